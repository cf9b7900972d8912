//! Cone complementarity linearisation (El Ghaoui, Oustry, AitRami 1997): LMIs plus the
//! non-convex coupling `X Y = I`, as in (C.15)-(C.17) (`P Q = I`) and (D.18)-(D.19) (`P Y = I`).
//!
//! `X Y = I` is relaxed to `[[X, I], [I, Y]] >= 0` (which implies `Y >= X^-1`, hence
//! `trace(X Y) >= n` with equality iff `X Y = I`), and `trace(X Y)` is driven down by solving a
//! sequence of SDPs with the linearised objective
//!
//! ```text
//!     (X_{k+1}, Y_{k+1}) = argmin trace(X_k Y + Y_k X)   s.t. the LMIs and the coupling,
//! ```
//!
//! starting from any feasible point `(X_0, Y_0)`. Each objective value `t_k` is at most the
//! previous one (the previous point is feasible for the next problem with the same value) and
//! at least `2n`; `t_k -> 2n` means `X Y -> I`. The algorithm stops when a user callback
//! accepts the current point (typically: "is the original BMI, or the closed-loop spectral
//! radius, satisfied with the current gain?"), when `trace(X Y) - n <= tol n`, when the
//! objective stalls, or after `max_iter` linearisations.
//!
//! [`ccl`] starts at the solver's feasible point of the relaxation; [`ccl_from`] at a point
//! the caller gives (e.g. the bounded-real certificate of a stabilising gain, which is what
//! "start CCL from a Ziegler-Nichols gain" means for (C.15)-(C.17)).

use std::time::Duration;

use nalgebra::DMatrix;

use crate::lmi::{
    Expr, LmiError, Objective, Problem, Shape, Solution, SolveStatus, SolverSettings, Sym,
    SymBlocks,
};

/// The two symmetric variables whose product should be the identity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CclPair {
    /// `X` (n x n), e.g. `P` of (C.15)-(C.17) or `Y` of (D.18)-(D.19).
    pub x: Sym,
    /// `Y` (n x n), meant to equal `X^-1` (`Q` in Appendix C, `P` in Appendix D).
    pub y: Sym,
}

/// Settings of [`ccl`].
#[derive(Debug, Clone, PartialEq)]
pub struct CclSettings {
    /// Largest number of linearised solves after the initial feasibility solve.
    pub max_iter: usize,
    /// Stop when `trace(X Y) - n <= tol * n`.
    pub tol: f64,
    /// Stop when the objective falls by less than `stall_tol * |objective|` in one iteration.
    pub stall_tol: f64,
    /// Add `[[X, I], [I, Y]] >= 0` to the base problem. Leave it on unless the base problem
    /// already has it (e.g. as (C.16)); a duplicate is harmless.
    pub add_coupling: bool,
    /// Settings of every SDP solve.
    pub solver: SolverSettings,
}

impl Default for CclSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol: 1e-6,
            stall_tol: 1e-9,
            add_coupling: true,
            solver: SolverSettings::default(),
        }
    }
}

/// One entry of the iteration log.
#[derive(Debug, Clone, PartialEq)]
pub struct CclStep {
    /// 0 for the initial feasibility solve, then 1, 2, ...
    pub iteration: usize,
    /// `trace(X_{k-1} Y_k + Y_{k-1} X_k)`, the linearised objective at its minimiser (`None`
    /// for iteration 0). Non-increasing when the base problem has no objective of its own.
    pub objective: Option<f64>,
    /// `trace(X_k Y_k) - n` (>= 0 up to solver accuracy; 0 iff `X_k Y_k = I`).
    pub trace_gap: f64,
    /// clarabel's status for this solve.
    pub status: SolveStatus,
    /// Interior-point iterations of this solve.
    pub solver_iterations: u32,
    /// Wall time of this solve (assembly, clarabel, the check).
    pub solve_time: Duration,
    /// Whether the callback accepted this point.
    pub accepted: bool,
}

/// Why [`ccl`] stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum CclStop {
    /// The callback accepted the current point.
    Accepted,
    /// `trace(X Y) - n <= tol n` while the callback did not accept.
    TraceGap,
    /// The objective stopped decreasing before the trace gap closed.
    Stalled,
    /// `max_iter` linearised solves without acceptance.
    MaxIterations,
    /// A linearised solve failed (the initial feasibility solve returns the error instead).
    SolverFailed(LmiError),
}

