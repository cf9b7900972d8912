//! The reaching law of Theorem 2, (D.26)-(D.29), and its parameters.
//!
//! ```text
//! u(k) = -B2^-1 [Cbar Abar ze(k) - (1 - Ts q) S(k) + eps Ts sgn(S(k))
//!                + (alpha0 + beta0) + (alpha_d + beta_d) sgn(S(k))]              (D.26)
//! alpha0 = (aU + aL)/2, alpha_d = (aU - aL)/2, beta0, beta_d likewise             (D.27)
//! aL <= alpha(k) = Cbar J Delta A J^-1 ze(k) <= aU                                 (D.28)
//! bL <= beta(k) = B2 df(x(k)) <= bU                                                (D.29)
//! ```
//!
//! The thesis gives `q = 100`, `eps = 5` (D.41) and says the alpha/beta bounds "can be
//! calculated ... at each step of the simulation"; it prints no values for them. Here:
//!
//! - **alpha** (D.28): `Delta A = G D H1`, so `alpha = (Cbar J G) D (H1 x_e)` with
//!   `x_e = J^-1 ze` and `|D| <= 1`: `aU = -aL = |Cbar J G| |H1 x_e|` (exact, per state, see
//!   [`ReachingLaw::alpha_bounds_at`]).
//! - **beta** (D.29): `df = -[a1 (2 V0 x2 x3 + beta CT x2^2) + a3 beta CT] sgn(x2) / (2 Ap Dp
//!   beta Kv)` (V) (D.10) with a1, a3 varying by +/-10 % (D.2.2); df is linear in (a1, a3), so
//!   the interval is exact: `beta0 = B2 df_nominal`, `beta_d = 0.1 |B2| (|a1 term| + |a3 term|)`
//!   ([`ReachingLaw::beta_bounds_at`]); at `x2 = 0` the Coulomb term may take any sign.
//! - **constant bounds** over the rig's operating envelope ([`OperatingEnvelope`]): speed up
//!   to the pump's `Dp Kv u_max / Ap`, acceleration up to `omega_h` times that (what a
//!   full-scale velocity command can produce through the hydraulic mode), errors up to twice
//!   the state bounds (desired and actual states both inside the envelope).
//!
//! Also reported: the quasi-sliding band `|S| < eps Ts / (1 - Ts q)` (D.39) and the
//! uncertainty below which the crossing condition (D.35) holds,
//! `alpha_d + beta_d < Ts^2 q eps / (2 (1 - Ts q))`.

use crate::EhaParams;
use crate::model::design::FRICTION_VARIATION;
use nalgebra::{RowVector2, RowVector3, Vector3};

use super::error::{SlidingError, check_arg};
use super::regular_form::{PlantModel, RegularForm};

/// The two tuning parameters of the reaching condition (Gao et al. 1995) used in (D.26).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachingParams {
    /// `q > 0` with `1 - Ts q > 0` [1/s].
    pub q: f64,
    /// `eps > 0` [units of S per second].
    pub epsilon: f64,
}

impl ReachingParams {
    /// The thesis's values (D.41): `q = 100`, `eps = 5`.
    pub const THESIS: ReachingParams = ReachingParams {
        q: 100.0,
        epsilon: 5.0,
    };
}

impl Default for ReachingParams {
    fn default() -> Self {
        Self::THESIS
    }
}

/// The states the bounds of (D.28)-(D.29) are taken over (absolute values, SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingEnvelope {
    /// `|x2| <=` [m/s].
    pub max_speed: f64,
    /// `|x3| <=` [m/s^2].
    pub max_acceleration: f64,
    /// `|x1 - x1d| <=` (m).
    pub max_position_error: f64,
    /// `|x2 - x2d| <=` [m/s].
    pub max_speed_error: f64,
    /// `|x3 - x3d| <=` [m/s^2].
    pub max_acceleration_error: f64,
}

impl OperatingEnvelope {
    /// The rig's envelope: `|v| <= Dp Kv u_max / Ap` (0.137 m/s), `|a| <= omega_h |v|max`
    /// (279.7 rad/s x 0.137 m/s = 38.3 m/s^2), position error up to the stroke, speed and
    /// acceleration errors up to twice the state bounds.
    pub fn of_rig(p: &EhaParams) -> Result<Self, SlidingError> {
        p.validate()?;
        let v = p.max_speed();
        let a = p.hydraulic_natural_frequency() * v;
        Ok(Self {
            max_speed: v,
            max_acceleration: a,
            max_position_error: p.stroke,
            max_speed_error: 2.0 * v,
            max_acceleration_error: 2.0 * a,
        })
    }

