//! The typed failures of the H2 synthesis.

use eha_control::analysis::AnalysisError;
use eha_control::model::DesignError;

use crate::lmi::{LmiError, SolveStatus};

/// Everything that can go wrong in [`h2_model_reference`](super::h2_model_reference) and the
/// plant builders of this module. Errors name the offending field or mode, its value and what
/// is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// A setting or builder argument outside its accepted range.
    #[error("`{field}` = {value}: expected {accepted}")]
    InvalidArgument {
        /// Name of the setting or argument (e.g. `back_off`, `reference_bandwidth`).
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// The accepted range, in words.
        accepted: &'static str,
    },

    /// An eigenvalue of A on or outside the unit circle that u cannot move (PBH test): no
    /// controller stabilises the plant.
    #[error(
        "the plant is not stabilisable: the mode z = {re:.6} {im:+.6}i (|z| = {modulus:.6}) is not \
         reachable from u (smallest singular value of [A - zI, B2] is {sigma:.3e}, threshold \
         {threshold:.3e}); every mode with |z| >= 1 must be reachable from the control"
    )]
    NotStabilisable {
        /// Real part of the mode `z` (an eigenvalue of the scaled A, `|z| >= 1`).
        re: f64,
        /// Imaginary part of `z`.
        im: f64,
        /// `|z|`.
        modulus: f64,
        /// Smallest singular value of `[A - zI, B2]` (PBH test, scaled plant).
        sigma: f64,
        /// The value below which `sigma` counts as zero (relative tolerance times the norms).
        threshold: f64,
    },

    /// An eigenvalue of A on or outside the unit circle that the measurement does not see.
    #[error(
        "the plant is not detectable: the mode z = {re:.6} {im:+.6}i (|z| = {modulus:.6}) is not \
         observable from e2 (smallest singular value of [A - zI; C2] is {sigma:.3e}, threshold \
         {threshold:.3e}); every mode with |z| >= 1 must be seen by the measurement"
    )]
    NotDetectable {
        /// Real part of the mode `z` (an eigenvalue of the scaled A, `|z| >= 1`).
        re: f64,
        /// Imaginary part of `z`.
        im: f64,
        /// `|z|`.
        modulus: f64,
        /// Smallest singular value of `[A - zI; C2]` (PBH test, scaled plant).
        sigma: f64,
        /// The value below which `sigma` counts as zero (relative tolerance times the norms).
        threshold: f64,
    },

    /// (B.8) `D11 + D12 R D21 = 0` has no solution R: every controller leaves a direct
    /// feedthrough `Dcl` from w to e1, which the characterisation (B.5)-(B.7) excludes (it
    /// bounds `trace(Ccl Wc Ccl')` of a strictly proper closed loop).
    #[error(
        "(B.8) D11 + D12 R D21 = 0 has no solution: the part of D11 outside the reach of \
         D12 (.) D21 has norm {residual:.3e} (D11 norm {d11_norm:.3e}); the design needs D11 in \
         the range of D12 and the row space of D21"
    )]
    FeedthroughNotCancellable {
        /// Norm of the part of `D11` that no `D12 R D21` can cancel (least-squares residual).
        residual: f64,
        /// Norm of `D11`, for scale.
        d11_norm: f64,
    },

    /// The LMI layer failed (building, solving, or its own check of the returned point).
    #[error("H2 LMIs (B.5)-(B.8): {0}")]
    Lmi(#[from] LmiError),

    /// `S - Y X = V U` is numerically singular: U and V cannot be inverted.
    #[error(
        "controller reconstruction: S - Y X is numerically singular (singular values {sigma_min:.3e} \
         .. {sigma_max:.3e}); expected a condition number below {max_condition:.1e}"
    )]
    SingularCoupling {
        /// Smallest singular value of `S - Y X` (scaled units).
        sigma_min: f64,
        /// Largest singular value of `S - Y X`.
        sigma_max: f64,
        /// The accepted limit on `sigma_max / sigma_min`
        /// ([`MAX_COUPLING_CONDITION`](super::reconstruct::MAX_COUPLING_CONDITION)).
        max_condition: f64,
    },

    /// The independent check of the reconstructed controller: the closed loop is not Schur
    /// stable.
    #[error(
        "verification: the reconstructed closed loop has spectral radius {spectral_radius:.9} >= 1 \
         (solver status {status:?})"
    )]
    ClosedLoopUnstable {
        /// Spectral radius of the closed loop on the unscaled plant (`>= 1`).
        spectral_radius: f64,
        /// The solver status of the point the controller came from.
        status: SolveStatus,
    },

    /// The independent check: a closed-loop pole lies outside the requested disc.
    #[error(
        "verification: the closed-loop spectral radius {spectral_radius:.9} exceeds the requested \
         pole radius {radius:.9} (solver status {status:?})"
    )]
    PoleRadiusNotMet {
        /// Spectral radius of the closed loop on the unscaled plant.
        spectral_radius: f64,
        /// The requested pole radius `exp(-decay_rate ts)`.
        radius: f64,
        /// The solver status of the point the controller came from.
        status: SolveStatus,
    },

    /// The independent check: the closed-loop H2 norm exceeds the LMI's bound.
    #[error(
        "verification: closed-loop H2 norm {verified:.9e} exceeds the LMI bound {bound:.9e} by more \
         than the relative tolerance {tolerance:.1e} (solver status {status:?})"
    )]
    BoundNotMet {
        /// Closed-loop H2 norm from w to e1 computed independently by eha-control, plant units.
        verified: f64,
        /// The LMI's bound `sqrt(trace W)` (B.5), plant units.
        bound: f64,
        /// Relative tolerance allowed between the two.
        tolerance: f64,
        /// The solver status of the point the controller came from.
        status: SolveStatus,
    },

    /// The independent check: the closed-loop H2 norm is below the controller-independent lower
    /// bound, which is impossible (a bug in the verification or the closed loop).
    #[error(
        "verification: closed-loop H2 norm {verified:.9e} is below the lower bound {lower_bound:.9e} \
         that no controller can beat"
    )]
    BelowLowerBound {
        /// Closed-loop H2 norm computed by eha-control, plant units.
        verified: f64,
        /// The controller-independent lower bound ([`h2_lower_bound`](super::h2_lower_bound)).
        lower_bound: f64,
    },

    /// A closed-loop analysis (eha-control) failed.
    #[error("analysis: {0}")]
    Analysis(#[from] AnalysisError),

    /// A design model (eha-control) could not be built.
    #[error("design model: {0}")]
    Design(#[from] DesignError),
}
