//! Sliding surface with a disc-region (decay-rate) requirement on the sliding dynamics.
//!
//! Theorem 1 does not pin down `C` for the EHA (the uncertainty is matched,
//! docs/thesis-inconsistencies.md §9), so this design asks for performance as well: every
//! eigenvalue of the sliding dynamics (D.17) in the disc `|z - c| < r` (decay rate: `c = 0`,
//! `r = rho`, i.e. `|z1e(k)| ~ rho^k`), robustly for `|D| <= 1`.
//!
//! `A` has its eigenvalues in the disc iff `(A - c I) Y (A - c I)' < r^2 Y` for some `Y > 0`,
//! i.e. `[[-r Y, Y (A - c I)'], [(A - c I) Y, -r Y]] < 0` (the disc LMI region of Chilali and
//! Gahinet 1996, "H-infinity design with pole placement constraints: an LMI approach", IEEE
//! TAC 41(3), eq. for the disc; equivalently `[[rho^2 Y, (A Y)'], [A Y, Y]] >= 0` for `c = 0`,
//! Boyd et al. 1994, Sec. 2.2). With `A = A11 - A12 C` and the change of variable `W = C Y`,
//! `(A - c I) Y = A11 Y - A12 W - c Y` is affine in `(Y, W)`. The uncertainty
//! `Delta(A11 - A12 C) = U2'G D (H1 U2 - H1 U1 C)` enters as `U2'G D (H1 U2 Y - H1 U1 W)`, and
//! Lemma 1 (Xie 1996) with a multiplier `psi` gives the convex condition
//!
//! ```text
//! [ -r Y                        *                     *   ]
//! [ A11 Y - A12 W - c Y          -r Y + psi U2'GG'U2   *   ]  < 0,     C = W Y^-1.
//! [ H1 U2 Y - H1 U1 W           0                     -psi]
//! ```
//!
//! For `c = 0`, `r = 1` this is exactly Theorem 1 (D.18) after the congruence `diag(Y, I, I)`
//! with `P = Y^-1`: the CCL of Remark 4 is not needed. When the uncertainty is exactly matched
//! (`U2'G = 0`, the Euler model) the sliding dynamics carry no uncertainty and the `psi` row
//! is left out.
//!
//! Among the surfaces meeting the region, the design returns the one minimising a bound on
//! the gain. The SDP is posed in scaled coordinates `z1s = S z1`, `S = diag(1/Ts^2, 1/Ts)`
//! (where `C` becomes the per-sample gain `Cs = C S^-1 = [c1 Ts^2, c2 Ts]`, of order 1), with
//! `Y >= I` (free: the LMI is homogeneous in `(Y, W, psi)`) and `[[Y, W'], [W, t]] >= 0`,
//! i.e. `Cs Y Cs' <= t`, hence `|Cs|^2 <= t`; `t` is minimised. An optional `max_gain` adds
//! `t <= max_gain^2`. The gain bound is sufficient, not necessary, so "infeasible with
//! `max_gain`" means "no C with this certificate"; the test uses a request that no C can meet
//! at all (see `impossible_request_is_a_typed_error`).

use eha_control::EhaParams;
use nalgebra::{Matrix2, RowVector2};

use super::error::{SmcError, check_arg};
use super::regular_form::{DesignModel, PlantModel, RegularForm};
use super::surface::{Finish, SolverSummary, SurfaceDesign, SurfaceMethod, SurfaceSettings};
use crate::lmi::{Expr, Problem, SymBlocks};

/// A disc `|z - center| < radius` inside the unit disc, with an optional gain bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscRegion {
    /// Centre of the disc on the real axis of the z-plane (dimensionless).
    pub center: f64,
    /// Radius of the disc; `|center| + radius <= 1` keeps it inside the unit disc.
    pub radius: f64,
    /// Require the per-sample gain `|C diag(Ts^2, Ts)| <= max_gain` ([`per_sample_gain`]).
    pub max_gain: Option<f64>,
}

impl DiscRegion {
    /// The decay-rate region `|z| < rho`.
    pub fn decay_rate(rho: f64) -> Self {
        Self {
            center: 0.0,
            radius: rho,
            max_gain: None,
        }
    }

    fn validate(&self) -> Result<(), SmcError> {
        check_arg(
            "center",
            self.center,
            |c| c.abs() < 1.0,
            "a finite number in (-1, 1)",
        )?;
        check_arg(
            "radius",
            self.radius,
            |r| r >= 0.0 && self.center.abs() + r <= 1.0,
            "a finite number >= 0 with |center| + radius <= 1 (a disc inside the unit circle)",
        )?;
        if let Some(g) = self.max_gain {
            check_arg("max_gain", g, |g| g > 0.0, "a finite number > 0")?;
        }
        Ok(())
    }
}

