//! The design model of the EHA and its regular form (D.13)-(D.14).
//!
//! The code lives in [`eha_control::sliding::regular_form`] (the run-time sliding-mode law
//! needs it and the daemon does not link this crate); re-exported here so that
//! `eha_synth::smc::regular_form::*` keeps working. Errors are
//! [`eha_control::sliding::SlidingError`], which converts into [`super::SmcError`].

pub use eha_control::sliding::regular_form::*;
