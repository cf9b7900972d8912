//! The service mode of ehad: the loop running until shutdown under the supervisor, and the
//! API its control plane uses.

pub mod api;