/// The outcome of [`ccl`].
#[derive(Debug, Clone)]
pub struct CclReport<T> {
    /// One entry per solve, the initial feasibility solve first.
    pub steps: Vec<CclStep>,
    /// Why the iteration stopped.
    pub stop: CclStop,
    /// What the callback returned for the point it accepted.
    pub accepted: Option<T>,
    /// The last successful solve (the accepted point when `stop == Accepted`).
    pub last: Solution,
}

impl<T> CclReport<T> {
    /// True when the callback accepted a point or `X Y = I` within `tol`.
    pub fn converged(&self) -> bool {
        matches!(self.stop, CclStop::Accepted | CclStop::TraceGap)
    }
}

/// Runs the cone complementarity linearisation on `base` (the convex LMIs, typically with no
/// objective) for the pair `X Y = I`.
///
/// `accept` sees every solution (including the initial feasible point) and returns
/// `Ok(Some(t))` to stop with `t` (e.g. the gain it extracted and checked), `Ok(None)` to go on,
/// or an error to abort. Errors of the initial feasibility solve are returned as they are:
/// [`LmiError::Infeasible`] there means the convex relaxation, hence the original problem, has
/// no solution.
pub fn ccl<T>(
    base: &Problem,
    pair: CclPair,
    settings: &CclSettings,
    mut accept: impl FnMut(&Solution) -> Result<Option<T>, LmiError>,
) -> Result<CclReport<T>, LmiError> {
    validate(settings)?;
    let n = pair.x.n();
    let mut problem = base.clone();
    if pair.y.n() != n {
        return Err(LmiError::Dimension {
            lmi: "ccl coupling".into(),
            block: "pair (X, Y)".into(),
            expected: Shape::square(n),
            got: Shape::square(pair.y.n()),
        });
    }
    if settings.add_coupling {
        let coupling = SymBlocks::new(2)
            .set(0, 0, pair.x)
            .set(0, 1, Expr::identity(n))
            .set(1, 1, pair.y);
        problem.ge0("ccl coupling [X I; I Y] >= 0", coupling)?;
    }

    let mut solution = problem.solve(&settings.solver)?;
    let mut steps = Vec::new();
    let (mut xk, mut yk) = values(&solution, pair)?;
    let mut previous: Option<f64> = None;
    for iteration in 0..=settings.max_iter {
        let trace_gap = (&xk * &yk).trace() - n as f64;
        let objective = previous.filter(|_| iteration > 0);
        let verdict = accept(&solution)?;
        steps.push(CclStep {
            iteration,
            objective,
            trace_gap,
            status: solution.status,
            solver_iterations: solution.iterations,
            solve_time: solution.total_time,
            accepted: verdict.is_some(),
        });
        if let Some(t) = verdict {
            return Ok(report(steps, CclStop::Accepted, Some(t), solution));
        }
        if trace_gap <= settings.tol * n as f64 {
            return Ok(report(steps, CclStop::TraceGap, None, solution));
        }
        if iteration == settings.max_iter {
            break;
        }
        if let (Some(now), Some(before)) = (
            objective,
            steps.iter().rev().nth(1).and_then(|s| s.objective),
        ) && before - now <= settings.stall_tol * now.abs()
        {
            return Ok(report(steps, CclStop::Stalled, None, solution));
        }

        let mut linearised = problem.clone();
        linearised.add_objective(
            Objective::trace_with(&xk, pair.y) + Objective::trace_with(&yk, pair.x),
        )?;
        match linearised.solve(&settings.solver) {
            Ok(next) => {
                let (x, y) = values(&next, pair)?;
                previous = Some((&xk * &y).trace() + (&yk * &x).trace());
                (xk, yk, solution) = (x, y, next);
            }
            Err(e) => return Ok(report(steps, CclStop::SolverFailed(e), None, solution)),
        }
    }
    Ok(report(steps, CclStop::MaxIterations, None, solution))
}

