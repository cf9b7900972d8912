//! Discrete-time H2-optimal model-reference output feedback (thesis Appendix B).
//!
//! The generalised plant (B.2) holds the plant and a reference model; its performance output
//! e1 and its measurement e2 are both the tracking error `yr - y`. The full-order controller
//! (B.3) minimising the H2 norm from w to e1 comes from the LMIs (B.5)-(B.8) — the discrete
//! H2 output-feedback conditions of de Oliveira, Geromel & Bernussou (2002) — corrected as
//! docs/thesis-inconsistencies.md §13 says (derivation in [`lmis`]), and is reconstructed with U, V
//! from an SVD of `S - Y X = V U` ([`reconstruct`]).
//!
//! [`h2_model_reference`]:
//! 1. checks that (B.8) can hold and computes the controller-independent lower bound
//!    ([`h2_lower_bound`]; `|Cg1 Bg1d|` for the HPCS);
//! 2. scales the plant by powers of 2 ([`PlantScaling`]) and checks by the PBH test that it
//!    is stabilisable and detectable (a typed error otherwise, before any solve);
//! 3. minimises `trace(W)` (B.5) and, by default, backs off by 1 % and re-solves for a
//!    well-centred point ([`H2Settings::back_off`]); optionally with a decay rate
//!    ([`H2Settings::decay_rate`]);
//! 4. reconstructs and unscales the controller and verifies it independently on the
//!    *unscaled* plant with eha-control: closed-loop spectral radius < 1 (and inside the
//!    requested pole radius), H2 norm from the controllability Gramian,
//!    `lower_bound <= h2_verified <= h2_bound (1 + tol)`. Any failure is a [`SynthError`].
//!
//! With all D = 0 the problem is singular (no control penalty, noise-free measurement): the
//! optimum inverts the plant, cancelling its stable poles and zeros and its integrator, and
//! the exact optimum sits on the boundary where `S - Y X` is singular. Solved for the optimum
//! itself, clarabel stops at `AlmostSolved` with `cond(S - Y X)` about 1e11; such a point is
//! accepted only when the LMI layer's eigenvalue check and step 4 pass, and the status is
//! recorded ([`H2Design::solver`]). The default back-off gives `Solved` points with
//! `cond(S - Y X)` of 1e5..1e7 and a verified H2 norm within 1e-4 of the optimum's.
//!
//! [`eha`] builds the same problem for the EHA (ZOH model plus a first-order reference model
//! matched to the pump's speed, optional control weight).

pub mod eha;
mod error;
pub mod lmis;
pub mod reconstruct;
pub mod scaling;
mod solve;
mod structure;
#[cfg(test)]
mod tests;
mod verify;

use std::time::{Duration, Instant};

use eha_control::analysis::{GeneralisedPlant, OutputFeedbackController};
use nalgebra::DMatrix;

pub use eha::{DEFAULT_CONTROL_WEIGHT, EhaDesignModel, EhaH2Plant, eha_generalised_zoh};
pub use error::SynthError;
pub use scaling::PlantScaling;
pub use solve::{BACK_OFF, LocateAttempt};
pub use structure::h2_lower_bound;

use crate::lmi::{Solution, SolveStatus, SolverSettings};

/// Settings of [`h2_model_reference`].
#[derive(Debug, Clone, PartialEq)]
pub struct H2Settings {
    /// The LMI solve. `accept_almost_solved` and `accept_unconverged` are honoured as given
    /// (default: both true, because the singular problem often ends there and where exactly
    /// depends on the CPU's BLAS kernels; the eigenvalue check and the independent
    /// verification decide, and the status is recorded).
    pub solver: SolverSettings,
    /// Scale the plant before solving ([`PlantScaling::balance`]); off only for diagnosis.
    pub balance: bool,
    /// Optional decay-rate requirement sigma (1/s): every closed-loop pole inside
    /// `|z| < exp(-sigma Ts)` (see [`lmis::build`]). `None` is (B.7) as printed, whose optimum
    /// with all D = 0 leaves a closed-loop pole next to `z = 1` that w does not excite (see the
    /// tests); poles the controller cannot move (the reference model's `exp(-Ts)` for the HPCS)
    /// bound the feasible sigma.
    pub decay_rate: Option<f64>,
    /// Back-off delta (relative; default 0.01): after the optimum `mu*` of (B.5) is located,
    /// the LMIs are solved again as a feasibility problem with `trace(W) <= (1 + delta) mu*`,
    /// whose interior-point solution lies well inside the feasible set. The H2 bound grows by
    /// at most `sqrt(1 + delta)`; in exchange the point is away from the singular boundary:
    /// `S - Y X` is far better conditioned (1e4..1e7 instead of 1e11) and the solves end
    /// `Solved` instead of `AlmostSolved`. `None` returns the optimal point itself.
    pub back_off: Option<f64>,
    /// Relative slack of the check `h2_verified <= h2_bound (1 + bound_tolerance)`, for the
    /// solver's residuals and the strictness margins.
    pub bound_tolerance: f64,
    /// Bound kappa on the certificate in the scaled coordinates, `(B.6), (B.7) <= kappa I`
    /// (see [`lmis::build`]); `None` leaves the variables free (the printed problem).
    pub certificate_bound: Option<f64>,
    /// When the design with these settings fails (solver stop, check, reconstruction or
    /// verification), try the other strategies of [`strategies`] before giving up; the
    /// failures are kept in [`H2Design::retries`].
    pub retry: bool,
}