/// Decay-rate surface: every sliding eigenvalue (for every `|D| <= 1`) inside `|z| < rho`,
/// with the smallest gain bound.
pub fn decay_rate_surface(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    rho: f64,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    disc_region_surface(p, ts, model, &DiscRegion::decay_rate(rho), settings)
}

/// Disc-region surface (module doc).
pub fn disc_region_surface(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    region: &DiscRegion,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    const DESIGN: &str = "disc-region sliding surface";
    region.validate()?;
    let plant = PlantModel::new(p, ts, model)?;
    let rf = RegularForm::of(&plant)?;
    let (c, gain_bound, solver) = solve_disc(&rf, ts, region, settings, DESIGN)?;
    let design = Finish {
        p,
        plant: &plant,
        rf: &rf,
        settings,
    }
    .design(
        SurfaceMethod::DiscRegion {
            center: region.center,
            radius: region.radius,
            max_gain: region.max_gain,
            gain_bound,
        },
        c,
        Some(solver),
        None,
        None,
    )?;
    // The independent check: nominal and sampled-uncertainty eigenvalues inside the disc
    // (to the solver's relative accuracy).
    let worst = worst_distance(&design.regular_form, &c, region.center)?;
    let allowed = region.radius + DISC_TOLERANCE;
    if worst > allowed {
        return Err(SmcError::VerificationFailed {
            design: DESIGN,
            what: "largest |z - center| over the sampled D",
            value: worst,
            required: region.radius,
        });
    }
    Ok(design)
}

/// Accepted excess of a verified eigenvalue over the disc (the solver's accuracy at the
/// boundary, where the minimum-gain surface sits).
pub const DISC_TOLERANCE: f64 = 1e-6;

/// Largest `|z - center|` over the eigenvalues of (D.17) for the sampled `D`.
pub fn worst_distance(rf: &RegularForm, c: &RowVector2<f64>, center: f64) -> Result<f64, SmcError> {
    let mut worst = 0.0_f64;
    for d in super::surface::UNCERTAINTY_SAMPLES {
        let eig = eha_control::model::design::eigenvalues(&rf.sliding_matrix_uncertain(c, d))?;
        for z in eig {
            worst = worst.max((z - nalgebra::Complex::new(center, 0.0)).norm());
        }
    }
    Ok(worst)
}

/// The per-sample gain `|C diag(Ts^2, Ts)|`: `C` acts on (position, velocity) [m, m/s] and
/// `z2` is an acceleration, so `c1 Ts^2` and `c2 Ts` are dimensionless (the thesis's C gives
/// `[1.378 0.170]`). [`DiscRegion::max_gain`] bounds it.
pub fn per_sample_gain(c: &RowVector2<f64>, ts: f64) -> f64 {
    RowVector2::new(c[0] * ts * ts, c[1] * ts).norm()
}

