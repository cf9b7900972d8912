//! The typed error of the sliding-mode maths (regular form, reaching law, run-time law).

use crate::ParamError;
use crate::model::DesignError;

/// Why a regular form, a reaching law or a sliding-mode controller could not be built.
///
/// Bad input is named with its value and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SlidingError {
    /// A plant parameter is not physically meaningful.
    #[error(transparent)]
    Param(#[from] ParamError),

    /// The design model could not be built (bad sampling period, non-finite matrix, ...).
    #[error(transparent)]
    Design(#[from] DesignError),

    /// An argument outside its accepted range.
    #[error("`{field}` = {value}: expected {accepted}")]
    InvalidArgument {
        /// Argument name, e.g. `"reaching.q"` or `"envelope.max_speed"`.
        field: &'static str,
        /// The value given, in the argument's unit (e.g. [1/s] for q, [m/s] for a speed).
        value: f64,
        /// What is accepted, in words.
        accepted: &'static str,
    },

    /// The input matrix is zero: no regular form (D.13) exists.
    #[error("B = 0: the regular form (D.13) needs a non-zero input matrix")]
    ZeroInput,
}

/// `Ok` when `value` is finite and inside `accepted(value)`, else `InvalidArgument`.
pub(crate) fn check_arg(
    field: &'static str,
    value: f64,
    ok: impl FnOnce(f64) -> bool,
    accepted: &'static str,
) -> Result<(), SlidingError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(SlidingError::InvalidArgument {
            field,
            value,
            accepted,
        })
    }
}
