//! Extended Kalman filter of position, velocity and acceleration from the position measurement
//! alone, on the nonlinear model (D.5)-(D.7) (see [`crate::model::nonlinear_d`]).
//!
//! Model choice: by default the filter predicts with the **exact-ZOH** discretisation of the
//! continuous linear part plus the matched friction term of (D.10), not with the printed forward
//! Euler matrices. At Ts = 1 ms the hydraulic mode sits at 35.5 +/- 277 j rad/s (a2 < 0 makes it
//! open-loop unstable); Euler maps it to spectral radius 1.0719 (growth of 69 /s, twice the true
//! 35.5 /s) and misplaces its frequency by 5.6 %, while the ZOH is exact for the linear part with
//! a held input. Euler's x1(k+1) = x1 + Ts x2 also drops the Ts^2/2 x3 term, so an Euler
//! filter settles on the mean velocity over the next period: a bias of Ts a/2 (2e-4 m/s at
//! 0.4 m/s^2). Measured on a 10 mm, 1 Hz cosine with a 0.1 um encoder, same Q and R (tests
//! `exact_zoh_beats_printed_euler_*`):
//!
//! | RMS error (after 0.2 s)                        | exact ZOH   | printed Euler |
//! |------------------------------------------------|-------------|---------------|
//! | velocity, analytic trajectory [m/s]            | 3.7e-5      | 1.47e-4       |
//! | velocity, truth plant (docs/plant.md §3) [m/s]     | 5.1e-5      | 1.75e-4       |
//! | acceleration, truth plant [m/s^2]              | 0.062       | 0.110         |
//!
//! Against the truth plant the largest errors of either filter come at velocity reversals (up
//! to 4e-4 m/s for the ZOH, 9e-4 m/s for Euler, for a few tens of ms): the Coulomb jump 2 a3/M
//! of the acceleration is not in (D.7), and only the process noise absorbs it.
//!
//! The printed model stays available through [`Ekf::with_model`] to reproduce the thesis.
//!
//! Per period ([`Ekf::step`]): predict with the previous command, then update with the
//! measurement; Joseph-form covariance update, symmetrised. Allocation-free.
//!
//! Numerical faults, counted in [`InnovationStats::numerical_faults`]; a NaN never leaves the
//! filter:
//! - a step that would produce a non-finite state or covariance (a non-finite or overflowing
//!   command, say) is discarded: the last finite estimate stays and P is re-initialised to P0,
//!   so the filter re-converges as soon as valid data arrive;
//! - a velocity estimate beyond [`VELOCITY_ENVELOPE`] times the pump's maximum speed is not
//!   physical. It is also past the point where the explicit friction term of (D.7) turns
//!   numerically unstable (A(3,3) - 2 a1 Ts |v| / M < -1 for |v| > 0.72 m/s) and the estimate
//!   would run away (seen after a long outage: P has grown, the first measurement back is far
//!   from the prediction, and without this guard the update threw v to 9e6 m/s). The filter
//!   restarts at rest at its position estimate with P = P0.

use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use super::StateEstimate;
use crate::model::nonlinear_d::NonlinearD;
use crate::params::{EhaParams, ParamError};

/// Largest credible velocity estimate, in multiples of the pump's maximum speed Dp Kv u_max / Ap
/// (0.137 m/s for the thesis rig, so 0.55 m/s, below the 0.72 m/s where (D.7) goes unstable).
pub const VELOCITY_ENVELOPE: f64 = 4.0;

/// Noise and start-up settings of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfConfig {
    /// Process-noise variances added per period, diag(Q): [m^2, (m/s)^2, (m/s^2)^2].
    pub q: [f64; 3],
    /// Measurement-noise variance R [m^2].
    pub r: f64,
    /// Initial covariance, diag(P0): [m^2, (m/s)^2, (m/s^2)^2].
    pub p0: [f64; 3],
    /// Filter period [s]; must equal the model's.
    pub ts: f64,
    /// Innovation gate in standard deviations: a measurement whose |innovation| exceeds
    /// `innovation_gate * sqrt(S)` is rejected (predict only) and counted. 0 = off.
    pub innovation_gate: f64,
}

