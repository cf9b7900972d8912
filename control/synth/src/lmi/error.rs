//! The typed errors of the LMI layer.

use std::fmt;

use super::solution::SolveStatus;

/// Rows x columns of a matrix expression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
}

impl Shape {
    /// A `rows x cols` shape.
    pub const fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols }
    }

    /// The shape of an `n x n` matrix (symmetric variables, diagonal blocks of an LMI).
    pub const fn square(n: usize) -> Self {
        Self { rows: n, cols: n }
    }

    /// Whether rows equal columns, as a matrix inequality requires of its matrix.
    pub const fn is_square(self) -> bool {
        self.rows == self.cols
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.rows, self.cols)
    }
}

/// Everything that can go wrong while building or solving an LMI problem.
///
/// Building errors (`Dimension`, `NonFinite`, `NotSymmetric`, `ForeignVariable`, `Blocks`,
/// `InvalidSetting`) name the constraint and the block; solve errors say what the solver found
/// (`Infeasible`, `Unbounded`, `Inaccurate`) or what the independent check found (`Violated`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LmiError {
    /// The constraints admit no point. `involved` lists the constraints that carry the
    /// solver's infeasibility certificate (a dual ray), largest share first; infeasibility is a
    /// property of this set, not of one LMI alone.
    #[error(
        "problem `{problem}` is infeasible{}; constraints in the certificate: {involved:?}",
        if *.reduced_accuracy { " (certificate found at reduced accuracy)" } else { "" }
    )]
    Infeasible {
        /// Name of the problem (as given to [`Problem::new`](super::Problem::new)).
        problem: String,
        /// Names of the constraints with a share in the dual ray, largest share first (or
        /// the constraints the independent check found violated, when that check decided).
        involved: Vec<String>,
        /// The certificate came with clarabel's `AlmostPrimalInfeasible` (reduced accuracy)
        /// rather than `PrimalInfeasible`.
        reduced_accuracy: bool,
    },

    /// The objective is unbounded below on the feasible set (the solver found a dual
    /// infeasibility certificate), e.g. `minimise gamma` without `gamma >= 0` or an LMI bounding it.
    #[error("problem `{problem}`: the objective is unbounded below on the feasible set")]
    Unbounded {
        /// Name of the problem.
        problem: String,
    },

    /// The solver stopped without a solution of full accuracy (`AlmostSolved`,
    /// `MaxIterations`, `MaxTime`, `NumericalError`, `InsufficientProgress`, ...).
    #[error(
        "problem `{problem}`: solver stopped with status {status:?} after {iterations} iterations \
         (primal residual {r_prim:.3e}, dual residual {r_dual:.3e})"
    )]
    Inaccurate {
        /// Name of the problem.
        problem: String,
        /// clarabel's termination status.
        status: SolveStatus,
        /// Interior-point iterations run before the solver stopped.
        iterations: u32,
        /// clarabel's primal residual at the last iterate (relative, as clarabel scales it).
        r_prim: f64,
        /// clarabel's dual residual at the last iterate (relative, as clarabel scales it).
        r_dual: f64,
    },

    /// Two matrix shapes do not fit. `lmi` names the constraint (or `objective`), `block` the
    /// block and, if the mismatch arose inside an expression, the operation.
    #[error("`{lmi}`, {block}: expected {expected}, got {got}")]
    Dimension {
        /// Name of the constraint, or `objective`.
        lmi: String,
        /// The block (`block (0,1)`), followed by the operation when the mismatch arose
        /// inside an expression.
        block: String,
        /// The shape the block or operation requires.
        expected: Shape,
        /// The shape that was supplied.
        got: Shape,
    },

    /// A NaN or infinity in the data (constant or coefficient matrix) or in the solver's output.
    #[error("non-finite number in {at}")]
    NonFinite {
        /// Where the number was found: constraint and block, objective, or solver output.
        at: String,
    },

    /// A matrix inequality whose matrix is not symmetric (typically a diagonal block such as
    /// `A P` where `A P + P A'` was meant). `asymmetry` is `max |M - M'|` of the offending data.
    #[error("`{lmi}`, {block}: matrix is not symmetric (max |M - M'| = {asymmetry:.3e})")]
    NotSymmetric {
        /// Name of the constraint.
        lmi: String,
        /// The block that is not symmetric (`block (0,0)`).
        block: String,
        /// `max |M - M'|` over the constant and coefficient matrices, in the data's units.
        asymmetry: f64,
    },

    /// A block matrix that cannot be assembled (duplicate block, a row of blocks whose size
    /// cannot be inferred, an index outside the block grid).
    #[error("`{lmi}`: {problem}")]
    Blocks {
        /// Name of the constraint.
        lmi: String,
        /// What is wrong with the block grid.
        problem: String,
    },

    /// A variable handle used with a problem (or solution) it does not belong to.
    #[error("variable `{variable}` does not belong to problem `{problem}`")]
    ForeignVariable {
        /// Name of the variable.
        variable: String,
        /// Name of the problem (or the solution's problem) it was used with.
        problem: String,
    },

    /// The independent check of the returned point failed: the matrix of constraint `lmi`
    /// misses its sign requirement by `violation` (in the constraint's own units), more than
    /// the allowed `tolerance`.
    #[error(
        "`{lmi}` is violated at the returned point by {violation:.3e} (tolerance {tolerance:.3e})"
    )]
    Violated {
        /// Name of the constraint.
        lmi: String,
        /// `required - value` of its [`ConstraintCheck`](super::ConstraintCheck).
        violation: f64,
        /// `verify_tol * scale`, the allowed violation.
        tolerance: f64,
    },

    /// A setting outside its accepted range.
    #[error("setting `{field}` = {value} is invalid: {accepted}")]
    InvalidSetting {
        /// Name of the setting (a field of [`SolverSettings`](super::SolverSettings) or
        /// [`CclSettings`](crate::ccl::CclSettings)).
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// The accepted range, in words.
        accepted: &'static str,
    },

    /// The solver refused the problem data (should not happen: the layer checks shapes first).
    #[error("problem `{problem}`: solver set-up failed: {message}")]
    Setup {
        /// Name of the problem.
        problem: String,
        /// clarabel's error message.
        message: String,
    },
}
