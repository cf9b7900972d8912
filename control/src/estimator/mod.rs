//! State estimation from the position measurement.

pub mod ekf;

pub use ekf::{Ekf, EkfConfig, EkfError, InnovationStats};

/// Position, velocity and acceleration estimate of the load.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateEstimate {
    /// Load (piston) position [m].
    pub x: f64,
    /// Load velocity [m/s].
    pub v: f64,
    /// Load acceleration [m/s^2].
    pub a: f64,
}
