//! H-infinity norm of a Schur-stable discrete system, two independent ways.
//!
//! - [`hinf_norm_sweep`]: `max_w sigma_max(G(e^{j w Ts}))` on a dense grid (w = 0, log-spaced
//!   points up to the Nyquist frequency, plus the angle of every pole and points either side of
//!   it at the pole's half-power width, so that lightly damped peaks are sampled), each local
//!   maximum of the grid refined by golden-section search. A lower bound that converges to the
//!   norm; it uses only frequency-response evaluations.
//! - [`hinf_norm_hamiltonian`]: bisection on gamma with the Hamiltonian test. The discrete
//!   system is first mapped to continuous time by the bilinear (Cayley) transform
//!   `z = (1 + s)/(1 - s)`, which maps the unit circle onto the imaginary axis
//!   (`e^{j theta}` <-> `j tan(theta/2)`) and so preserves the H-infinity norm:
//!   `Ac = (I + A)^{-1}(A - I)`, `Bc = sqrt 2 (I + A)^{-1} B`, `Cc = sqrt 2 C (I + A)^{-1}`,
//!   `Dc = D - C (I + A)^{-1} B` (I + A is invertible because A is Schur stable). For
//!   `gamma > sigma_max(Dc)`, gamma is a singular value of `Gc(j w)` iff `j w` is an eigenvalue
//!   of the Hamiltonian matrix
//!   `H = [[Ac + Bc R^-1 Dc' Cc, gamma Bc R^-1 Bc'], [-gamma Cc' S^-1 Cc, -(Ac + Bc R^-1 Dc' Cc)']]`
//!   with `R = gamma^2 I - Dc' Dc`, `S = gamma^2 I - Dc Dc'` (Boyd, Balakrishnan and Kabamba
//!   1989; Bruinsma and Steinbuch 1990), so `gamma > |G|_inf` iff H has no imaginary
//!   eigenvalue. We use the bilinear route rather than the discrete symplectic matrix because
//!   the latter needs A invertible, and the PI+FF closed loop (C.14) has an eigenvalue at 0
//!   (the stored r_{k-1}); the symplectic *pencil* would need a QZ solver, which nalgebra does
//!   not have.
//!
//!   Every "gamma is below the norm" decision is certified: the imaginary eigenvalues found
//!   are turned into frequencies and `sigma_max(Gc(j w))` is evaluated at them and at the
//!   midpoints between them; the largest value becomes the new lower bound (the
//!   Boyd-Balakrishnan step). A near-imaginary eigenvalue that is not a crossing therefore
//!   cannot raise the lower bound, and the upper bound is only lowered when H has no
//!   eigenvalue within the tolerance of the axis.

use nalgebra::{Complex, DMatrix};

use super::AnalysisError;
use super::frequency::{evaluate, log_frequencies, max_singular_value};
use super::system::{DiscreteSystem, balance};
use crate::model::design::eigenvalues;

/// The H-infinity norm and a frequency where it is reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// `sup_w sigma_max(G(e^{j w Ts}))`.
    pub gamma: f64,
    /// Peak frequency [rad/s], in `[0, pi/Ts]`.
    pub peak_frequency: f64,
}

/// Log-spaced points of the default sweep, from `1e-6` of Nyquist to Nyquist.
pub const SWEEP_POINTS: usize = 2000;
/// Relative gap between the bounds at which the Hamiltonian bisection stops.
pub const HAMILTONIAN_RTOL: f64 = 1e-10;
/// An eigenvalue of H counts as imaginary when `|Re| <= IMAGINARY_TOL (|lambda| + |H|_bal eps)`.
const IMAGINARY_TOL: f64 = 1e-6;
const MAX_BISECTIONS: usize = 200;

fn sigma_at(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    s: Complex<f64>,
) -> Result<f64, AnalysisError> {
    let g = evaluate(a, b, c, d, s).ok_or(AnalysisError::Singular {
        what: "H-infinity norm: frequency response at a pole",
    })?;
    max_singular_value(&g).ok_or(AnalysisError::NoConvergence {
        what: "singular value decomposition of the frequency response",
        iterations: 1000,
    })
}

/// [`hinf_norm_sweep_with`] with [`SWEEP_POINTS`] grid points.
pub fn hinf_norm_sweep(sys: &DiscreteSystem) -> Result<HinfNorm, AnalysisError> {
    hinf_norm_sweep_with(sys, SWEEP_POINTS)
}

