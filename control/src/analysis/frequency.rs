//! Frequency response on the unit circle, `G(e^{j w Ts}) = C (e^{j w Ts} I - A)^{-1} B + D`,
//! its largest singular value, Bode data and the -3 dB bandwidth.
//!
//! Frequencies are in rad/s; any finite `w >= 0` is accepted (the response is periodic with
//! period `2 pi / Ts` and symmetric about the Nyquist frequency `pi / Ts`).

use nalgebra::{Complex, DMatrix, SVD};

use super::AnalysisError;
use super::system::DiscreteSystem;

/// One point of a SISO frequency response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodePoint {
    /// Frequency [rad/s].
    pub omega: f64,
    /// `G(e^{j w Ts})`.
    pub response: Complex<f64>,
    /// `|G|` (absolute, not dB).
    pub magnitude: f64,
    /// Phase [rad], unwrapped along the frequency list (starting in (-pi, pi]).
    pub phase: f64,
}

impl BodePoint {
    /// `20 log10 |G|`.
    pub fn magnitude_db(&self) -> f64 {
        20.0 * self.magnitude.log10()
    }
}

/// `C (s I - A)^{-1} B + D` at a complex point `s` (z for discrete, j w for continuous
/// systems); `None` when `s I - A` is singular (s is a pole).
pub(crate) fn evaluate(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    s: Complex<f64>,
) -> Option<DMatrix<Complex<f64>>> {
    let n = a.nrows();
    let shifted = DMatrix::from_fn(n, n, |i, j| {
        let diagonal = if i == j { s } else { Complex::new(0.0, 0.0) };
        diagonal - a[(i, j)]
    });
    let bc = b.map(|v| Complex::new(v, 0.0));
    let x = shifted.lu().solve(&bc)?;
    let g = c.map(|v| Complex::new(v, 0.0)) * x + d.map(|v| Complex::new(v, 0.0));
    g.iter()
        .all(|v| v.re.is_finite() && v.im.is_finite())
        .then_some(g)
}

/// Largest singular value of a complex matrix (the modulus or the vector 2-norm when it has a
/// single row or column).
pub(crate) fn max_singular_value(g: &DMatrix<Complex<f64>>) -> Option<f64> {
    if g.nrows() == 1 || g.ncols() == 1 {
        return Some(g.iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt());
    }
    let svd = SVD::try_new(g.clone(), false, false, f64::EPSILON, 1000)?;
    Some(svd.singular_values.iter().copied().fold(0.0, f64::max))
}

fn check_omega(omega: f64) -> Result<(), AnalysisError> {
    if omega.is_finite() && omega >= 0.0 {
        Ok(())
    } else {
        Err(AnalysisError::Argument {
            name: "omega",
            value: omega,
            expected: "a finite frequency >= 0 rad/s",
        })
    }
}

/// The complex response `G(e^{j w Ts})` (p x m) at one frequency `omega` [rad/s].
/// Error when `e^{j w Ts}` is a pole of the system.
pub fn frequency_response(
    sys: &DiscreteSystem,
    omega: f64,
) -> Result<DMatrix<Complex<f64>>, AnalysisError> {
    check_omega(omega)?;
    let z = Complex::from_polar(1.0, omega * sys.ts());
    evaluate(sys.a(), sys.b(), sys.c(), sys.d(), z).ok_or(AnalysisError::Singular {
        what: "frequency response: e^{j w Ts} is a pole of the system",
    })
}

/// [`frequency_response`] at every frequency of `omegas`.
pub fn frequency_responses(
    sys: &DiscreteSystem,
    omegas: &[f64],
) -> Result<Vec<DMatrix<Complex<f64>>>, AnalysisError> {
    omegas.iter().map(|&w| frequency_response(sys, w)).collect()
}

/// Largest singular value of `G(e^{j w Ts})` (the gain for SISO systems).
pub fn sigma_max(sys: &DiscreteSystem, omega: f64) -> Result<f64, AnalysisError> {
    max_singular_value(&frequency_response(sys, omega)?).ok_or(AnalysisError::NoConvergence {
        what: "singular value decomposition of the frequency response",
        iterations: 1000,
    })
}

