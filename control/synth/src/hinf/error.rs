//! The typed failures of the H-infinity PI plus feedforward synthesis.

use eha_control::analysis::AnalysisError;
use eha_control::model::DesignError;

use crate::lmi::LmiError;

/// Everything that can go wrong in [`hinf_pi_ff_ccl`](super::hinf_pi_ff_ccl),
/// [`hinf_pi_ff_nonsmooth`](super::hinf_pi_ff_nonsmooth) and the problem builders. Errors name
/// the offending field, its value and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HinfError {
    /// A weight of (C.11)/(C.13) outside its accepted range.
    #[error("weight `{field}` = {value}: expected {accepted}")]
    InvalidWeight {
        /// Name of the weight (a field of [`HinfWeights`](super::HinfWeights)).
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range, in words.
        accepted: &'static str,
    },

    /// Every weight of the controlled output (C.13) is zero: there is nothing to minimise.
    #[error(
        "the controlled output (C.13) is identically zero (r = r_error = f = 0): expected at least \
         one of the weights r, r_error, f to be non-zero"
    )]
    ZeroPerformanceOutput,

    /// A setting outside its accepted range.
    #[error("setting `{field}` = {value}: expected {accepted}")]
    InvalidSetting {
        /// Name of the setting (e.g. `max_iter`, `model.ts`).
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// The accepted range, in words.
        accepted: &'static str,
    },

    /// A design-model matrix with a NaN or an infinity.
    #[error("design model `{matrix}` entry {index} = {value}: expected a finite number")]
    NonFiniteModel {
        /// Which matrix of the discrete model (`a`, `b`, `c`).
        matrix: &'static str,
        /// Column-major index of the entry.
        index: usize,
        /// The entry (NaN or an infinity).
        value: f64,
    },

    /// A mode of the augmented plant (C.11) on or outside the unit circle that u cannot move
    /// (PBH test): no controller, static or dynamic, stabilises the loop.
    #[error(
        "the augmented plant (C.11) is not stabilisable: the mode z = {re:.6} {im:+.6}i \
         (|z| = {modulus:.6}) is not reachable from u (smallest singular value of \
         [Abar - zI, Bbar] is {sigma:.3e}); every mode with |z| >= 1 must be reachable"
    )]
    NotStabilisable {
        /// Real part of the mode `z` (an eigenvalue of `Abar`, `|z| >= 1`).
        re: f64,
        /// Imaginary part of `z`.
        im: f64,
        /// `|z|`.
        modulus: f64,
        /// Smallest singular value of `[Abar - zI, Bbar]` (PBH test; ~0: unreachable).
        sigma: f64,
    },

    /// A start gain (given, or the Ziegler-Nichols PI) that does not stabilise (C.14).
    #[error(
        "start gain K = [{:.6e} {:.6e} {:.6e}] ({origin}) does not stabilise the closed loop \
         (C.14): spectral radius {spectral_radius:.6} (expected < 1)",
        k[0], k[1], k[2]
    )]
    StartNotStabilising {
        /// The start gain `K = [Kp Ki Kff]` of (C.12).
        k: [f64; 3],
        /// Where it came from (`given`, `Ziegler-Nichols PI`, ...).
        origin: &'static str,
        /// Spectral radius of the closed loop (C.14) with `k` (`>= 1`).
        spectral_radius: f64,
    },

    /// No stabilising start gain could be found (the Ziegler-Nichols rule failed and no start
    /// was given).
    #[error("no stabilising start gain: {reason}")]
    NoStabilisingStart {
        /// Why the Ziegler-Nichols rule gave no stabilising gain.
        reason: String,
    },

    /// A figure reported by the synthesis disagrees with the independent computation.
    #[error(
        "verification: {what} = {reported:.9e} but the independent computation gives \
         {verified:.9e} (relative tolerance {tolerance:.1e})"
    )]
    VerificationMismatch {
        /// The figure compared (e.g. the H-inf norm of a run).
        what: &'static str,
        /// The value the synthesis reported.
        reported: f64,
        /// The value eha-control computed independently.
        verified: f64,
        /// Relative tolerance allowed between the two.
        tolerance: f64,
    },

    /// The LMI layer failed (building, solving, or its own check of the returned point).
    #[error("H-inf LMIs (C.15)-(C.16): {0}")]
    Lmi(#[from] LmiError),

    /// A closed-loop analysis (eha-control) failed.
    #[error("analysis: {0}")]
    Analysis(#[from] AnalysisError),

    /// A design model (eha-control) could not be built.
    #[error("design model: {0}")]
    Design(#[from] DesignError),
}