/// Dense sweep on the unit circle with golden-section refinement of every local maximum.
/// `points >= 2` log-spaced frequencies; errors when the system is not Schur stable.
pub fn hinf_norm_sweep_with(
    sys: &DiscreteSystem,
    points: usize,
) -> Result<HinfNorm, AnalysisError> {
    sys.require_stable()?;
    let (ts, nyquist) = (sys.ts(), sys.nyquist());
    let theta_of = |w: f64| w * ts;
    // Work in theta = w Ts in [0, pi]; |G(e^{j theta})| is even about 0 and about pi.
    let f = |theta: f64| -> Result<f64, AnalysisError> {
        let folded = fold_angle(theta);
        sigma_at(
            sys.a(),
            sys.b(),
            sys.c(),
            sys.d(),
            Complex::from_polar(1.0, folded),
        )
    };
    let mut grid: Vec<f64> = vec![0.0];
    grid.extend(
        log_frequencies(nyquist * 1e-6, nyquist, points)?
            .into_iter()
            .map(theta_of),
    );
    for pole in sys.poles()? {
        let (r, angle) = (pole.norm(), pole.arg().abs());
        if r == 0.0 {
            continue;
        }
        // Half-power half-width of a resonance at radius r: about 1 - r in angle.
        let width = (1.0 - r).max(1e-12);
        for k in [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0] {
            let theta = angle + k * width;
            if (0.0..=std::f64::consts::PI).contains(&theta) {
                grid.push(theta);
            }
        }
    }
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    let values: Vec<f64> = grid.iter().map(|&t| f(t)).collect::<Result<_, _>>()?;

    let mut best = (values[0], grid[0]);
    let last = grid.len() - 1;
    for i in 0..=last {
        let left = if i == 0 { values[1] } else { values[i - 1] };
        let right = if i == last {
            values[last - 1]
        } else {
            values[i + 1]
        };
        // Local maxima only; on a plateau refine its first point only.
        if values[i] < left || values[i] < right || (i > 0 && values[i] == left) {
            continue;
        }
        // Bracketing triple; at the ends mirror about 0 or pi.
        let lo = if i == 0 { -grid[1] } else { grid[i - 1] };
        let hi = if i == last {
            2.0 * std::f64::consts::PI - grid[last - 1]
        } else {
            grid[i + 1]
        };
        let (value, theta) = golden_section_max(&f, lo, grid[i], values[i], hi)?;
        if value > best.0 {
            best = (value, fold_angle(theta));
        }
    }
    Ok(HinfNorm {
        gamma: best.0,
        peak_frequency: best.1 / ts,
    })
}

/// Maps any angle to `[0, pi]` using the symmetries of `|G(e^{j theta})|`.
fn fold_angle(theta: f64) -> f64 {
    let t = theta.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        std::f64::consts::TAU - t
    } else {
        t
    }
}

/// Golden-section search for a local maximum of `f` inside the bracket `lo < mid < hi` with
/// `f(mid) >= f(lo), f(hi)`; returns `(max, argmax)`.
fn golden_section_max<F>(
    f: &F,
    mut lo: f64,
    mut mid: f64,
    mut f_mid: f64,
    mut hi: f64,
) -> Result<(f64, f64), AnalysisError>
where
    F: Fn(f64) -> Result<f64, AnalysisError>,
{
    const RATIO: f64 = 0.381_966_011_250_105_1; // 2 - golden ratio
    for _ in 0..200 {
        if hi - lo <= 1e-12 * mid.abs().max(1e-6) {
            break;
        }
        // Probe the larger of the two sub-intervals.
        let x = if hi - mid > mid - lo {
            mid + RATIO * (hi - mid)
        } else {
            mid - RATIO * (mid - lo)
        };
        let fx = f(x)?;
        if fx > f_mid {
            if x > mid {
                lo = mid;
            } else {
                hi = mid;
            }
            mid = x;
            f_mid = fx;
        } else if x > mid {
            hi = x;
        } else {
            lo = x;
        }
    }
    Ok((f_mid, mid))
}

/// A continuous-time realisation `(Ac, Bc, Cc, Dc)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousRealisation {
    /// State matrix Ac (n x n).
    pub a: DMatrix<f64>,
    /// Input matrix Bc (n x m).
    pub b: DMatrix<f64>,
    /// Output matrix Cc (p x n).
    pub c: DMatrix<f64>,
    /// Feedthrough matrix Dc (p x m).
    pub d: DMatrix<f64>,
}

