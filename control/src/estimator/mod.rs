//! State estimation from the position measurement.

pub mod ekf;

pub use ekf::{Ekf, EkfConfig, EkfError, InnovationStats};

/// Position, velocity and acceleration estimate of the load.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateEstimate {
    pub x: f64,
    pub v: f64,
    pub a: f64,
}
