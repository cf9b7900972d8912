//! Discrete algebraic Riccati equation and the discrete LQR baseline.
//!
//! `A' P A - P - A' P B (R + B' P B)^{-1} B' P A + Q = 0`, `K = (R + B' P B)^{-1} B' P A`, so
//! that `u = -K x` minimises `sum x' Q x + u' R u` and `A - B K` is Schur stable.
//!
//! Solved by the structured doubling algorithm (SDA; Chu, Fan, Lin and Wang 2004):
//! `A_0 = A`, `G_0 = B R^-1 B'`, `H_0 = Q`,
//! `A_{j+1} = A_j (I + G_j H_j)^-1 A_j`, `G_{j+1} = G_j + A_j (I + G_j H_j)^-1 G_j A_j'`,
//! `H_{j+1} = H_j + A_j' H_j (I + G_j H_j)^-1 A_j`, with `H_j -> P` quadratically when (A, B) is
//! stabilisable and (Q, A) detectable. The result is checked: residual of the DARE and
//! spectral radius of `A - B K`.

use nalgebra::DMatrix;

use super::AnalysisError;
use super::system::{balance, check_matrix, check_square};
use crate::model::design::{eigenvalues, spectral_radius};

/// Accepted relative residual of the DARE (Frobenius norms, relative to `|A|^2 |P| + |Q|`).
pub const DARE_RESIDUAL_TOLERANCE: f64 = 1e-9;
const SDA_MAX_ITERATIONS: usize = 100;

/// The stabilising solution of the DARE and its LQR gain.
#[derive(Debug, Clone, PartialEq)]
pub struct DareSolution {
    /// `P = P' >= 0`.
    pub p: DMatrix<f64>,
    /// `K = (R + B' P B)^{-1} B' P A` (m x n); the control law is `u = -K x`.
    pub k: DMatrix<f64>,
    /// Spectral radius of `A - B K` (< 1).
    pub closed_loop_spectral_radius: f64,
    /// Relative residual of the DARE.
    pub residual: f64,
    /// SDA iterations used.
    pub iterations: usize,
}

fn check_symmetric(name: &'static str, m: &DMatrix<f64>) -> Result<(), AnalysisError> {
    let asymmetry = (m - m.transpose()).abs().max();
    if asymmetry <= 1e-12 * m.abs().max() {
        Ok(())
    } else {
        Err(AnalysisError::Argument {
            name,
            value: asymmetry,
            expected: "a symmetric matrix (the value is max |M - M'|)",
        })
    }
}

/// Relative residual of the DARE for a candidate P.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let at_p = a.transpose() * p;
    let gain = (r + b.transpose() * p * b)
        .lu()
        .solve(&(b.transpose() * p * a));
    let Some(gain) = gain else {
        return f64::INFINITY;
    };
    let res = &at_p * a - p - &at_p * b * gain + q;
    let scale = a.norm_squared() * p.norm() + q.norm();
    if scale == 0.0 {
        0.0
    } else {
        res.norm() / scale
    }
}

