#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod alloc;
mod bins;
mod config;
mod instance;
mod process;

pub use alloc::{CountingAllocator, allocations, count_allocations};
pub use bins::{bin, release_bin};
pub use config::{TestConfig, shipped_toml, shipped_toml_replacing};
pub use instance::unique_instance;
pub use process::ChildGuard;
