//! Discrete-time sliding-mode position control at run time: the robust DT-SMC of Appendix D
//! (RSMC, Theorem 2) and the Wang 2008 baseline, as one law with settings.
//!
//! Notation (original coordinates): `x = [position, velocity, acceleration]` is the EKF's
//! estimate, `x_d(k) = [r, dr, d2r](t_k)`, `x_d(k+1)` the same at `t_{k+1}`; `(A, B, G, H1)`
//! is the design model (D.10)-(D.12) (exact ZOH or printed Euler), `J` the rotation of (D.13)
//! ([`RegularForm`]), `Cbar = [C 1]`, `B2 = (J B)(3)`, `u` in volts. As implemented:
//!
//! ```text
//! S(k)  = Cbar J (x(k) - x_d(k))                                                   (D.16)
//! u(k)  = -B2^-1 [ Cbar J A x(k) - m(k) - (1 - Ts q) S(k) + eps Ts sgn(S(k))
//!                  + (alpha0 + beta0) + (alpha_d + beta_d) sgn(S(k)) ]             (D.26)
//! m(k)  = Cbar J x_d(k+1)     with feedforward (docs/thesis-inconsistencies.md §11)
//!       = Cbar J A x_d(k)     without: (D.26) as printed, Cbar Abar ze = Cbar J A (x - x_d)
//! beta0 = B2 df(x(k))         nominal friction input of (D.10), in every variant
//! PerStep:  alpha0 = 0, alpha_d = |Cbar J G| |H1 x(k)|                             (D.28)
//!           beta_d  = 10 % |B2| (|a1 part of df(x)| + |a3 part|)                   (D.29)
//!           (at x2 = 0: beta0 = 0, beta_d = 1.1 |B2| k_const: the Coulomb sign is open)
//! Envelope: alpha_d = bound of |alpha| over the envelope, beta_d = largest residual
//!           half-width over it (ReachingLaw::beta_residual_bound), both constant
//! None:     alpha_d = beta_d = 0 (Wang 2008 did not model the uncertainty)
//! ```
//!
//! On a plant `x(k+1) = (A + G D H1) x + B (u + df_true(x))` this gives
//!
//! ```text
//! S(k+1) = (1 - Ts q) S(k) - eps Ts sgn(S(k))
//!          + [alpha(k) - alpha0 - alpha_d sgn S] + [beta(k) - beta0 - beta_d sgn S] + rho(k)
//! alpha(k) = Cbar J G D H1 x(k),  beta(k) = B2 df_true(x(k)),
//! rho(k) = 0 with feedforward, Cbar J (A x_d(k) - x_d(k+1)) without.
//! ```
//!
//! (D.31) is the case `rho = 0`; the printed law keeps `rho`, which on a moving reference is
//! the whole velocity feedforward (about 73 V per m/s): docs/thesis-inconsistencies.md §11.
//!
//! **Sign convention.** (D.15) writes `z1e = z1d - z1`, but (D.30), `Delta S = Cbar (Abar +
//! Delta Abar) ze(k) + B2 [u + df] - Cbar ze(k)`, from which (D.26) gives (D.31), holds only for
//! `ze = z - zd` (with `zd - z` the input enters with `-B2` and the printed law would drive S
//! away from zero). We follow (D.30)/(D.26), as docs/thesis-inconsistencies.md §10 does:
//! `e = x - x_d`, so `S > 0` when the piston is ahead of the desired state (the metrics' `r - x`
//! has the other sign).
//!
//! **alpha on x, not ze.** The thesis takes (D.28) on `ze` because it assumes the desired
//! state obeys the uncertain model too; in the plant the change of a2 multiplies the piston's
//! own state, so the bound is evaluated at `x(k)`. `alpha` is symmetric, so `alpha0 = 0`.
//!
//! **sgn(0) = 0** (reaching.rs): the thesis defines `u` for `S > 0` and `S < 0` only; at
//! `S = 0` exactly no switching term is added.
//!
//! `step` is allocation-free (fixed-size nalgebra, everything precomputed in `new`). A
//! non-finite estimate or reference gives 0 V (safe) and `surface_value` NaN; a result that
//! overflows gives 0 V too.