/// Power spectral density of the white jerk that stands for the model error [m^2/s^5].
///
/// What (D.7) leaves out is mostly acceleration that appears in steps or drifts: the Coulomb
/// jump 2 a3 / M = 2.9 m/s^2 at each velocity reversal (D.7 is the time derivative of the force
/// balance and loses the Dirac of d sgn(v)/dt), check-valve switching, the change of the
/// hydraulic stiffness with position (V1, V2 vary by up to 44 % over the stroke) and the 10 %
/// friction drift of D.2.2. Against the truth plant (10 mm, 1 Hz cosine, 0.1 um encoder,
/// exact-ZOH filter, errors after 0.1 s) the RMS velocity error for q3 = S_j Ts = 1e-5, 1e-4,
/// 3e-4, 1e-3, 3e-3, 1e-2, 1e-1 (m/s^2)^2 per 1 ms step was 27.8, 12.4, 8.5, 6.0, **5.0**, 5.2,
/// 7.7 e-5 m/s: q3 = 3e-3 (0.055 m/s^2 per step) is the best. S_j scales q3 with Ts so that the
/// continuous model error stays the same if the period changes.
pub const JERK_PSD: f64 = 3.0;

impl EkfConfig {
    /// A filter tuned for a quadrature encoder of resolution `resolution_m` read every `ts`.
    ///
    /// - R = resolution^2 / 12: the variance of the quantisation error (uniform over one count);
    ///   add sensor noise with [`EkfConfig::with_measurement_noise`].
    /// - Q = diag(0, 1e-3 * S_j Ts^3, S_j Ts) with S_j = [`JERK_PSD`]: a random-walk acceleration
    ///   plus a small velocity term that keeps P well conditioned.
    /// - P0 = diag((10 counts)^2, (0.01 m/s)^2, (1 m/s^2)^2): the filter starts at rest at x0.
    /// - No innovation gate.
    pub fn for_encoder(resolution_m: f64, ts: f64) -> Self {
        let q3 = JERK_PSD * ts;
        Self {
            q: [0.0, 1e-3 * JERK_PSD * ts * ts * ts, q3],
            r: resolution_m * resolution_m / 12.0,
            p0: [100.0 * resolution_m * resolution_m, 1e-4, 1.0],
            ts,
            innovation_gate: 0.0,
        }
    }

    /// Adds the variance of independent sensor noise of standard deviation `std_m` to R.
    pub fn with_measurement_noise(mut self, std_m: f64) -> Self {
        self.r += std_m * std_m;
        self
    }

    /// Checks every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), EkfError> {
        let bad = |field, value, expected| {
            Err(EkfError::Config {
                field,
                value,
                expected,
            })
        };
        for (field, value) in [
            ("q[0]", self.q[0]),
            ("q[1]", self.q[1]),
            ("q[2]", self.q[2]),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, value, "a finite variance >= 0");
            }
        }
        if !(self.r.is_finite() && self.r > 0.0) {
            return bad("r", self.r, "a finite variance > 0 m^2");
        }
        for (field, value) in [
            ("p0[0]", self.p0[0]),
            ("p0[1]", self.p0[1]),
            ("p0[2]", self.p0[2]),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, value, "a finite variance > 0");
            }
        }
        if !(self.ts.is_finite() && self.ts > 0.0) {
            return bad("ts", self.ts, "a finite period > 0 s");
        }
        if !(self.innovation_gate.is_finite() && self.innovation_gate >= 0.0) {
            return bad(
                "innovation_gate",
                self.innovation_gate,
                "a finite number of sigmas >= 0 (0 = off)",
            );
        }
        Ok(())
    }
}

/// Why a filter could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EkfError {
    #[error("EKF config `{field}` = {value}: expected {expected}")]
    /// A field of [`EkfConfig`] is out of range.
    Config {
        /// Field name, e.g. `"q[1]"`, `"r"`, `"p0[2]"`, `"ts"`.
        field: &'static str,
        /// The value given, in the field's unit (a variance per period for q and p0, [m^2] for r,
        /// [s] for ts, sigmas for the innovation gate).
        value: f64,
        /// What is accepted, in words.
        expected: &'static str,
    },
    #[error("EKF model: {0}")]
    /// The EHA parameters of the filter's model are refused.
    Model(#[from] ParamError),
    #[error("EKF period ts = {config_ts} s differs from the model's {model_ts} s")]
    /// The configuration's period differs from that of the model the filter runs on.
    PeriodMismatch {
        /// Period `ts` of the [`EkfConfig`] [s].
        config_ts: f64,
        /// Sampling period of the [`NonlinearD`] model [s].
        model_ts: f64,
    },
}

