//! Ziegler-Nichols baselines from the ultimate gain of the discrete plant.
//!
//! The ultimate gain Ku is the smallest proportional gain of `u = K (r - y)` at which the
//! discrete closed loop `A - K B C` reaches the unit circle (found by a geometric scan of K
//! followed by bisection on the spectral radius); the ultimate period comes from the angle of
//! the critical eigenvalue, `Tu = 2 pi Ts / angle`. Classic rules (Ziegler and Nichols 1942):
//! PI `Kp = 0.45 Ku`, `Ti = Tu / 1.2`; PID `Kp = 0.6 Ku`, `Ti = Tu / 2`, `Td = Tu / 8`.

use nalgebra::{Complex, DMatrix};

use super::AnalysisError;
use super::frequency::frequency_response;
use super::system::{DiscreteSystem, balance};
use crate::controller::{HinfPiFfGains, PidGains};
use crate::model::DiscreteModel;
use crate::model::design::{eigenvalues, spectral_radius};

/// The stability limit of proportional feedback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UltimateGain {
    /// Ultimate gain Ku [input units per output unit, e.g. V/m].
    pub ku: f64,
    /// Ultimate period Tu [s].
    pub tu: f64,
    /// The critical closed-loop eigenvalue at Ku (upper half plane), on the unit circle.
    pub critical_eigenvalue: Complex<f64>,
    /// Sampling period of the model [s].
    pub ts: f64,
}

/// Z-N PI gains in the units of the run-time controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZnPi {
    /// `Kp = 0.45 Ku` [V/m].
    pub kp: f64,
    /// `Ti = Tu / 1.2` [s].
    pub ti: f64,
    /// Integral gain of (C.10) per sample, `Ki = Kp Ts / Ti` [V/m per sample].
    pub ki_per_sample: f64,
    /// Integral gain per second, `Kp / Ti` [V/(m s)].
    pub ki: f64,
}

/// Z-N PID gains in the units of [`crate::controller::Pid`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZnPid {
    /// `Kp = 0.6 Ku` [V/m].
    pub kp: f64,
    /// `Ti = Tu / 2` [s].
    pub ti: f64,
    /// `Td = Tu / 8` [s].
    pub td: f64,
    /// `Ki = Kp / Ti` [V/(m s)].
    pub ki: f64,
    /// `Kd = Kp Td` [V s/m].
    pub kd: f64,
}

impl UltimateGain {
    /// Classic Z-N PI rule.
    pub fn zn_pi(&self) -> ZnPi {
        let kp = 0.45 * self.ku;
        let ti = self.tu / 1.2;
        ZnPi {
            kp,
            ti,
            ki_per_sample: kp * self.ts / ti,
            ki: kp / ti,
        }
    }

    /// Classic Z-N PID rule.
    pub fn zn_pid(&self) -> ZnPid {
        let kp = 0.6 * self.ku;
        let (ti, td) = (self.tu / 2.0, self.tu / 8.0);
        ZnPid {
            kp,
            ti,
            td,
            ki: kp / ti,
            kd: kp * td,
        }
    }
}

impl ZnPi {
    /// As gains of the PI+FF controller (C.10), with no feedforward (Kff = 0, G = 1).
    pub fn pi_ff_gains(&self) -> HinfPiFfGains {
        HinfPiFfGains {
            kp: self.kp,
            ki: self.ki_per_sample,
            kff: 0.0,
            g: 1.0,
        }
    }
}

impl ZnPid {
    /// As gains of [`crate::controller::Pid`] with the given derivative filter corner [Hz].
    pub fn pid_gains(&self, derivative_filter_hz: f64) -> PidGains {
        PidGains {
            kp: self.kp,
            ki: self.ki,
            kd: self.kd,
            derivative_filter_hz,
        }
    }
}

/// Geometric scan of K: `SCAN_STEPS_PER_DECADE` points per decade over `SCAN_DECADES`
/// decades, from `1e-8 / |G(e^{j 0.1 pi})|` (the plant's gain scale at a tenth of Nyquist).
const SCAN_STEPS_PER_DECADE: usize = 12;
const SCAN_DECADES: usize = 20;

