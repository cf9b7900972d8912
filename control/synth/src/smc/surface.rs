//! The result of a sliding-surface design and its independent verification.

use std::time::Duration;

use eha_control::EhaParams;
use eha_control::model::design::eigenvalues;
use nalgebra::{Complex, Matrix2, RowVector2, RowVector3};

use super::error::SmcError;
use super::reaching::{OperatingEnvelope, ReachingLaw, ReachingParams};
use super::regular_form::{DesignModel, PlantModel, RegularForm};
use super::theorem1::{Theorem1Certificate, theorem1_certificate};
use crate::ccl::{CclSettings, CclStep, CclStop};
use crate::lmi::{Solution, SolveStatus, SolverSettings};

/// Values of the uncertainty `D` at which the sliding dynamics are checked (|D| <= 1).
pub const UNCERTAINTY_SAMPLES: [f64; 9] = [-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0];

/// How the surface was obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum SurfaceMethod {
    /// Supplied by the caller (e.g. the thesis's `C = [1378.1 170.3]`).
    Given,
    /// Theorem 1, (D.18)-(D.19), by cone complementarity linearisation; `radius < 1`: with the
    /// decay rate, every sliding eigenvalue inside `|z| < radius` (D.18 rho); `max_gain`: the
    /// per-sample gain `|C diag(Ts^2, Ts)|` bounded.
    Theorem1 {
        /// Decay radius of (D.18 rho), `0 < radius <= 1` (1: plain Schur stability).
        radius: f64,
        /// Bound on the per-sample gain `|C diag(Ts^2, Ts)|` (dimensionless), if asked.
        max_gain: Option<f64>,
    },
    /// Robust disc region `|z - center| < radius` for the sliding eigenvalues (convex after
    /// `W = C Y`); `max_gain` is the bound asked on `|C|`, `gain_bound` the one achieved.
    DiscRegion {
        /// Centre of the disc on the real axis of the z-plane.
        center: f64,
        /// Radius of the disc (`|center| + radius <= 1`).
        radius: f64,
        /// Bound asked on the per-sample gain `|C diag(Ts^2, Ts)|`, if any.
        max_gain: Option<f64>,
        /// The bound on `|C|` certified by the SDP (the minimised objective).
        gain_bound: f64,
    },
    /// LQR of the regular-form subsystem `z1(k+1) = A11 z1 + A12 z2`, `z2` as its input.
    Lqr {
        /// Weight on `z1` (position, velocity in regular-form coordinates), see
        /// [`LqrWeights`](super::lqr::LqrWeights).
        q: Matrix2<f64>,
        /// Weight on `z2` (~ acceleration).
        r: f64,
    },
}

impl SurfaceMethod {
    /// Short name for gains files.
    pub fn name(&self) -> &'static str {
        match self {
            SurfaceMethod::Given => "given",
            SurfaceMethod::Theorem1 { .. } => "theorem1-ccl",
            SurfaceMethod::DiscRegion { .. } => "disc-region",
            SurfaceMethod::Lqr { .. } => "lqr",
        }
    }
}

/// Solver statistics of one SDP (from the LMI layer's [`Solution`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSummary {
    /// clarabel's termination status (`Solved`, or a stop accepted after the check).
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// clarabel's primal residual.
    pub r_prim: f64,
    /// clarabel's dual residual.
    pub r_dual: f64,
    /// Objective at the returned point (0 for a feasibility problem).
    pub objective: f64,
    /// clarabel's own solve time.
    pub solver_time: Duration,
    /// Assembly, set-up, solve and verification.
    pub total_time: Duration,
    /// Largest relative violation of the independent eigenvalue check (negative: slack).
    pub worst_violation: f64,
}

impl From<&Solution> for SolverSummary {
    fn from(s: &Solution) -> Self {
        Self {
            status: s.status,
            iterations: s.iterations,
            r_prim: s.r_prim,
            r_dual: s.r_dual,
            objective: s.objective,
            solver_time: s.solver_time,
            total_time: s.total_time,
            worst_violation: s.worst_violation,
        }
    }
}

/// The iteration log of a CCL run.
#[derive(Debug, Clone, PartialEq)]
pub struct CclLog {
    /// One entry per solve: the initial point, then each step `min trace(P_k Y + Y_k P)`.
    pub steps: Vec<CclStep>,
    /// Why the CCL stopped (`Accepted`: a C passed the Theorem 1 certificate).
    pub stop: CclStop,
    /// `trace(P Y) - n` at the CCL's last point (its P, Y satisfy (D.19) only this well; the
    /// certificate's do exactly).
    pub trace_gap: f64,
    /// Largest eigenvalue of the (D.18) matrix at the CCL's last point (< 0).
    pub d18_max_eigenvalue: f64,
}

/// Settings shared by the designs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfaceSettings {
    /// Settings of every SDP solve (design, CCL steps, Theorem 1 certificate).
    pub solver: SolverSettings,
    /// Iteration limit and stopping rules of the CCL for Theorem 1.
    pub ccl: CclSettings,
    /// Parameters of the reaching law (D.26) built on the surface.
    pub reaching: ReachingParams,
    /// The states the reaching-law bounds are taken over; `None`: [`OperatingEnvelope::of_rig`].
    pub envelope: Option<OperatingEnvelope>,
}

