//! A plain discrete PID on the position error, for comparison and commissioning.
//!
//! ```text
//! u_k     = Kp e_k + I_k + D_k,                         e_k = r_k - y_k
//! I_{k+1} = I_k + Ki Ts e_k                             forward Euler, as the sum of (C.10)
//! D_k     = Tf/(Tf+Ts) D_{k-1} - Kd/(Tf+Ts) (y_k - y_{k-1})   backward Euler of -Kd s/(1 + Tf s) y
//! ```
//!
//! - Derivative on the measurement, not the error: a reference step gives no derivative kick.
//!   Filter time constant Tf = 1 / (2 pi f_d). Backward Euler puts the filter pole at
//!   Tf/(Tf+Ts) in (0, 1) for any f_d, so it never rings; Tustin's pole (2Tf-Ts)/(2Tf+Ts) goes
//!   negative (alternating) once f_d > 1/(pi Ts), 318 Hz at 1 kHz.
//! - Integral by forward Euler: e_k enters from the next tick on, which makes the conditional
//!   integration decision on the output actually returned and the bumpless initialisation exact.
//! - Anti-windup, always on: e_k is not integrated while |u_k| >= max_volts and Ki e_k pushes u
//!   further into the limit (conditional integration).
//! - Missing samples: the last valid measurement is held (so the derivative decays); before any
//!   valid one the estimator's position is used, and failing that the reference.

use super::{ControlInput, Controller};
use crate::params::ParamError;

/// Continuous-time PID gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Proportional gain [V/m].
    pub kp: f64,
    /// Integral gain [V/(m s)].
    pub ki: f64,
    /// Derivative gain [V s/m].
    pub kd: f64,
    /// Corner frequency f_d of the first-order derivative filter [Hz].
    pub derivative_filter_hz: f64,
}

impl PidGains {
    /// Kp, Ki, Kd finite and >= 0; the filter corner finite and > 0.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, value) in [("kp", self.kp), ("ki", self.ki), ("kd", self.kd)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamError {
                    field,
                    value,
                    expected: "a finite gain >= 0",
                });
            }
        }
        let fd = self.derivative_filter_hz;
        if !(fd.is_finite() && fd > 0.0) {
            return Err(ParamError {
                field: "derivative_filter_hz",
                value: fd,
                expected: "a finite corner frequency > 0 Hz",
            });
        }
        Ok(())
    }
}

/// Discrete PID with a filtered derivative on the measurement and conditional integration.
#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    ts: f64,
    max_volts: f64,
    /// Tf / (Tf + Ts).
    d_pole: f64,
    /// Kd / (Tf + Ts) [V/m].
    d_gain: f64,
    /// I_k [V].
    integral: f64,
    /// D_{k-1} [V].
    derivative: f64,
    /// y_{k-1}; `None` before the first tick.
    y_prev: Option<f64>,
    /// Last valid measurement.
    y_hold: Option<f64>,
}

impl Pid {
    /// `ts` is the loop period [s], `max_volts` the command limit the integrator respects.
    pub fn new(gains: PidGains, ts: f64, max_volts: f64) -> Result<Self, ParamError> {
        gains.validate()?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(ParamError {
                field: "ts",
                value: ts,
                expected: "a finite period > 0 s",
            });
        }
        if !(max_volts.is_finite() && max_volts > 0.0) {
            return Err(ParamError {
                field: "max_volts",
                value: max_volts,
                expected: "a finite limit > 0 V",
            });
        }
        let tf = 1.0 / (std::f64::consts::TAU * gains.derivative_filter_hz);
        Ok(Self {
            gains,
            ts,
            max_volts,
            d_pole: tf / (tf + ts),
            d_gain: gains.kd / (tf + ts),
            integral: 0.0,
            derivative: 0.0,
            y_prev: None,
            y_hold: None,
        })
    }

    /// The gains Kp [V/m], Ki [V/(m s)], Kd [V s/m] and derivative filter cut-off the controller
    /// was built with.
    pub fn gains(&self) -> PidGains {
        self.gains
    }

    /// The integral term I_k [V].
    pub fn integral(&self) -> f64 {
        self.integral
    }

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