/// Default [`H2Settings::certificate_bound`].
pub const CERTIFICATE_BOUND: f64 = 1e3;

/// One way to solve the problem: certificate bound and back-off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strategy {
    /// `kappa` of `(B.6), (B.7) <= kappa I` in scaled units, or `None` for no bound
    /// (see [`H2Settings::certificate_bound`]).
    pub certificate_bound: Option<f64>,
    /// Relative back-off `delta` from the optimum `mu*` of (B.5), or `None` for the optimal
    /// point itself (see [`H2Settings::back_off`]).
    pub back_off: Option<f64>,
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.certificate_bound {
            Some(k) => write!(f, "certificate bound {k:e}")?,
            None => write!(f, "no certificate bound")?,
        }
        match self.back_off {
            Some(d) => write!(f, ", back-off {d}"),
            None => write!(f, ", the optimum itself"),
        }
    }
}

/// A strategy that failed before the one that gave the design, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Retry {
    /// The strategy that was tried.
    pub strategy: Strategy,
    /// Its failure, formatted (a [`SynthError`]).
    pub error: String,
}

/// The strategies [`h2_model_reference`] tries, in order: the settings' own; then (with
/// `retry`) the optimum itself instead of the back-off (for problems whose optimum is
/// interior, the back-off's margin is thin), then a certificate bound ten times larger
/// (in case the bound was active), with and without the back-off.
pub fn strategies(settings: &H2Settings) -> Vec<Strategy> {
    let own = Strategy {
        certificate_bound: settings.certificate_bound,
        back_off: settings.back_off,
    };
    let mut list = vec![own];
    if settings.retry {
        let wider = settings.certificate_bound.map(|k| 10.0 * k);
        for s in [
            Strategy {
                back_off: None,
                ..own
            },
            Strategy {
                certificate_bound: wider,
                ..own
            },
            Strategy {
                certificate_bound: wider,
                back_off: None,
            },
        ] {
            if !list.contains(&s) {
                list.push(s);
            }
        }
    }
    list
}

impl Default for H2Settings {
    fn default() -> Self {
        Self {
            solver: SolverSettings {
                accept_almost_solved: true,
                accept_unconverged: true,
                ..SolverSettings::default()
            },
            balance: true,
            decay_rate: None,
            back_off: Some(0.01),
            bound_tolerance: 1e-6,
            certificate_bound: Some(CERTIFICATE_BOUND),
            retry: true,
        }
    }
}

impl H2Settings {
    /// Checks every field; the error names the field, its value and what is accepted.
    pub fn validate(&self) -> Result<(), SynthError> {
        self.solver.validate()?;
        if !(self.bound_tolerance.is_finite() && (0.0..1.0).contains(&self.bound_tolerance)) {
            return Err(SynthError::InvalidArgument {
                field: "bound_tolerance",
                value: self.bound_tolerance.to_string(),
                accepted: "a finite number in [0, 1)",
            });
        }
        if let Some(delta) = self.back_off
            && !(delta.is_finite() && delta > 0.0 && delta < 1.0)
        {
            return Err(SynthError::InvalidArgument {
                field: "back_off",
                value: delta.to_string(),
                accepted: "a finite relative back-off in (0, 1), or None",
            });
        }
        if let Some(kappa) = self.certificate_bound
            && !(kappa.is_finite() && kappa > 1.0)
        {
            return Err(SynthError::InvalidArgument {
                field: "certificate_bound",
                value: kappa.to_string(),
                accepted: "a finite bound > 1 (the scaled data is of order one), or None",
            });
        }
        if let Some(sigma) = self.decay_rate
            && !(sigma.is_finite() && sigma >= 0.0)
        {
            return Err(SynthError::InvalidArgument {
                field: "decay_rate",
                value: sigma.to_string(),
                accepted: "a finite decay rate >= 0 1/s, or None",
            });
        }
        Ok(())
    }

