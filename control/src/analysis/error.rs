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
    Shape {
        name: &'static str,
        rows: usize,
        cols: usize,
        expected_rows: usize,
        expected_cols: usize,
        reason: &'static str,
    },
    #[error("matrix `{name}` entry ({row}, {col}) = {value}: expected a finite number")]
    NonFinite {
        name: &'static str,
        row: usize,
        col: usize,
        value: f64,
    },
    #[error("`{name}` = {value}: expected {expected}")]
    Argument {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "the system is not Schur stable: spectral radius {spectral_radius} (expected every \
         eigenvalue of A strictly inside the unit circle)"
    )]
    Unstable { spectral_radius: f64 },
    #[error("the system is {outputs}x{inputs} (outputs x inputs): expected a SISO system")]
    NotSiso { outputs: usize, inputs: usize },
    #[error("{what}: singular matrix")]
    Singular { what: &'static str },
    #[error("{what} did not converge within {iterations} iterations")]
    NoConvergence {
        what: &'static str,
        iterations: usize,
    },
    #[error(
        "{what}: relative residual {residual:e} exceeds the accepted {tolerance:e} \
         (ill-conditioned problem)"
    )]
    Residual {
        what: &'static str,
        residual: f64,
        tolerance: f64,
    },
    #[error(
        "the DARE has no stabilising solution ({reason}; A - BK spectral radius \
         {spectral_radius}): (A, B) must be stabilisable and (Q, A) detectable"
    )]
    NoStabilisingSolution {
        reason: &'static str,
        spectral_radius: f64,
    },
    #[error("{0}")]
    NoCrossing(&'static str),
    #[error(transparent)]
    Design(#[from] DesignError),
}