impl Controller for Pid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn step(&mut self, input: &ControlInput) -> f64 {
        let y = self.measurement(input);
        let e = input.reference.r - y;
        let y_prev = self.y_prev.unwrap_or(y);
        let d = self.d_pole * self.derivative - self.d_gain * (y - y_prev);
        if d.is_finite() {
            self.derivative = d;
            self.y_prev = Some(y);
        }
        let u = self.gains.kp * e + self.integral + self.derivative;
        let windup = u.abs() >= self.max_volts && self.gains.ki * e * u > 0.0;
        let next = self.integral + self.gains.ki * self.ts * e;
        if !windup && next.is_finite() {
            self.integral = next;
        }
        u
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.derivative = 0.0;
        self.y_prev = None;
        self.y_hold = None;
    }

    /// Prepares a switch to this controller at the tick of `input` (the next `step` must get
    /// the same input): the derivative starts at rest on this measurement and the integral
    /// takes `u_now - Kp e`, so that that step returns `u_now`. With Ki = 0 the integral is
    /// left at 0 (a PD has no state to absorb the difference).
    fn init_bumpless(&mut self, input: &ControlInput, u_now: f64) {
        let y = self.measurement(input);
        self.y_prev = Some(y);
        self.derivative = 0.0;
        let integral = u_now - self.gains.kp * (input.reference.r - y);
        self.integral = if self.gains.ki > 0.0 && integral.is_finite() {
            integral
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const TS: f64 = 0.001;

    fn input(r: f64, y: f64) -> ControlInput {
        crate::testing::input_at_rest(0.0, r, y)
    }

    fn gains(kp: f64, ki: f64, kd: f64) -> PidGains {
        PidGains {
            kp,
            ki,
            kd,
            derivative_filter_hz: 50.0,
        }
    }

    #[test]
    fn proportional_only_step_response() {
        let mut c = Pid::new(gains(1000.0, 0.0, 0.0), TS, 10.0).unwrap();
        assert_eq!(c.step(&input(0.0, 0.0)), 0.0);
        for y in [0.0, 1e-3, 2e-3, 2e-3] {
            assert_relative_eq!(
                c.step(&input(5e-3, y)),
                1000.0 * (5e-3 - y),
                max_relative = 1e-12
            );
        }
        assert_eq!(c.name(), "pid");
    }

    #[test]
    fn integral_accumulates_ki_ts_e_from_the_next_tick() {
        let mut c = Pid::new(gains(0.0, 200.0, 0.0), TS, 10.0).unwrap();
        for k in 0..100 {
            let u = c.step(&input(1e-3, 0.0));
            assert_relative_eq!(u, 200.0 * TS * 1e-3 * k as f64, max_relative = 1e-12);
        }
        assert_relative_eq!(c.integral(), 200.0 * 0.1 * 1e-3, max_relative = 1e-12);
    }

    #[test]
    fn derivative_on_measurement_has_no_reference_kick() {
        let mut c = Pid::new(gains(500.0, 0.0, 2.0), TS, 10.0).unwrap();
        c.step(&input(0.0, 0.0));
        // A 1 mm reference step with the load at rest: only Kp e, no Kd de/dt (which would be
        // 2 V s/m * 1 m/s = 2 V through the filter, or 0.48 V after it at 50 Hz).
        assert_relative_eq!(c.step(&input(1e-3, 0.0)), 0.5, max_relative = 1e-12);
        // The load moving does produce derivative action, opposing the motion.
        let tf = 1.0 / (std::f64::consts::TAU * 50.0);
        let d = -2.0 / (tf + TS) * 1e-5;
        assert_relative_eq!(
            c.step(&input(1e-3, 1e-5)),
            500.0 * (1e-3 - 1e-5) + d,
            max_relative = 1e-12
        );
        // The filtered derivative decays by Tf/(Tf+Ts) per tick once the load stops.
        let u = c.step(&input(1e-3, 1e-5));
        assert_relative_eq!(
            u,
            500.0 * (1e-3 - 1e-5) + d * tf / (tf + TS),
            max_relative = 1e-12
        );
    }

    #[test]
    fn anti_windup_stops_integrating_in_saturation() {
        let mut c = Pid::new(gains(5000.0, 1000.0, 0.0), TS, 10.0).unwrap();
        // 5 mm error: Kp e = 25 V > 10 V, the error pushes further: no integration.
        for _ in 0..200 {
            c.step(&input(5e-3, 0.0));
        }
        assert_eq!(c.integral(), 0.0);
        // Small error, unsaturated: integrates.
        c.step(&input(1e-3, 0.0));
        assert_relative_eq!(c.integral(), 1000.0 * TS * 1e-3, max_relative = 1e-12);
        // Saturated below -10 V by a negative error that pushes further: held.
        let held = c.integral();
        c.step(&input(-5e-3, 0.0));
        assert_eq!(c.integral(), held);
        // Saturated above +10 V by the integral while the error pulls back: integrates.
        c.init_bumpless(&input(0.0, 0.0), 30.0);
        assert!(c.step(&input(-1e-4, 0.0)) > 10.0);
        assert_relative_eq!(
            c.integral(),
            30.0 - 1000.0 * TS * 1e-4,
            max_relative = 1e-12
        );
    }

    #[test]
    fn missing_samples_hold_the_last_measurement() {
        let mut a = Pid::new(gains(1000.0, 100.0, 1.0), TS, 10.0).unwrap();
        let mut b = a.clone();
        a.step(&input(1e-3, 2e-4));
        b.step(&input(1e-3, 2e-4));
        assert_eq!(a.step(&input(1e-3, f64::NAN)), b.step(&input(1e-3, 2e-4)));
        assert_eq!(a.integral(), b.integral());
    }

    #[test]
    fn bumpless_init_gives_u_now() {
        let mut c = Pid::new(gains(1000.0, 100.0, 1.0), TS, 10.0).unwrap();
        for k in 0..20 {
            c.step(&input(1e-3, 1e-5 * k as f64));
        }
        for u_now in [2.5, -9.0] {
            let i = input(2e-3, 1.5e-3);
            c.init_bumpless(&i, u_now);
            assert_relative_eq!(c.step(&i), u_now, max_relative = 1e-12);
        }
        c.reset();
        assert_eq!(c.integral(), 0.0);
    }

    #[test]
    fn bad_gains_are_named() {
        let bad = |g: PidGains| Pid::new(g, TS, 10.0).unwrap_err().field;
        let g = gains(1.0, 1.0, 1.0);
        assert_eq!(bad(PidGains { kp: f64::NAN, ..g }), "kp");
        assert_eq!(bad(PidGains { ki: -1.0, ..g }), "ki");
        assert_eq!(
            bad(PidGains {
                kd: f64::INFINITY,
                ..g
            }),
            "kd"
        );
        assert_eq!(
            bad(PidGains {
                derivative_filter_hz: 0.0,
                ..g
            }),
            "derivative_filter_hz"
        );
        assert_eq!(Pid::new(g, 0.0, 10.0).unwrap_err().field, "ts");
        assert_eq!(Pid::new(g, TS, -1.0).unwrap_err().field, "max_volts");
    }
}
