//! The typed errors of the LMI layer.

use std::fmt;

use super::solution::SolveStatus;

/// Rows x columns of a matrix expression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    pub rows: usize,
    pub cols: usize,
}

impl Shape {
    pub const fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols }
    }

    pub const fn square(n: usize) -> Self {
        Self { rows: n, cols: n }
    }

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
        problem: String,
        involved: Vec<String>,
        reduced_accuracy: bool,
    },

    /// The objective is unbounded below on the feasible set (the solver found a dual
    /// infeasibility certificate), e.g. `minimise gamma` without `gamma >= 0` or an LMI bounding it.
    #[error("problem `{problem}`: the objective is unbounded below on the feasible set")]
    Unbounded { problem: String },

    /// The solver stopped without a solution of full accuracy (`AlmostSolved`,
    /// `MaxIterations`, `MaxTime`, `NumericalError`, `InsufficientProgress`, ...).
    #[error(
        "problem `{problem}`: solver stopped with status {status:?} after {iterations} iterations \
         (primal residual {r_prim:.3e}, dual residual {r_dual:.3e})"
    )]
    Inaccurate {
        problem: String,
        status: SolveStatus,
        iterations: u32,
        r_prim: f64,
        r_dual: f64,
    },

    /// Two matrix shapes do not fit. `lmi` names the constraint (or `objective`), `block` the
    /// block and, if the mismatch arose inside an expression, the operation.
    #[error("`{lmi}`, {block}: expected {expected}, got {got}")]
    Dimension {
        lmi: String,
        block: String,
        expected: Shape,
        got: Shape,
    },

    /// A NaN or infinity in the data (constant or coefficient matrix) or in the solver's output.
    #[error("non-finite number in {at}")]
    NonFinite { at: String },

    /// A matrix inequality whose matrix is not symmetric (typically a diagonal block such as
    /// `A P` where `A P + P A'` was meant). `asymmetry` is `max |M - M'|` of the offending data.
    #[error("`{lmi}`, {block}: matrix is not symmetric (max |M - M'| = {asymmetry:.3e})")]
    NotSymmetric {
        lmi: String,
        block: String,
        asymmetry: f64,
    },

    /// A block matrix that cannot be assembled (duplicate block, a row of blocks whose size
    /// cannot be inferred, an index outside the block grid).
    #[error("`{lmi}`: {problem}")]
    Blocks { lmi: String, problem: String },

    /// A variable handle used with a problem (or solution) it does not belong to.
    #[error("variable `{variable}` does not belong to problem `{problem}`")]
    ForeignVariable { variable: String, problem: String },

    /// The independent check of the returned point failed: the matrix of constraint `lmi`
    /// misses its sign requirement by `violation` (in the constraint's own units), more than
    /// the allowed `tolerance`.
    #[error(
        "`{lmi}` is violated at the returned point by {violation:.3e} (tolerance {tolerance:.3e})"
    )]
    Violated {
        lmi: String,
        violation: f64,
        tolerance: f64,
    },

    /// A setting outside its accepted range.
    #[error("setting `{field}` = {value} is invalid: {accepted}")]
    InvalidSetting {
        field: &'static str,
        value: String,
        accepted: &'static str,
    },

    /// The solver refused the problem data (should not happen: the layer checks shapes first).
    #[error("problem `{problem}`: solver set-up failed: {message}")]
    Setup { problem: String, message: String },
}
