//! PI plus feedforward controller of Appendix C, (C.10), with the gains of the H-infinity SOF
//! synthesis (C.11)-(C.17):
//!
//! ```text
//! u_k = Kp e_k + Ki sum_{i=0}^{k-1} e_i + Kff G (r_{k-1} - r_k),   e_k = r_k - y_k    (C.10)
//! ```
//!
//! Measured position only. The sum runs to k-1, so e_k enters the integral from the next tick
//! on; it is in metres (no Ts), as in the augmented state of (C.11). On the first tick
//! r_{-1} = r_0 (the reference is taken to have been at rest before the start).
//!
//! Missing samples: on a non-finite measurement the last valid one is held; before any valid
//! one the estimator's position is used, and failing that the reference (e = 0).
//!
//! The printed law has no anti-windup; [`HinfPiFf::with_anti_windup`] adds conditional
//! integration (off by default = the thesis): e_k is not added to the sum while |u_k| is at or
//! beyond the limit and `Ki e_k` pushes u further into it.

use super::{ControlInput, Controller};
use crate::params::ParamError;

/// Gains of (C.10)/(C.12), `K = [Kp Ki Kff]`, and the weighting factor G of (C.11).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfPiFfGains {
    /// Proportional gain Kp [V/m].
    pub kp: f64,
    /// Integral gain Ki [V/m per sample]: it multiplies the plain sum of the errors.
    pub ki: f64,
    /// Feedforward gain Kff [V/m].
    pub kff: f64,
    /// Weighting factor G of the output G (r_{k-1} - r_k) in (C.11).
    pub g: f64,
}

impl HinfPiFfGains {
    /// The thesis's CCL result `K = [2428.6 20.2 2.8e4]` (C.4) with G = 1.
    ///
    /// Note the sign (docs/thesis-inconsistencies.md §7):
    /// `Kff G (r_{k-1} - r_k) = -Kff G Ts dr/dt`, so with G > 0 the printed Kff = +2.8e4 is
    /// *negative* velocity feedforward (-28 V per m/s at Ts = 1 ms), where the ideal one is +73.1 V
    /// per m/s.
    pub const THESIS: HinfPiFfGains = HinfPiFfGains {
        kp: 2428.6,
        ki: 20.2,
        kff: 2.8e4,
        g: 1.0,
    };

    /// Kp and Ki must be finite and >= 0; Kff and G finite (any sign).
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, value) in [("kp", self.kp), ("ki", self.ki)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamError {
                    field,
                    value,
                    expected: "a finite gain >= 0",
                });
            }
        }
        for (field, value) in [("kff", self.kff), ("g", self.g)] {
            if !value.is_finite() {
                return Err(ParamError {
                    field,
                    value,
                    expected: "a finite number",
                });
            }
        }
        Ok(())
    }
}

/// The PI plus feedforward controller (C.10).
#[derive(Debug, Clone)]
pub struct HinfPiFf {
    gains: HinfPiFfGains,
    /// Limit for conditional integration [V]; `None` = integrate always (the thesis).
    anti_windup: Option<f64>,
    /// sum_{i=0}^{k-1} e_i [m].
    error_sum: f64,
    /// r_{k-1}; `None` before the first tick.
    r_prev: Option<f64>,
    /// Last valid measurement.
    y_hold: Option<f64>,
}

impl HinfPiFf {
    /// The law (C.10) with `gains` (checked by [`HinfPiFfGains::validate`]), integrating always
    /// (no anti-windup, as in the thesis), at rest: empty error sum and no r_{k-1} yet.
    pub fn new(gains: HinfPiFfGains) -> Result<Self, ParamError> {
        gains.validate()?;
        Ok(Self {
            gains,
            anti_windup: None,
            error_sum: 0.0,
            r_prev: None,
            y_hold: None,
        })
    }

    /// Enables conditional integration against `+/- max_volts` (not in the thesis).
    pub fn with_anti_windup(mut self, max_volts: f64) -> Result<Self, ParamError> {
        if !(max_volts.is_finite() && max_volts > 0.0) {
            return Err(ParamError {
                field: "max_volts",
                value: max_volts,
                expected: "a finite limit > 0 V",
            });
        }
        self.anti_windup = Some(max_volts);
        Ok(self)
    }

    /// The gains Kp [V/m], Ki [V/m per sample], Kff [V/m] and the weight G of (C.10)-(C.11).
    pub fn gains(&self) -> HinfPiFfGains {
        self.gains
    }

    /// The integral state sum_{i=0}^{k-1} e_i [m].
    pub fn error_sum(&self) -> f64 {
        self.error_sum
    }

