//! The iceoryx2 shared-memory backend: [`ShmRig`], the client of `eha-sim`, and the protocol
//! both sides share ([`protocol`]: service names, QoS, the iceoryx2 service flavour), and the
//! hybrid spin-then-block wait both sides use in lockstep ([`wait`]).
//!
//! iceoryx2 needs no configuration file; its shared memory is created 0600, so the daemon
//! and the simulator must run as the same user.

mod client;
mod error;
mod liveness;
pub mod protocol;
pub mod wait;

pub use client::{ShmConfig, ShmRig};
pub use error::{Channel, InstanceName, IpcCause, ShmError};
pub use liveness::{PeerHooks, PeerWatch};
pub use protocol::{ServiceNames, ShmMode, ShmService};
