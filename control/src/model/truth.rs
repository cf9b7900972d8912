//! The truth model the simulated rig integrates (docs/plant.md §3).
//!
//! States: position x, velocity v, chamber pressures P1, P2 (and, with the optional pump-motor
//! lag, the lagged pump command). With `xc = x0`, the mid-stroke point of the run:
//!
//! ```text
//! V1 = V0 + Ap (x - xc),  V2 = V0 - Ap (x - xc)
//! Q  = Dp Kv sat(u, u_max),  QL = (CT/2) (P1 - P2)      (QL reproduces the CT terms of (D.7))
//! dP1/dt =  beta_e / V1 (Q - Ap v - QL)
//! dP2/dt = -beta_e / V2 (Q - Ap v - QL)
//! M dv/dt = Ap (P1 - P2) - Ff(v, t)                      (D.2), Ff of (D.4) with tanh(v/1e-4)
//! ```
//!
//! Integration: classical RK4 with `substeps` sub-steps per call of [`TruthPlant::step`], the
//! input held over the call (zero-order hold). After each sub-step the make-up check valves
//! apply, `P_i = max(P_i, P_acc)`, and so do the end stops (see below).
//!
//! The check valves are also held inside the right-hand side (an ideal valve: at `P_i <= P_acc`,
//! `dP_i/dt = max(dP_i/dt, 0)`). With the clamp alone the RK4 stages see the low-pressure
//! chamber below P_acc for the whole time it rides on the accumulator, which makes the scheme
//! first order (1.8e-7 m after 0.4 s of a 4 V sine at 20 sub-steps); with it, 1.5e-11 m.
//!
//! Additions to docs/plant.md §3, both inactive unless asked for or reached:
//! - pump-motor lag `tau_m dw/dt = sat(u) - w`: integrated exactly (the input is held), so it is
//!   stable for any `tau_m > 0` however small against the sub-step (and accurate for `tau_m`
//!   of a sub-step or more: real motors are milliseconds, a sub-step is 50 us);
//! - inelastic end stops at `xc +/- stroke/2`: x is clamped there and an outward velocity zeroed,
//!   so the chamber volumes stay positive (guaranteed by `EhaParams::validate`) and the state
//!   finite whatever the command. Inside the stroke they change nothing.
//!
//! Time-varying inputs (lag, friction drift) are evaluated at the RK4 stage times; both are
//! advanced by exact recurrences over half sub-steps (a phasor rotation for the drift, a decay
//! factor for the lag), re-anchored at the start of every call, so `step` needs no
//! transcendental function per stage other than the `tanh` of the friction law.

use std::f64::consts::TAU;

use thiserror::Error;

use super::friction::{FrictionCoefficients, FrictionDrift, FrictionDriftError, regularised_sgn};
use crate::{EhaParams, ParamError};

/// Settings of a truth-model run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthConfig {
    /// Physical parameters (docs/plant.md §2.1).
    pub params: EhaParams,
    /// Initial position, which is also the mid-stroke point xc of the volumes [m].
    pub x0: f64,
    /// Drift of the friction coefficients (docs/plant.md §3.2); amplitude 0 is the nominal plant.
    pub drift: FrictionDrift,
    /// RK4 sub-steps per call of `step` (20 per 1 ms period in docs/plant.md §3.4).
    pub substeps: u32,
    /// First-order pump-motor lag tau_m [s]; `None` = off (docs/plant.md §3.5, optional).
    pub motor_lag: Option<f64>,
}

impl Default for TruthConfig {
    /// Thesis parameters, x0 = 0, no drift, 20 sub-steps, no lag.
    fn default() -> Self {
        Self {
            params: EhaParams::THESIS,
            x0: 0.0,
            drift: FrictionDrift::default(),
            substeps: 20,
            motor_lag: None,
        }
    }
}

/// Largest accepted number of sub-steps per call (a guard against a typo, not a physical limit).
pub const MAX_SUBSTEPS: u32 = 100_000;

