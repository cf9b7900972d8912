#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod dac;
pub mod fault;
pub mod in_process;
pub mod rig;
pub mod sensor;
pub mod server;
pub mod signal;
pub mod timing;

pub use fault::{FaultKind, FaultSpec, RunTime};
pub use in_process::{InProcessError, InProcessRig};
pub use rig::{Output, SimError, SimRig, SimRigConfig};
pub use sensor::{Noise, SensorModel};
pub use server::{ExitReason, ServeConfig, ServeStats, SimServeError, SimServer};
