//! The solve strategy: locate the optimum of (B.5), then (optionally) back off.

use crate::lmi::{Expr, LmiError, Objective, Problem, Solution, SolverSettings};

use super::error::SynthError;
use super::lmis::H2Variables;
use super::{H2Settings, SolverRecord};

/// Name of the back-off constraint.
pub const BACK_OFF: &str = "back-off: trace(W) <= (1 + delta) mu*";

/// With a back-off delta the optimum is located with tolerance `max(tol, f delta)`, trying the
/// factors f in turn while the solver stops short (`InsufficientProgress`, `MaxIterations`...):
/// the singular problem's duality gap can stall near 1e-5 (HPCS at 3 ms, EHA Appendix D).
/// `f = 1e-2` (1e-4 for the default delta) puts the located value within a hundredth of the
/// back-off; a coarser one only loosens the final bound (`<= (1 + delta) mu^`, `mu^ >= mu*`
/// up to the tolerance), which stays verified.
const LOCATE_TOL_FACTORS: [f64; 2] = [1e-2, 1e-1];

/// The point the controller is reconstructed from.
pub struct Solved {
    /// Its `objective` is `trace(W)` at that point (also after a back-off).
    pub solution: Solution,
    /// `trace(W)` at the located optimum.
    pub optimum: f64,
    /// With a back-off: the solve that located the optimum.
    pub optimum_record: Option<SolverRecord>,
    /// With a back-off: the tolerance that located it, after the attempts that stopped short.
    pub locate_attempts: Vec<LocateAttempt>,
}

/// One attempt to locate the optimum: its tolerance and, if it stopped short, why.
#[derive(Debug, Clone, PartialEq)]
pub struct LocateAttempt {
    /// clarabel's tolerance for this attempt (`max(tol, f delta)`, finer attempts first).
    pub tol: f64,
    /// `None` for the attempt that succeeded.
    pub failure: Option<LmiError>,
}

/// Minimises (B.5) on `problem`; with `settings.back_off = Some(delta)` solves the centred
/// problem `centred` (see [`lmis::build`](super::lmis::build)) with `trace(W) <= (1 + delta)
/// mu*`, maximising its margin, and returns that point instead.
///
/// Why the margin and not a bare feasibility problem: the feasible set is unbounded (X, Y,
/// S... can grow along directions that keep the LMIs), so an interior-point solver without
/// an objective wanders along them and where it stops depends on rounding, i.e. on the BLAS
/// kernels of the machine. Maximising `t` has a bounded optimum (`t <= 1`) and gives a point
/// whose every block is at least `t` inside its cone.
pub fn solve(
    problem: &Problem,
    centred: (&Problem, &H2Variables),
    settings: &H2Settings,
) -> Result<Solved, SynthError> {
    let Some(delta) = settings.back_off else {
        let solution = problem.solve(&settings.solver)?;
        return Ok(Solved {
            optimum: solution.objective,
            solution,
            optimum_record: None,
            locate_attempts: Vec::new(),
        });
    };
    let (optimum_solution, locate_attempts) = locate(problem, &settings.solver, delta)?;
    let optimum = optimum_solution.objective;
    let (centred, vars) = centred;
    let trace_w = vars.w.expr().trace();
    let mut relaxed = centred.clone();
    relaxed.nonneg(
        BACK_OFF,
        Expr::scalar((1.0 + delta) * optimum) - trace_w.clone(),
    )?;
    let t = vars.margin.ok_or(SynthError::InvalidArgument {
        field: "centred problem",
        value: "without a margin variable".into(),
        accepted: "the problem of lmis::build(.., centred = true)",
    })?;
    relaxed.maximize(Objective::scalar(t))?;
    let mut solution = relaxed.solve(&settings.solver)?;
    solution.objective = solution.eval(&trace_w)?[(0, 0)];
    Ok(Solved {
        solution,
        optimum,
        optimum_record: Some(SolverRecord::from(&optimum_solution)),
        locate_attempts,
    })
}

/// The minimisation at the finest tolerance still well within `delta` that the solver
/// reaches, coarsened while it stops short.
fn locate(
    problem: &Problem,
    solver: &SolverSettings,
    delta: f64,
) -> Result<(Solution, Vec<LocateAttempt>), SynthError> {
    let mut attempts = Vec::new();
    for factor in LOCATE_TOL_FACTORS {
        let tol = solver.tol.max(factor * delta);
        let settings = SolverSettings {
            tol,
            ..solver.clone()
        };
        match problem.solve(&settings) {
            Ok(s) => {
                attempts.push(LocateAttempt { tol, failure: None });
                return Ok((s, attempts));
            }
            Err(e @ LmiError::Inaccurate { .. }) => attempts.push(LocateAttempt {
                tol,
                failure: Some(e),
            }),
            Err(e) => return Err(e.into()),
        }
    }
    let last = attempts.pop().and_then(|a| a.failure);
    Err(last.map_or_else(
        || SynthError::InvalidArgument {
            field: "back_off",
            value: delta.to_string(),
            accepted: "a finite relative back-off in (0, 1)",
        },
        SynthError::from,
    ))
}