/// [`sigma_max`] at every frequency of `omegas`.
pub fn sigma_max_response(sys: &DiscreteSystem, omegas: &[f64]) -> Result<Vec<f64>, AnalysisError> {
    omegas.iter().map(|&w| sigma_max(sys, w)).collect()
}

fn require_siso(sys: &DiscreteSystem) -> Result<(), AnalysisError> {
    if sys.inputs() == 1 && sys.outputs() == 1 {
        Ok(())
    } else {
        Err(AnalysisError::NotSiso {
            outputs: sys.outputs(),
            inputs: sys.inputs(),
        })
    }
}

/// Bode data of a SISO system; the phase is unwrapped along `omegas` (so sort them).
pub fn bode(sys: &DiscreteSystem, omegas: &[f64]) -> Result<Vec<BodePoint>, AnalysisError> {
    require_siso(sys)?;
    let mut points = Vec::with_capacity(omegas.len());
    let mut previous: Option<f64> = None;
    for &omega in omegas {
        let g = frequency_response(sys, omega)?[(0, 0)];
        let mut phase = g.arg();
        if let Some(p) = previous {
            phase += std::f64::consts::TAU * ((p - phase) / std::f64::consts::TAU).round();
        }
        previous = Some(phase);
        points.push(BodePoint {
            omega,
            response: g,
            magnitude: g.norm(),
            phase,
        });
    }
    Ok(points)
}

/// `n >= 2` frequencies log-spaced from `low` to `high` (both included, `0 < low < high`).
pub fn log_frequencies(low: f64, high: f64, n: usize) -> Result<Vec<f64>, AnalysisError> {
    if !(low.is_finite() && low > 0.0) {
        return Err(AnalysisError::Argument {
            name: "low",
            value: low,
            expected: "a finite frequency > 0",
        });
    }
    if !(high.is_finite() && high > low) {
        return Err(AnalysisError::Argument {
            name: "high",
            value: high,
            expected: "a finite frequency > low",
        });
    }
    if n < 2 {
        return Err(AnalysisError::Argument {
            name: "n",
            value: n as f64,
            expected: "at least 2 points",
        });
    }
    let ratio = (high / low).ln() / (n - 1) as f64;
    let mut w: Vec<f64> = (0..n).map(|i| low * (ratio * i as f64).exp()).collect();
    w[n - 1] = high;
    Ok(w)
}

/// Points of the log grid [`bandwidth`] scans, from `1e-6` of Nyquist to Nyquist.
pub const BANDWIDTH_GRID_POINTS: usize = 2000;