use nalgebra::{Matrix2, RowVector2, Vector3};

use super::{ControlInput, Controller};
use crate::EhaParams;
use crate::sliding::reaching::sign;
use crate::sliding::{
    DesignModel, OperatingEnvelope, PlantModel, ReachingLaw, ReachingParams, RegularForm,
    SlidingError,
};

/// How the law bounds the friction uncertainty (the alpha/beta switching terms of (D.26)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SlidingUncertainty {
    /// (D.27)-(D.29) from the current state every period (the thesis's RSMC).
    PerStep,
    /// Constant bounds over the rig's operating envelope ([`OperatingEnvelope::of_rig`]).
    Envelope,
    /// Nominal friction compensation only (Wang 2008 did not model the uncertainty).
    None,
}

/// Settings of [`SlidingMode`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingModeSettings {
    /// `C` of (D.16), regular-form coordinates.
    pub surface: [f64; 2],
    /// The design model of the regular form and the law (ZOH by default, printed Euler).
    pub model: DesignModel,
    /// `q` of (D.26) [1/s], `0 < q Ts < 1`; the thesis (D.41) has 100.
    pub q: f64,
    /// `eps` of (D.26) [units of S per second], `> 0`; the thesis (D.41) has 5.
    pub epsilon: f64,
    /// `true`: desired state at k+1 (docs/thesis-inconsistencies.md §11); `false`: (D.26) as
    /// printed.
    pub feedforward: bool,
    /// How the switching terms alpha/beta of (D.26) bound the friction uncertainty: `PerStep` for
    /// the thesis's RSMC, `None` for Wang (2008)'s law.
    pub uncertainty: SlidingUncertainty,
}

impl SlidingModeSettings {
    /// The thesis's RSMC (D.40)-(D.41), `C = [1378.1 170.3]`, `q = 100`, `eps = 5`, with
    /// per-step bounds, on the exact ZOH model and with feedforward (docs/controllers.md §3.1).
    pub const THESIS_RSMC: SlidingModeSettings = SlidingModeSettings {
        surface: [1378.1, 170.3],
        model: DesignModel::Zoh,
        q: ReachingParams::THESIS.q,
        epsilon: ReachingParams::THESIS.epsilon,
        feedforward: true,
        uncertainty: SlidingUncertainty::PerStep,
    };
}

/// The sliding-mode law (D.16)/(D.26); see the module doc for the equations.
#[derive(Debug, Clone)]
pub struct SlidingMode {
    name: &'static str,
    settings: SlidingModeSettings,
    law: ReachingLaw,
    /// `(Cbar J)'`: `S = s . (x - x_d)`.
    s: Vector3<f64>,
    /// `(Cbar J A)'`.
    sa: Vector3<f64>,
    inv_b2: f64,
    /// `eps Ts`.
    eps_ts: f64,
    /// `alpha_d + beta_d` of the envelope variant.
    envelope_delta: f64,
    /// S of the last step.
    surface: f64,
    /// Bumpless-transfer offset [V] set by `init_bumpless`, decaying by `1 - Ts q` a period.
    transfer: f64,
}

