//! Run-time controllers. Each is a pure, allocation-free `step` from the reference and the
//! measured or estimated state to a command in volts (before the loop's limits).

pub mod h2;
pub mod hinf_pi_ff;
pub mod pid;
pub mod sliding_mode;

pub use h2::*;
pub use hinf_pi_ff::{HinfPiFf, HinfPiFfGains};
pub use pid::{Pid, PidGains};
pub use sliding_mode::*;

use crate::estimator::StateEstimate;
use crate::reference::RefSample;

/// What a controller sees at tick k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// Time of the tick [s] since the start of the run.
    pub t: f64,
    /// Reference at t_k (and its derivatives).
    pub reference: RefSample,
    /// Reference at t_{k+1}, for controllers that use the next desired state.
    pub reference_next: RefSample,
    /// Measured position [m]; NaN when the sample is missing this tick.
    pub measured: f64,
    /// The estimator's state after its update with this tick's measurement.
    pub estimate: StateEstimate,
    /// The command applied in the previous tick (after limits) [V].
    pub u_prev: f64,
}

/// A discrete-time controller running at the loop's fixed period.
pub trait Controller: Send {
    /// Stable name as used in config files and the CLI.
    fn name(&self) -> &'static str;
    /// Computes the command for this tick [V]. Must not allocate, lock or block.
    fn step(&mut self, input: &ControlInput) -> f64;
    /// Returns the controller to its initial state.
    fn reset(&mut self);
    /// Prepares a bumpless switch to this controller at the tick of `input`: sets its internal
    /// state so that the next `step(input)` returns `u_now` (the command the outgoing
    /// controller applied last) as nearly as its structure allows. Called in the loop thread:
    /// must not allocate, lock or block. Static laws (sliding mode) have nothing to set.
    fn init_bumpless(&mut self, input: &ControlInput, u_now: f64);
}
