//! The typed errors of the sliding-surface designs.

use eha_control::ParamError;
use eha_control::analysis::AnalysisError;
use eha_control::model::DesignError;
use eha_control::sliding::SlidingError;

use crate::ccl::CclStop;
use crate::lmi::LmiError;

/// Everything that can go wrong while designing a sliding surface or its reaching law.
///
/// Bad input is named with its value and what is accepted; solver failures keep the LMI
/// layer's error (which names the problem and, when infeasible, the constraints of the
/// certificate); a design that the independent check rejects says what it found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmcError {
    /// A plant parameter is not physically meaningful.
    #[error(transparent)]
    Param(#[from] ParamError),

    /// The design model could not be built (bad sampling period, non-finite matrix, ...).
    #[error(transparent)]
    Design(#[from] DesignError),

    /// The independent analysis (Riccati, eigenvalues) failed.
    #[error(transparent)]
    Analysis(#[from] AnalysisError),

    /// An argument of a design function outside its accepted range.
    #[error("`{field}` = {value}: expected {accepted}")]
    InvalidArgument {
        /// Name of the argument (e.g. `ts`, `radius`, `reaching.q`).
        field: &'static str,
        /// The rejected value, in the argument's own units.
        value: f64,
        /// The accepted range, in words.
        accepted: &'static str,
    },

    /// The input matrix is zero: no regular form (D.13) exists.
    #[error("B = 0: the regular form (D.13) needs a non-zero input matrix")]
    ZeroInput,

    /// The SDP of a design failed (infeasible request, solver trouble, failed check).
    #[error("{design}: {source}")]
    Lmi {
        /// Which design ran the SDP (e.g. `Theorem 1 certificate`, `disc region`).
        design: &'static str,
        /// The LMI layer's error.
        #[source]
        source: LmiError,
    },

    /// The cone complementarity linearisation stopped without a surface that satisfies
    /// Theorem 1.
    #[error(
        "Theorem 1 (D.18)-(D.19): CCL stopped ({stop:?}) after {iterations} linearisations \
         without a C that passes the Theorem 1 certificate (last trace(P Y) - n = {trace_gap:e})"
    )]
    CclNotConverged {
        /// Why the CCL stopped (iteration limit, stalled trace, failed linearisation, ...).
        stop: CclStop,
        /// Number of linearisation steps after the initial solve.
        iterations: usize,
        /// `trace(P Y) - n` at the last step: how far the coupling `P Y = I` (D.19) was from
        /// holding (0 when it holds; n = 2, the order of the sliding dynamics).
        trace_gap: f64,
    },

    /// The verified sliding dynamics miss the requirement of the design.
    #[error(
        "{design}: verified sliding dynamics A11 - A12 C have {what} {value}, required {required}"
    )]
    VerificationFailed {
        /// Which design was checked (e.g. `LQR sliding surface`).
        design: &'static str,
        /// The quantity checked (spectral radius, largest `|z - center|`, ...).
        what: &'static str,
        /// Its verified value.
        value: f64,
        /// The bound the design requires of it (e.g. 1 for Schur stability, the disc radius).
        required: f64,
    },
}

/// The regular form and the reaching law moved to eha-control with their own error; each
/// variant maps onto the one of the same meaning, so callers matching on `SmcError` (e.g.
/// `InvalidArgument { field: "reaching.q", .. }`) see no difference.
impl From<SlidingError> for SmcError {
    fn from(e: SlidingError) -> Self {
        match e {
            SlidingError::Param(e) => SmcError::Param(e),
            SlidingError::Design(e) => SmcError::Design(e),
            SlidingError::InvalidArgument {
                field,
                value,
                accepted,
            } => SmcError::InvalidArgument {
                field,
                value,
                accepted,
            },
            SlidingError::ZeroInput => SmcError::ZeroInput,
        }
    }
}

impl SmcError {
    pub(crate) fn lmi(design: &'static str) -> impl FnOnce(LmiError) -> SmcError {
        move |source| SmcError::Lmi { design, source }
    }
}

/// `Ok` when `value` is finite and inside `accepted(value)`, else `InvalidArgument`.
pub(crate) fn check_arg(
    field: &'static str,
    value: f64,
    ok: impl FnOnce(f64) -> bool,
    accepted: &'static str,
) -> Result<(), SmcError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(SmcError::InvalidArgument {
            field,
            value,
            accepted,
        })
    }
}