    /// Measurement for this tick: the sample, else the last valid one, else the estimate,
    /// else the reference.
    fn measurement(&mut self, input: &ControlInput) -> f64 {
        if input.measured.is_finite() {
            self.y_hold = Some(input.measured);
        }
        match self.y_hold {
            Some(y) => y,
            None if input.estimate.x.is_finite() => input.estimate.x,
            None => input.reference.r,
        }
    }
}

impl Controller for HinfPiFf {
    fn name(&self) -> &'static str {
        "hinf_pi_ff"
    }

    fn step(&mut self, input: &ControlInput) -> f64 {
        let g = self.gains;
        let r = input.reference.r;
        let e = r - self.measurement(input); // e_k = r_k - y_k
        let r_prev = self.r_prev.unwrap_or(r);
        let u = g.kp * e + g.ki * self.error_sum + g.kff * g.g * (r_prev - r); // (C.10)
        let windup = match self.anti_windup {
            Some(limit) => u.abs() >= limit && g.ki * e * u > 0.0,
            None => false,
        };
        if e.is_finite() && !windup {
            self.error_sum += e;
        }
        if r.is_finite() {
            self.r_prev = Some(r);
        }
        u
    }

    fn reset(&mut self) {
        self.error_sum = 0.0;
        self.r_prev = None;
        self.y_hold = None;
    }

    /// Prepares a switch to this controller at the tick of `input` (the next `step` must get
    /// the same input): r_{k-1} is extrapolated from r_k and r_{k+1} (exact on a ramp) so that
    /// the feedforward carries on, and the sum is set so that that step returns `u_now`.
    /// With Ki = 0 there is no state to absorb the difference and the sum is left at 0.
    fn init_bumpless(&mut self, input: &ControlInput, u_now: f64) {
        let r = input.reference.r;
        let r_next = input.reference_next.r;
        let r_prev = if r_next.is_finite() {
            2.0 * r - r_next
        } else {
            r
        };
        self.r_prev = Some(r_prev);
        let e = r - self.measurement(input);
        let g = self.gains;
        let rest = g.kp * e + g.kff * g.g * (r_prev - r);
        let sum = (u_now - rest) / g.ki;
        self.error_sum = if g.ki > 0.0 && sum.is_finite() {
            sum
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::StateEstimate;
    use crate::reference::RefSample;
    use approx::assert_relative_eq;

    fn input(r: f64, r_next: f64, y: f64) -> ControlInput {
        ControlInput {
            t: 0.0,
            reference: RefSample {
                r,
                dr: 0.0,
                d2r: 0.0,
            },
            reference_next: RefSample {
                r: r_next,
                dr: 0.0,
                d2r: 0.0,
            },
            measured: y,
            estimate: StateEstimate {
                x: y,
                v: 0.0,
                a: 0.0,
            },
            u_prev: 0.0,
        }
    }

    fn thesis() -> HinfPiFf {
        HinfPiFf::new(HinfPiFfGains::THESIS).unwrap()
    }

    #[test]
    fn hand_computed_ticks() {
        // 0.1 m/s ramp sampled at 1 ms, the load lagging.
        let r = [0.0, 1e-4, 2e-4, 3e-4];
        let y = [0.0, 0.0, 5e-5, 1.5e-4];
        // u_k = 2428.6 e_k + 20.2 sum_{i<k} e_i + 2.8e4 (r_{k-1} - r_k)
        let expected = [
            0.0,
            2428.6 * 1e-4 - 2.8,
            2428.6 * 1.5e-4 + 20.2 * 1e-4 - 2.8,
            2428.6 * 1.5e-4 + 20.2 * 2.5e-4 - 2.8,
        ];
        let mut c = thesis();
        for k in 0..4 {
            let u = c.step(&input(r[k], r[k] + 1e-4, y[k]));
            assert_relative_eq!(u, expected[k], max_relative = 1e-12, epsilon = 1e-15);
        }
        assert_eq!(c.name(), "hinf_pi_ff");
    }

    #[test]
    fn integrator_sums_past_errors_only() {
        let gains = HinfPiFfGains {
            kp: 0.0,
            ki: 1.0,
            kff: 0.0,
            g: 1.0,
        };
        let mut c = HinfPiFf::new(gains).unwrap();
        let errors = [1.0, 2.0, 4.0, 8.0];
        let mut sum = 0.0;
        for e in errors {
            // With Kp = Kff = 0, u_k = sum_{i=0}^{k-1} e_i: e_k is not in it yet.
            assert_eq!(c.step(&input(e, e, 0.0)), sum);
            sum += e;
        }
        assert_eq!(c.error_sum(), 15.0);
    }

    #[test]
    fn feedforward_is_minus_kff_g_ts_velocity_on_a_ramp() {
        let (ts, dr) = (0.001, 0.05);
        let mut c = thesis();
        let mut u = 0.0;
        for k in 0..50 {
            let r = dr * ts * k as f64;
            u = c.step(&input(r, r + dr * ts, r)); // tracking exactly: e = 0
        }
        let g = HinfPiFfGains::THESIS;
        assert_relative_eq!(u, -g.kff * g.g * ts * dr, max_relative = 1e-9);
        assert_relative_eq!(u, -1.4, max_relative = 1e-9); // negative velocity feedforward
    }

    #[test]
    fn missing_measurements_hold_the_last_valid_one() {
        let mut a = thesis();
        let mut b = thesis();
        a.step(&input(1e-3, 1e-3, 2e-4));
        b.step(&input(1e-3, 1e-3, 2e-4));
        let held = a.step(&input(1e-3, 1e-3, f64::NAN));
        let same = b.step(&input(1e-3, 1e-3, 2e-4));
        assert_eq!(held, same);
        assert!(a.step(&input(1e-3, 1e-3, f64::INFINITY)).is_finite());
        // Before any valid sample the estimate stands in.
        let mut c = thesis();
        let mut i = input(1e-3, 1e-3, f64::NAN);
        i.estimate.x = 4e-4;
        assert_relative_eq!(c.step(&i), 2428.6 * 6e-4, max_relative = 1e-12);
    }

    #[test]
    fn bumpless_init_gives_u_now() {
        let mut c = thesis();
        for k in 0..10 {
            c.step(&input(1e-4 * k as f64, 1e-4 * (k + 1) as f64, 0.0));
        }
        for u_now in [3.7, -10.0, 0.0] {
            // Mid-ramp switch: the feedforward continues, the sum absorbs the rest.
            let i = input(5e-3, 5.1e-3, 4.8e-3);
            c.init_bumpless(&i, u_now);
            assert_relative_eq!(c.step(&i), u_now, max_relative = 1e-12, epsilon = 1e-12);
            // Next tick on the same ramp: only the small change of Kp e and Ki e_k.
            let next = c.step(&input(5.1e-3, 5.2e-3, 4.9e-3));
            assert_relative_eq!(
                next,
                u_now + 20.2 * 2e-4,
                max_relative = 1e-9,
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn anti_windup_is_off_by_default_and_conditional_when_on() {
        let mut plain = thesis();
        let mut aw = thesis().with_anti_windup(10.0).unwrap();
        // 10 mm error: Kp e = 24 V, saturated.
        for _ in 0..100 {
            plain.step(&input(0.01, 0.01, 0.0));
            aw.step(&input(0.01, 0.01, 0.0));
        }
        assert_relative_eq!(plain.error_sum(), 1.0, max_relative = 1e-12); // thesis: winds up
        assert_eq!(aw.error_sum(), 0.0);
        // An error that pulls out of saturation is integrated.
        aw.step(&input(-0.001, -0.001, 0.0));
        assert_eq!(aw.error_sum(), -0.001);
    }

    #[test]
    fn reset_forgets_everything() {
        let mut c = thesis();
        c.step(&input(1e-3, 2e-3, 0.0));
        c.step(&input(2e-3, 3e-3, 0.0));
        c.reset();
        let mut fresh = thesis();
        assert_eq!(
            c.step(&input(1e-3, 2e-3, 0.0)),
            fresh.step(&input(1e-3, 2e-3, 0.0))
        );
    }

    #[test]
    fn bad_gains_are_named() {
        let bad = |g: HinfPiFfGains| HinfPiFf::new(g).unwrap_err().field;
        let t = HinfPiFfGains::THESIS;
        assert_eq!(bad(HinfPiFfGains { kp: -1.0, ..t }), "kp");
        assert_eq!(bad(HinfPiFfGains { ki: f64::NAN, ..t }), "ki");
        assert_eq!(
            bad(HinfPiFfGains {
                kff: f64::INFINITY,
                ..t
            }),
            "kff"
        );
        assert_eq!(bad(HinfPiFfGains { g: f64::NAN, ..t }), "g");
        assert_eq!(
            thesis().with_anti_windup(0.0).unwrap_err().field,
            "max_volts"
        );
        assert!(HinfPiFf::new(HinfPiFfGains { kff: -73.1, ..t }).is_ok());
    }
}