/// Solves the disc LMI in the scaled coordinates `z1s = S z1`, `S = diag(1/Ts^2, 1/Ts)`, where
/// `A11 ~ [[1, 1], [0, 1]]`, `A12 ~ [0; 1]` and `Cs = C S^-1 ~ 1` (in SI units the two
/// entries of `C` differ by a factor 1/Ts and the SDP is badly conditioned). Eigenvalues are
/// invariant; `C = Cs S`.
fn solve_disc(
    rf: &RegularForm,
    ts: f64,
    region: &DiscRegion,
    settings: &SurfaceSettings,
    design: &'static str,
) -> Result<(RowVector2<f64>, f64, SolverSummary), SmcError> {
    let err = || SmcError::lmi(design);
    let s = Matrix2::new(1.0 / (ts * ts), 0.0, 0.0, 1.0 / ts);
    let s_inv = Matrix2::new(ts * ts, 0.0, 0.0, ts);
    let a11 = s * rf.a11 * s_inv;
    let a12 = s * rf.a12;
    let u2_g = s * rf.u2_g;
    let h1_u2 = rf.h1_u2 * s_inv;
    let (c0, r) = (region.center, region.radius);
    let mut prob = Problem::new(design);
    let y = prob.sym("Y", 2);
    let w = prob.mat("W", 1, 2);
    let t = prob.scalar("t");
    let shifted = &a11 * y - &a12 * w - Expr::from(y) * c0;
    let mut lmi = SymBlocks::new(if rf.is_matched() { 2 } else { 3 })
        .set(0, 0, Expr::from(y) * -r)
        .set(1, 0, shifted);
    if rf.is_matched() {
        lmi = lmi.set(1, 1, Expr::from(y) * -r);
    } else {
        let psi = prob.scalar("psi");
        let eg = u2_g * u2_g.transpose();
        lmi = lmi
            .set(1, 1, Expr::from(y) * -r + psi.times(&eg))
            .set(2, 0, &h1_u2 * y - w * rf.h1_u1)
            .set(2, 2, -psi);
        prob.gt0("psi > 0", psi).map_err(err())?;
    }
    prob.lt0("robust disc region (Chilali-Gahinet, Lemma 1)", lmi)
        .map_err(err())?;
    prob.ge0("Y >= I (scale)", Expr::from(y) - Expr::identity(2))
        .map_err(err())?;
    // [[Y, W'], [W, t]] >= 0  <=>  Cs Y Cs' <= t, and Y >= I gives |Cs|^2 <= t.
    let gain = SymBlocks::new(2)
        .set(0, 0, y)
        .set(1, 0, w)
        .set(1, 1, t.expr());
    prob.ge0("Cs Y Cs' <= t", gain).map_err(err())?;
    if let Some(g) = region.max_gain {
        prob.nonneg("t <= max_gain^2", Expr::scalar(g * g) - t)
            .map_err(err())?;
    }
    prob.minimize(t).map_err(err())?;
    let sol = prob.solve(&settings.solver).map_err(err())?;
    let yv = sol.value_sym(y).map_err(err())?;
    let wv = sol.value_mat(w).map_err(err())?;
    let y2 = Matrix2::new(yv[(0, 0)], yv[(0, 1)], yv[(1, 0)], yv[(1, 1)]);
    let y_inv = y2.try_inverse().ok_or(SmcError::VerificationFailed {
        design,
        what: "a singular Y, determinant",
        value: y2.determinant(),
        required: 0.0,
    })?;
    let c_scaled = RowVector2::new(wv[(0, 0)], wv[(0, 1)]) * y_inv;
    let gain_bound = sol.value(t).map_err(err())?.max(0.0).sqrt();
    Ok((c_scaled * s, gain_bound, SolverSummary::from(&sol)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lmi::LmiError;

    const TS: f64 = 1e-3;

    fn settings() -> SurfaceSettings {
        SurfaceSettings::default()
    }

    /// Issue 3: the decay-rate variant returns a C whose sliding eigenvalues meet the radius.
    #[test]
    fn decay_rate_surface_meets_the_requested_radius() {
        for model in [DesignModel::Zoh, DesignModel::Euler] {
            for rho in [0.995, 0.98, 0.95, 0.9, 0.8] {
                let d = decay_rate_surface(&EhaParams::THESIS, TS, model, rho, &settings())
                    .unwrap_or_else(|e| panic!("{model:?} rho {rho}: {e}"));
                // Independent eigenvalues of A11 - A12 C (eha-control's Schur routine) ...
                let eig = d.regular_form.sliding_matrix(&d.c).complex_eigenvalues();
                let radius = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
                assert!(radius <= rho + DISC_TOLERANCE, "{model:?} {rho}: {eig}");
                assert!((radius - d.spectral_radius).abs() < 1e-12);
                // ... and for every sampled uncertainty.
                assert!(d.robust_spectral_radius <= rho + DISC_TOLERANCE);
                // The minimum-gain surface sits on the boundary, not deep inside it.
                assert!(radius > rho - 0.02, "{model:?} {rho}: {radius}");
                // |C diag(Ts^2, Ts)| <= sqrt(t), the bound the SDP minimised.
                let SurfaceMethod::DiscRegion { gain_bound, .. } = d.method else {
                    panic!("{:?}", d.method)
                };
                let g = per_sample_gain(&d.c, TS);
                assert!(g <= gain_bound * (1.0 + 1e-6), "{} {gain_bound}", d.c);
                // Every disc surface passes Theorem 1 (it is (D.18) for c = 0, r = 1).
                assert!(d.theorem1.is_some());
            }
        }
    }

    #[test]
    fn faster_decay_needs_larger_gains() {
        let gains: Vec<f64> = [0.99, 0.95, 0.9]
            .iter()
            .map(|&rho| {
                decay_rate_surface(&EhaParams::THESIS, TS, DesignModel::Zoh, rho, &settings())
                    .unwrap()
                    .c
                    .norm()
            })
            .collect();
        assert!(gains[0] < gains[1] && gains[1] < gains[2], "{gains:?}");
    }

    #[test]
    fn off_centre_disc_is_met() {
        let region = DiscRegion {
            center: 0.5,
            radius: 0.45,
            max_gain: None,
        };
        let d = disc_region_surface(
            &EhaParams::THESIS,
            TS,
            DesignModel::Zoh,
            &region,
            &settings(),
        )
        .unwrap();
        let eig = d.regular_form.sliding_matrix(&d.c).complex_eigenvalues();
        for z in eig.iter() {
            assert!(
                (z - nalgebra::Complex::new(0.5, 0.0)).norm() <= 0.45 + DISC_TOLERANCE,
                "{eig}"
            );
        }
    }

    /// Issue 3: an impossible decay rate is a typed error, never a panic.
    ///
    /// `tr(A11 - A12 C) = tr A11 - C A12` and both eigenvalues inside `|z| < rho` need
    /// `|tr| < 2 rho`. With `Cs = C S^-1`, `C A12 = Cs (S A12)`, so every admissible C has
    /// `|Cs| >= (tr A11 - 2 rho) / |S A12|` (Cauchy-Schwarz): 1 for the Euler model at
    /// rho = 0.5 (`S A12 = [0; 1]`), 0.70 for the ZOH model. Asking for half of it as well is
    /// infeasible for every C, not only for the LMI's sufficient condition.
    #[test]
    fn impossible_request_is_a_typed_error() {
        for model in [DesignModel::Euler, DesignModel::Zoh] {
            let plant = PlantModel::new(&EhaParams::THESIS, TS, model).unwrap();
            let rf = RegularForm::of(&plant).unwrap();
            let rho = 0.5;
            let s_a12 = nalgebra::Vector2::new(rf.a12[0] / (TS * TS), rf.a12[1] / TS);
            let necessary = (rf.a11.trace() - 2.0 * rho) / s_a12.norm();
            // 1 (Euler, S A12 = [0; 1]); 0.70 (ZOH, S A12 = [1.0006; 1.0066]).
            assert!(necessary > 0.7 && necessary < 1.01, "{necessary}");
            let region = DiscRegion {
                center: 0.0,
                radius: rho,
                max_gain: Some(0.5 * necessary),
            };
            let e = disc_region_surface(&EhaParams::THESIS, TS, model, &region, &settings())
                .unwrap_err();
            assert!(
                matches!(
                    &e,
                    SmcError::Lmi {
                        source: LmiError::Infeasible { .. },
                        ..
                    }
                ),
                "{model:?}: {e}"
            );
            // The same radius without the gain bound is fine.
            let ok = decay_rate_surface(&EhaParams::THESIS, TS, model, rho, &settings()).unwrap();
            assert!(per_sample_gain(&ok.c, TS) >= necessary * (1.0 - 1e-9));
        }
        // rho = 0 with the strict inequality: no Y > 0 has A Y A' < 0.
        for model in [DesignModel::Euler, DesignModel::Zoh] {
            let e =
                decay_rate_surface(&EhaParams::THESIS, TS, model, 0.0, &settings()).unwrap_err();
            assert!(
                matches!(
                    &e,
                    SmcError::Lmi {
                        source: LmiError::Infeasible { .. },
                        ..
                    }
                ),
                "{model:?}: {e}"
            );
        }
    }

    #[test]
    fn bad_regions_are_typed_errors() {
        let p = EhaParams::THESIS;
        let s = settings();
        for (rho, field) in [(f64::NAN, "radius"), (-0.1, "radius"), (1.2, "radius")] {
            let e = decay_rate_surface(&p, TS, DesignModel::Zoh, rho, &s).unwrap_err();
            assert!(
                matches!(e, SmcError::InvalidArgument { field: f, .. } if f == field),
                "{e}"
            );
        }
        let region = DiscRegion {
            center: 0.6,
            radius: 0.5,
            max_gain: None,
        };
        let e = disc_region_surface(&p, TS, DesignModel::Zoh, &region, &s).unwrap_err();
        assert!(
            matches!(
                e,
                SmcError::InvalidArgument {
                    field: "radius",
                    ..
                }
            ),
            "{e}"
        );
        let region = DiscRegion {
            max_gain: Some(f64::INFINITY),
            ..DiscRegion::decay_rate(0.9)
        };
        let e = disc_region_surface(&p, TS, DesignModel::Zoh, &region, &s).unwrap_err();
        assert!(
            matches!(
                e,
                SmcError::InvalidArgument {
                    field: "max_gain",
                    ..
                }
            ),
            "{e}"
        );
        let mut bad = p;
        bad.mass = f64::NAN;
        let e = decay_rate_surface(&bad, TS, DesignModel::Zoh, 0.9, &s).unwrap_err();
        assert!(matches!(e, SmcError::Design(_) | SmcError::Param(_)), "{e}");
    }
}