    fn validate(&self) -> Result<(), SlidingError> {
        let accepted = "a finite number >= 0";
        let non_negative = |v: f64| v >= 0.0;
        check_arg("envelope.max_speed", self.max_speed, non_negative, accepted)?;
        check_arg(
            "envelope.max_acceleration",
            self.max_acceleration,
            non_negative,
            accepted,
        )?;
        check_arg(
            "envelope.max_position_error",
            self.max_position_error,
            non_negative,
            accepted,
        )?;
        check_arg(
            "envelope.max_speed_error",
            self.max_speed_error,
            non_negative,
            accepted,
        )?;
        check_arg(
            "envelope.max_acceleration_error",
            self.max_acceleration_error,
            non_negative,
            accepted,
        )
    }
}

/// An interval `[lower, upper]` of (D.28)/(D.29).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower end of the interval, in the units of the switching function S of (D.16).
    pub lower: f64,
    /// Upper end of the interval, in the units of the switching function S of (D.16).
    pub upper: f64,
}

impl Bounds {
    /// `(upper + lower) / 2`, i.e. `alpha0` / `beta0` of (D.27).
    pub fn mid(&self) -> f64 {
        0.5 * (self.upper + self.lower)
    }

    /// `(upper - lower) / 2`, i.e. `alpha_delta` / `beta_delta` of (D.27).
    pub fn half_width(&self) -> f64 {
        0.5 * (self.upper - self.lower)
    }

    fn symmetric(r: f64) -> Self {
        Self {
            lower: -r,
            upper: r,
        }
    }

    fn around(mid: f64, half_width: f64) -> Self {
        Self {
            lower: mid - half_width,
            upper: mid + half_width,
        }
    }
}

/// Coefficients of the friction input `df` of (D.10) in volts:
/// `df = -(k_x2x3 x2 x3 + k_x2sq x2^2 + k_const) sgn(x2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionInput {
    /// `2 a1 V0 / (2 Ap Dp beta Kv)` [V s^3/m^2] (a1 term).
    pub k_x2x3: f64,
    /// `beta CT a1 / (2 Ap Dp beta Kv)` [V s^2/m^2] (a1 term).
    pub k_x2sq: f64,
    /// `beta CT a3 / (2 Ap Dp beta Kv)` (V) (a3 term).
    pub k_const: f64,
    /// Relative variation of a1 and a3 (0.1).
    pub variation: f64,
}

impl FrictionInput {
    /// From the plant parameters (the same coefficients as `eha_control::model::nonlinear_d`).
    pub fn of(p: &EhaParams) -> Result<Self, SlidingError> {
        p.validate()?;
        let to_volts = 2.0 * p.piston_area * p.pump_displacement * p.bulk_modulus * p.kv();
        let beta_ct = p.bulk_modulus * p.leakage;
        Ok(Self {
            k_x2x3: 2.0 * p.a1 * p.v0() / to_volts,
            k_x2sq: beta_ct * p.a1 / to_volts,
            k_const: beta_ct * p.a3 / to_volts,
            variation: FRICTION_VARIATION,
        })
    }

    /// Nominal `df(x)` (V) with the hard sign (`sgn(0) = 0`).
    pub fn nominal(&self, x: &Vector3<f64>) -> f64 {
        let (a1_term, a3_term) = self.terms(x);
        a1_term + a3_term
    }

    /// The a1 and a3 parts of `df(x)` (each scales with its coefficient).
    fn terms(&self, x: &Vector3<f64>) -> (f64, f64) {
        let (x2, x3) = (x[1], x[2]);
        let s = sign(x2);
        (
            -(self.k_x2x3 * x2 * x3 + self.k_x2sq * x2 * x2) * s,
            -self.k_const * s,
        )
    }
}