    /// The pole radius `exp(-sigma ts)` that `decay_rate` asks for at `ts` (1 without one).
    pub fn pole_radius(&self, ts: f64) -> f64 {
        self.decay_rate.map_or(1.0, |sigma| (-sigma * ts).exp())
    }
}

/// What the solver reported for the LMI problem.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverRecord {
    /// `Solved` or (accepted after verification) `AlmostSolved`.
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// clarabel's primal residual.
    pub r_prim: f64,
    /// clarabel's dual residual.
    pub r_dual: f64,
    /// `trace(W)` of the scaled problem.
    pub objective: f64,
    /// Largest constraint violation over its scale at the returned point (negative: slack).
    pub worst_violation: f64,
    /// clarabel's own solve time.
    pub solver_time: Duration,
    /// Assembly, solve and the layer's eigenvalue check.
    pub total_time: Duration,
}

impl From<&Solution> for SolverRecord {
    fn from(s: &Solution) -> Self {
        Self {
            status: s.status,
            iterations: s.iterations,
            r_prim: s.r_prim,
            r_dual: s.r_dual,
            objective: s.objective,
            worst_violation: s.worst_violation,
            solver_time: s.solver_time,
            total_time: s.total_time,
        }
    }
}

/// A verified H2 model-reference controller (B.3): `xk+ = Ak xk + Bk e2`, `u = Ck xk + Dk e2`.
#[derive(Debug, Clone, PartialEq)]
pub struct H2Design {
    /// `Ak` (n x n): controller state transition, unscaled.
    pub ak: DMatrix<f64>,
    /// `Bk` (n x ny): measurement `e2` into the controller state, unscaled.
    pub bk: DMatrix<f64>,
    /// `Ck` (nu x n): controller state to the control `u`, unscaled.
    pub ck: DMatrix<f64>,
    /// `Dk` (nu x ny): direct feedthrough from `e2` to `u` (`R` of (B.8)), unscaled.
    pub dk: DMatrix<f64>,
    /// `sqrt(trace W)` of (B.5) at the point the controller comes from, in the plant's units:
    /// the LMI's bound on the closed-loop H2 norm.
    pub h2_bound: f64,
    /// `sqrt(mu*)`, the optimum of (B.5) as located (equal to `h2_bound` without back-off;
    /// with it, `h2_bound <= sqrt(1 + delta) h2_optimum`).
    pub h2_optimum: f64,
    /// Closed-loop H2 norm from w to e1 computed by eha-control (controllability Gramian).
    pub h2_verified: f64,
    /// The controller-independent lower bound ([`h2_lower_bound`]).
    pub lower_bound: f64,
    /// Closed-loop spectral radius (eha-control).
    pub spectral_radius: f64,
    /// The pole radius imposed (`exp(-decay_rate ts)`, 1 for none).
    pub pole_radius: f64,
    /// Sampling period (s).
    pub ts: f64,
    /// The solve whose point gives the controller (the back-off solve, if any).
    pub solver: SolverRecord,
    /// With a back-off: the solve that located the optimum.
    pub optimum_solver: Option<SolverRecord>,
    /// With a back-off: the tolerances tried to locate the optimum (the last one succeeded;
    /// the ones before stopped short, e.g. `InsufficientProgress`).
    pub locate_attempts: Vec<LocateAttempt>,
    /// Condition number of `S - Y X = V U`.
    pub coupling_condition: f64,
    /// The scaling the LMIs were solved under.
    pub scaling: PlantScaling,
    /// The strategy that gave this design.
    pub strategy: Strategy,
    /// The strategies that failed before it (empty when the settings' own succeeded).
    pub retries: Vec<Retry>,
    /// Wall time of the whole design (checks, scaling, solve, reconstruction, verification).
    pub design_time: Duration,
}

