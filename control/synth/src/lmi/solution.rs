//! What a solve returns: variable values, solver statistics, and the independent check of
//! every constraint at the returned point.

use std::time::Duration;

use nalgebra::DMatrix;

use super::error::LmiError;
use super::expr::Expr;
use super::problem::ConstraintKind;
use super::var::{Mat, Scalar, Sym, VarTable};

/// clarabel's termination status (mirrored so that callers need not depend on clarabel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SolveStatus {
    /// The solver has not run (the initial status).
    Unsolved,
    /// Converged to full accuracy (`tol` of [`SolverSettings`](super::SolverSettings)).
    Solved,
    /// A primal infeasibility certificate was found: no point satisfies the constraints.
    PrimalInfeasible,
    /// A dual infeasibility certificate was found: the objective is unbounded below.
    DualInfeasible,
    /// Converged to clarabel's reduced accuracy only.
    AlmostSolved,
    /// A primal infeasibility certificate at reduced accuracy.
    AlmostPrimalInfeasible,
    /// A dual infeasibility certificate at reduced accuracy.
    AlmostDualInfeasible,
    /// The iteration limit (`max_iter`) was reached.
    MaxIterations,
    /// The wall-clock limit (`time_limit`) was reached.
    MaxTime,
    /// The solver stopped on a numerical failure (e.g. of its KKT factorisation).
    NumericalError,
    /// The iterates stopped improving (typical of nearly singular problems).
    InsufficientProgress,
    /// A user callback stopped the solver.
    CallbackTerminated,
}

impl From<clarabel::solver::SolverStatus> for SolveStatus {
    fn from(s: clarabel::solver::SolverStatus) -> Self {
        use clarabel::solver::SolverStatus as S;
        match s {
            S::Unsolved => Self::Unsolved,
            S::Solved => Self::Solved,
            S::PrimalInfeasible => Self::PrimalInfeasible,
            S::DualInfeasible => Self::DualInfeasible,
            S::AlmostSolved => Self::AlmostSolved,
            S::AlmostPrimalInfeasible => Self::AlmostPrimalInfeasible,
            S::AlmostDualInfeasible => Self::AlmostDualInfeasible,
            S::MaxIterations => Self::MaxIterations,
            S::MaxTime => Self::MaxTime,
            S::NumericalError => Self::NumericalError,
            S::InsufficientProgress => Self::InsufficientProgress,
            S::CallbackTerminated => Self::CallbackTerminated,
        }
    }
}

/// The independent check of one constraint at the returned point.
///
/// For an LMI `value` is the smallest eigenvalue of `+-M(x)` (the sign that should be
/// non-negative), for `NonNegative` the smallest entry, for `Equality` minus the largest
/// absolute entry. The constraint holds when `value >= required - tolerance`;
/// `violation = required - value` (negative: satisfied with slack).
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintCheck {
    /// Name of the constraint, as given when it was added (e.g. `(B.6)`).
    pub name: String,
    /// What the constraint asks of its expression (sign of an LMI, equality, non-negativity).
    pub kind: ConstraintKind,
    /// Smallest eigenvalue of `+-M(x)`, smallest entry, or minus the largest absolute entry,
    /// as described above; in the constraint's own units.
    pub value: f64,
    /// The strict margin `eps` for `> 0` / `< 0`, else 0.
    pub required: f64,
    /// `required - value`: positive when the requirement is missed, negative with slack.
    pub violation: f64,
    /// `verify_tol * scale`.
    pub tolerance: f64,
    /// The constraint's scale at the point: the largest absolute entry of its constant and
    /// of its terms `x_p M_p`.
    pub scale: f64,
}

/// A verified solution.
#[derive(Debug, Clone)]
pub struct Solution {
    pub(crate) vars: VarTable,
    pub(crate) x: Vec<f64>,
    /// clarabel's termination status (`Solved`, or a stop accepted by the settings).
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// clarabel's primal residual at the returned point.
    pub r_prim: f64,
    /// clarabel's dual residual at the returned point.
    pub r_dual: f64,
    /// Objective value at the returned point (0 for a feasibility problem).
    pub objective: f64,
    /// clarabel's own solve time.
    pub solver_time: Duration,
    /// Assembly, set-up, solve and verification.
    pub total_time: Duration,
    /// Largest `violation / scale` over the constraints (negative: every one holds with slack).
    pub worst_violation: f64,
    /// One entry per constraint, in the order added.
    pub checks: Vec<ConstraintCheck>,
}

impl Solution {
    /// Value of a scalar variable.
    pub fn value(&self, x: Scalar) -> Result<f64, LmiError> {
        Ok(self.vars.get(&x.0)?.value(&self.x)[(0, 0)])
    }

    /// Value of a symmetric variable.
    pub fn value_sym(&self, x: Sym) -> Result<DMatrix<f64>, LmiError> {
        Ok(self.vars.get(&x.0)?.value(&self.x))
    }

    /// Value of a general variable.
    pub fn value_mat(&self, x: Mat) -> Result<DMatrix<f64>, LmiError> {
        Ok(self.vars.get(&x.0)?.value(&self.x))
    }

    /// Value of any expression in the problem's variables.
    pub fn eval(&self, e: &Expr) -> Result<DMatrix<f64>, LmiError> {
        e.eval(&self.vars, &self.x)
    }

    /// The check of the named constraint.
    pub fn check(&self, name: &str) -> Option<&ConstraintCheck> {
        self.checks.iter().find(|c| c.name == name)
    }

    /// The raw solver vector (variables in creation order, see [`crate::lmi`]).
    pub fn raw(&self) -> &[f64] {
        &self.x
    }
}