/// -3 dB bandwidth [rad/s] of a SISO system: the lowest frequency at which
/// `|G(e^{j w Ts})|` falls to `|G(1)| / sqrt(2)` (the DC gain as reference, like MATLAB's
/// `bandwidth`). Found as the first crossing on a log grid ([`BANDWIDTH_GRID_POINTS`], plus
/// w = 0) and refined by bisection to 1e-12 relative.
///
/// Errors: not SISO; a pole at z = 1 (infinite DC gain); zero DC gain; the magnitude staying
/// above the threshold up to the Nyquist frequency.
pub fn bandwidth(sys: &DiscreteSystem) -> Result<f64, AnalysisError> {
    require_siso(sys)?;
    let magnitude =
        |w: f64| -> Result<f64, AnalysisError> { Ok(frequency_response(sys, w)?[(0, 0)].norm()) };
    let dc = magnitude(0.0)?;
    if dc == 0.0 {
        return Err(AnalysisError::NoCrossing(
            "bandwidth: the DC gain is zero, so there is no -3 dB reference",
        ));
    }
    let threshold = dc * std::f64::consts::FRAC_1_SQRT_2;
    let nyquist = sys.nyquist();
    let mut grid = vec![0.0];
    grid.extend(log_frequencies(
        nyquist * 1e-6,
        nyquist,
        BANDWIDTH_GRID_POINTS,
    )?);
    let mut low = 0.0;
    for &w in &grid[1..] {
        if magnitude(w)? < threshold {
            let mut high = w;
            while high - low > 1e-12 * high {
                let mid = 0.5 * (low + high);
                if magnitude(mid)? < threshold {
                    high = mid;
                } else {
                    low = mid;
                }
            }
            return Ok(0.5 * (low + high));
        }
        low = w;
    }
    Err(AnalysisError::NoCrossing(
        "bandwidth: |G| stays above |G(1)|/sqrt(2) up to the Nyquist frequency",
    ))
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::PI;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// `G(z) = (1 - a) / (z - a)`: unit DC gain, first-order low-pass.
    fn low_pass(a: f64, ts: f64) -> DiscreteSystem {
        DiscreteSystem::strictly_proper(dm(1, 1, &[a]), dm(1, 1, &[1.0 - a]), dm(1, 1, &[1.0]), ts)
            .unwrap()
    }

    #[test]
    fn first_order_response_is_analytic() {
        let (a, ts) = (0.8, 0.01);
        let sys = low_pass(a, ts);
        for w in [0.0, 1.0, 30.0, 200.0, PI / ts] {
            let z = Complex::from_polar(1.0, w * ts);
            let exact = Complex::new(1.0 - a, 0.0) / (z - a);
            let g = frequency_response(&sys, w).unwrap()[(0, 0)];
            assert!((g - exact).norm() < 1e-15, "{w}");
            assert_relative_eq!(
                sigma_max(&sys, w).unwrap(),
                exact.norm(),
                max_relative = 1e-14
            );
        }
        // At Nyquist z = -1: G = (1 - a)/(-1 - a), magnitude 0.2/1.8, phase -pi (unwrapped).
        let w = log_frequencies(0.1, PI / ts, 400).unwrap();
        let b = bode(&sys, &w).unwrap();
        let last = b.last().unwrap();
        assert_relative_eq!(last.magnitude, 0.2 / 1.8, max_relative = 1e-12);
        assert_relative_eq!(last.phase, -PI, max_relative = 1e-9);
        assert_relative_eq!(b[0].magnitude_db(), 20.0 * b[0].magnitude.log10());
        assert!(
            b.windows(2).all(|p| p[1].phase < p[0].phase),
            "monotone phase lag"
        );
    }

    #[test]
    fn phase_is_unwrapped_past_minus_pi() {
        // Triple pole at 0.5: the phase runs from 0 to -3 pi at Nyquist.
        #[rustfmt::skip]
        let a = dm(3, 3, &[
            0.5, 1.0, 0.0,
            0.0, 0.5, 1.0,
            0.0, 0.0, 0.5,
        ]);
        let sys = DiscreteSystem::strictly_proper(
            a,
            dm(3, 1, &[0.0, 0.0, 1.0]),
            dm(1, 3, &[1.0, 0.0, 0.0]),
            1.0,
        )
        .unwrap();
        let b = bode(&sys, &log_frequencies(1e-3, PI, 500).unwrap()).unwrap();
        assert_relative_eq!(b.last().unwrap().phase, -3.0 * PI, max_relative = 1e-9);
        // G(-1) = 1/(-1.5)^3.
        assert_relative_eq!(
            b.last().unwrap().magnitude,
            1.0 / 3.375,
            max_relative = 1e-12
        );
    }

    #[test]
    fn mimo_sigma_max_is_the_largest_singular_value() {
        // Diagonal system diag(1/(z - 0.5), 2/(z + 0.5)): sigma_max = max of the two moduli.
        let sys = DiscreteSystem::strictly_proper(
            dm(2, 2, &[0.5, 0.0, 0.0, -0.5]),
            dm(2, 2, &[1.0, 0.0, 0.0, 2.0]),
            DMatrix::identity(2, 2),
            0.1,
        )
        .unwrap();
        for w in [0.0, 3.0, 10.0, 31.4] {
            let z = Complex::from_polar(1.0, w * 0.1);
            let g1 = (Complex::new(1.0, 0.0) / (z - 0.5)).norm();
            let g2 = (Complex::new(2.0, 0.0) / (z + 0.5)).norm();
            assert_relative_eq!(
                sigma_max(&sys, w).unwrap(),
                g1.max(g2),
                max_relative = 1e-13
            );
        }
        assert!(matches!(
            bode(&sys, &[1.0]),
            Err(AnalysisError::NotSiso {
                outputs: 2,
                inputs: 2
            })
        ));
        let g = frequency_response(&sys, 3.0).unwrap();
        assert_eq!(g.shape(), (2, 2));
        assert!(g[(0, 1)].norm() < 1e-15);
    }

    #[test]
    fn bandwidth_of_a_first_order_low_pass_is_analytic() {
        // |1 - a|^2 / |z - a|^2 = 1/2  <=>  cos(w Ts) = (1 + a^2 - 2 (1 - a)^2) / (2 a).
        for (a, ts) in [(0.8, 0.01), (0.99, 0.001), (0.3, 0.1)] {
            let sys = low_pass(a, ts);
            let exact = ((1.0 + a * a - 2.0 * (1.0 - a) * (1.0 - a)) / (2.0 * a)).acos() / ts;
            assert_relative_eq!(bandwidth(&sys).unwrap(), exact, max_relative = 1e-10);
        }
    }

    #[test]
    fn bandwidth_of_the_thesis_pi_ff_loop_matches_numpy() {
        // r -> x of (C.14) with the thesis K on the ZOH model at 1 ms (G = 1). numpy brentq on
        // |G| - |G(1)|/sqrt 2 over [30, 100] rad/s: 59.65685733374472 rad/s (|G(1)| = 1). The
        // loop then resonates: |G| = 13.9 at 276.5 rad/s, so the first crossing is the answer.
        use crate::EhaParams;
        use crate::model::design::{appendix_c_zoh, pi_ff_augmented};
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let aug = pi_ff_augmented(&model, 1.0);
        let k = [2428.6, 20.2, 2.8e4];
        let sys = DiscreteSystem::strictly_proper(
            DMatrix::from_column_slice(5, 5, aug.closed_loop(k).as_slice()),
            DMatrix::from_column_slice(5, 1, aug.closed_loop_exogenous(k).column(0).as_slice()),
            dm(1, 5, &[1.0, 0.0, 0.0, 0.0, 0.0]),
            1e-3,
        )
        .unwrap();
        assert_relative_eq!(sigma_max(&sys, 0.0).unwrap(), 1.0, max_relative = 1e-12);
        assert_relative_eq!(
            bandwidth(&sys).unwrap(),
            59.65685733374472,
            max_relative = 1e-10
        );
    }

    #[test]
    fn bandwidth_errors() {
        // High-pass (z - 1)/(z - 0.5) = 1 - 0.5/(z - 0.5): zero DC gain.
        let hp = DiscreteSystem::new(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[-0.5]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            0.1,
        )
        .unwrap();
        assert!(frequency_response(&hp, 0.0).unwrap()[(0, 0)].norm() < 1e-15);
        assert!(matches!(bandwidth(&hp), Err(AnalysisError::NoCrossing(_))));
        // All-pass-like constant gain: never crosses.
        let flat = DiscreteSystem::new(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[0.0]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[2.0]),
            0.1,
        )
        .unwrap();
        assert!(matches!(
            bandwidth(&flat),
            Err(AnalysisError::NoCrossing(_))
        ));
        // Integrator: pole at z = 1.
        let int = DiscreteSystem::strictly_proper(
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            0.1,
        )
        .unwrap();
        assert!(matches!(
            bandwidth(&int),
            Err(AnalysisError::Singular { .. })
        ));
        assert!(matches!(
            frequency_response(&int, -1.0),
            Err(AnalysisError::Argument { name: "omega", .. })
        ));
        assert!(log_frequencies(0.0, 1.0, 10).is_err());
        assert!(log_frequencies(1.0, 1.0, 10).is_err());
        assert!(log_frequencies(1.0, 2.0, 1).is_err());
    }
}
