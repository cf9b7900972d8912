//! Why an analysis could not be carried out.

use thiserror::Error;

use crate::model::DesignError;

/// Every failure of the analysis layer, naming the offending matrix or argument, its value and
/// what is accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AnalysisError {
    #[error(
        "matrix `{name}` is {rows}x{cols}: expected {expected_rows}x{expected_cols} ({reason})"
    )]
    /// A matrix argument has the wrong dimensions.
    Shape {
        /// Name of the matrix as the caller knows it (e.g. `"a"`, `"b"`).
        name: &'static str,
        /// Number of rows it has.
        rows: usize,
        /// Number of columns it has.
        cols: usize,
        /// Number of rows the operation needs.
        expected_rows: usize,
        /// Number of columns the operation needs.
        expected_cols: usize,
        /// Why these dimensions are required (e.g. "square", "as many rows as A").
        reason: &'static str,
    },
    #[error("matrix `{name}` entry ({row}, {col}) = {value}: expected a finite number")]
    /// A matrix argument holds a NaN or infinite entry.
    NonFinite {
        /// Name of the matrix as the caller knows it.
        name: &'static str,
        /// Row index (from 0) of the first non-finite entry.
        row: usize,
        /// Column index (from 0) of the first non-finite entry.
        col: usize,
        /// The offending entry (NaN or +/-infinity).
        value: f64,
    },
    #[error("`{name}` = {value}: expected {expected}")]
    /// A scalar argument (or a scalar summary of a matrix argument, such as its smallest
    /// eigenvalue) is outside the accepted range.
    Argument {
        /// Name of the argument (e.g. `"ts"`, `"q"`).
        name: &'static str,
        /// The value given, in the argument's own unit (e.g. [s] for a sampling period).
        value: f64,
        /// What is accepted, in words.
        expected: &'static str,
    },
    #[error(
        "the system is not Schur stable: spectral radius {spectral_radius} (expected every \
         eigenvalue of A strictly inside the unit circle)"
    )]
    /// The operation needs a Schur-stable discrete system and the system is not.
    Unstable {
        /// Largest eigenvalue modulus of A (>= 1 here; below 1 means stable).
        spectral_radius: f64,
    },
    #[error("the system is {outputs}x{inputs} (outputs x inputs): expected a SISO system")]
    /// The operation is defined for single-input single-output systems only.
    NotSiso {
        /// Number of outputs (rows of C).
        outputs: usize,
        /// Number of inputs (columns of B).
        inputs: usize,
    },
    #[error("{what}: singular matrix")]
    /// A matrix that must be inverted is singular (or numerically so).
    Singular {
        /// Which matrix or step, e.g. `"DARE: R + B' P B"`.
        what: &'static str,
    },
    #[error("{what} did not converge within {iterations} iterations")]
    /// An iterative algorithm stopped at its iteration limit without meeting its tolerance.
    NoConvergence {
        /// The algorithm, e.g. "structured doubling algorithm for the DARE".
        what: &'static str,
        /// The iteration limit that was reached.
        iterations: usize,
    },
    #[error(
        "{what}: relative residual {residual:e} exceeds the accepted {tolerance:e} \
         (ill-conditioned problem)"
    )]
    /// A solution was computed but does not satisfy its equation to the accepted accuracy.
    Residual {
        /// The equation checked, e.g. "discrete algebraic Riccati equation".
        what: &'static str,
        /// Relative residual of the computed solution (dimensionless).
        residual: f64,
        /// Largest relative residual accepted (dimensionless).
        tolerance: f64,
    },
    #[error(
        "the DARE has no stabilising solution ({reason}; A - BK spectral radius \
         {spectral_radius}): (A, B) must be stabilisable and (Q, A) detectable"
    )]
    /// The discrete algebraic Riccati equation has no stabilising solution.
    NoStabilisingSolution {
        /// How this showed, e.g. "the doubling iteration diverges".
        reason: &'static str,
        /// Spectral radius of the closed loop A - B K with the computed gain (infinity when
        /// the iteration diverged before a gain existed).
        spectral_radius: f64,
    },
    /// A search for a stability boundary (the ultimate gain of Ziegler-Nichols tuning) found
    /// none; the text says which boundary was missing.
    #[error("{0}")]
    NoCrossing(&'static str),
    /// Building a design model failed.
    #[error(transparent)]
    Design(#[from] DesignError),
}