/// Bilinear (Cayley) transform `z = (1 + s)/(1 - s)`: `Gc(s) = G((1 + s)/(1 - s))`, with
/// `G(e^{j theta}) = Gc(j tan(theta/2))`. Error when -1 is an eigenvalue of A.
pub fn bilinear_to_continuous(
    sys: &DiscreteSystem,
) -> Result<ContinuousRealisation, AnalysisError> {
    let n = sys.states();
    let identity = DMatrix::<f64>::identity(n, n);
    let lu = (&identity + sys.a()).lu();
    let singular = AnalysisError::Singular {
        what: "bilinear transform: I + A (-1 is an eigenvalue of A)",
    };
    let m_inv_a = lu.solve(&(sys.a() - &identity)).ok_or(singular.clone())?;
    let m_inv_b = lu.solve(sys.b()).ok_or(singular.clone())?;
    // C (I + A)^{-1} = ((I + A)'^{-1} C')'.
    let c_m_inv = (&identity + sys.a())
        .transpose()
        .lu()
        .solve(&sys.c().transpose())
        .ok_or(singular)?
        .transpose();
    let sqrt2 = std::f64::consts::SQRT_2;
    Ok(ContinuousRealisation {
        a: m_inv_a,
        b: &m_inv_b * sqrt2,
        c: &c_m_inv * sqrt2,
        d: sys.d() - sys.c() * m_inv_b,
    })
}

/// Frequencies `w >= 0` (of the continuous realisation) at which `gamma` is a singular value,
/// from the Hamiltonian's imaginary-axis eigenvalues, mirrored to include `-w`.
fn crossings(cont: &ContinuousRealisation, gamma: f64) -> Result<Vec<f64>, AnalysisError> {
    let (ac, bc, cc, dc) = (&cont.a, &cont.b, &cont.c, &cont.d);
    let (n, m, p) = (ac.nrows(), bc.ncols(), cc.nrows());
    let g2 = gamma * gamma;
    let r = DMatrix::<f64>::identity(m, m) * g2 - dc.transpose() * dc;
    let s = DMatrix::<f64>::identity(p, p) * g2 - dc * dc.transpose();
    let not_pd = AnalysisError::Singular {
        what: "Hamiltonian test: gamma^2 I - D'D",
    };
    let r_chol = r.cholesky().ok_or(not_pd.clone())?;
    let s_chol = s.cholesky().ok_or(not_pd)?;
    let f = ac + bc * r_chol.solve(&(dc.transpose() * cc));
    let top_right = bc * r_chol.solve(&bc.transpose()) * gamma;
    let bottom_left = cc.transpose() * s_chol.solve(cc) * -gamma;
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(&f);
    h.view_mut((0, n), (n, n)).copy_from(&top_right);
    h.view_mut((n, 0), (n, n)).copy_from(&bottom_left);
    h.view_mut((n, n), (n, n)).copy_from(&(-f.transpose()));
    let h = balance(&h);
    let scale = h.abs().max() * f64::EPSILON;
    let mut w: Vec<f64> = eigenvalues(&h)?
        .into_iter()
        .filter(|l| l.re.abs() <= IMAGINARY_TOL * (l.norm() + scale))
        .map(|l| l.im.abs())
        .collect();
    w.sort_by(f64::total_cmp);
    Ok(w)
}

/// [`hinf_norm_hamiltonian_with`] with [`HAMILTONIAN_RTOL`].
pub fn hinf_norm_hamiltonian(sys: &DiscreteSystem) -> Result<HinfNorm, AnalysisError> {
    hinf_norm_hamiltonian_with(sys, HAMILTONIAN_RTOL)
}

