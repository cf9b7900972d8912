#![warn(missing_docs)]
#![doc = include_str!("../README.md")]

pub mod analysis;
pub mod controller;
pub mod estimator;
pub mod metrics;
pub mod model;
pub mod params;
pub mod reference;
pub mod sliding;
#[cfg(any(test, feature = "test-util"))]
pub mod testing;

pub use params::{EhaParams, ParamError};