/// Running statistics of the innovations since construction or the last reset.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InnovationStats {
    /// Measurements used in an update.
    pub count: u64,
    /// Missing (non-finite) measurements: predict only.
    pub missing: u64,
    /// Measurements rejected by the innovation gate (not in `mean` or `nis_mean`).
    pub gated: u64,
    /// Steps whose result was not finite (discarded) or left the velocity envelope (filter
    /// restarted at rest); see the module doc.
    pub numerical_faults: u64,
    /// Mean innovation y - x1_prior over the used measurements [m]; 0 when `count` = 0.
    pub mean: f64,
    /// Mean normalised innovation squared nu^2 / S over the used measurements; about 1 for a
    /// consistent filter; 0 when `count` = 0.
    pub nis_mean: f64,
}

/// Extended Kalman filter on (D.5)-(D.7), position measurement only.
#[allow(non_snake_case)]
#[derive(Debug, Clone)]
pub struct Ekf {
    model: NonlinearD,
    cfg: EkfConfig,
    Q: Matrix3<f64>,
    P0: Matrix3<f64>,
    x: Vector3<f64>,
    P: Matrix3<f64>,
    /// |v| above which the estimate is restarted [m/s].
    velocity_limit: f64,
    stats: InnovationStats,
    sum_innovation: f64,
    sum_nis: f64,
}

impl Ekf {
    /// A filter on the exact-ZOH model of `p` at period `cfg.ts`, starting at rest at `x0`.
    pub fn new(p: EhaParams, cfg: EkfConfig, x0: f64) -> Result<Self, EkfError> {
        cfg.validate()?;
        Self::with_model(NonlinearD::exact_zoh(p, cfg.ts)?, cfg, x0)
    }

    /// A filter on any discretisation of the model (e.g. the printed Euler one).
    #[allow(non_snake_case)]
    pub fn with_model(model: NonlinearD, cfg: EkfConfig, x0: f64) -> Result<Self, EkfError> {
        cfg.validate()?;
        if !x0.is_finite() {
            return Err(EkfError::Config {
                field: "x0",
                value: x0,
                expected: "a finite position [m]",
            });
        }
        if (model.ts() - cfg.ts).abs() > 1e-12 * cfg.ts {
            return Err(EkfError::PeriodMismatch {
                config_ts: cfg.ts,
                model_ts: model.ts(),
            });
        }
        let P0 = Matrix3::from_diagonal(&Vector3::from(cfg.p0));
        let mut ekf = Self {
            model,
            cfg,
            Q: Matrix3::from_diagonal(&Vector3::from(cfg.q)),
            P0,
            x: Vector3::zeros(),
            P: P0,
            velocity_limit: VELOCITY_ENVELOPE * model.params().max_speed(),
            stats: InnovationStats::default(),
            sum_innovation: 0.0,
            sum_nis: 0.0,
        };
        ekf.reset(x0);
        Ok(ekf)
    }

    /// Back to rest at `x0` with covariance P0; clears the statistics. A non-finite `x0` is
    /// replaced by the current position estimate.
    pub fn reset(&mut self, x0: f64) {
        let x0 = if x0.is_finite() { x0 } else { self.x[0] };
        self.x = Vector3::new(x0, 0.0, 0.0);
        self.P = self.P0;
        self.stats = InnovationStats::default();
        self.sum_innovation = 0.0;
        self.sum_nis = 0.0;
    }