/// Bisection on gamma with the Hamiltonian test of the bilinear-transformed system, until the
/// certified lower bound and the upper bound are within `rtol` (relative). Returns the lower
/// bound (a value of `sigma_max` actually reached) and its frequency. The upper bound is as
/// good as the eigenvalues of H: on a resonance with damping ratio 1e-5 it agrees with the
/// sweep to 3e-10 rather than `rtol`.
pub fn hinf_norm_hamiltonian_with(
    sys: &DiscreteSystem,
    rtol: f64,
) -> Result<HinfNorm, AnalysisError> {
    if !(rtol.is_finite() && rtol > 0.0) {
        return Err(AnalysisError::Argument {
            name: "rtol",
            value: rtol,
            expected: "a finite relative tolerance > 0",
        });
    }
    sys.require_stable()?;
    let cont = bilinear_to_continuous(sys)?;
    let sigma = |w: f64| sigma_at(&cont.a, &cont.b, &cont.c, &cont.d, Complex::new(0.0, w));
    // Initial lower bound: w = infinity (the Nyquist point, sigma(Dc)), DC, and the moduli and
    // imaginary parts of the poles of Ac.
    let mut lower = (
        max_singular_value(&cont.d.map(|v| Complex::new(v, 0.0))).unwrap_or(0.0),
        f64::INFINITY,
    );
    let mut trial = vec![0.0];
    for pole in eigenvalues(&cont.a)? {
        trial.push(pole.im.abs());
        trial.push(pole.norm());
    }
    for w in trial {
        let value = sigma(w)?;
        if value > lower.0 {
            lower = (value, w);
        }
    }
    if lower.0 == 0.0 {
        return Ok(HinfNorm {
            gamma: 0.0,
            peak_frequency: 0.0,
        });
    }
    // Returns Some(certified lower bound, frequency) when gamma is below the norm.
    let below = |gamma: f64| -> Result<Option<(f64, f64)>, AnalysisError> {
        let w = crossings(&cont, gamma)?;
        if w.is_empty() {
            return Ok(None);
        }
        let mut probes: Vec<f64> = w.clone();
        probes.push(0.5 * w[0]); // midpoint of [-w0, w0]
        probes.extend(w.windows(2).map(|p| 0.5 * (p[0] + p[1])));
        let mut best: Option<(f64, f64)> = None;
        for x in probes {
            let value = sigma(x)?;
            if value >= gamma && best.is_none_or(|b| value > b.0) {
                best = Some((value, x));
            }
        }
        Ok(best)
    };
    let mut upper = 2.0 * lower.0;
    let mut iterations = 0;
    while let Some(found) = below(upper)? {
        if found.0 > lower.0 {
            lower = found;
        }
        upper = 2.0 * lower.0.max(upper);
        iterations += 1;
        if iterations > MAX_BISECTIONS {
            return Err(AnalysisError::NoConvergence {
                what: "H-infinity norm: search for an upper bound",
                iterations,
            });
        }
    }
    while upper - lower.0 > rtol * lower.0 {
        iterations += 1;
        if iterations > MAX_BISECTIONS {
            return Err(AnalysisError::NoConvergence {
                what: "H-infinity norm: bisection on gamma",
                iterations,
            });
        }
        let gamma = 0.5 * (lower.0 + upper);
        match below(gamma)? {
            // A certified value is >= gamma > the previous lower bound.
            Some(found) => lower = found,
            None => upper = gamma,
        }
    }
    // Back to the unit circle: theta = 2 atan(w).
    Ok(HinfNorm {
        gamma: lower.0,
        peak_frequency: 2.0 * lower.1.atan() / sys.ts(),
    })
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use crate::EhaParams;
    use crate::analysis::interconnection::{pi_ff_closed_loop, pi_ff_error_closed_loop};
    use crate::model::design::{appendix_c_zoh, pi_ff_augmented, zoh_dyn};
    use approx::assert_relative_eq;
    use std::f64::consts::PI;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    fn both(sys: &DiscreteSystem) -> (HinfNorm, HinfNorm) {
        (
            hinf_norm_sweep(sys).unwrap(),
            hinf_norm_hamiltonian(sys).unwrap(),
        )
    }

    fn assert_agree(sys: &DiscreteSystem, reference: f64, peak: f64) {
        let (sweep, ham) = both(sys);
        assert_relative_eq!(sweep.gamma, ham.gamma, max_relative = 1e-6);
        assert_relative_eq!(sweep.gamma, reference, max_relative = 1e-6);
        assert_relative_eq!(ham.gamma, reference, max_relative = 1e-6);
        // The peak frequency is flat-topped: 1e-3 relative is all it is determined to.
        assert_relative_eq!(sweep.peak_frequency, peak, max_relative = 1e-3);
        assert_relative_eq!(ham.peak_frequency, peak, max_relative = 1e-3);
    }

    /// `wn^2 / (s^2 + 2 zeta wn s + wn^2)` discretised by ZOH.
    fn second_order(wn: f64, zeta: f64, ts: f64) -> DiscreteSystem {
        let a = dm(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * zeta * wn]);
        let b = dm(2, 1, &[0.0, wn * wn]);
        let (ad, bd) = zoh_dyn(&a, &b, ts).unwrap();
        DiscreteSystem::strictly_proper(ad, bd, dm(1, 2, &[1.0, 0.0]), ts).unwrap()
    }

    /// The 5-state PI+FF closed loop (C.14) of the thesis K on the ZOH model at 1 ms, G = 1.
    fn thesis_loop(e: &[f64], f: f64) -> DiscreteSystem {
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let aug = pi_ff_augmented(&model, 1.0);
        pi_ff_closed_loop(
            &aug,
            [2428.6, 20.2, 2.8e4],
            &dm(1, 5, e),
            &dm(1, 1, &[f]),
            1e-3,
        )
        .unwrap()
    }

    #[test]
    fn first_order_peaks_are_analytic() {
        // G = b/(z - a): peak b/(1 - |a|) at w = 0 for a > 0, at Nyquist for a < 0.
        let ts = 0.01;
        for (a, peak) in [(0.6, 0.0), (-0.6, PI / ts)] {
            let sys = DiscreteSystem::strictly_proper(
                dm(1, 1, &[a]),
                dm(1, 1, &[2.0]),
                dm(1, 1, &[1.0]),
                ts,
            )
            .unwrap();
            let (sweep, ham) = both(&sys);
            assert_relative_eq!(sweep.gamma, 5.0, max_relative = 1e-12);
            assert_relative_eq!(ham.gamma, 5.0, max_relative = 1e-9);
            assert!(
                (sweep.peak_frequency - peak).abs() < 1e-6 * PI / ts,
                "{sweep:?}"
            );
            assert!(
                (ham.peak_frequency - peak).abs() < 1e-6 * PI / ts,
                "{ham:?}"
            );
        }
    }

    #[test]
    fn lightly_damped_peak_agrees_with_scipy() {
        // wn = 50 rad/s, zeta = 0.002, Ts = 1 ms (ZOH). numpy dense sweep (4e5 points) refined
        // with scipy.optimize.minimize_scalar: 249.97445930512342 at 49.999799916481656 rad/s.
        let sys = second_order(50.0, 0.002, 1e-3);
        assert_agree(&sys, 249.97445930512342, 49.999799916481656);
        // Continuous-time intuition: 1/(2 zeta sqrt(1 - zeta^2)) = 250.0005.
        assert_relative_eq!(
            hinf_norm_sweep(&sys).unwrap().gamma,
            250.0,
            max_relative = 2e-4
        );
    }

    #[test]
    fn very_lightly_damped_peak_is_found_even_on_a_coarse_grid() {
        // zeta = 1e-5: the resonance is 1e-3 rad/s wide; 20 grid points cannot see it, the
        // pole-angle points do.
        let sys = second_order(50.0, 1e-5, 1e-3);
        let coarse = hinf_norm_sweep_with(&sys, 20).unwrap();
        let ham = hinf_norm_hamiltonian(&sys).unwrap();
        assert_relative_eq!(coarse.gamma, ham.gamma, max_relative = 1e-6);
        assert_relative_eq!(ham.gamma, 5e4, max_relative = 1e-3);
    }

    #[test]
    fn mimo_norm_agrees_with_scipy() {
        // numpy/scipy (same sweep + refinement): 5.731155814631196 at 291.56564787750006 rad/s.
        #[rustfmt::skip]
        let a = dm(4, 4, &[
            0.5,  0.3,  0.0, 0.1,
            -0.4, 0.6,  0.2, 0.0,
            0.0,  0.0, -0.7, 0.5,
            0.1,  0.0, -0.3, -0.2,
        ]);
        let b = dm(4, 2, &[1.0, 0.0, 0.5, -1.0, 0.0, 2.0, 0.3, 0.1]);
        let c = dm(
            3,
            4,
            &[1.0, 0.0, 0.0, 0.5, 0.0, 1.0, -1.0, 0.0, 0.2, 0.0, 0.3, 1.0],
        );
        let d = dm(3, 2, &[0.1, 0.0, 0.0, -0.2, 0.05, 0.05]);
        let sys = DiscreteSystem::new(a, b, c, d, 0.01).unwrap();
        assert_agree(&sys, 5.731155814631196, 291.56564787750006);
    }

    #[test]
    fn thesis_pi_ff_closed_loop_norms_agree_with_scipy() {
        // w = [r, v1, v2] -> z. numpy/scipy sweep + refinement:
        // z = e_k = r - y - v2 (first rows of Cbar and Dbar, pi_ff_error_closed_loop):
        //   15.085838390687753 at 276.27867229797425 rad/s;
        // z = sum e (E = [0 0 0 1 0], F = 0): 54.783290373712205 at 276.22238707919297 rad/s.
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let aug = pi_ff_augmented(&model, 1.0);
        let e = pi_ff_error_closed_loop(&aug, [2428.6, 20.2, 2.8e4], 1e-3).unwrap();
        assert_agree(&e, 15.085838390687753, 276.27867229797425);
        let sum_e = thesis_loop(&[0.0, 0.0, 0.0, 1.0, 0.0], 0.0);
        assert_agree(&sum_e, 54.783290373712205, 276.22238707919297);
    }

    #[test]
    fn hamiltonian_has_imaginary_eigenvalues_just_below_the_norm_only() {
        // The test itself, without the bisection: crossings at 0.999 gamma* bracket the peak,
        // none at 1.001 gamma*.
        for (sys, gamma, peak) in [
            (
                second_order(50.0, 0.002, 1e-3),
                249.97445930512342,
                49.999799916481656,
            ),
            (
                thesis_loop(&[0.0, 0.0, 0.0, 1.0, 0.0], 0.0),
                54.783290373712205,
                276.22238707919297,
            ),
        ] {
            let cont = bilinear_to_continuous(&sys).unwrap();
            let below = crossings(&cont, 0.999 * gamma).unwrap();
            assert!(crossings(&cont, 1.001 * gamma).unwrap().is_empty());
            let peak_c = (peak * sys.ts() / 2.0).tan();
            assert!(below.iter().any(|&w| w < peak_c), "{below:?}");
            assert!(below.iter().any(|&w| w > peak_c), "{below:?}");
            // Each crossing is a frequency where gamma is a singular value (both systems have
            // a single output, so the only one).
            for w in below {
                let g = evaluate(&cont.a, &cont.b, &cont.c, &cont.d, Complex::new(0.0, w)).unwrap();
                let sigma = max_singular_value(&g).unwrap();
                assert_relative_eq!(sigma, 0.999 * gamma, max_relative = 1e-6);
            }
        }
    }

    #[test]
    fn bilinear_transform_preserves_the_response() {
        let sys = thesis_loop(&[0.0, 0.0, 0.0, 1.0, 0.0], 1e-4);
        let cont = bilinear_to_continuous(&sys).unwrap();
        for theta in [1e-4, 0.01, 0.276, 1.0, 3.0] {
            let gd = evaluate(
                sys.a(),
                sys.b(),
                sys.c(),
                sys.d(),
                Complex::from_polar(1.0, theta),
            )
            .unwrap();
            let gc = evaluate(
                &cont.a,
                &cont.b,
                &cont.c,
                &cont.d,
                Complex::new(0.0, (theta / 2.0).tan()),
            )
            .unwrap();
            assert!((&gd - &gc).norm() <= 1e-9 * gd.norm(), "{theta}");
        }
    }

    #[test]
    fn unstable_systems_and_bad_tolerances_are_rejected() {
        let sys = DiscreteSystem::strictly_proper(
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            0.1,
        )
        .unwrap();
        assert!(matches!(
            hinf_norm_sweep(&sys),
            Err(AnalysisError::Unstable { .. })
        ));
        assert!(matches!(
            hinf_norm_hamiltonian(&sys),
            Err(AnalysisError::Unstable { .. })
        ));
        let ok = second_order(10.0, 0.5, 0.01);
        assert!(matches!(
            hinf_norm_hamiltonian_with(&ok, 0.0),
            Err(AnalysisError::Argument { name: "rtol", .. })
        ));
        // A zero system has norm 0.
        let zero = DiscreteSystem::strictly_proper(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[0.0]),
            dm(1, 1, &[1.0]),
            0.1,
        )
        .unwrap();
        assert_eq!(hinf_norm_hamiltonian(&zero).unwrap().gamma, 0.0);
        assert_eq!(hinf_norm_sweep(&zero).unwrap().gamma, 0.0);
    }
}
