//! Robust discrete-time sliding-mode control of the EHA, offline part (Appendix D): the
//! regular form (D.13)-(D.14), sliding surfaces and the reaching-law parameters of Theorem 2.
//!
//! - [`regular_form`]: the design model (exact ZOH by default, the printed Euler model for
//!   reproducing the thesis) and the orthogonal `J` with `J B = [0; 0; B2]` (re-exported from
//!   [`eha_control::sliding`], which the run-time law shares);
//! - [`theorem1`]: Theorem 1, (D.18)-(D.19), by CCL, with an exact certificate for any `C`;
//! - [`disc`]: the robust disc-region / decay-rate surface (convex after `W = C Y`), the
//!   design that actually determines `C` when the uncertainty is matched
//!   (docs/thesis-inconsistencies.md §9);
//! - [`lqr`]: the Wang 2008-style LQR baseline;
//! - [`reaching`]: `q`, `eps`, the alpha/beta bounds (D.26)-(D.29), the band (D.39)
//!   (re-exported from [`eha_control::sliding`]);
//! - [`surface`]: the result [`SurfaceDesign`] and its independent verification.
//!
//! Every design returns a [`SurfaceDesign`] whose sliding eigenvalues were recomputed with
//! eha-control's eigenvalue routine (not taken from the SDP), with the solver's statistics
//! and, for Theorem 1, the CCL iteration log.

pub mod disc;
mod error;
pub mod lqr;
pub mod reaching;
pub mod regular_form;
pub mod surface;
pub mod theorem1;

pub use disc::{
    DISC_TOLERANCE, DiscRegion, decay_rate_surface, disc_region_surface, per_sample_gain,
};
pub use eha_control::sliding::SlidingError;
pub use error::SmcError;
pub use lqr::{LqrWeights, lqr_surface};
pub use reaching::{Bounds, FrictionInput, OperatingEnvelope, ReachingLaw, ReachingParams};
pub use regular_form::{DesignModel, PlantModel, RegularForm};
pub use surface::{
    CclLog, SolverSummary, SurfaceDesign, SurfaceMethod, SurfaceSettings, given_surface,
    sliding_eigenvalues,
};
pub use theorem1::{
    Theorem1Certificate, d18_matrix, d18_matrix_in_disc, robust_surface_theorem1,
    robust_surface_theorem1_decay, theorem1_certificate, theorem1_certificate_in_disc,
};
