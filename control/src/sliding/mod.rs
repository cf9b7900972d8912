//! The maths of discrete-time sliding-mode control of the EHA (Appendix D) that both the
//! offline synthesis (eha-synth) and the run-time law ([`crate::controller::SlidingMode`]) need:
//!
//! - [`regular_form`]: the design model (exact ZOH by default, the printed Euler model for
//!   reproducing the thesis), the orthogonal `J` with `J B = [0; 0; B2]` (D.13) and the
//!   regular form (D.14);
//! - [`reaching`]: the reaching law of Theorem 2: `q`, `eps`, the alpha/beta bounds
//!   (D.26)-(D.29) per state and over the rig's operating envelope, the band (D.39).
//!
//! Fixed-size nalgebra throughout, no solver: what runs in the loop thread only evaluates
//! what these types precompute.

mod error;
pub mod reaching;
pub mod regular_form;

pub use error::SlidingError;
pub use reaching::{Bounds, FrictionInput, OperatingEnvelope, ReachingLaw, ReachingParams};
pub use regular_form::{DesignModel, PlantModel, RegularForm};