/// A verified sliding surface `S = C z1e + z2e` (D.16) with its reaching law.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceDesign {
    /// `"zoh"` or `"euler"` via [`DesignModel::as_str`].
    pub model: DesignModel,
    /// Sampling period `Ts` of the design model [s].
    pub ts: f64,
    /// How `C` was obtained, with the design's parameters.
    pub method: SurfaceMethod,
    /// `C` of (D.16) (regular-form coordinates).
    pub c: RowVector2<f64>,
    /// `Cbar = [C 1]`.
    pub c_bar: RowVector3<f64>,
    /// The surface in the original coordinates, `S = (Cbar J) x_e`.
    pub surface_x: RowVector3<f64>,
    /// `J`, `Abar` and the blocks of (D.14).
    pub regular_form: RegularForm,
    /// Eigenvalues of `A11 - A12 C`, computed independently (real Schur form).
    pub sliding_eigenvalues: [Complex<f64>; 2],
    /// Largest modulus of `sliding_eigenvalues` (nominal plant, D = 0; < 1: Schur stable).
    pub spectral_radius: f64,
    /// Largest spectral radius of (D.17) over [`UNCERTAINTY_SAMPLES`].
    pub robust_spectral_radius: f64,
    /// The SDP that produced `C` (disc region; the last CCL step for Theorem 1).
    pub solver: Option<SolverSummary>,
    /// The CCL iterations (Theorem 1 designs only).
    pub ccl_log: Option<CclLog>,
    /// A point `(P = Y^-1, Y, psi, C)` satisfying (D.18)-(D.19) exactly, when one exists.
    pub theorem1: Option<Theorem1Certificate>,
    /// The reaching law (D.26) for this surface, with its gains bounded over the envelope.
    pub reaching: ReachingLaw,
}

/// The common tail of every design: verify the sliding dynamics, look for a Theorem 1
/// certificate, build the reaching law.
pub(crate) struct Finish<'a> {
    pub p: &'a EhaParams,
    pub plant: &'a PlantModel,
    pub rf: &'a RegularForm,
    pub settings: &'a SurfaceSettings,
}

impl Finish<'_> {
    pub(crate) fn design(
        &self,
        method: SurfaceMethod,
        c: RowVector2<f64>,
        solver: Option<SolverSummary>,
        ccl_log: Option<CclLog>,
        theorem1: Option<Theorem1Certificate>,
    ) -> Result<SurfaceDesign, SmcError> {
        let rf = self.rf;
        let sliding = sliding_eigenvalues(rf, &c)?;
        let spectral_radius = sliding.iter().map(|z| z.norm()).fold(0.0, f64::max);
        let mut robust = spectral_radius;
        for d in UNCERTAINTY_SAMPLES {
            let eig = eigenvalues(&rf.sliding_matrix_uncertain(&c, d))?;
            robust = eig.iter().map(|z| z.norm()).fold(robust, f64::max);
        }
        let theorem1 = match theorem1 {
            Some(t) => Some(t),
            None if spectral_radius < 1.0 => {
                theorem1_certificate(rf, &c, &self.settings.solver).ok()
            }
            None => None,
        };
        let envelope = match self.settings.envelope {
            Some(e) => e,
            None => OperatingEnvelope::of_rig(self.p)?,
        };
        let reaching = ReachingLaw::new(
            self.p,
            self.plant,
            rf,
            &c,
            &self.settings.reaching,
            &envelope,
        )?;
        Ok(SurfaceDesign {
            model: self.plant.model,
            ts: self.plant.ts,
            method,
            c,
            c_bar: RegularForm::c_bar(&c),
            surface_x: rf.surface_in_x(&c),
            regular_form: *rf,
            sliding_eigenvalues: sliding,
            spectral_radius,
            robust_spectral_radius: robust,
            solver,
            ccl_log,
            theorem1,
            reaching,
        })
    }
}

/// Eigenvalues of `A11 - A12 C` (D.17), by eha-control's real Schur routine.
pub fn sliding_eigenvalues(
    rf: &RegularForm,
    c: &RowVector2<f64>,
) -> Result<[Complex<f64>; 2], SmcError> {
    let eig = eigenvalues(&rf.sliding_matrix(c))?;
    let mut out = [eig[0], eig[1]];
    // Largest modulus first, for stable reporting.
    out.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
    Ok(out)
}

/// The design of a surface supplied by the caller (e.g. the thesis's C): verified like the
/// others, with a Theorem 1 certificate when one exists.
pub fn given_surface(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    c: RowVector2<f64>,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    super::error::check_arg("c[0]", c[0], |_| true, "a finite number")?;
    super::error::check_arg("c[1]", c[1], |_| true, "a finite number")?;
    let plant = PlantModel::new(p, ts, model)?;
    let rf = RegularForm::of(&plant)?;
    Finish {
        p,
        plant: &plant,
        rf: &rf,
        settings,
    }
    .design(SurfaceMethod::Given, c, None, None, None)
}