/// Solves the DARE for `A` (n x n), `B` (n x m), `Q = Q' >= 0` (n x n), `R = R' > 0` (m x m).
///
/// Errors: shapes, non-finite entries, Q not symmetric positive semi-definite, R not
/// symmetric positive definite, no convergence, [`AnalysisError::NoStabilisingSolution`]
/// when (A, B) is not stabilisable (the iteration diverges, or `A - B K` is not Schur).
#[allow(non_snake_case)]
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, AnalysisError> {
    let n = check_square("a", a)?;
    let m = b.ncols().max(1);
    check_matrix("b", b, n, m, "as many rows as A and at least one column")?;
    check_matrix("q", q, n, n, "the size of A")?;
    check_matrix("r", r, m, m, "as many rows and columns as B has columns")?;
    check_symmetric("q", q)?;
    check_symmetric("r", r)?;
    let q_min = eigenvalues(q)?
        .iter()
        .map(|l| l.re)
        .fold(f64::INFINITY, f64::min);
    if q_min < -1e-12 * q.abs().max() {
        return Err(AnalysisError::Argument {
            name: "q",
            value: q_min,
            expected: "a positive semi-definite matrix (the value is its smallest eigenvalue)",
        });
    }
    let r_chol = r
        .clone()
        .cholesky()
        .ok_or_else(|| AnalysisError::Argument {
            name: "r",
            value: eigenvalues(r)
                .map(|l| l.iter().map(|z| z.re).fold(f64::INFINITY, f64::min))
                .unwrap_or(f64::NAN),
            expected: "a positive definite matrix (the value is its smallest eigenvalue)",
        })?;

    let I = DMatrix::<f64>::identity(n, n);
    let (mut Aj, mut G, mut H) = (a.clone(), b * r_chol.solve(&b.transpose()), q.clone());
    let diverged = AnalysisError::NoStabilisingSolution {
        reason: "the doubling iteration diverges",
        spectral_radius: f64::INFINITY,
    };
    let mut iterations = 0;
    loop {
        iterations += 1;
        if iterations > SDA_MAX_ITERATIONS {
            return Err(AnalysisError::NoConvergence {
                what: "structured doubling algorithm for the DARE",
                iterations: SDA_MAX_ITERATIONS,
            });
        }
        let lu = (&I + &G * &H).lu();
        let (Some(w_a), Some(w_g)) = (lu.solve(&Aj), lu.solve(&G)) else {
            return Err(diverged);
        };
        let H_next = &H + Aj.transpose() * &H * &w_a;
        G = &G + &Aj * w_g * Aj.transpose();
        Aj = &Aj * w_a;
        let change = (&H_next - &H).norm();
        H = (&H_next + H_next.transpose()) * 0.5;
        if !H
            .iter()
            .chain(G.iter())
            .chain(Aj.iter())
            .all(|v| v.is_finite())
        {
            return Err(diverged);
        }
        if change <= 1e-14 * H.norm() {
            break;
        }
    }
    let p = H;
    let k = (r + b.transpose() * &p * b)
        .lu()
        .solve(&(b.transpose() * &p * a))
        .ok_or(AnalysisError::Singular {
            what: "DARE: R + B' P B",
        })?;
    let rho = spectral_radius(&balance(&(a - b * &k)))?;
    if rho >= 1.0 {
        return Err(AnalysisError::NoStabilisingSolution {
            reason: "A - B K is not Schur stable",
            spectral_radius: rho,
        });
    }
    let residual = dare_residual(a, b, q, r, &p);
    if residual > DARE_RESIDUAL_TOLERANCE {
        return Err(AnalysisError::Residual {
            what: "discrete algebraic Riccati equation",
            residual,
            tolerance: DARE_RESIDUAL_TOLERANCE,
        });
    }
    Ok(DareSolution {
        p,
        k,
        closed_loop_spectral_radius: rho,
        residual,
        iterations,
    })
}