/// Ultimate gain and period of a SISO, strictly proper (D = 0) discrete plant under
/// `u = K (r - y)`, i.e. `x+ = (A - K B C) x + K B r`.
///
/// Errors: not SISO; D != 0; no gain in the scanned range (20 decades around the plant's
/// gain scale) stabilises the loop; the loop stays stable over the whole range (infinite gain
/// margin); the loop loses stability through z = 1 (no oscillation, no ultimate period).
pub fn ultimate_gain(sys: &DiscreteSystem) -> Result<UltimateGain, AnalysisError> {
    if sys.inputs() != 1 || sys.outputs() != 1 {
        return Err(AnalysisError::NotSiso {
            outputs: sys.outputs(),
            inputs: sys.inputs(),
        });
    }
    if sys.d()[(0, 0)] != 0.0 {
        return Err(AnalysisError::Argument {
            name: "d",
            value: sys.d()[(0, 0)],
            expected: "0 (a strictly proper plant)",
        });
    }
    let bc = sys.b() * sys.c();
    let closed = |k: f64| sys.a() - &bc * k;
    let rho = |k: f64| spectral_radius(&balance(&closed(k)));

    // Gain scale of the plant, 1 / |G| at a tenth of Nyquist (falls back to 1).
    let g_ref = frequency_response(sys, 0.1 * sys.nyquist())
        .map(|g| g[(0, 0)].norm())
        .unwrap_or(0.0);
    let scale = if g_ref.is_finite() && g_ref > 0.0 {
        1.0 / g_ref
    } else {
        1.0
    };
    let start = 1e-8 * scale;
    let factor = 10f64.powf(1.0 / SCAN_STEPS_PER_DECADE as f64);

    let mut stable: Option<f64> = if rho(0.0)? < 1.0 { Some(0.0) } else { None };
    let mut unstable: Option<f64> = None;
    let mut k = start;
    for _ in 0..=SCAN_DECADES * SCAN_STEPS_PER_DECADE {
        if rho(k)? < 1.0 {
            stable = Some(k);
        } else if stable.is_some() {
            unstable = Some(k);
            break;
        }
        k *= factor;
    }
    let Some(mut lo) = stable else {
        return Err(AnalysisError::NoCrossing(
            "ultimate gain: no proportional gain in the scanned range stabilises the loop",
        ));
    };
    let Some(mut hi) = unstable else {
        return Err(AnalysisError::NoCrossing(
            "ultimate gain: the loop stays stable over the scanned range (infinite gain margin)",
        ));
    };
    while hi - lo > 1e-13 * hi {
        let mid = 0.5 * (lo + hi);
        if rho(mid)? < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let ku = 0.5 * (lo + hi);
    let critical = eigenvalues(&balance(&closed(ku)))?
        .into_iter()
        .max_by(|x, y| x.norm().total_cmp(&y.norm()).then(x.im.total_cmp(&y.im)))
        .unwrap_or_default();
    let critical = if critical.im < 0.0 {
        critical.conj()
    } else {
        critical
    };
    let angle = critical.arg();
    if angle < 1e-9 {
        return Err(AnalysisError::NoCrossing(
            "ultimate gain: the loop loses stability through z = 1 (no ultimate period)",
        ));
    }
    Ok(UltimateGain {
        ku,
        tu: std::f64::consts::TAU * sys.ts() / angle,
        critical_eigenvalue: critical,
        ts: sys.ts(),
    })
}

/// [`ultimate_gain`] of a 3-state design model (e.g. [`crate::model::design::appendix_c_zoh`]).
pub fn ultimate_gain_of_model(model: &DiscreteModel) -> Result<UltimateGain, AnalysisError> {
    let sys = DiscreteSystem::strictly_proper(
        DMatrix::from_column_slice(3, 3, model.a.as_slice()),
        DMatrix::from_column_slice(3, 1, model.b.as_slice()),
        DMatrix::from_column_slice(1, 3, model.c.as_slice()),
        model.ts,
    )?;
    ultimate_gain(&sys)
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use crate::EhaParams;
    use crate::analysis::frequency::frequency_response;
    use crate::model::design::{appendix_c_zoh, zoh_dyn};
    use approx::assert_relative_eq;
    use std::f64::consts::{PI, TAU};

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn integrator_plus_lag_matches_the_hand_solved_characteristic_polynomial() {
        // G(s) = 1/(s (tau s + 1)) under ZOH: G(z) = (b1 z + b0) / ((z - 1)(z - p)),
        // p = e^{-Ts/tau}, b1 = Ts - tau (1 - p), b0 = tau (1 - p) - p Ts.
        // Closed loop z^2 + (K b1 - 1 - p) z + (p + K b0): the complex pair reaches |z| = 1
        // when p + K b0 = 1, so Ku = (1 - p)/b0, with 2 cos(theta) = 1 + p - Ku b1.
        for (tau, ts) in [(0.1, 0.01), (0.5, 0.001), (0.02, 0.01)] {
            let ac = dm(2, 2, &[0.0, 1.0, 0.0, -1.0 / tau]);
            let bc = dm(2, 1, &[0.0, 1.0 / tau]);
            let (ad, bd) = zoh_dyn(&ac, &bc, ts).unwrap();
            let sys = DiscreteSystem::strictly_proper(ad, bd, dm(1, 2, &[1.0, 0.0]), ts).unwrap();
            let p = (-ts / tau).exp();
            let (b1, b0) = (ts - tau * (1.0 - p), tau * (1.0 - p) - p * ts);
            let ku = (1.0 - p) / b0;
            let theta = ((1.0 + p - ku * b1) / 2.0).acos();
            let u = ultimate_gain(&sys).unwrap();
            assert_relative_eq!(u.ku, ku, max_relative = 1e-9);
            assert_relative_eq!(u.tu, TAU * ts / theta, max_relative = 1e-6);
            assert_relative_eq!(u.critical_eigenvalue.norm(), 1.0, epsilon = 1e-9);
        }
    }

    #[test]
    fn first_order_lag_crosses_at_minus_one() {
        // G(z) = 1/(z - 0.5): closed-loop pole 0.5 - K reaches -1 at K = 1.5; Tu = 2 Ts.
        let ts = 0.01;
        let sys = DiscreteSystem::strictly_proper(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            ts,
        )
        .unwrap();
        let u = ultimate_gain(&sys).unwrap();
        assert_relative_eq!(u.ku, 1.5, max_relative = 1e-12);
        assert_relative_eq!(u.tu, 2.0 * ts, max_relative = 1e-6);
    }

    #[test]
    fn eha_ultimate_gain_matches_the_gain_margin_and_numpy() {
        // numpy: bisection on the spectral radius gives Ku = 2983.3769528004505 V/m; the phase
        // crossover (Im G = 0, Re G < 0, brentq) is at theta = 0.2770230513901804 rad
        // (277.02 rad/s) with 1/|G| = 2983.3769528004827, Tu = 0.022681091972847664 s.
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let u = ultimate_gain_of_model(&model).unwrap();
        assert_relative_eq!(u.ku, 2983.3769528004505, max_relative = 1e-9);
        assert_relative_eq!(u.tu, 0.022681091972847664, max_relative = 1e-6);
        // Independent check from the frequency response: at w = 2 pi / Tu, G is real negative
        // and -1/G = Ku.
        let sys = DiscreteSystem::strictly_proper(
            DMatrix::from_column_slice(3, 3, model.a.as_slice()),
            DMatrix::from_column_slice(3, 1, model.b.as_slice()),
            DMatrix::from_column_slice(1, 3, model.c.as_slice()),
            model.ts,
        )
        .unwrap();
        let g = frequency_response(&sys, TAU / u.tu).unwrap()[(0, 0)];
        assert!((g.arg().abs() - PI).abs() < 1e-5, "{g}");
        assert_relative_eq!(-1.0 / g.re, u.ku, max_relative = 1e-5);

        // Z-N rules in controller units.
        let pi = u.zn_pi();
        assert_relative_eq!(pi.kp, 0.45 * u.ku, max_relative = 1e-15);
        assert_relative_eq!(pi.ti, u.tu / 1.2, max_relative = 1e-15);
        assert_relative_eq!(pi.ki_per_sample, pi.kp * 1e-3 / pi.ti, max_relative = 1e-15);
        assert_relative_eq!(pi.ki, pi.kp / pi.ti, max_relative = 1e-15);
        // 0.45 * 2983.377 = 1342.52 V/m; Ti = 18.90 ms; Ki = 71.03 V/m per sample.
        assert_relative_eq!(pi.ki_per_sample, 71.03, max_relative = 1e-3);
        let gains = pi.pi_ff_gains();
        assert_eq!(
            (gains.kp, gains.ki, gains.kff),
            (pi.kp, pi.ki_per_sample, 0.0)
        );
        gains.validate().unwrap();
        let pid = u.zn_pid();
        assert_relative_eq!(pid.kp, 0.6 * u.ku, max_relative = 1e-15);
        assert_relative_eq!(pid.ki, pid.kp / (u.tu / 2.0), max_relative = 1e-15);
        assert_relative_eq!(pid.kd, pid.kp * u.tu / 8.0, max_relative = 1e-15);
        pid.pid_gains(100.0).validate().unwrap();
    }

    #[test]
    fn loops_without_an_ultimate_gain_are_typed_errors() {
        // G = b/(z - a), closed-loop pole a - K b.
        // Unstable plant a = 2, b = 1: stable for 1 < K < 3, leaves through -1 at K = 3.
        let sys = |a: f64, b: f64| {
            DiscreteSystem::strictly_proper(dm(1, 1, &[a]), dm(1, 1, &[b]), dm(1, 1, &[1.0]), 0.1)
                .unwrap()
        };
        assert_relative_eq!(
            ultimate_gain(&sys(2.0, 1.0)).unwrap().ku,
            3.0,
            max_relative = 1e-12
        );
        // b < 0: the pole 2 + K only moves out: nothing stabilises it.
        assert!(matches!(
            ultimate_gain(&sys(2.0, -1.0)),
            Err(AnalysisError::NoCrossing(_))
        ));
        // Stable plant whose loop leaves through z = +1: G = -1/(z - 0.5), pole 0.5 + K.
        assert!(matches!(
            ultimate_gain(&sys(0.5, -1.0)),
            Err(AnalysisError::NoCrossing(_))
        ));
        // Not SISO / not strictly proper.
        let mimo = DiscreteSystem::strictly_proper(
            DMatrix::identity(2, 2) * 0.5,
            DMatrix::identity(2, 2),
            DMatrix::identity(2, 2),
            0.1,
        )
        .unwrap();
        assert!(matches!(
            ultimate_gain(&mimo),
            Err(AnalysisError::NotSiso { .. })
        ));
        let proper = DiscreteSystem::new(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[0.1]),
            0.1,
        )
        .unwrap();
        assert!(matches!(
            ultimate_gain(&proper),
            Err(AnalysisError::Argument { name: "d", .. })
        ));
    }
}
