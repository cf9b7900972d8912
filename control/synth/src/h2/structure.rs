//! Structural checks made before the LMIs are solved, and the controller-independent lower
//! bound on the closed-loop H2 norm.

use eha_control::analysis::GeneralisedPlant;
use eha_control::model::design::eigenvalues;
use nalgebra::{Complex, DMatrix};

use super::error::SynthError;

/// Modes with `|z| >= 1 - UNIT_CIRCLE_MARGIN` count as not asymptotically stable.
const UNIT_CIRCLE_MARGIN: f64 = 1e-9;
/// PBH rank test: a singular value below `PBH_TOLERANCE * scale` counts as zero, `scale` the
/// largest of `|A|`, `|B2|` (or `|C2|`) and 1 (2-norms).
const PBH_TOLERANCE: f64 = 1e-8;

/// The smallest singular value of `[A - zI, M]` (or of its transpose, via `m` given
/// transposed), for the PBH test of one mode.
fn pbh_sigma(a: &DMatrix<f64>, m: &DMatrix<f64>, z: Complex<f64>) -> f64 {
    let n = a.nrows();
    let mut pencil = DMatrix::<Complex<f64>>::zeros(n, n + m.ncols());
    for i in 0..n {
        for j in 0..n {
            pencil[(i, j)] = Complex::new(a[(i, j)], 0.0);
        }
        pencil[(i, i)] -= z;
        for j in 0..m.ncols() {
            pencil[(i, n + j)] = Complex::new(m[(i, j)], 0.0);
        }
    }
    pencil
        .singular_values()
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

/// The first mode with `|z| >= 1` that fails the PBH test for `(A, M)`:
/// `(z, sigma_min, threshold)`.
fn unreachable_unstable_mode(
    a: &DMatrix<f64>,
    m: &DMatrix<f64>,
) -> Result<Option<(Complex<f64>, f64, f64)>, SynthError> {
    let scale = a.norm().max(m.norm()).max(1.0);
    let threshold = PBH_TOLERANCE * scale;
    for z in eigenvalues(a)? {
        if z.norm() < 1.0 - UNIT_CIRCLE_MARGIN {
            continue;
        }
        let sigma = pbh_sigma(a, m, z);
        if sigma <= threshold {
            return Ok(Some((z, sigma, threshold)));
        }
    }
    Ok(None)
}

/// `(A, B2)` stabilisable and `(C2, A)` detectable, by the PBH test on every mode with
/// `|z| >= 1`. Run it on the scaled plant (the thresholds are relative to its norms).
pub(crate) fn check_stabilisable_detectable(plant: &GeneralisedPlant) -> Result<(), SynthError> {
    if let Some((z, sigma, threshold)) = unreachable_unstable_mode(plant.a(), plant.b2())? {
        return Err(SynthError::NotStabilisable {
            re: z.re,
            im: z.im,
            modulus: z.norm(),
            sigma,
            threshold,
        });
    }
    let at = plant.a().transpose();
    let c2t = plant.c2().transpose();
    if let Some((z, sigma, threshold)) = unreachable_unstable_mode(&at, &c2t)? {
        return Err(SynthError::NotDetectable {
            re: z.re,
            im: z.im,
            modulus: z.norm(),
            sigma,
            threshold,
        });
    }
    Ok(())
}

/// (B.8) `D11 + D12 R D21 = 0` is solvable for R iff
/// `D11 = D12 D12^+ D11 D21^+ D21` (`^+` the Moore-Penrose inverse). Returns `true` when the
/// product `D12 R D21` is not identically zero, i.e. when the equality must go to the LMI
/// problem; `false` when D11 = 0 and there is nothing to impose.
pub(crate) fn check_feedthrough(plant: &GeneralisedPlant) -> Result<bool, SynthError> {
    let (d11, d12, d21) = (plant.d11(), plant.d12(), plant.d21());
    let pinv = |m: &DMatrix<f64>| {
        let eps = 1e-12 * m.norm().max(f64::MIN_POSITIVE);
        m.clone()
            .pseudo_inverse(eps)
            .unwrap_or_else(|_| m.transpose() * 0.0)
    };
    let reach = d12 * pinv(d12) * d11 * pinv(d21) * d21;
    let residual = (d11 - reach).norm();
    let scale = d11.norm();
    if residual > 1e-10 * scale.max(1e-300) && residual > 0.0 {
        return Err(SynthError::FeedthroughNotCancellable {
            residual,
            d11_norm: scale,
        });
    }
    Ok(d12.norm() > 0.0 && d21.norm() > 0.0)
}

/// A lower bound on the closed-loop H2 norm that holds for every controller.
///
/// The closed-loop impulse response from w to e1 is `h_0 = Dcl = 0` (B.8) and
/// `h_1 = Ccl Bcl = C1 B1 + C1 B2 Dk D21 + D12 Dk C2 B1 + D12 Dk C2 B2 Dk D21 + D12 Ck Bk D21`.
/// Every controller-dependent term has D12 on its left or D21 on its right, so the entries
/// `(i, j)` of `h_1` whose row `i` of D12 and column `j` of D21 are zero equal `(C1 B1)_ij`
/// whatever the controller: an impulse in w reaches e1 one sample later through the plant
/// alone, before the controller has measured anything (e2 sees w only through the state, one
/// sample late, and u acts on e1 only through the state, another sample later). Since
/// `||T||_2^2 = sum_k ||h_k||_F^2 >= ||h_1||_F^2`, the root of the sum of those squared
/// entries bounds the norm from below. For the HPCS (all D = 0) it is `|Cg1 Bg1d|`.
pub fn h2_lower_bound(plant: &GeneralisedPlant) -> f64 {
    let h1 = plant.c1() * plant.b1();
    let (d12, d21) = (plant.d12(), plant.d21());
    let mut sum = 0.0;
    for i in 0..h1.nrows() {
        if d12.row(i).iter().any(|v| *v != 0.0) {
            continue;
        }
        for j in 0..h1.ncols() {
            if d21.column(j).iter().all(|v| *v == 0.0) {
                sum += h1[(i, j)] * h1[(i, j)];
            }
        }
    }
    sum.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_control::model::hpcs::generalised_zoh;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// A 2-state plant: an unstable mode 1.2 and a stable one 0.5, with `b2` and `c2` chosen
    /// per test.
    fn two_state(b2: &[f64], c2: &[f64]) -> GeneralisedPlant {
        GeneralisedPlant::new(
            dm(2, 2, &[1.2, 0.0, 0.0, 0.5]),
            dm(2, 1, &[1.0, 1.0]),
            dm(2, 1, b2),
            dm(1, 2, &[1.0, 1.0]),
            dm(1, 2, c2),
            dm(1, 1, &[0.0]),
            dm(1, 1, &[0.0]),
            dm(1, 1, &[0.0]),
            0.01,
        )
        .unwrap()
    }

    #[test]
    fn pbh_finds_the_unreachable_and_the_unseen_unstable_mode() {
        // The stable mode may be unreachable and unseen.
        assert!(check_stabilisable_detectable(&two_state(&[1.0, 0.0], &[1.0, 0.0])).is_ok());
        match check_stabilisable_detectable(&two_state(&[0.0, 1.0], &[1.0, 1.0])) {
            Err(SynthError::NotStabilisable { re, im, sigma, .. }) => {
                assert!((re - 1.2).abs() < 1e-12 && im == 0.0 && sigma < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        match check_stabilisable_detectable(&two_state(&[1.0, 1.0], &[0.0, 1.0])) {
            Err(SynthError::NotDetectable { re, .. }) => assert!((re - 1.2).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        // The HPCS: the integrator (z = 1) is reachable and seen.
        assert!(check_stabilisable_detectable(&generalised_zoh(0.03).unwrap()).is_ok());
    }

    #[test]
    fn lower_bound_is_cg1_bg1d_for_the_hpcs_and_shrinks_with_d_terms() {
        for ts in [0.03, 0.003] {
            let g = generalised_zoh(ts).unwrap();
            // Cg1 Bg1d = 0.5 (1 - e^-Ts) (the reference model alone).
            let expected = 0.5 * (1.0 - (-ts).exp());
            assert!((h2_lower_bound(&g) - expected).abs() < 1e-15, "{ts}");
        }
        let with = |d12: f64, d21: f64| {
            GeneralisedPlant::new(
                dm(1, 1, &[0.5]),
                dm(1, 1, &[2.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[3.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[0.0]),
                dm(1, 1, &[d12]),
                dm(1, 1, &[d21]),
                0.01,
            )
            .unwrap()
        };
        assert_eq!(h2_lower_bound(&with(0.0, 0.0)), 6.0);
        assert_eq!(h2_lower_bound(&with(1.0, 0.0)), 0.0);
        assert_eq!(h2_lower_bound(&with(0.0, 1.0)), 0.0);
    }

    #[test]
    fn feedthrough_must_be_cancellable() {
        let g = |d11: f64, d12: f64, d21: f64| {
            GeneralisedPlant::new(
                dm(1, 1, &[0.5]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[d11]),
                dm(1, 1, &[d12]),
                dm(1, 1, &[d21]),
                0.01,
            )
            .unwrap()
        };
        assert_eq!(check_feedthrough(&g(0.0, 0.0, 0.0)), Ok(false));
        assert_eq!(check_feedthrough(&g(0.3, 2.0, 1.0)), Ok(true));
        assert!(matches!(
            check_feedthrough(&g(0.3, 0.0, 1.0)),
            Err(SynthError::FeedthroughNotCancellable { .. })
        ));
        assert!(matches!(
            check_feedthrough(&g(0.3, 1.0, 0.0)),
            Err(SynthError::FeedthroughNotCancellable { .. })
        ));
    }
}