/// The hard sign with `sgn(0) = 0`, as in (D.26) and the friction input (D.10).
pub(crate) fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Everything (D.26) needs besides the state: the parameters, the bounds, and what they imply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachingLaw {
    /// `q` of the reaching law (D.26) [1/s], with `0 < q Ts < 1` (the thesis (D.41): 100).
    pub q: f64,
    /// `eps` of (D.26) [units of S per second], `> 0` (the thesis (D.41): 5).
    pub epsilon: f64,
    /// Sampling period Ts of the plant model [s].
    pub ts: f64,
    /// `1 - Ts q` (in (0, 1)).
    pub decay: f64,
    /// Quasi-sliding-mode band `eps Ts / (1 - Ts q)` (D.39).
    pub band: f64,
    /// `B2` of (D.13).
    pub b2: f64,
    /// `Cbar J G`: `alpha = (Cbar J G) D (H1 x_e)`.
    pub alpha_gain: f64,
    /// `H1` in the original coordinates.
    pub h1: RowVector3<f64>,
    /// Coefficients of the nominal friction input df of (D.10); `beta0 = B2 df` and the bounds
    /// (D.29) follow from them.
    pub friction: FrictionInput,
    /// The operating envelope over which `alpha_bounds` and `beta_bounds` are taken.
    pub envelope: OperatingEnvelope,
    /// (D.28) over the envelope.
    pub alpha_bounds: Bounds,
    /// (D.29) over the envelope.
    pub beta_bounds: Bounds,
    /// `Ts^2 q eps / (2 (1 - Ts q))`: (D.35) holds when `alpha_d + beta_d` is below it.
    pub crossing_limit: f64,
}

impl ReachingLaw {
    /// The reaching law for the surface `C` on `plant` in regular form `rf`.
    pub fn new(
        p: &EhaParams,
        plant: &PlantModel,
        rf: &RegularForm,
        c: &RowVector2<f64>,
        params: &ReachingParams,
        envelope: &OperatingEnvelope,
    ) -> Result<Self, SlidingError> {
        let ts = plant.ts;
        check_arg(
            "reaching.q",
            params.q,
            |q| q > 0.0 && 1.0 - ts * q > 0.0,
            "q > 0 with 1 - Ts q > 0",
        )?;
        check_arg(
            "reaching.epsilon",
            params.epsilon,
            |e| e > 0.0,
            "a finite number > 0",
        )?;
        check_arg("c[0]", c[0], |_| true, "a finite number")?;
        check_arg("c[1]", c[1], |_| true, "a finite number")?;
        envelope.validate()?;
        let friction = FrictionInput::of(p)?;
        let decay = 1.0 - ts * params.q;
        let alpha_gain = (RegularForm::c_bar(c) * rf.j * plant.G)[0];
        let mut law = Self {
            q: params.q,
            epsilon: params.epsilon,
            ts,
            decay,
            band: params.epsilon * ts / decay,
            b2: rf.b2,
            alpha_gain,
            h1: plant.H1,
            friction,
            envelope: *envelope,
            alpha_bounds: Bounds::symmetric(0.0),
            beta_bounds: Bounds::symmetric(0.0),
            crossing_limit: ts * ts * params.q * params.epsilon / (2.0 * decay),
        };
        let h = law.h1.abs();
        let worst_h1_xe = h[0] * envelope.max_position_error
            + h[1] * envelope.max_speed_error
            + h[2] * envelope.max_acceleration_error;
        law.alpha_bounds = Bounds::symmetric(alpha_gain.abs() * worst_h1_xe);
        let (v, a) = (envelope.max_speed, envelope.max_acceleration);
        let worst_df = friction.k_x2x3 * v * a + friction.k_x2sq * v * v + friction.k_const;
        law.beta_bounds = Bounds::symmetric(rf.b2.abs() * (1.0 + friction.variation) * worst_df);
        Ok(law)
    }

    /// (D.28) for the state vector `w` that `Delta A` multiplies (original coordinates):
    /// `|Cbar J G| |H1 w|`, symmetric, so the sign convention of `w` does not matter.
    ///
    /// The thesis evaluates it on the error `ze` because it assumes the desired state obeys
    /// the uncertain model too; in the plant `Delta A` (a change of a2) multiplies the plant's
    /// own state, so the run-time law passes the state `x` (see
    /// [`crate::controller::SlidingMode`]).
    pub fn alpha_bounds_at(&self, w: &Vector3<f64>) -> Bounds {
        Bounds::symmetric(self.alpha_gain.abs() * (self.h1 * w)[0].abs())
    }

    /// (D.29) at one plant state `x`.
    pub fn beta_bounds_at(&self, x: &Vector3<f64>) -> Bounds {
        let f = &self.friction;
        let b2 = self.b2;
        if x[1] == 0.0 {
            // sgn(0): the static friction may act either way, up to (1 + 10 %) a3.
            return Bounds::symmetric(b2.abs() * (1.0 + f.variation) * f.k_const);
        }
        let (a1_term, a3_term) = f.terms(x);
        Bounds::around(
            b2 * (a1_term + a3_term),
            b2.abs() * f.variation * (a1_term.abs() + a3_term.abs()),
        )
    }