/// The CCL iteration of [`ccl`] started at a given point `(X0, Y0)` instead of the solver's
/// feasible point: the same linearised objective, stopping tests and log
/// (`base` must already contain the coupling (C.16)). Iteration 0 of the log is the given
/// point (no solve, not offered to `accept`). The given point need not satisfy `base`, so the
/// objective is non-increasing only from iteration 2 on, and the stall test starts there.
pub fn ccl_from<T>(
    base: &Problem,
    pair: CclPair,
    x0: DMatrix<f64>,
    y0: DMatrix<f64>,
    settings: &CclSettings,
    mut accept: impl FnMut(&Solution) -> Result<Option<T>, LmiError>,
) -> Result<Option<CclReport<T>>, LmiError> {
    validate(settings)?;
    for (name, m) in [("X0", &x0), ("Y0", &y0)] {
        if m.shape() != (pair.x.n(), pair.x.n()) || pair.y.n() != pair.x.n() {
            return Err(LmiError::Dimension {
                lmi: "ccl_from start point".into(),
                block: name.into(),
                expected: Shape::square(pair.x.n()),
                got: Shape {
                    rows: m.nrows(),
                    cols: m.ncols(),
                },
            });
        }
    }
    let n = x0.nrows() as f64;
    let (mut xk, mut yk) = (x0, y0);
    let mut steps = vec![CclStep {
        iteration: 0,
        objective: None,
        trace_gap: (&xk * &yk).trace() - n,
        status: SolveStatus::Solved,
        solver_iterations: 0,
        solve_time: Duration::ZERO,
        accepted: false,
    }];
    let mut last: Option<Solution> = None;
    let finish = |steps, stop, accepted, last: Option<Solution>| {
        last.map(|last| CclReport {
            steps,
            stop,
            accepted,
            last,
        })
    };
    for iteration in 1..=settings.max_iter {
        let mut linearised = base.clone();
        linearised.add_objective(
            Objective::trace_with(&xk, pair.y) + Objective::trace_with(&yk, pair.x),
        )?;
        let solution = match linearised.solve(&settings.solver) {
            Ok(s) => s,
            Err(e) if last.is_some() => {
                return Ok(finish(steps, CclStop::SolverFailed(e), None, last));
            }
            Err(e) => return Err(e),
        };
        let (x, y) = (solution.value_sym(pair.x)?, solution.value_sym(pair.y)?);
        let objective = (&xk * &y).trace() + (&yk * &x).trace();
        let trace_gap = (&x * &y).trace() - n;
        let verdict = accept(&solution)?;
        steps.push(CclStep {
            iteration,
            objective: Some(objective),
            trace_gap,
            status: solution.status,
            solver_iterations: solution.iterations,
            solve_time: solution.total_time,
            accepted: verdict.is_some(),
        });
        // t_{k+1} <= t_k needs (X_{k-1}, Y_{k-1}) feasible, which the given point need not be
        // (it certifies another gamma): the stall test starts at iteration 3.
        let before = steps[iteration - 1].objective.filter(|_| iteration >= 3);
        (xk, yk, last) = (x, y, Some(solution));
        if let Some(t) = verdict {
            return Ok(finish(steps, CclStop::Accepted, Some(t), last));
        }
        if trace_gap <= settings.tol * n {
            return Ok(finish(steps, CclStop::TraceGap, None, last));
        }
        if let Some(before) = before
            && before - objective <= settings.stall_tol * objective.abs()
        {
            return Ok(finish(steps, CclStop::Stalled, None, last));
        }
    }
    Ok(finish(steps, CclStop::MaxIterations, None, last))
}

fn values(s: &Solution, pair: CclPair) -> Result<(DMatrix<f64>, DMatrix<f64>), LmiError> {
    Ok((s.value_sym(pair.x)?, s.value_sym(pair.y)?))
}

fn report<T>(
    steps: Vec<CclStep>,
    stop: CclStop,
    accepted: Option<T>,
    last: Solution,
) -> CclReport<T> {
    CclReport {
        steps,
        stop,
        accepted,
        last,
    }
}

fn validate(s: &CclSettings) -> Result<(), LmiError> {
    if !(s.tol.is_finite() && s.tol > 0.0) {
        return Err(LmiError::InvalidSetting {
            field: "CclSettings::tol",
            value: s.tol.to_string(),
            accepted: "a finite positive number",
        });
    }
    if !(s.stall_tol.is_finite() && s.stall_tol >= 0.0) {
        return Err(LmiError::InvalidSetting {
            field: "CclSettings::stall_tol",
            value: s.stall_tol.to_string(),
            accepted: "a finite non-negative number",
        });
    }
    s.solver.validate()
}
