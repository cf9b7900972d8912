#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

#[cfg(feature = "conformance")]
pub mod conformance;
pub mod msg;
pub mod pacing;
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
    /// What kind of failure this is.
    fn kind(&self) -> ErrorKind;
}

/// Declares the error type of a HAL device (as embedded-hal's `ErrorType`).
pub trait ErrorType {
    /// The device's error.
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
    /// Sequence number of the sample taken at the same instant.
    pub seq: u64,
    /// Piston position [m].
    pub x: f64,
    /// Piston velocity [m/s].
    pub v: f64,
    /// Pressure in chamber 1 [Pa].
    pub p1: f64,
    /// Pressure in chamber 2 [Pa].
    pub p2: f64,
    /// The command the plant actually received after DAC quantisation and saturation [V].
    pub u_applied: f64,
}

/// Reads the piston position.
pub trait PositionSensor: ErrorType {
    /// The newest sample. Never waits for a new one: the same `seq` again (with
    /// `status.stale`) means nothing new arrived since the last read. How periods are paced
    /// is not the sensor's business (see [`pacing`]).
    fn read(&mut self) -> Result<Sample, Self::Error>;
}

/// Drives the actuator with a command in volts: pump speed for a pump-controlled EHA, spool
/// position for a valve-controlled rig.
pub trait Actuator: ErrorType {
    /// Commands the actuator [V]. Refused with `ErrorKind::NotActive` unless the device is
    /// active, with `ErrorKind::InvalidData` for a non-finite value; clamped to the device's
    /// range.
    fn write(&mut self, volts: f64) -> Result<(), Self::Error>;
    /// Commands 0 V, the safe command (pump at rest, valve centred). Allowed in every state in
    /// which I/O is open; also after a `write` in the same period.
    fn write_safe(&mut self) -> Result<(), Self::Error>;
}

/// An enable output (amplifier or drive enable): the actuator is powered only while it is set.
pub trait EnableOutput: ErrorType {
    /// Sets or clears the output.
    fn set_enabled(&mut self, enabled: bool) -> Result<(), Self::Error>;
}

/// A hardware e-stop input (mushroom button, safety relay).
pub trait EstopInput: ErrorType {
    /// Whether the e-stop is asserted now. A backend that cannot tell (wire broken, input
    /// unreadable) returns an error, which the supervisor treats as a trip.
    fn estop_asserted(&mut self) -> Result<bool, Self::Error>;
}

/// Access to a simulated plant's true state, for metrics only.
pub trait TruthTap {
    /// The truth at the instant of the last sample read, if known.
    fn truth(&mut self) -> Option<TruthState>;
}

/// Lifecycle of a hardware device (as ros2_control's): only `Active` may move the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LifecycleState {
    /// Nothing opened.
    Unconfigured,
    /// I/O open, rig held at the safe command (0 V).
    Inactive,
    /// Commands are applied.
    Active,
    /// Closed for good.
    Finalized,
}

/// Lifecycle transitions. Every transition out of `Active`, and dropping the device, leaves the
/// rig at the safe command.
pub trait Lifecycle: ErrorType {
    /// The current state.
    fn state(&self) -> LifecycleState;
    /// Unconfigured (or inactive) -> inactive: open the I/O, hold the rig at 0 V, take a first
    /// sample.
    fn configure(&mut self) -> Result<(), Self::Error>;
    /// Inactive -> active.
    fn activate(&mut self) -> Result<(), Self::Error>;
    /// Active -> inactive: 0 V.
    fn deactivate(&mut self) -> Result<(), Self::Error>;
    /// Any -> finalized: 0 V, close the I/O (and, for a simulator, ask it to exit).
    fn shutdown(&mut self) -> Result<(), Self::Error>;
}

/// A capability this rig does not have: the type of the `None` an accessor of [`Rig`] returns.
/// It has no values, so code holding one is unreachable.
#[derive(Debug)]
pub enum Unsupported<E> {
    #[doc(hidden)]
    Never(core::convert::Infallible, core::marker::PhantomData<E>),
}

impl<E: Error> ErrorType for Unsupported<E> {
    type Error = E;
}

impl<E: Error> EnableOutput for Unsupported<E> {
    fn set_enabled(&mut self, _: bool) -> Result<(), E> {
        match self {
            Unsupported::Never(never, _) => match *never {},
        }
    }
}

impl<E: Error> EstopInput for Unsupported<E> {
    fn estop_asserted(&mut self) -> Result<bool, E> {
        match self {
            Unsupported::Never(never, _) => match *never {},
        }
    }
}

impl<E: Error> pacing::RigPacing for Unsupported<E> {
    fn await_period(&mut self) -> Result<(), E> {
        match self {
            Unsupported::Never(never, _) => match *never {},
        }
    }
}