impl SlidingMode {
    /// The law for the plant `params` at period `ts`. `name` is what [`Controller::name`]
    /// returns ("rsmc" or "wang_smc" in the daemon).
    ///
    /// Refuses (naming the field) a non-finite `C`, one whose sliding dynamics
    /// `A11 - A12 C` (D.17) are not Schur stable, `q` outside `0 < q Ts < 1` and `eps <= 0`.
    pub fn new(
        name: &'static str,
        params: &EhaParams,
        ts: f64,
        settings: SlidingModeSettings,
    ) -> Result<Self, SlidingError> {
        let plant = PlantModel::new(params, ts, settings.model)?;
        let rf = RegularForm::of(&plant)?;
        let [c0, c1] = settings.surface;
        let bad = |field, value, accepted| SlidingError::InvalidArgument {
            field,
            value,
            accepted,
        };
        if !c0.is_finite() {
            return Err(bad("surface[0]", c0, "a finite number"));
        }
        if !c1.is_finite() {
            return Err(bad("surface[1]", c1, "a finite number"));
        }
        let (q, eps) = (settings.q, settings.epsilon);
        if !(q.is_finite() && q > 0.0 && q * ts < 1.0) {
            return Err(bad(
                "q",
                q,
                "0 < q < 1/Ts [1/s] (1 - Ts q must be in (0, 1))",
            ));
        }
        if !(eps.is_finite() && eps > 0.0) {
            return Err(bad("epsilon", eps, "a finite number > 0"));
        }
        let c = RowVector2::new(c0, c1);
        let radius = spectral_radius_2x2(&rf.sliding_matrix(&c));
        if !radius.is_finite() || radius >= 1.0 {
            return Err(bad(
                "surface",
                radius,
                "a C whose sliding dynamics A11 - A12 C (D.17) are Schur stable \
                 (the value is their spectral radius)",
            ));
        }
        let envelope = OperatingEnvelope::of_rig(params)?;
        let reaching = ReachingParams { q, epsilon: eps };
        let law = ReachingLaw::new(params, &plant, &rf, &c, &reaching, &envelope)?;
        let s_row = rf.surface_in_x(&c);
        let sa_row = s_row * plant.A;
        Ok(Self {
            name,
            settings,
            law,
            s: s_row.transpose(),
            sa: sa_row.transpose(),
            inv_b2: 1.0 / rf.b2,
            eps_ts: eps * ts,
            envelope_delta: law.alpha_bounds.half_width() + law.beta_residual_bound(),
            surface: 0.0,
            transfer: 0.0,
        })
    }

    /// S of the last step (0 before the first and after `reset`; NaN after a step whose
    /// input was not finite).
    pub fn surface_value(&self) -> f64 {
        self.surface
    }

    /// The settings the law was built with (surface C, design model, q, eps, options).
    pub fn settings(&self) -> &SlidingModeSettings {
        &self.settings
    }

    /// The reaching law with its bounds, band (D.39) and crossing limit (D.35).
    pub fn reaching_law(&self) -> &ReachingLaw {
        &self.law
    }

    /// `(alpha0 + beta0, alpha_d + beta_d)` at the state `x` for the configured variant.
    /// The law's command and S for `input`; `None` when an input or the result is not finite.
    fn command(&self, input: &ControlInput) -> Option<(f64, f64)> {
        let (e, r, rn) = (&input.estimate, &input.reference, &input.reference_next);
        let x = Vector3::new(e.x, e.v, e.a);
        let xd = Vector3::new(r.r, r.dr, r.d2r);
        let xd_next = Vector3::new(rn.r, rn.dr, rn.d2r);
        let ff = self.settings.feedforward;
        if !(all_finite(&x) && all_finite(&xd) && (!ff || all_finite(&xd_next))) {
            return None;
        }
        let s = self.s.dot(&(x - xd)); // (D.16)
        // Cbar zd(k+1) (docs/thesis-inconsistencies.md §11), or Cbar Abar zd(k) as in (D.26).
        let desired = if ff {
            self.s.dot(&xd_next)
        } else {
            self.sa.dot(&xd)
        };
        let sgn = sign(s);
        let (offset, delta) = self.uncertainty_terms(&x);
        // (D.26)
        let bracket = self.sa.dot(&x) - desired - self.law.decay * s
            + self.eps_ts * sgn
            + offset
            + delta * sgn;
        let u = -bracket * self.inv_b2;
        u.is_finite().then_some((u, s))
    }

    fn uncertainty_terms(&self, x: &Vector3<f64>) -> (f64, f64) {
        let law = &self.law;
        let beta0 = law.b2 * law.friction.nominal(x);
        match self.settings.uncertainty {
            SlidingUncertainty::PerStep => {
                let alpha = law.alpha_bounds_at(x);
                let beta = law.beta_bounds_at(x);
                (alpha.mid() + beta0, alpha.half_width() + beta.half_width())
            }
            SlidingUncertainty::Envelope => (law.alpha_bounds.mid() + beta0, self.envelope_delta),
            SlidingUncertainty::None => (beta0, 0.0),
        }
    }
}

/// Largest eigenvalue modulus of a real 2x2 matrix, in closed form.
fn spectral_radius_2x2(m: &Matrix2<f64>) -> f64 {
    let half_trace = 0.5 * (m[(0, 0)] + m[(1, 1)]);
    let det = m.determinant();
    let disc = half_trace * half_trace - det;
    if disc >= 0.0 {
        half_trace.abs() + disc.sqrt()
    } else {
        det.sqrt()
    }
}