/// Discrete LQR: the gain `K` of `u = -K x` and the cost matrix `P` (see [`dare`]).
pub fn dlqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), AnalysisError> {
    let s = dare(a, b, q, r)?;
    Ok((s.k, s.p))
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use crate::EhaParams;
    use crate::model::design::appendix_c_zoh;
    use approx::assert_relative_eq;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    fn eha_zoh() -> (DMatrix<f64>, DMatrix<f64>) {
        let m = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        (
            DMatrix::from_column_slice(3, 3, m.a.as_slice()),
            DMatrix::from_column_slice(3, 1, m.b.as_slice()),
        )
    }

    /// Riccati difference equation from P = Q, iterated to a fixed point (independent of SDA).
    fn riccati_iteration(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> DMatrix<f64> {
        let mut p = q.clone();
        for _ in 0..100_000 {
            let k = (r + b.transpose() * &p * b)
                .lu()
                .solve(&(b.transpose() * &p * a))
                .unwrap();
            let next = a.transpose() * &p * a - a.transpose() * &p * b * k + q;
            let done = (&next - &p).norm() <= 1e-15 * next.norm();
            p = next;
            if done {
                break;
            }
        }
        p
    }

    #[test]
    fn scalar_dare_is_the_positive_root_of_a_quadratic() {
        // b^2 p^2 + (r (1 - a^2) - q b^2) p - q r = 0.
        for (a, b, q, r) in [
            (1.2, 0.5, 2.0, 0.3),
            (0.5, 1.0, 1.0, 1.0),
            (-3.0, 2.0, 0.1, 5.0),
        ] {
            let s = dare(
                &dm(1, 1, &[a]),
                &dm(1, 1, &[b]),
                &dm(1, 1, &[q]),
                &dm(1, 1, &[r]),
            )
            .unwrap();
            let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
            let p = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert_relative_eq!(s.p[(0, 0)], p, max_relative = 1e-12);
            let k = b * p * a / (r + b * b * p);
            assert_relative_eq!(s.k[(0, 0)], k, max_relative = 1e-12);
            assert!((a - b * k).abs() < 1.0);
        }
    }

    #[test]
    fn eha_lqr_matches_scipy() {
        // scipy.linalg.solve_discrete_are(Ad, Bd, diag(1e8, 0, 0), 1) on the ZOH model at 1 ms:
        // K = [9.058535065414e+03, 2.121593244467e+01, 1.755320027219e-01],
        // P[0,0] = 1042325268.3116794, rho(A - BK) = 0.940728168781785.
        let (a, b) = eha_zoh();
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[1e8, 0.0, 0.0]));
        let r = dm(1, 1, &[1.0]);
        let s = dare(&a, &b, &q, &r).unwrap();
        for (got, want) in
            s.k.iter()
                .zip([9.058535065414e3, 2.121593244467e1, 1.755320027219e-1])
        {
            assert_relative_eq!(*got, want, max_relative = 1e-9);
        }
        assert_relative_eq!(s.p[(0, 0)], 1042325268.3116794, max_relative = 1e-9);
        assert_relative_eq!(
            s.closed_loop_spectral_radius,
            0.940728168781785,
            max_relative = 1e-9
        );
        assert!(s.residual < 1e-12, "{}", s.residual);
        // The Riccati difference equation converges to the same P.
        let p_iter = riccati_iteration(&a, &b, &q, &r);
        assert!((&p_iter - &s.p).norm() <= 1e-9 * s.p.norm());
        let (k, p) = dlqr(&a, &b, &q, &r).unwrap();
        assert_eq!((k, p), (s.k, s.p));
    }

    #[test]
    fn integral_augmented_lqr_matches_scipy() {
        // [x; sum e] with sum e+ = sum e - x, Q = diag(1e8, 1, 1e-6, 100), R = 0.5. scipy:
        // K = [1.250499912911e+04, 3.496025937134e+01, 2.308742698114e-01, -1.239110632532e+01],
        // rho(A - BK) = 0.9990004864855636.
        let (ad, bd) = eha_zoh();
        let mut a = DMatrix::zeros(4, 4);
        a.view_mut((0, 0), (3, 3)).copy_from(&ad);
        a[(3, 0)] = -1.0;
        a[(3, 3)] = 1.0;
        let mut b = DMatrix::zeros(4, 1);
        b.view_mut((0, 0), (3, 1)).copy_from(&bd);
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[1e8, 1.0, 1e-6, 1e2]));
        let s = dare(&a, &b, &q, &dm(1, 1, &[0.5])).unwrap();
        let want = [
            1.250499912911e4,
            3.496025937134e1,
            2.308742698114e-1,
            -1.239110632532e1,
        ];
        for (got, want) in s.k.iter().zip(want) {
            assert_relative_eq!(*got, want, max_relative = 1e-8);
        }
        assert_relative_eq!(
            s.closed_loop_spectral_radius,
            0.9990004864855636,
            max_relative = 1e-10
        );
        assert!(dare_residual(&a, &b, &q, &dm(1, 1, &[0.5]), &s.p) < 1e-10);
    }

    #[test]
    fn mimo_dare_has_a_small_residual() {
        #[rustfmt::skip]
        let a = dm(4, 4, &[
            1.1, 0.2, 0.0, 0.0,
            0.0, 0.9, 0.5, 0.0,
            0.0, 0.0, 1.05, 0.3,
            0.2, 0.0, 0.0, 0.7,
        ]);
        let b = dm(4, 2, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.5]);
        let q = DMatrix::identity(4, 4);
        let r = dm(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let s = dare(&a, &b, &q, &r).unwrap();
        assert!(s.residual < 1e-12);
        assert!(s.closed_loop_spectral_radius < 1.0);
        let p_iter = riccati_iteration(&a, &b, &q, &r);
        assert!((&p_iter - &s.p).norm() <= 1e-9 * s.p.norm());
    }

    #[test]
    fn non_stabilisable_pairs_are_reported() {
        // Mode 2.0 is not reachable from B.
        let a = dm(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let b = dm(2, 1, &[0.0, 1.0]);
        let r = dm(1, 1, &[1.0]);
        for q in [DMatrix::identity(2, 2), dm(2, 2, &[0.0, 0.0, 0.0, 1.0])] {
            assert!(
                matches!(
                    dare(&a, &b, &q, &r),
                    Err(AnalysisError::NoStabilisingSolution { .. })
                ),
                "{q}"
            );
        }
    }

    #[test]
    fn bad_weights_are_rejected() {
        let (a, b) = (dm(1, 1, &[0.5]), dm(1, 1, &[1.0]));
        let r = dm(1, 1, &[1.0]);
        assert!(matches!(
            dare(&a, &b, &dm(1, 1, &[-1.0]), &r),
            Err(AnalysisError::Argument { name: "q", value, .. }) if value == -1.0
        ));
        assert!(matches!(
            dare(&a, &b, &dm(1, 1, &[1.0]), &dm(1, 1, &[0.0])),
            Err(AnalysisError::Argument { name: "r", .. })
        ));
        let a2 = DMatrix::identity(2, 2) * 0.5;
        let b2 = dm(2, 1, &[1.0, 1.0]);
        assert!(matches!(
            dare(&a2, &b2, &dm(2, 2, &[1.0, 0.5, 0.0, 1.0]), &r),
            Err(AnalysisError::Argument { name: "q", .. })
        ));
        assert!(matches!(
            dare(
                &a2,
                &dm(3, 1, &[1.0, 1.0, 1.0]),
                &DMatrix::identity(2, 2),
                &r
            ),
            Err(AnalysisError::Shape { name: "b", .. })
        ));
    }
}
