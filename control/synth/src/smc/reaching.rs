//! The reaching law of Theorem 2, (D.26)-(D.29), and its parameters.
//!
//! The code lives in [`eha_control::sliding::reaching`] (the run-time sliding-mode law needs
//! it and the daemon does not link this crate); re-exported here so that
//! `eha_synth::smc::reaching::*` keeps working. Errors are
//! [`eha_control::sliding::SlidingError`], which converts into [`super::SmcError`].

pub use eha_control::sliding::reaching::*;