impl<E> TruthTap for Unsupported<E> {
    fn truth(&mut self) -> Option<TruthState> {
        match self {
            Unsupported::Never(never, _) => match *never {},
        }
    }
}

/// Everything the control loop needs from a rig: the required capabilities as supertraits,
/// the optional ones through accessors that return `None` when the rig lacks them (their type
/// is then [`Unsupported`]). Static dispatch throughout: the loop is generic over the rig.
pub trait Rig: PositionSensor + Actuator + Lifecycle + Send {
    /// The enable output's handle.
    type Enable<'a>: EnableOutput<Error = Self::Error>
    where
        Self: 'a;
    /// The e-stop input's handle.
    type Estop<'a>: EstopInput<Error = Self::Error>
    where
        Self: 'a;
    /// The truth tap's handle.
    type Truth<'a>: TruthTap
    where
        Self: 'a;
    /// The rig's own period, when it paces the loop.
    type Pacing<'a>: pacing::RigPacing<Error = Self::Error>
    where
        Self: 'a;

    /// The enable output, if the rig has one.
    fn enable_output(&mut self) -> Option<Self::Enable<'_>>;
    /// The hardware e-stop input, if the rig has one.
    fn estop_input(&mut self) -> Option<Self::Estop<'_>>;
    /// The true plant state (simulators only).
    fn truth_tap(&mut self) -> Option<Self::Truth<'_>>;
    /// The rig's own period, if it can pace the loop (a lockstep simulator; a node that
    /// answers SYNC). `None` means the loop must keep time itself.
    fn rig_pacing(&mut self) -> Option<Self::Pacing<'_>>;

    /// Shorthand: the truth, if the rig has a tap and knows it.
    fn truth_state(&mut self) -> Option<TruthState> {
        self.truth_tap().and_then(|mut t| t.truth())
    }
}

// Forwarding impls, so that `&mut R` is a rig wherever `R` is (as embedded-hal does).
impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

impl<T: PositionSensor + ?Sized> PositionSensor for &mut T {
    fn read(&mut self) -> Result<Sample, Self::Error> {
        T::read(self)
    }
}

impl<T: Actuator + ?Sized> Actuator for &mut T {
    fn write(&mut self, volts: f64) -> Result<(), Self::Error> {
        T::write(self, volts)
    }
    fn write_safe(&mut self) -> Result<(), Self::Error> {
        T::write_safe(self)
    }
}

impl<T: EnableOutput + ?Sized> EnableOutput for &mut T {
    fn set_enabled(&mut self, enabled: bool) -> Result<(), Self::Error> {
        T::set_enabled(self, enabled)
    }
}

impl<T: EstopInput + ?Sized> EstopInput for &mut T {
    fn estop_asserted(&mut self) -> Result<bool, Self::Error> {
        T::estop_asserted(self)
    }
}

impl<T: TruthTap + ?Sized> TruthTap for &mut T {
    fn truth(&mut self) -> Option<TruthState> {
        T::truth(self)
    }
}

impl<T: pacing::RigPacing + ?Sized> pacing::RigPacing for &mut T {
    fn await_period(&mut self) -> Result<(), Self::Error> {
        T::await_period(self)
    }
    fn real_time(&self) -> bool {
        T::real_time(self)
    }
}

impl<T: Lifecycle + ?Sized> Lifecycle for &mut T {
    fn state(&self) -> LifecycleState {
        T::state(self)
    }
    fn configure(&mut self) -> Result<(), Self::Error> {
        T::configure(self)
    }
    fn activate(&mut self) -> Result<(), Self::Error> {
        T::activate(self)
    }
    fn deactivate(&mut self) -> Result<(), Self::Error> {
        T::deactivate(self)
    }
    fn shutdown(&mut self) -> Result<(), Self::Error> {
        T::shutdown(self)
    }
}

impl<T: Rig + ?Sized> Rig for &mut T {
    type Enable<'a>
        = T::Enable<'a>
    where
        Self: 'a;
    type Estop<'a>
        = T::Estop<'a>
    where
        Self: 'a;
    type Truth<'a>
        = T::Truth<'a>
    where
        Self: 'a;
    type Pacing<'a>
        = T::Pacing<'a>
    where
        Self: 'a;
    fn enable_output(&mut self) -> Option<Self::Enable<'_>> {
        T::enable_output(self)
    }
    fn estop_input(&mut self) -> Option<Self::Estop<'_>> {
        T::estop_input(self)
    }
    fn truth_tap(&mut self) -> Option<Self::Truth<'_>> {
        T::truth_tap(self)
    }
    fn rig_pacing(&mut self) -> Option<Self::Pacing<'_>> {
        T::rig_pacing(self)
    }
}