/// Why a [`TruthConfig`] was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TruthError {
    #[error(transparent)]
    /// A plant parameter is refused by [`crate::EhaParams::validate`].
    Param(#[from] ParamError),
    #[error(transparent)]
    /// The friction-drift setting is refused.
    Drift(#[from] FrictionDriftError),
    #[error("truth config `{field}` = {value}: expected {expected}")]
    /// A setting of [`TruthConfig`] itself is out of range.
    Config {
        /// Setting name: `"x0"`, `"substeps"` or `"motor_lag"`.
        field: &'static str,
        /// The value given: [m] for x0, a count for substeps, [s] for motor_lag.
        value: f64,
        /// What is accepted, in words.
        expected: &'static str,
    },
}

/// The physical state of the truth model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantState {
    /// Position [m].
    pub x: f64,
    /// Velocity [m/s].
    pub v: f64,
    /// Chamber pressure P1 [Pa] (the chamber that fills for u > 0).
    pub p1: f64,
    /// Chamber pressure P2 [Pa].
    pub p2: f64,
}

/// Constants of the right-hand side, derived once from the configuration.
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    ap: f64,
    inv_mass: f64,
    beta: f64,
    v0: f64,
    half_ct: f64,
    /// Dp Kv [m^3/s per volt].
    flow_per_volt: f64,
    max_volts: f64,
    xc: f64,
    x_min: f64,
    x_max: f64,
    p_acc: f64,
    friction: FrictionCoefficients,
}

impl Coefficients {
    fn new(cfg: &TruthConfig) -> Self {
        let p = &cfg.params;
        let half_stroke = 0.5 * p.stroke;
        Self {
            ap: p.piston_area,
            inv_mass: 1.0 / p.mass,
            beta: p.bulk_modulus,
            v0: p.v0(),
            half_ct: 0.5 * p.leakage,
            flow_per_volt: p.pump_displacement * p.kv(),
            max_volts: p.max_volts,
            xc: cfg.x0,
            x_min: cfg.x0 - half_stroke,
            x_max: cfg.x0 + half_stroke,
            p_acc: p.accumulator_pressure,
            friction: FrictionCoefficients::from_params(p),
        }
    }

    /// Right-hand side of docs/plant.md §3.1 for the pump flow `q` and friction coefficients `f`.
    #[inline(always)]
    fn rhs(&self, s: &PlantState, q: f64, f: &FrictionCoefficients) -> PlantState {
        let dp = s.p1 - s.p2;
        let stroke_volume = self.ap * (s.x - self.xc);
        // Q - Ap v - QL with QL = (CT/2)(P1 - P2).
        let net_flow = q - self.ap * s.v - self.half_ct * dp;
        // (D.4) with the regularised sign.
        let ff = f.a2 * s.v + regularised_sgn(s.v) * (f.a1 * s.v * s.v + f.a3);
        // beta/V1 and beta/V2 with one division, beta V2/(V1 V2) and beta V1/(V1 V2), that
        // depends on x only: it overlaps the previous stage instead of lengthening the chain.
        let (v1, v2) = (self.v0 + stroke_volume, self.v0 - stroke_volume);
        let beta_flow = net_flow * (self.beta / (v1 * v2));
        let mut dp1 = beta_flow * v2;
        let mut dp2 = -beta_flow * v1;
        // Ideal make-up check valve: a chamber at P_acc cannot be drawn below it.
        if s.p1 <= self.p_acc {
            dp1 = dp1.max(0.0);
        }
        if s.p2 <= self.p_acc {
            dp2 = dp2.max(0.0);
        }
        PlantState {
            x: s.v,
            v: (self.ap * dp - ff) * self.inv_mass,
            p1: dp1,
            p2: dp2,
        } // (D.2)
    }

    /// Make-up check valves and end stops, applied after each sub-step.
    #[inline(always)]
    fn constrain(&self, s: &mut PlantState) {
        s.p1 = s.p1.max(self.p_acc);
        s.p2 = s.p2.max(self.p_acc);
        if s.x > self.x_max {
            s.x = self.x_max;
            s.v = s.v.min(0.0);
        } else if s.x < self.x_min {
            s.x = self.x_min;
            s.v = s.v.max(0.0);
        }
    }
}

/// Phasors `(sin, cos)` of the three drift angles, advanced by exact rotations.
#[derive(Debug, Clone, Copy)]
struct DriftPhasors {
    sin: [f64; 3],
    cos: [f64; 3],
    sin_step: [f64; 3],
    cos_step: [f64; 3],
    amplitude: f64,
}