    /// The largest half-width of [`ReachingLaw::beta_bounds_at`] over the envelope: what is
    /// left of the friction uncertainty once the nominal `beta0 = B2 df(x)` of the current
    /// state is compensated. 10 % of the worst `|df|` while moving; at `x2 = 0` the Coulomb
    /// term may take either sign, `(1 + 10 %) B2 k_const`; the larger of the two.
    pub fn beta_residual_bound(&self) -> f64 {
        let f = &self.friction;
        let e = &self.envelope;
        let (v, a) = (e.max_speed, e.max_acceleration);
        let worst_df = f.k_x2x3 * v * a + f.k_x2sq * v * v + f.k_const;
        let b2 = self.b2.abs();
        (b2 * f.variation * worst_df).max(b2 * (1.0 + f.variation) * f.k_const)
    }

    /// `alpha_d + beta_d` over the envelope (what (D.35) compares with `crossing_limit`).
    pub fn envelope_uncertainty(&self) -> f64 {
        self.alpha_bounds.half_width() + self.beta_bounds.half_width()
    }

    /// Whether the crossing condition (D.35) holds for an uncertainty `alpha_d + beta_d`.
    pub fn crosses_every_step(&self, uncertainty: f64) -> bool {
        self.ts * self.q * (self.epsilon * self.ts + uncertainty)
            > (2.0 - self.ts * self.q) * uncertainty
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nonlinear_d::NonlinearD;
    use crate::sliding::regular_form::DesignModel;

    const TS: f64 = 1e-3;

    fn law(model: DesignModel) -> (PlantModel, RegularForm, ReachingLaw) {
        let p = EhaParams::THESIS;
        let plant = PlantModel::new(&p, TS, model).unwrap();
        let rf = RegularForm::of(&plant).unwrap();
        let c = RowVector2::new(1378.1, 170.3);
        let env = OperatingEnvelope::of_rig(&p).unwrap();
        let law = ReachingLaw::new(&p, &plant, &rf, &c, &ReachingParams::THESIS, &env).unwrap();
        (plant, rf, law)
    }

    #[test]
    fn thesis_parameters_give_the_band_of_d39() {
        let (_, _, law) = law(DesignModel::Euler);
        assert_eq!((law.q, law.epsilon), (100.0, 5.0));
        assert!((law.decay - 0.9).abs() < 1e-15);
        // eps Ts / (1 - Ts q) = 0.005 / 0.9.
        assert!((law.band - 0.005 / 0.9).abs() < 1e-15);
        // (D.35): Ts^2 q eps / (2 (1 - Ts q)) = 5e-4 / 1.8.
        assert!((law.crossing_limit - 5e-4 / 1.8).abs() < 1e-15);
        assert!(law.crosses_every_step(0.99 * law.crossing_limit));
        assert!(!law.crosses_every_step(1.01 * law.crossing_limit));
        // Over the whole envelope the friction uncertainty is far above it.
        assert!(!law.crosses_every_step(law.envelope_uncertainty()));
    }

    #[test]
    fn alpha_is_the_exact_range_of_cbar_j_delta_a_x_e() {
        for model in [DesignModel::Euler, DesignModel::Zoh] {
            let (plant, rf, law) = law(model);
            let c_bar = RegularForm::c_bar(&RowVector2::new(1378.1, 170.3));
            let xe = Vector3::new(1e-3, -0.02, 3.0);
            let b = law.alpha_bounds_at(&xe);
            // alpha(D) = Cbar J (G D H1) J^-1 ze with ze = J x_e, at the extreme D = +-1.
            let ze = rf.j * xe;
            let alpha = |d: f64| (c_bar * rf.j * (plant.G * d * plant.H1) * rf.j_inv * ze)[0];
            let (lo, hi) = (alpha(-1.0).min(alpha(1.0)), alpha(-1.0).max(alpha(1.0)));
            assert!(
                (b.lower - lo).abs() < 1e-12 && (b.upper - hi).abs() < 1e-12,
                "{b:?}"
            );
            assert!(b.mid().abs() < 1e-15 && b.half_width() > 0.0);
            // The envelope bound dominates every state inside it.
            assert!(law.alpha_bounds.upper >= b.upper);
        }
    }

    #[test]
    fn beta_brackets_the_friction_input_for_every_coefficient_in_the_band() {
        let p = EhaParams::THESIS;
        let (plant, _, law) = law(DesignModel::Euler);
        for x in [
            Vector3::new(0.0, 0.05, 10.0),
            Vector3::new(0.0, -0.1, 2.0),
            Vector3::new(0.0, 0.137, -38.0),
        ] {
            let b = law.beta_bounds_at(&x);
            // beta0 is B2 df of the nominal model (eha-control's independent implementation,
            // whose tanh sign is 1 to 1e-15 at these speeds).
            let nominal = NonlinearD::new(p, TS).unwrap().friction_input(&x);
            assert!((b.mid() - plant.B.norm() * nominal).abs() < 1e-9 * (1.0 + nominal.abs()));
            // Every a1, a3 within +-10 % stays inside, and the corners reach the ends.
            let mut seen = (f64::INFINITY, f64::NEG_INFINITY);
            for (s1, s3) in [
                (-1.0, -1.0),
                (-1.0, 1.0),
                (1.0, -1.0),
                (1.0, 1.0),
                (0.3, -0.6),
            ] {
                let mut q = p;
                q.a1 *= 1.0 + 0.1 * s1;
                q.a3 *= 1.0 + 0.1 * s3;
                let beta = law.b2 * NonlinearD::new(q, TS).unwrap().friction_input(&x);
                assert!(
                    beta >= b.lower - 1e-12 && beta <= b.upper + 1e-12,
                    "{beta} {b:?}"
                );
                seen = (seen.0.min(beta), seen.1.max(beta));
            }
            assert!((seen.0 - b.lower).abs() < 1e-9 && (seen.1 - b.upper).abs() < 1e-9);
            assert!(law.beta_bounds.upper >= b.upper && law.beta_bounds.lower <= b.lower);
        }
        // At rest the Coulomb term may point either way.
        let rest = law.beta_bounds_at(&Vector3::zeros());
        assert_eq!(rest.mid(), 0.0);
        assert!(rest.half_width() > 0.0);
    }

    #[test]
    fn residual_beta_bound_covers_every_state_of_the_envelope() {
        let (_, _, law) = law(DesignModel::Zoh);
        let env = law.envelope;
        let bound = law.beta_residual_bound();
        let mut largest: f64 = 0.0;
        for i in -4..=4 {
            for j in -4..=4 {
                let x = Vector3::new(
                    0.0,
                    env.max_speed * f64::from(i) / 4.0,
                    env.max_acceleration * f64::from(j) / 4.0,
                );
                let h = law.beta_bounds_at(&x).half_width();
                assert!(h <= bound * (1.0 + 1e-12), "{x}: {h} > {bound}");
                largest = largest.max(h);
            }
        }
        // Reached at the corner (top speed, top acceleration): the bound is not slack.
        assert!((largest - bound).abs() <= 1e-12 * bound);
        // Far below the bound on beta itself, which leaves df uncompensated.
        assert!(bound < 0.1 * law.beta_bounds.half_width());
    }

    #[test]
    fn rig_envelope_uses_the_pump_speed_limit() {
        let p = EhaParams::THESIS;
        let env = OperatingEnvelope::of_rig(&p).unwrap();
        assert!((env.max_speed - 0.137).abs() < 5e-4);
        assert!((env.max_acceleration - 279.7 * env.max_speed).abs() < 0.1);
    }

    #[test]
    fn bad_reaching_parameters_are_typed_errors() {
        let p = EhaParams::THESIS;
        let plant = PlantModel::new(&p, TS, DesignModel::Zoh).unwrap();
        let rf = RegularForm::of(&plant).unwrap();
        let c = RowVector2::new(1378.1, 170.3);
        let env = OperatingEnvelope::of_rig(&p).unwrap();
        let bad = |params: ReachingParams, env: OperatingEnvelope| {
            ReachingLaw::new(&p, &plant, &rf, &c, &params, &env).unwrap_err()
        };
        let e = bad(
            ReachingParams {
                q: 1000.0,
                epsilon: 5.0,
            },
            env,
        );
        assert!(
            matches!(
                e,
                SlidingError::InvalidArgument {
                    field: "reaching.q",
                    ..
                }
            ),
            "{e}"
        );
        let e = bad(
            ReachingParams {
                q: 100.0,
                epsilon: f64::NAN,
            },
            env,
        );
        assert!(matches!(
            e,
            SlidingError::InvalidArgument {
                field: "reaching.epsilon",
                ..
            }
        ));
        let mut env2 = env;
        env2.max_speed = -1.0;
        let e = bad(ReachingParams::THESIS, env2);
        assert!(matches!(
            e,
            SlidingError::InvalidArgument {
                field: "envelope.max_speed",
                ..
            }
        ));
    }
}
