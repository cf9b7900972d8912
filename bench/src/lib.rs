#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod compare;
pub mod contender;
pub mod freq;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod series;

pub use compare::{CompareOptions, Comparison, Row, ScenarioResult, Status, compare};
pub use runner::Binaries;
pub use scenario::{DEFAULT_NOISE_M, FreqPlan, Scenario};
