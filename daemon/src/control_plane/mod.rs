//! The operator control plane of `ehad serve`: a Unix-domain socket speaking a small
//! versioned JSON protocol (one request per line, see [`protocol`]), served on tokio off the
//! loop thread. Requests that change what the rig does need the operator group; reads need
//! the viewer group (see [`access`]). [`client`] is the blocking client `ehactl` uses.

pub mod access;
pub mod client;
mod lanes;
pub mod limits;
pub mod protocol;
pub mod server;
mod strict_json;

pub use access::{Peer, Policy, Role};
pub use client::{Client, ClientError};
pub use protocol::{ErrorBody, OperatorCommand, ReplyErrorKind};
pub use server::{BoundSocket, ControlPlane, ControlPlaneError, bind, serve};

#[cfg(test)]
mod fake;
#[cfg(test)]
mod tests;