impl DriftPhasors {
    /// Angles at time `t`, rotation by the time increment `dt`.
    fn new(drift: &FrictionDrift, t: f64, dt: f64) -> Self {
        let mut p = Self {
            sin: [0.0; 3],
            cos: [1.0; 3],
            sin_step: [0.0; 3],
            cos_step: [1.0; 3],
            amplitude: drift.amplitude,
        };
        for i in 0..3 {
            let w = TAU * drift.freq_hz[i];
            (p.sin[i], p.cos[i]) = (w * t + drift.phase[i]).sin_cos();
            (p.sin_step[i], p.cos_step[i]) = (w * dt).sin_cos();
        }
        p
    }

    #[inline(always)]
    fn advance(&mut self) {
        for i in 0..3 {
            let (s, c) = (self.sin[i], self.cos[i]);
            self.sin[i] = s * self.cos_step[i] + c * self.sin_step[i];
            self.cos[i] = c * self.cos_step[i] - s * self.sin_step[i];
        }
    }

    /// `a_i (1 + amplitude sin(2 pi f_i t + phi_i))` (docs/plant.md §3.2).
    #[inline(always)]
    fn coefficients(&self, nominal: &FrictionCoefficients) -> FrictionCoefficients {
        FrictionCoefficients {
            a1: nominal.a1 * (1.0 + self.amplitude * self.sin[0]),
            a2: nominal.a2 * (1.0 + self.amplitude * self.sin[1]),
            a3: nominal.a3 * (1.0 + self.amplitude * self.sin[2]),
        }
    }
}

/// The simulated EHA: state, time and the configuration it was built from.
#[derive(Debug, Clone)]
pub struct TruthPlant {
    cfg: TruthConfig,
    k: Coefficients,
    state: PlantState,
    /// Pump command after the motor lag [V] (equals the held input when the lag is off).
    pump_volts: f64,
    t: f64,
}

impl TruthPlant {
    /// Validates the parameters (`ParamError`) and the other fields of `cfg`.
    pub fn new(cfg: TruthConfig) -> Result<Self, TruthError> {
        cfg.params.validate()?;
        cfg.drift.validate()?;
        if !cfg.x0.is_finite() {
            return Err(TruthError::Config {
                field: "x0",
                value: cfg.x0,
                expected: "a finite position [m]",
            });
        }
        if !(1..=MAX_SUBSTEPS).contains(&cfg.substeps) {
            return Err(TruthError::Config {
                field: "substeps",
                value: f64::from(cfg.substeps),
                expected: "an integer in 1..=100000 (20 per 1 ms period is the reference)",
            });
        }
        if let Some(tau) = cfg.motor_lag
            && !(tau.is_finite() && tau > 0.0)
        {
            return Err(TruthError::Config {
                field: "motor_lag",
                value: tau,
                expected: "a finite time constant > 0 s, or None for no lag",
            });
        }
        let k = Coefficients::new(&cfg);
        let mut plant = Self {
            cfg,
            k,
            state: Self::rest_state(&cfg),
            pump_volts: 0.0,
            t: 0.0,
        };
        plant.reset();
        Ok(plant)
    }

    fn rest_state(cfg: &TruthConfig) -> PlantState {
        let p_acc = cfg.params.accumulator_pressure;
        PlantState {
            x: cfg.x0,
            v: 0.0,
            p1: p_acc,
            p2: p_acc,
        }
    }

    /// Back to x0, v = 0, P1 = P2 = P_acc, t = 0 (and a pump at rest).
    pub fn reset(&mut self) {
        self.state = Self::rest_state(&self.cfg);
        self.pump_volts = 0.0;
        self.t = 0.0;
    }

    /// The current state: position [m], velocity [m/s], chamber pressures P1 and P2 [Pa].
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// Simulated time [s].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The configuration the plant was built with.
    pub fn config(&self) -> &TruthConfig {
        &self.cfg
    }