fn all_finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

impl Controller for SlidingMode {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self, input: &ControlInput) -> f64 {
        match self.command(input) {
            Some((u, s)) => {
                self.surface = s;
                let u = u + self.transfer;
                self.transfer *= self.law.decay;
                u
            }
            None => {
                self.surface = f64::NAN;
                0.0
            }
        }
    }

    fn reset(&mut self) {
        self.surface = 0.0;
        self.transfer = 0.0;
    }

    /// The law is static (`u(k)` depends only on this tick's estimate and reference), so no
    /// state of its own can absorb the difference to `u_now`: during motion, the outgoing
    /// controller's tracking error alone makes the two commands differ by a volt or more.
    /// A bumpless-transfer offset `u_now - u_law` is added instead and decays by the reaching
    /// law's own factor `1 - Ts q` (0.9) a period, so the first step returns `u_now`, the
    /// offset changes the command by at most `Ts q` of itself a period and is under 1 % after
    /// 44 periods; afterwards the law is (D.26) unchanged.
    fn init_bumpless(&mut self, input: &ControlInput, u_now: f64) {
        self.transfer = match self.command(input) {
            Some((u, _)) if u_now.is_finite() => u_now - u,
            _ => 0.0,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::StateEstimate;
    use crate::model::design::appendix_d_uncertainty;
    use crate::model::nonlinear_d::{Discretisation, NonlinearD};
    use crate::reference::{RefSample, Reference};

    const TS: f64 = 1e-3;
    /// A sign scale so small that `tanh(v / V_EPS)` is exactly +-1 for any |v| > 2e-299 m/s:
    /// the design model's friction then equals the law's hard-sign `df`.
    const V_EPS: f64 = 1e-300;

    fn settings(feedforward: bool, uncertainty: SlidingUncertainty) -> SlidingModeSettings {
        SlidingModeSettings {
            feedforward,
            uncertainty,
            ..SlidingModeSettings::THESIS_RSMC
        }
    }

    fn input(x: Vector3<f64>, reference: RefSample, reference_next: RefSample) -> ControlInput {
        ControlInput {
            t: 0.0,
            reference,
            reference_next,
            measured: x[0],
            estimate: StateEstimate {
                x: x[0],
                v: x[1],
                a: x[2],
            },
            u_prev: 0.0,
        }
    }

    fn design_plant(model: DesignModel, p: EhaParams) -> NonlinearD {
        let d = match model {
            DesignModel::Zoh => Discretisation::ExactZoh,
            DesignModel::Euler => Discretisation::PrintedEuler,
        };
        NonlinearD::with_discretisation(p, TS, V_EPS, d).unwrap()
    }

    /// The switching magnitude `alpha_d + beta_d` at `x`, computed without the law's code:
    /// alpha from `G`, `H1` and `Cbar J`; beta from the design model's friction with only the
    /// a1 term and only the a3 term (each scaled by the 10 % of D.2.2).
    struct IndependentDelta {
        cbar_j_g: f64,
        h1: nalgebra::RowVector3<f64>,
        b2: f64,
        only_a1: NonlinearD,
        only_a3: NonlinearD,
    }

    impl IndependentDelta {
        fn new(model: DesignModel) -> Self {
            let p = EhaParams::THESIS;
            let plant = PlantModel::new(&p, TS, model).unwrap();
            let rf = RegularForm::of(&plant).unwrap();
            let (g, h1) = appendix_d_uncertainty(&p, TS).unwrap();
            let c = RowVector2::from(SlidingModeSettings::THESIS_RSMC.surface);
            let (mut p1, mut p3) = (p, p);
            p1.a3 = 0.0;
            p3.a1 = 0.0;
            Self {
                cbar_j_g: (rf.surface_in_x(&c) * g)[0],
                h1,
                b2: rf.b2,
                only_a1: design_plant(model, p1),
                only_a3: design_plant(model, p3),
            }
        }

        fn at(&self, x: &Vector3<f64>) -> f64 {
            let alpha = self.cbar_j_g.abs() * (self.h1 * x)[0].abs();
            let coulomb = self
                .only_a3
                .friction_input(&Vector3::new(0.0, 1.0, 0.0))
                .abs();
            let beta = if x[1] == 0.0 {
                1.1 * self.b2 * coulomb
            } else {
                0.1 * self.b2
                    * (self.only_a1.friction_input(x).abs() + self.only_a3.friction_input(x).abs())
            };
            alpha + beta
        }
    }

    struct Run {
        /// S(k) computed from (D.16) with `RegularForm::surface_in_x`.
        s: Vec<f64>,
        /// S(k+1) - [(1 - Ts q) S(k) - (eps Ts + known delta) sgn S(k)].
        residual: Vec<f64>,
        /// Cbar J (A x_d(k) - x_d(k+1)): the reference term of the printed law.
        rho: Vec<f64>,
        scale: Vec<f64>,
        skipped: usize,
    }

    /// Runs the law on its own design model (exact state, nominal friction, no saturation).
    fn run_on_design_model(settings: SlidingModeSettings, reference: &Reference, n: usize) -> Run {
        let p = EhaParams::THESIS;
        let model = design_plant(settings.model, p);
        let plant = PlantModel::new(&p, TS, settings.model).unwrap();
        let rf = RegularForm::of(&plant).unwrap();
        let s_row = rf.surface_in_x(&RowVector2::from(settings.surface));
        let mut ctrl = SlidingMode::new("rsmc", &p, TS, settings).unwrap();
        let delta_of = IndependentDelta::new(settings.model);
        let law = *ctrl.reaching_law();
        let (decay, eps_ts) = (1.0 - TS * settings.q, settings.epsilon * TS);
        let envelope_delta = law.alpha_bounds.half_width() + law.beta_residual_bound();
        let desired = |k: usize| {
            let r = reference.at(k as f64 * TS);
            (r, Vector3::new(r.r, r.dr, r.d2r))
        };
        let mut x = Vector3::zeros();
        let mut out = Run {
            s: Vec::new(),
            residual: Vec::new(),
            rho: Vec::new(),
            scale: Vec::new(),
            skipped: 0,
        };
        for k in 0..n {
            let ((r, xd), (r_next, xd_next)) = (desired(k), desired(k + 1));
            let s = (s_row * (x - xd))[0];
            let u = ctrl.step(&input(x, r, r_next));
            assert!((ctrl.surface_value() - s).abs() <= 1e-12 * (1.0 + s.abs()));
            let delta = match settings.uncertainty {
                SlidingUncertainty::PerStep => delta_of.at(&x),
                SlidingUncertainty::Envelope => envelope_delta,
                SlidingUncertainty::None => 0.0,
            };
            // Inside |v| < 2e-299 m/s the model's tanh sign is not yet +-1.
            let in_sign_layer = x[1] != 0.0 && x[1].abs() < 1e-290;
            x = model.f(&x, u);
            let s_next = (s_row * (x - xd_next))[0];
            let predicted = decay * s - (eps_ts + delta) * sign(s);
            if in_sign_layer {
                out.skipped += 1;
            } else {
                out.s.push(s);
                out.residual.push(s_next - predicted);
                out.rho.push((s_row * (plant.A * xd - xd_next))[0]);
                out.scale.push(s.abs() + predicted.abs() + law.band);
            }
        }
        out
    }

    #[test]
    fn the_reaching_law_holds_exactly_on_the_design_model() {
        let references = [
            Reference::sine(0.01, 1.0).unwrap(),
            Reference::d4(0.02).unwrap(),
        ];
        for model in [DesignModel::Zoh, DesignModel::Euler] {
            for uncertainty in [
                SlidingUncertainty::None,
                SlidingUncertainty::PerStep,
                SlidingUncertainty::Envelope,
            ] {
                for reference in &references {
                    let mut st = settings(true, uncertainty);
                    st.model = model;
                    let run = run_on_design_model(st, reference, 1500);
                    assert_eq!(run.skipped, 0, "steps in the sign layer");
                    for (k, (r, scale)) in run.residual.iter().zip(&run.scale).enumerate() {
                        assert!(
                            r.abs() <= 1e-9 * scale,
                            "{model:?} {uncertainty:?} {}: k = {k}, S = {}, residual {r:e}",
                            reference.name(),
                            run.s[k]
                        );
                    }
                    if uncertainty == SlidingUncertainty::None {
                        // (D.39): once in the band |S| < eps Ts / (1 - Ts q), S stays there.
                        let band = 5.0 * TS / (1.0 - 100.0 * TS);
                        let first = run.s.iter().position(|s| s.abs() < band).unwrap();
                        assert!(first < 100, "band reached only at k = {first}");
                        let worst = run.s[first..].iter().fold(0.0_f64, |m, s| m.max(s.abs()));
                        assert!(
                            worst < band,
                            "{model:?} {}: |S| = {worst} after the band",
                            reference.name()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn without_feedforward_the_reference_term_breaks_the_reaching_law() {
        let reference = Reference::sine(0.01, 1.0).unwrap();
        let run = run_on_design_model(settings(false, SlidingUncertainty::None), &reference, 1500);
        // The printed law is off by exactly rho = Cbar J (A x_d(k) - x_d(k+1)) ...
        let band = 5.0 * TS / (1.0 - 100.0 * TS);
        for (k, (r, rho)) in run.residual.iter().zip(&run.rho).enumerate() {
            assert!(
                (r - rho).abs() <= 1e-9 * (run.scale[k] + rho.abs()),
                "k = {k}: residual {r:e}, rho {rho:e}"
            );
        }
        // ... which on a moving reference is far outside the band (the missing velocity
        // feedforward: A(3,2) dr = -78 dr per step), so S never settles into it.
        let max_rho = run.rho.iter().fold(0.0_f64, |m, r| m.max(r.abs()));
        assert!(max_rho > 100.0 * band, "max |rho| = {max_rho}");
        let late = run.s[500..].iter().fold(0.0_f64, |m, s| m.max(s.abs()));
        assert!(late > 100.0 * band, "max |S| after 0.5 s = {late}");
    }

    #[test]
    fn the_command_pulls_the_piston_back_to_the_reference() {
        let p = EhaParams::THESIS;
        for uncertainty in [
            SlidingUncertainty::None,
            SlidingUncertainty::PerStep,
            SlidingUncertainty::Envelope,
        ] {
            for ff in [true, false] {
                let mut c = SlidingMode::new("rsmc", &p, TS, settings(ff, uncertainty)).unwrap();
                let rest = RefSample::default();
                // Ahead of (above) the reference at rest: S > 0 and the pump pulls back.
                let u = c.step(&input(Vector3::new(1e-3, 0.0, 0.0), rest, rest));
                assert!(
                    c.surface_value() > 0.0 && u < 0.0,
                    "{uncertainty:?} {ff}: {u}"
                );
                let u = c.step(&input(Vector3::new(-1e-3, 0.0, 0.0), rest, rest));
                assert!(
                    c.surface_value() < 0.0 && u > 0.0,
                    "{uncertainty:?} {ff}: {u}"
                );
                // On the reference at rest: S = 0, sgn(0) = 0, no switching, no friction: 0 V.
                assert_eq!(c.step(&input(Vector3::zeros(), rest, rest)), 0.0);
                assert_eq!(c.surface_value(), 0.0);
            }
        }
    }

    #[test]
    fn non_finite_inputs_give_zero_volts() {
        let p = EhaParams::THESIS;
        let rest = RefSample::default();
        let nan = RefSample {
            r: f64::NAN,
            ..rest
        };
        let x = Vector3::new(1e-3, 0.01, 0.5);
        for ff in [true, false] {
            let mut c = SlidingMode::new("rsmc", &p, TS, settings(ff, SlidingUncertainty::PerStep))
                .unwrap();
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for i in 0..3 {
                    let mut xb = x;
                    xb[i] = bad;
                    assert_eq!(c.step(&input(xb, rest, rest)), 0.0);
                    assert!(c.surface_value().is_nan());
                }
            }
            assert_eq!(c.step(&input(x, nan, rest)), 0.0);
            // The next desired state is only read with feedforward.
            let u = c.step(&input(x, rest, nan));
            assert_eq!(u == 0.0, ff, "ff = {ff}: {u}");
            // Finite but absurd inputs overflow inside the law: still a finite command.
            let huge = Vector3::new(1e300, -1e300, 1e300);
            assert!(c.step(&input(huge, rest, rest)).is_finite());
            c.reset();
            assert_eq!(c.surface_value(), 0.0);
        }
    }

    #[test]
    fn init_bumpless_starts_at_u_now_and_decays_into_the_law() {
        let p = EhaParams::THESIS;
        let mut a = SlidingMode::new("wang_smc", &p, TS, SlidingModeSettings::THESIS_RSMC).unwrap();
        let mut b = a.clone();
        assert_eq!(a.name(), "wang_smc");
        let r = Reference::sine(0.01, 1.0).unwrap();
        let inp = input(Vector3::new(2e-4, 0.03, 0.1), r.at(0.2), r.at(0.201));
        b.init_bumpless(&inp, 7.5);
        let law = a.step(&inp);
        assert!((b.step(&inp) - 7.5).abs() < 1e-12);
        // The offset decays by 1 - Ts q = 0.9 a period, on the same input.
        let mut offset = 7.5 - law;
        for _ in 0..100 {
            offset *= 0.9;
            let (ua, ub) = (a.step(&inp), b.step(&inp));
            assert!(
                (ub - ua - offset).abs() < 1e-9 * (1.0 + offset.abs()),
                "{ub} {ua} {offset}"
            );
        }
        // reset clears it.
        b.init_bumpless(&inp, -3.0);
        b.reset();
        assert_eq!(a.step(&inp), b.step(&inp));
    }

    #[test]
    fn bad_settings_are_named() {
        let p = EhaParams::THESIS;
        let field = |st: SlidingModeSettings| match SlidingMode::new("rsmc", &p, TS, st) {
            Err(SlidingError::InvalidArgument { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let base = SlidingModeSettings::THESIS_RSMC;
        for q in [1000.0, 2000.0, 0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(field(SlidingModeSettings { q, ..base }), "q", "q = {q}");
        }
        for epsilon in [0.0, -5.0, f64::NAN] {
            assert_eq!(field(SlidingModeSettings { epsilon, ..base }), "epsilon");
        }
        let surface = [f64::NAN, 170.3];
        assert_eq!(field(SlidingModeSettings { surface, ..base }), "surface[0]");
        let surface = [1378.1, f64::INFINITY];
        assert_eq!(field(SlidingModeSettings { surface, ..base }), "surface[1]");
        // Sliding modes that run away: eigenvalues 1 and 1.1, and 1.008 and 0.84.
        let surface = [0.0, -100.0];
        assert_eq!(field(SlidingModeSettings { surface, ..base }), "surface");
        let surface = [-1378.1, 170.3];
        assert_eq!(field(SlidingModeSettings { surface, ..base }), "surface");
        // The thesis's and Wang's surfaces are accepted on both models.
        for model in [DesignModel::Zoh, DesignModel::Euler] {
            for surface in [[1378.1, 170.3], [1265.05, 156.316]] {
                let st = SlidingModeSettings {
                    surface,
                    model,
                    ..base
                };
                assert!(SlidingMode::new("rsmc", &p, TS, st).is_ok());
            }
        }
        // Plant and period errors come through typed.
        assert!(matches!(
            SlidingMode::new("rsmc", &p, f64::NAN, base),
            Err(SlidingError::Design(_))
        ));
        let mut bad = p;
        bad.mass = 0.0;
        assert!(matches!(
            SlidingMode::new("rsmc", &bad, TS, base),
            Err(SlidingError::Design(_) | SlidingError::Param(_))
        ));
    }

    #[test]
    fn spectral_radius_2x2_matches_the_eigenvalues() {
        for m in [
            Matrix2::new(1.0, 1e-3, 0.0, 1.0),
            Matrix2::new(0.9, 0.2, -0.3, 0.8),
            Matrix2::new(0.5, 2.0, 0.1, -0.7),
            Matrix2::new(0.0, 1.0, -1.0, 0.0),
        ] {
            let want = m
                .complex_eigenvalues()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            assert!((spectral_radius_2x2(&m) - want).abs() < 1e-12, "{m}");
        }
    }
}