    /// One period: predict with the previous command `u_prev` [V], then update with the
    /// measurement `y` [m]. A non-finite `y` (NaN = missing sample) means predict only.
    /// Returns the posterior. The state held after `new`/`reset` is the posterior of the tick
    /// before the first call.
    #[allow(non_snake_case)]
    pub fn step(&mut self, y: f64, u_prev: f64) -> StateEstimate {
        // Predict: x- = f(x+, u), P- = F P+ F' + Q.
        let F = self.model.jacobian(&self.x, u_prev);
        let x_prior = self.model.f(&self.x, u_prev);
        let P_prior = F * self.P * F.transpose() + self.Q;

        let mut stats = self.stats;
        let (mut sum_innovation, mut sum_nis) = (self.sum_innovation, self.sum_nis);
        let (x_post, P_post) = if !y.is_finite() {
            stats.missing += 1;
            (x_prior, P_prior)
        } else {
            // H = [1 0 0]: S = P-(0,0) + R, K = P-(:,0) / S.
            let innovation = y - x_prior[0];
            let s = P_prior[(0, 0)] + self.cfg.r;
            let gate = self.cfg.innovation_gate;
            if gate > 0.0 && innovation * innovation > gate * gate * s {
                stats.gated += 1;
                (x_prior, P_prior)
            } else {
                let K = P_prior.column(0) / s;
                let mut I_KH = Matrix3::identity();
                I_KH.set_column(0, &(Vector3::x() - K));
                // Joseph form: (I - K H) P- (I - K H)' + K R K'.
                let P = I_KH * P_prior * I_KH.transpose() + K * K.transpose() * self.cfg.r;
                stats.count += 1;
                sum_innovation += innovation;
                sum_nis += innovation * innovation / s;
                (x_prior + K * innovation, (P + P.transpose()) * 0.5)
            }
        };

        let finite = x_post.iter().chain(P_post.iter()).all(|v| v.is_finite());
        if !finite || P_post.diagonal().iter().any(|&d| d < 0.0) {
            self.P = self.P0;
            self.stats.numerical_faults += 1;
        } else {
            let plausible = x_post[1].abs() <= self.velocity_limit;
            if plausible {
                self.x = x_post;
                self.P = P_post;
            } else {
                self.x = Vector3::new(x_post[0], 0.0, 0.0);
                self.P = self.P0;
            }
            self.sum_innovation = sum_innovation;
            self.sum_nis = sum_nis;
            self.stats = stats;
            self.stats.numerical_faults += u64::from(!plausible);
        }
        self.estimate()
    }

    /// The current (posterior) estimate.
    pub fn estimate(&self) -> StateEstimate {
        StateEstimate {
            x: self.x[0],
            v: self.x[1],
            a: self.x[2],
        }
    }

    /// The current (posterior) covariance.
    pub fn covariance(&self) -> Matrix3<f64> {
        self.P
    }

    /// Innovation statistics since construction or the last `reset`, with `mean` and `nis_mean`
    /// computed from the running sums.
    pub fn innovation_stats(&self) -> InnovationStats {
        let mut s = self.stats;
        if s.count > 0 {
            s.mean = self.sum_innovation / s.count as f64;
            s.nis_mean = self.sum_nis / s.count as f64;
        }
        s
    }