    /// Advances by `dt` [s] with the command `u_volts` held (ZOH), by `substeps` RK4 sub-steps.
    ///
    /// The command saturates at +/- `max_volts`; a non-finite command counts as 0 V. A `dt`
    /// that is not finite and positive leaves the plant untouched. Allocation-free.
    pub fn step(&mut self, u_volts: f64, dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let u = if u_volts.is_finite() {
            u_volts.clamp(-self.k.max_volts, self.k.max_volts)
        } else {
            0.0
        };
        let n = self.cfg.substeps;
        let h = dt / f64::from(n);
        let half_h = 0.5 * h;

        // Lag over half a sub-step, exact for a held input: w <- u + (w - u) e^{-h/(2 tau)}.
        let lag_decay = self.cfg.motor_lag.map(|tau| (-half_h / tau).exp());
        let mut w = if lag_decay.is_some() {
            self.pump_volts
        } else {
            u
        };
        let mut phasors = self
            .cfg
            .drift
            .is_active()
            .then(|| DriftPhasors::new(&self.cfg.drift, self.t, half_h));

        let k = self.k;
        let nominal = k.friction;
        let friction_now = |p: &Option<DriftPhasors>| match p {
            Some(p) => p.coefficients(&nominal),
            None => nominal,
        };
        let mut q0 = k.flow_per_volt * w;
        let mut f0 = friction_now(&phasors);
        let mut s = self.state;
        for _ in 0..n {
            // Inputs at the stage times t + h/2 and t + h.
            if let Some(d) = lag_decay {
                w = u + (w - u) * d;
            }
            if let Some(p) = phasors.as_mut() {
                p.advance();
            }
            let (q_mid, f_mid) = (k.flow_per_volt * w, friction_now(&phasors));
            if let Some(d) = lag_decay {
                w = u + (w - u) * d;
            }
            if let Some(p) = phasors.as_mut() {
                p.advance();
            }
            let (q_end, f_end) = (k.flow_per_volt * w, friction_now(&phasors));

            // Classical RK4.
            let k1 = k.rhs(&s, q0, &f0);
            let k2 = k.rhs(&axpy(&s, half_h, &k1), q_mid, &f_mid);
            let k3 = k.rhs(&axpy(&s, half_h, &k2), q_mid, &f_mid);
            let k4 = k.rhs(&axpy(&s, h, &k3), q_end, &f_end);
            let sixth = h / 6.0;
            s = PlantState {
                x: s.x + sixth * (k1.x + 2.0 * (k2.x + k3.x) + k4.x),
                v: s.v + sixth * (k1.v + 2.0 * (k2.v + k3.v) + k4.v),
                p1: s.p1 + sixth * (k1.p1 + 2.0 * (k2.p1 + k3.p1) + k4.p1),
                p2: s.p2 + sixth * (k1.p2 + 2.0 * (k2.p2 + k3.p2) + k4.p2),
            };
            k.constrain(&mut s);
            (q0, f0) = (q_end, f_end);
        }
        self.state = s;
        self.pump_volts = w;
        self.t += dt;
    }

    /// Runs `steps` periods of `dt` in a sampled-data loop: at the start of each period
    /// `command(t, state)` gives the volts held over it. The fastest way to drive the plant
    /// (no allocation, no I/O); returns the final state.
    pub fn run<F: FnMut(f64, PlantState) -> f64>(
        &mut self,
        dt: f64,
        steps: u64,
        mut command: F,
    ) -> PlantState {
        for _ in 0..steps {
            let u = command(self.t, self.state);
            self.step(u, dt);
        }
        self.state
    }
}

