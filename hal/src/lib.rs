#![doc = include_str!("../README.md")]

pub mod msg;
#[cfg(feature = "shm")]
pub mod shm;

use core::fmt;

/// What went wrong, in terms the loop can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The peer (simulator, I/O node, card) is gone or was never reachable.
    Disconnected,
    /// Nothing arrived within the allowed time.
    Timeout,
    /// Data arrived but makes no sense (wrong sequence, bad frame, impossible value).
    InvalidData,
    /// The request is not allowed in the current lifecycle state (e.g. moving the rig while inactive).
    NotActive,
    /// An operating-system or transport error.
    Io,
    /// Anything else.
    Other,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::Timeout => "timeout",
            ErrorKind::InvalidData => "invalid data",
            ErrorKind::NotActive => "not active",
            ErrorKind::Io => "i/o",
            ErrorKind::Other => "other",
        };
        f.write_str(s)
    }
}

/// A HAL error: anything printable with a kind.
pub trait Error: fmt::Debug + fmt::Display + Send + 'static {
    fn kind(&self) -> ErrorKind;
}

/// Declares the error type of a HAL device (as embedded-hal's `ErrorType`).
pub trait ErrorType {
    type Error: Error;
}

/// What the device says about a sample, beside its value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleStatus {
    /// The position is a measurement. When false the device flagged it invalid and the
    /// position is NaN.
    pub valid: bool,
    /// No new sample since the previous read: `seq` is the same as last time and the
    /// position is the old one.
    pub stale: bool,
    /// The device reported a fault (encoder counter error, CANopen emergency, ...); the code
    /// is the device's own (documented per backend in docs/hal.md).
    pub device_fault: Option<u32>,
}

impl SampleStatus {
    /// A new, valid measurement without a device fault.
    pub const FRESH: SampleStatus = SampleStatus {
        valid: true,
        stale: false,
        device_fault: None,
    };
}

/// One decoded position sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Sequence number of the sample as counted by the rig.
    pub seq: u64,
    /// Rig time of the sample [s].
    pub t: f64,
    /// Position [m]; NaN when `status.valid` is false.
    pub position: f64,
    /// Validity, staleness and device faults.
    pub status: SampleStatus,
}

/// Which HAL call failed (in trips and loop faults). Displays as what the loop was doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HalCall {
    /// Waiting for the rig to advance one period (rig-paced backends).
    AwaitPeriod,
    /// `PositionSensor::read`.
    Read,
    /// `Actuator::write` or `Actuator::write_safe`.
    Write,
    /// `EnableOutput::set_enabled`.
    Enable,
    /// `EstopInput::estop_asserted`.
    EstopInput,
}

impl core::fmt::Display for HalCall {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            HalCall::AwaitPeriod => "waiting for the rig's period",
            HalCall::Read => "reading the sensor",
            HalCall::Write => "writing the actuator",
            HalCall::Enable => "setting the enable output",
            HalCall::EstopInput => "reading the e-stop input",
        })
    }
}

/// The true plant state, known only to a simulated rig; for evaluation, never for control.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthState {
    pub seq: u64,
    pub x: f64,
    pub v: f64,
    pub p1: f64,
    pub p2: f64,
    /// The command the plant actually received after DAC quantisation and saturation [V].
    pub u_applied: f64,
}

/// Reads the piston position.
pub trait PositionSensor: ErrorType {
    /// The sample for this period. In lockstep it blocks until the rig has advanced; in real
    /// time it returns the newest sample (the same `seq` twice means no new sample).
    fn read(&mut self) -> Result<Sample, Self::Error>;
}

/// Drives the pump.
pub trait PumpActuator: ErrorType {
    /// Commands the pump [V]. Refused with `ErrorKind::NotActive` unless the device is active.
    fn write(&mut self, volts: f64) -> Result<(), Self::Error>;
    /// Commands zero pump speed. Allowed in every state in which I/O is open.
    fn write_safe(&mut self) -> Result<(), Self::Error>;
}

/// Lifecycle of a hardware device (as ros2_control's): only `Active` may move the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LifecycleState {
    /// Nothing opened.
    Unconfigured,
    /// I/O open, rig held at zero pump speed.
    Inactive,
    /// Commands are applied.
    Active,
    /// Closed for good.
    Finalized,
}

/// Lifecycle transitions.
pub trait Lifecycle: ErrorType {
    fn state(&self) -> LifecycleState;
    /// Unconfigured -> inactive: open the I/O, hold the rig at zero pump speed.
    fn configure(&mut self) -> Result<(), Self::Error>;
    /// Inactive -> active.
    fn activate(&mut self) -> Result<(), Self::Error>;
    /// Active -> inactive: zero pump speed.
    fn deactivate(&mut self) -> Result<(), Self::Error>;
    /// Any -> finalized: zero pump speed, close the I/O (and, for a simulator, ask it to exit).
    fn shutdown(&mut self) -> Result<(), Self::Error>;
}

/// Access to the simulated plant's true state, for metrics only. Real rigs return `None`.
pub trait TruthTap {
    fn truth(&mut self) -> Option<TruthState> {
        None
    }
}

/// Everything the control loop needs from a rig.
pub trait Rig: PositionSensor + PumpActuator + Lifecycle + TruthTap + Send {}
impl<T: PositionSensor + PumpActuator + Lifecycle + TruthTap + Send> Rig for T {}