    /// The configuration the filter was built with (noise covariances, P0, period, gate).
    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// The nonlinear discrete model (D.10) the filter predicts with.
    pub fn model(&self) -> &NonlinearD {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::friction::FrictionCoefficients;
    use crate::model::nonlinear_d::{DEFAULT_V_EPS, Discretisation};
    use crate::model::truth::{PlantState, TruthConfig, TruthPlant};

    const TS: f64 = 0.001;
    const RES: f64 = 1e-7; // 0.1 um encoder

    /// Steady-state posterior standard deviation of the velocity of the `for_encoder` filter at
    /// 0.1 um and 1 ms, from the DARE of the exact-ZOH linear part (scipy, independent of this
    /// code) [m/s]. The tests below check the filter's own P against it.
    const V_SIGMA: f64 = 5.12e-5;

    /// SplitMix64 with Box-Muller: a tiny seeded generator for the tests.
    struct TestRng(u64);

    impl TestRng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        /// Uniform in (0, 1].
        fn uniform(&mut self) -> f64 {
            ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
        }
        fn gaussian(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    fn quantise(x: f64) -> f64 {
        (x / RES).round() * RES
    }

    /// x(t) = A (1 - cos wt) with its derivatives up to jerk: 10 mm, 1 Hz.
    fn cosine(t: f64) -> [f64; 4] {
        let (a, w) = (0.01, std::f64::consts::TAU);
        let (s, c) = (w * t).sin_cos();
        [a * (1.0 - c), a * w * s, a * w * w * c, -a * w * w * w * s]
    }

    /// The pump command that moves the load along the cosine, from the physics of (D.1)-(D.2)
    /// with V1 = V2 = V0, not from the discrete model under test:
    /// Dp Kv u = Ap v + V0/(2 beta) dDP/dt + CT/2 DP, with Ap DP = M a + Ff(v).
    fn inverse_dynamics(p: &EhaParams, t: f64) -> f64 {
        let [_, v, a, j] = cosine(t);
        let sgn = if v == 0.0 { 0.0 } else { v.signum() };
        let ff = p.a2 * v + sgn * (p.a1 * v * v + p.a3);
        let dff_dv = p.a2 + 2.0 * p.a1 * v.abs();
        let dp = (p.mass * a + ff) / p.piston_area;
        let dp_rate = (p.mass * j + dff_dv * a) / p.piston_area;
        (p.piston_area * v + p.v0() / (2.0 * p.bulk_modulus) * dp_rate + p.leakage / 2.0 * dp)
            / (p.pump_displacement * p.kv())
    }

    /// State feedback that stabilises the (open-loop unstable) linear part: continuous poles
    /// at -100 rad/s and 280 rad/s with zeta = 0.7 (s^3 + 492 s^2 + 117600 s + 7.84e6 with
    /// b = 1070 m/s^3/V, stiffness 78100 /s^2, damping -70.97 /s).
    fn tracking_command(p: &EhaParams, t: f64, x: [f64; 3]) -> f64 {
        let (k1, k2, k3) = (7327.0, 36.9, 0.526);
        let [r, dr, d2r, _] = cosine(t);
        let u = inverse_dynamics(p, t + TS / 2.0)
            + k1 * (r - x[0])
            + k2 * (dr - x[1])
            + k3 * (d2r - x[2]);
        u.clamp(-p.max_volts, p.max_volts)
    }

    /// Errors of the estimate against the truth.
    #[derive(Debug, Default)]
    struct ErrorSummary {
        rms_v: f64,
        max_v: f64,
        rms_a: f64,
        max_x: f64,
    }

    fn summarise(errors: &[[f64; 3]]) -> ErrorSummary {
        let n = errors.len() as f64;
        let mut s = ErrorSummary::default();
        for e in errors {
            s.max_x = s.max_x.max(e[0].abs());
            s.rms_v += e[1] * e[1] / n;
            s.max_v = s.max_v.max(e[1].abs());
            s.rms_a += e[2] * e[2] / n;
        }
        s.rms_v = s.rms_v.sqrt();
        s.rms_a = s.rms_a.sqrt();
        s
    }

    /// Runs the filter on the analytic cosine for 3 s: `y(k)` quantised, `u_prev` the
    /// mid-interval inverse-dynamics command over [t(k-1), t(k)], `drop(k)` marks missing
    /// samples. Errors after 0.2 s.
    fn run_on_cosine(ekf: &mut Ekf, mut drop: impl FnMut(usize) -> bool) -> ErrorSummary {
        let p = *ekf.model().params();
        let mut errors = Vec::with_capacity(3000);
        for k in 1..=3000 {
            let t = k as f64 * TS;
            let u_prev = inverse_dynamics(&p, t - TS / 2.0);
            let [x, v, a, _] = cosine(t);
            let y = if drop(k) { f64::NAN } else { quantise(x) };
            let e = ekf.step(y, u_prev);
            assert!(e.x.is_finite() && e.v.is_finite() && e.a.is_finite());
            if t > 0.2 {
                errors.push([e.x - x, e.v - v, e.a - a]);
            }
        }
        summarise(&errors)
    }

    /// The truth plant (docs/plant.md §3: pressures, check valves, RK4 x 20) tracking the cosine
    /// under `tracking_command` of its *true* state, so that every filter sees the same data.
    /// 3 s; errors after 0.2 s.
    fn run_against_truth(ekf: &mut Ekf) -> ErrorSummary {
        let p = *ekf.model().params();
        let cfg = TruthConfig {
            params: p,
            ..TruthConfig::default()
        };
        let mut plant = TruthPlant::new(cfg).unwrap();
        let friction = FrictionCoefficients::from_params(&p);
        let accel = |s: PlantState| {
            (p.piston_area * (s.p1 - s.p2) - friction.force_regularised(s.v)) / p.mass
        };
        let mut errors = Vec::with_capacity(3000);
        let mut u_prev = 0.0;
        for k in 0..3000 {
            let t = k as f64 * TS;
            let s = plant.state();
            let a = accel(s);
            let e = ekf.step(quantise(s.x), u_prev);
            if t > 0.2 {
                errors.push([e.x - s.x, e.v - s.v, e.a - a]);
            }
            u_prev = tracking_command(&p, t, [s.x, s.v, a]);
            plant.step(u_prev, TS);
        }
        summarise(&errors)
    }

    fn model(d: Discretisation) -> NonlinearD {
        NonlinearD::with_discretisation(EhaParams::THESIS, TS, DEFAULT_V_EPS, d).unwrap()
    }

    fn thesis_ekf() -> Ekf {
        Ekf::new(EhaParams::THESIS, EkfConfig::for_encoder(RES, TS), 0.0).unwrap()
    }

    /// Threshold: the velocity error stays within the filter's own steady-state uncertainty
    /// (RMS below 1 sigma, max below 3 sigma, sigma = V_SIGMA = 5.1e-5 m/s, half a count per
    /// period), and P itself converges to the independent DARE value.
    #[test]
    fn velocity_error_is_small_on_an_analytic_cosine() {
        let mut ekf = thesis_ekf();
        let s = run_on_cosine(&mut ekf, |_| false);
        eprintln!("analytic cosine, exact ZOH: {s:?}");
        let sigma_v = ekf.covariance()[(1, 1)].sqrt();
        assert!((sigma_v / V_SIGMA - 1.0).abs() < 0.05, "{sigma_v}");
        assert!(s.rms_v < V_SIGMA, "{s:?}");
        assert!(s.max_v < 3.0 * V_SIGMA, "{s:?}");
        assert!(s.max_x < RES, "{s:?}");
        let stats = ekf.innovation_stats();
        assert_eq!(stats.count, 3000);
        assert_eq!(stats.missing + stats.gated + stats.numerical_faults, 0);
        // Rounding is unbiased: the innovations have a mean far below one count.
        assert!(stats.mean.abs() < 0.05 * RES, "{stats:?}");
    }

    #[test]
    fn converges_with_a_fifth_of_the_samples_missing_and_counts_them() {
        let mut ekf = thesis_ekf();
        let mut rng = TestRng(7);
        let mut dropped = 0;
        let s = run_on_cosine(&mut ekf, |_| {
            let d = rng.uniform() < 0.2;
            dropped += u64::from(d);
            d
        });
        eprintln!("20 % missing: {s:?}");
        let stats = ekf.innovation_stats();
        assert_eq!(stats.missing, dropped);
        assert!((550..650).contains(&dropped), "{dropped}");
        assert_eq!(stats.count + stats.missing, 3000);
        assert!(s.rms_v < 1.5 * V_SIGMA, "{s:?}");
        assert!(s.max_v < 4.0 * V_SIGMA, "{s:?}");
    }

    /// Textbook consistency check: the truth is the filter's own model driven by process noise
    /// of covariance Q and measured with Gaussian noise of variance R (seeded), so the
    /// normalised innovations are chi-square(1) and their mean is 1 (over 5000 samples its
    /// standard deviation is sqrt(2/5000) = 0.02).
    #[test]
    fn nis_is_near_one_when_the_noise_matches_r() {
        let run = |noise_scale: f64| {
            let sigma = 1e-6; // ten counts of sensor noise on top of the quantisation
            let cfg = EkfConfig::for_encoder(RES, TS).with_measurement_noise(sigma);
            let m = model(Discretisation::ExactZoh);
            let mut ekf = Ekf::with_model(m, cfg, 0.0).unwrap();
            let mut rng = TestRng(42);
            let p = EhaParams::THESIS;
            let mut x = Vector3::zeros();
            let mut u_prev = 0.0;
            for k in 0..5000 {
                let t = k as f64 * TS;
                ekf.step(x[0] + noise_scale * cfg.r.sqrt() * rng.gaussian(), u_prev);
                u_prev = tracking_command(&p, t, [x[0], x[1], x[2]]);
                let w = Vector3::from_fn(|i, _| cfg.q[i].sqrt() * rng.gaussian());
                x = m.f(&x, u_prev) + w;
            }
            ekf.innovation_stats()
        };
        let matched = run(1.0);
        eprintln!("matched noise: {matched:?}");
        assert_eq!(matched.count, 5000);
        assert!((matched.nis_mean - 1.0).abs() < 0.1, "{matched:?}");
        assert!(matched.mean.abs() < 0.1 * 1e-6, "{matched:?}");
        // Noise ten times larger than R claims: NIS far above 1 reveals the mismatch.
        let mismatched = run(10.0);
        assert!(mismatched.nis_mean > 20.0, "{mismatched:?}");
    }

    #[test]
    fn exact_zoh_beats_printed_euler_on_the_analytic_cosine() {
        let cfg = EkfConfig::for_encoder(RES, TS);
        let mut zoh = Ekf::with_model(model(Discretisation::ExactZoh), cfg, 0.0).unwrap();
        let mut euler = Ekf::with_model(model(Discretisation::PrintedEuler), cfg, 0.0).unwrap();
        let z = run_on_cosine(&mut zoh, |_| false);
        let e = run_on_cosine(&mut euler, |_| false);
        eprintln!("analytic cosine: exact ZOH {z:?}\n                 printed Euler {e:?}");
        // Euler's velocity is biased by Ts a / 2 (0.2 mm/s at the 0.39 m/s^2 peaks).
        assert!(e.rms_v > 2.0 * z.rms_v, "zoh {z:?} euler {e:?}");
        assert!(e.max_v > 1.5e-4, "{e:?}");
    }

    #[test]
    fn exact_zoh_beats_printed_euler_against_the_truth_plant() {
        let cfg = EkfConfig::for_encoder(RES, TS);
        let mut zoh = Ekf::with_model(model(Discretisation::ExactZoh), cfg, 0.0).unwrap();
        let mut euler = Ekf::with_model(model(Discretisation::PrintedEuler), cfg, 0.0).unwrap();
        let z = run_against_truth(&mut zoh);
        let e = run_against_truth(&mut euler);
        eprintln!("truth plant: exact ZOH {z:?}\n             printed Euler {e:?}");
        assert!(e.rms_v > 2.0 * z.rms_v, "zoh {z:?} euler {e:?}");
        assert!(e.rms_a > z.rms_a, "zoh {z:?} euler {e:?}");
        // Reversals dominate (Coulomb jump not in D.7), yet RMS stays near one sigma.
        assert!(z.rms_v < 1.5 * V_SIGMA, "{z:?}");
        assert!(z.max_x < 5.0 * RES, "{z:?}");
    }

    #[test]
    fn an_outlier_is_gated_and_counted() {
        let settled = |gate: f64| {
            let cfg = EkfConfig {
                innovation_gate: gate,
                ..EkfConfig::for_encoder(RES, TS)
            };
            let mut ekf = Ekf::new(EhaParams::THESIS, cfg, 0.0).unwrap();
            for _ in 0..500 {
                ekf.step(0.0, 0.0);
            }
            ekf
        };
        let mut gated = settled(6.0);
        let before = gated.estimate();
        let after = gated.step(1e-3, 0.0); // a 1 mm glitch, 10^4 counts
        assert_eq!(gated.innovation_stats().gated, 1);
        assert_eq!(gated.innovation_stats().count, 500);
        assert!((after.x - before.x).abs() < RES, "{before:?} {after:?}");
        // The same glitch without a gate pulls the estimate.
        let mut open = settled(0.0);
        assert!(open.step(1e-3, 0.0).x > 1e-4);
        assert_eq!(open.innovation_stats().gated, 0);
    }

    #[test]
    fn non_finite_inputs_never_leak_into_the_estimate() {
        let mut ekf = thesis_ekf();
        for k in 0..100 {
            ekf.step(quantise(1e-5 * k as f64), 0.1);
        }
        // +-inf measurements are missing samples.
        ekf.step(f64::INFINITY, 0.1);
        ekf.step(f64::NEG_INFINITY, 0.1);
        assert_eq!(ekf.innovation_stats().missing, 2);
        // A NaN command is a numerical fault: the last finite estimate stays, P back to P0.
        let before = ekf.estimate();
        let e = ekf.step(1e-3, f64::NAN);
        assert_eq!(e, before);
        assert_eq!(ekf.innovation_stats().numerical_faults, 1);
        let p0 = Matrix3::from_diagonal(&Vector3::from(ekf.config().p0));
        assert_eq!(ekf.covariance(), p0);
        // A command that overflows the prediction is a fault too.
        assert_eq!(ekf.step(1e-3, f64::MAX), before);
        assert_eq!(ekf.innovation_stats().numerical_faults, 2);
        // A 40 s outage on the open-loop unstable model: the prediction settles on the model's
        // stick-slip limit cycle; nothing non-finite, nothing beyond the velocity envelope.
        let limit = VELOCITY_ENVELOPE * EhaParams::THESIS.max_speed();
        for _ in 0..40_000 {
            let e = ekf.step(f64::NAN, 0.0);
            assert!(
                e.x.is_finite() && e.a.is_finite() && e.v.abs() <= limit,
                "{e:?}"
            );
            assert!(ekf.covariance().iter().all(|v| v.is_finite()));
        }
        assert_eq!(ekf.innovation_stats().missing, 40_002);
        // Measurements return 19 mm away: the first update leaves the envelope and restarts the
        // filter at rest there (one more fault); then it converges.
        for _ in 0..2000 {
            let e = ekf.step(0.02, 0.0);
            assert!(e.v.abs() <= limit, "{e:?}");
        }
        assert_eq!(ekf.innovation_stats().numerical_faults, 3);
        let e = ekf.estimate();
        assert!(
            (e.x - 0.02).abs() < 1e-6 && e.v.abs() < 1e-4 && e.a.abs() < 0.1,
            "{e:?}"
        );
    }

    #[test]
    fn joseph_update_keeps_the_covariance_symmetric_positive_definite() {
        let mut ekf = thesis_ekf();
        run_on_cosine(&mut ekf, |k| k % 7 == 0);
        let p = ekf.covariance();
        assert_eq!(p, p.transpose());
        assert!(p.cholesky().is_some(), "{p}");
    }

    #[test]
    fn reset_returns_to_rest_and_clears_statistics() {
        let mut ekf = thesis_ekf();
        run_on_cosine(&mut ekf, |k| k % 3 == 0);
        ekf.reset(0.004);
        assert_eq!(
            ekf.estimate(),
            StateEstimate {
                x: 0.004,
                v: 0.0,
                a: 0.0
            }
        );
        assert_eq!(ekf.innovation_stats(), InnovationStats::default());
        let p0 = Matrix3::from_diagonal(&Vector3::from(ekf.config().p0));
        assert_eq!(ekf.covariance(), p0);
    }

    #[test]
    fn bad_configuration_is_named() {
        let p = EhaParams::THESIS;
        let field = |cfg: EkfConfig| match Ekf::new(p, cfg, 0.0).unwrap_err() {
            EkfError::Config { field, .. } => field,
            other => panic!("{other}"),
        };
        let good = EkfConfig::for_encoder(RES, TS);
        assert_eq!(field(EkfConfig { r: 0.0, ..good }), "r");
        assert_eq!(
            field(EkfConfig {
                q: [0.0, -1.0, 0.0],
                ..good
            }),
            "q[1]"
        );
        assert_eq!(
            field(EkfConfig {
                p0: [1.0, 1.0, f64::NAN],
                ..good
            }),
            "p0[2]"
        );
        assert_eq!(field(EkfConfig { ts: -1.0, ..good }), "ts");
        assert_eq!(
            field(EkfConfig {
                innovation_gate: f64::INFINITY,
                ..good
            }),
            "innovation_gate"
        );
        let e = Ekf::new(p, good, f64::NAN).unwrap_err();
        assert!(e.to_string().contains("x0"), "{e}");
        let mut bad = p;
        bad.bulk_modulus = -1.0;
        assert!(
            matches!(Ekf::new(bad, good, 0.0), Err(EkfError::Model(e)) if e.field == "bulk_modulus")
        );
        let other_ts = NonlinearD::exact_zoh(p, 0.002).unwrap();
        assert!(matches!(
            Ekf::with_model(other_ts, good, 0.0),
            Err(EkfError::PeriodMismatch { .. })
        ));
    }
}