/// `s + a d`, component-wise.
#[inline(always)]
fn axpy(s: &PlantState, a: f64, d: &PlantState) -> PlantState {
    PlantState {
        x: s.x + a * d.x,
        v: s.v + a * d.v,
        p1: s.p1 + a * d.p1,
        p2: s.p2 + a * d.p2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const TS: f64 = 1e-3;

    fn plant(cfg: TruthConfig) -> TruthPlant {
        TruthPlant::new(cfg).unwrap()
    }

    #[test]
    fn starts_and_resets_at_rest_on_the_accumulator() {
        let cfg = TruthConfig {
            x0: 0.003,
            ..TruthConfig::default()
        };
        let mut p = plant(cfg);
        let rest = PlantState {
            x: 0.003,
            v: 0.0,
            p1: 344_738.0,
            p2: 344_738.0,
        };
        assert_eq!(p.state(), rest);
        assert_eq!(p.time(), 0.0);
        p.run(TS, 100, |_, _| 4.0);
        assert!(p.state().x > 0.003 && p.time() > 0.0999);
        p.reset();
        assert_eq!(p.state(), rest);
        assert_eq!(p.time(), 0.0);
        // Zero command from rest is an exact equilibrium (Ff(0) = 0, no flow).
        p.run(TS, 1000, |_, _| 0.0);
        assert_eq!(p.state(), rest);
    }

    #[test]
    fn right_hand_side_matches_plant_md_formulas() {
        // Independent evaluation of docs/plant.md §3.1 (numpy) at x - xc = 0.01, v = 0.02,
        // P1 = 2 MPa, P2 = 1 MPa, u = 3 V.
        let cfg = TruthConfig {
            x0: 0.005,
            ..TruthConfig::default()
        };
        let k = Coefficients::new(&cfg);
        let s = PlantState {
            x: 0.015,
            v: 0.02,
            p1: 2e6,
            p2: 1e6,
        };
        let d = k.rhs(&s, k.flow_per_volt * 3.0, &k.friction);
        assert_eq!(d.x, 0.02);
        assert_relative_eq!(d.v, 24.67448, max_relative = 1e-9);
        assert_relative_eq!(d.p1, 29_637_209.425747298, max_relative = 1e-9);
        assert_relative_eq!(d.p2, -34_356_719.22100323, max_relative = 1e-9);
    }

    #[test]
    fn constant_command_reaches_the_flow_and_force_balance() {
        // Steady state: Q = Ap v + (CT/2) dP and Ap dP = Ff(v); solved by fixed point.
        let prm = EhaParams::THESIS;
        let u = 5.0;
        let q = prm.pump_displacement * prm.kv() * u;
        let f = FrictionCoefficients::from_params(&prm);
        let mut v = q / prm.piston_area;
        for _ in 0..50 {
            let dp = f.force(v) / prm.piston_area;
            v = (q - 0.5 * prm.leakage * dp) / prm.piston_area;
        }
        let mut p = plant(TruthConfig::default());
        let s = p.run(TS, 500, |_, _| u);
        assert_relative_eq!(s.v, v, max_relative = 1e-6);
        assert_relative_eq!(
            s.p1 - s.p2,
            f.force(v) / prm.piston_area,
            max_relative = 1e-4
        );
        // The make-up valves only ever add fluid (CT is cross-port): both stay above P_acc.
        assert!(s.p2 >= prm.accumulator_pressure && s.p1 > s.p2, "{s:?}");
        assert!(s.x < prm.stroke / 2.0);
    }

    #[test]
    fn saturation_and_non_finite_commands() {
        let run = |u: f64| plant(TruthConfig::default()).run(TS, 50, |_, _| u);
        assert_eq!(run(25.0), run(10.0));
        assert_eq!(run(-1e9), run(-10.0));
        let rest = run(0.0);
        assert_eq!(run(f64::NAN), rest);
        assert_eq!(run(f64::INFINITY), rest);
        // A bad dt is ignored.
        let mut p = plant(TruthConfig::default());
        for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            p.step(5.0, dt);
        }
        assert_eq!(p.time(), 0.0);
        assert_eq!(p.state().v, 0.0);
    }

    #[test]
    fn opposite_commands_give_mirrored_motion() {
        let cmd = |t: f64| 6.0 * (TAU * 3.0 * t).sin() + 1.0;
        let a = plant(TruthConfig::default()).run(TS, 700, |t, _| cmd(t));
        let b = plant(TruthConfig::default()).run(TS, 700, |t, _| -cmd(t));
        assert_relative_eq!(a.x, -b.x, max_relative = 1e-12);
        assert_relative_eq!(a.v, -b.v, max_relative = 1e-9);
        assert_relative_eq!(a.p1, b.p2, max_relative = 1e-12);
        assert_relative_eq!(a.p2, b.p1, max_relative = 1e-12);
    }

    #[test]
    fn twenty_substeps_are_converged_with_the_valves_active() {
        let cmd = |t: f64| 4.0 * (TAU * 2.0 * t).sin();
        let run = |n| {
            let cfg = TruthConfig {
                substeps: n,
                ..TruthConfig::default()
            };
            plant(cfg).run(TS, 400, |t, _| cmd(t))
        };
        let (s20, fine) = (run(20), run(400));
        // With the valve held in the right-hand side (not only clamped after each sub-step,
        // which is first order: 1.8e-7 m here) the error is ~1e-11 m.
        assert!((s20.x - fine.x).abs() < 1e-9, "{s20:?} vs {fine:?}");
        assert!((s20.v - fine.v).abs() < 1e-8, "{s20:?} vs {fine:?}");
        assert!((s20.p1 - fine.p1).abs() < 1.0, "{s20:?} vs {fine:?}");
    }

    /// A plain RK4 over (x, v, P1, P2, w) evaluating the drift with `sin` at every stage and
    /// integrating the lag as a state: the reference for the recurrences of `step`.
    fn reference_run(
        cfg: &TruthConfig,
        tau: f64,
        steps: usize,
        cmd: impl Fn(f64) -> f64,
    ) -> [f64; 5] {
        let k = Coefficients::new(cfg);
        let f = |t: f64, y: &[f64; 5], u: f64| -> [f64; 5] {
            let s = PlantState {
                x: y[0],
                v: y[1],
                p1: y[2],
                p2: y[3],
            };
            let c = cfg.drift.coefficients_at(&k.friction, t);
            let d = k.rhs(&s, k.flow_per_volt * y[4], &c);
            [d.x, d.v, d.p1, d.p2, (u - y[4]) / tau]
        };
        let p = cfg.params.accumulator_pressure;
        let mut y = [cfg.x0, 0.0, p, p, 0.0];
        let h = TS / f64::from(cfg.substeps);
        let mut t = 0.0;
        for i in 0..steps {
            let u = cmd(i as f64 * TS).clamp(-10.0, 10.0);
            for j in 0..cfg.substeps {
                let tj = t + f64::from(j) * h;
                let add =
                    |a: &[f64; 5], s: f64, b: &[f64; 5]| std::array::from_fn(|n| a[n] + s * b[n]);
                let k1 = f(tj, &y, u);
                let k2 = f(tj + h / 2.0, &add(&y, h / 2.0, &k1), u);
                let k3 = f(tj + h / 2.0, &add(&y, h / 2.0, &k2), u);
                let k4 = f(tj + h, &add(&y, h, &k3), u);
                y = std::array::from_fn(|n| {
                    y[n] + h / 6.0 * (k1[n] + 2.0 * (k2[n] + k3[n]) + k4[n])
                });
                let mut s = PlantState {
                    x: y[0],
                    v: y[1],
                    p1: y[2],
                    p2: y[3],
                };
                k.constrain(&mut s);
                (y[0], y[1], y[2], y[3]) = (s.x, s.v, s.p1, s.p2);
            }
            t += TS;
        }
        y
    }

    #[test]
    fn drift_and_lag_recurrences_match_a_direct_integration() {
        let tau = 0.01;
        let cfg = TruthConfig {
            drift: FrictionDrift::thesis_ten_percent(),
            motor_lag: Some(tau),
            ..TruthConfig::default()
        };
        let cmd = |t: f64| 3.0 * (TAU * 1.5 * t).sin() + 0.5;
        let y = reference_run(&cfg, tau, 800, cmd);
        let mut p = plant(cfg);
        let s = p.run(TS, 800, |t, _| cmd(t));
        assert_relative_eq!(s.x, y[0], max_relative = 1e-9);
        assert_relative_eq!(s.v, y[1], epsilon = 1e-9);
        assert_relative_eq!(s.p1, y[2], max_relative = 1e-8);
        assert_relative_eq!(s.p2, y[3], max_relative = 1e-8);
        // And the drift does change the motion against the nominal plant.
        let nominal = plant(TruthConfig {
            motor_lag: Some(tau),
            ..TruthConfig::default()
        })
        .run(TS, 800, |t, _| cmd(t));
        assert!((nominal.p1 - s.p1).abs() > 100.0, "{nominal:?} vs {s:?}");
    }

    #[test]
    fn motor_lag_delays_the_ramp_by_tau() {
        // A first-order lag on a constant-speed ramp delays it by tau: x lags by v_ss tau
        // (exactly so for a linear plant; friction and the make-up valves make the start-up
        // transients differ by a few per cent here).
        let tau = 0.02;
        let fast = plant(TruthConfig::default()).run(TS, 300, |_, _| 4.0);
        let lagged = plant(TruthConfig {
            motor_lag: Some(tau),
            ..TruthConfig::default()
        })
        .run(TS, 300, |_, _| 4.0);
        assert_relative_eq!(lagged.v, fast.v, max_relative = 1e-6);
        assert_relative_eq!(fast.x - lagged.x, fast.v * tau, max_relative = 0.1);
        // Exact integration of the lag: a tau far below the sub-step is stable and close to no
        // lag. (Not equal: the first RK4 stage after a command change still sees the old pump
        // speed with Simpson weight 1/6, worth h/6 of flow; 3e-5 relative here.)
        let stiff = plant(TruthConfig {
            motor_lag: Some(1e-9),
            ..TruthConfig::default()
        })
        .run(TS, 300, |_, _| 4.0);
        assert_relative_eq!(stiff.x, fast.x, max_relative = 1e-4);
    }

    #[test]
    fn end_stops_keep_the_state_finite() {
        let cfg = TruthConfig {
            x0: 0.1,
            ..TruthConfig::default()
        };
        let mut p = plant(cfg);
        let s = p.run(TS, 2000, |_, _| 10.0);
        assert_eq!(s.x, 0.1 + 0.06);
        assert_eq!(s.v, 0.0);
        assert!(s.p1.is_finite() && s.p1 > 1e7, "{s:?}");
        // Back out of the stop under a reversed command.
        let s = p.run(TS, 2000, |_, _| -10.0);
        assert_eq!(s.x, 0.1 - 0.06);
        assert!(s.p2.is_finite());
    }

    #[test]
    fn bad_config_is_named() {
        let err = |cfg: TruthConfig| TruthPlant::new(cfg).unwrap_err();
        let field = |e: TruthError| match e {
            TruthError::Config { field, .. } => field,
            TruthError::Param(p) => p.field,
            TruthError::Drift(d) => d.field,
        };
        let d = TruthConfig::default();
        assert_eq!(field(err(TruthConfig { substeps: 0, ..d })), "substeps");
        assert_eq!(field(err(TruthConfig { x0: f64::NAN, ..d })), "x0");
        assert_eq!(
            field(err(TruthConfig {
                motor_lag: Some(0.0),
                ..d
            })),
            "motor_lag"
        );
        assert_eq!(
            field(err(TruthConfig {
                motor_lag: Some(f64::NAN),
                ..d
            })),
            "motor_lag"
        );
        let mut params = EhaParams::THESIS;
        params.bulk_modulus = -1.0;
        let e = err(TruthConfig { params, ..d });
        assert!(
            matches!(e, TruthError::Param(_)) && e.to_string().contains("bulk_modulus"),
            "{e}"
        );
        let drift = FrictionDrift {
            amplitude: -0.1,
            ..FrictionDrift::default()
        };
        assert_eq!(field(err(TruthConfig { drift, ..d })), "amplitude");
    }

    #[test]
    fn slow_open_loop_motion_is_a_stick_slip_limit_cycle() {
        // a2 < 0: below the friction minimum (0.025 m/s) steady sliding is unstable (docs/plant.md
        // §3.7).
        let mut p = plant(TruthConfig::default());
        let u = 0.5; // pump speed worth 0.0069 m/s
        p.run(TS, 2000, |_, _| u);
        let (mut v_min, mut v_max, mut v_sum) = (f64::MAX, f64::MIN, 0.0);
        for _ in 0..1000 {
            p.step(u, TS);
            let v = p.state().v;
            (v_min, v_max, v_sum) = (v_min.min(v), v_max.max(v), v_sum + v);
        }
        let v_mean = v_sum / 1000.0;
        let expected = EhaParams::THESIS.max_speed() * u / 10.0;
        assert_relative_eq!(v_mean, expected, max_relative = 0.05);
        assert!(
            v_min < 0.1 * v_mean && v_max > 2.0 * v_mean,
            "{v_min} {v_mean} {v_max}"
        );
    }
}