impl H2Design {
    /// The controller, for [`closed_loop`](eha_control::analysis::closed_loop) and [`simulate`](eha_control::analysis::simulate).
    pub fn controller(&self) -> Result<OutputFeedbackController, SynthError> {
        Ok(OutputFeedbackController::new(
            self.ak.clone(),
            self.bk.clone(),
            self.ck.clone(),
            self.dk.clone(),
        )?)
    }
}

/// The H2-optimal full-order output-feedback controller of `plant` by (B.5)-(B.8), verified
/// independently (see the module documentation). With `settings.retry` the other
/// [`strategies`] are tried when the first fails; if all fail, the first one's error is
/// returned (the settings as given).
pub fn h2_model_reference(
    plant: &GeneralisedPlant,
    settings: &H2Settings,
) -> Result<H2Design, SynthError> {
    let start = Instant::now();
    settings.validate()?;
    let with_b8 = structure::check_feedthrough(plant)?;
    let lower_bound = h2_lower_bound(plant);
    let scaling = if settings.balance {
        PlantScaling::balance(plant)
    } else {
        PlantScaling::identity(plant)
    };
    let scaled = scaling.apply(plant)?;
    structure::check_stabilisable_detectable(&scaled)?;
    let problem = Prepared {
        plant,
        scaled: &scaled,
        scaling: &scaling,
        with_b8,
        lower_bound,
    };
    let mut retries = Vec::new();
    let mut first_error = None;
    for strategy in strategies(settings) {
        match problem.design(settings, strategy) {
            Ok(mut d) => {
                d.retries = retries;
                d.design_time = start.elapsed();
                return Ok(d);
            }
            // Bad input stays bad whatever the strategy.
            Err(e @ SynthError::InvalidArgument { .. }) => return Err(e),
            Err(e) => {
                retries.push(Retry {
                    strategy,
                    error: e.to_string(),
                });
                first_error.get_or_insert(e);
            }
        }
    }
    Err(first_error.expect("strategies() holds the settings' own strategy"))
}

/// The plant, scaled and checked, ready for any strategy.
struct Prepared<'a> {
    plant: &'a GeneralisedPlant,
    scaled: &'a GeneralisedPlant,
    scaling: &'a PlantScaling,
    with_b8: bool,
    lower_bound: f64,
}

impl Prepared<'_> {
    fn design(&self, settings: &H2Settings, strategy: Strategy) -> Result<H2Design, SynthError> {
        let settings = H2Settings {
            back_off: strategy.back_off,
            certificate_bound: strategy.certificate_bound,
            ..settings.clone()
        };
        let (scaled, scaling) = (self.scaled, self.scaling);
        let radius = settings.pole_radius(self.plant.ts());
        let kappa = settings.certificate_bound;
        let (problem, plain_vars) = lmis::build(scaled, self.with_b8, radius, kappa, false)?;
        let (centred, centred_vars) = lmis::build(scaled, self.with_b8, radius, kappa, true)?;
        let solved = solve::solve(&problem, (&centred, &centred_vars), &settings)?;
        let vars = if settings.back_off.is_some() {
            centred_vars
        } else {
            plain_vars
        };
        let record = SolverRecord::from(&solved.solution);
        let k = reconstruct::controller(scaled, &vars, &solved.solution)?;
        let (ak, bk, ck, dk) = scaling.unscale_controller(k.ak, k.bk, k.ck, k.dk);
        let to_norm = |trace: f64| trace.max(0.0).sqrt() * scaling.h2_factor();
        let h2_bound = to_norm(solved.solution.objective);

        let controller = OutputFeedbackController::new(ak, bk, ck, dk)?;
        let verified = verify::verify(
            self.plant,
            &controller,
            &verify::Claims {
                h2_bound,
                lower_bound: self.lower_bound,
                pole_radius: radius,
                bound_tolerance: settings.bound_tolerance,
                status: record.status,
            },
        )?;
        Ok(H2Design {
            ak: controller.ak().clone(),
            bk: controller.bk().clone(),
            ck: controller.ck().clone(),
            dk: controller.dk().clone(),
            h2_bound,
            h2_optimum: to_norm(solved.optimum),
            h2_verified: verified.h2_norm,
            lower_bound: self.lower_bound,
            spectral_radius: verified.spectral_radius,
            pole_radius: radius,
            ts: self.plant.ts(),
            solver: record,
            optimum_solver: solved.optimum_record,
            locate_attempts: solved.locate_attempts,
            coupling_condition: k.coupling_condition,
            scaling: scaling.clone(),
            strategy,
            retries: Vec::new(),
            design_time: Default::default(),
        })
    }
}
