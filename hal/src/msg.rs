//! Fixed-size messages exchanged with the simulated rig over shared memory.
//!
//! Both processes compile these very types, so the payloads cannot drift apart; the
//! iceoryx2 type name carries a version so that a mismatched peer fails to connect
//! instead of misreading bytes.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// What a command asks of the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandKind {
    /// Apply `volts` for one period (lockstep: then advance and publish the next sample).
    Drive = 0,
    /// Reset the plant to its initial state and publish sample 0.
    Reset = 1,
    /// Exit cleanly.
    Shutdown = 2,
}

impl CommandKind {
    /// Decodes the wire value; unknown values are rejected, never guessed.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Drive),
            1 => Some(Self::Reset),
            2 => Some(Self::Shutdown),
            _ => None,
        }
    }
}

/// Daemon -> simulator. Travels through a latest-value store (an iceoryx2 blackboard entry),
/// not a queue: each new command replaces the previous one.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("eha::Command/2"))]
#[repr(C)]
pub struct CommandMsg {
    /// Sequence number of the period this command is for.
    pub seq: u64,
    /// Pump command [V], before the simulated DAC.
    pub volts: f64,
    /// A `CommandKind` as `u32`.
    pub kind: u32,
    /// Changes with every command the client sends, so the simulator can tell a new command
    /// from one it has already seen (two `Reset`s in a row are otherwise identical).
    pub serial: u32,
}

/// Sample flag: the position is valid.
pub const SAMPLE_VALID: u32 = 1 << 0;

/// Simulator -> daemon: what the encoder counter reports.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("eha::Sample/2"))]
#[repr(C)]
pub struct SampleMsg {
    /// Sample number: 0 after `Reset`, one more per period.
    pub seq: u64,
    /// Rig time of the sample [ns] since the start of the run.
    pub t_ns: u64,
    /// Encoder counts from the reference mark (position = counts * resolution).
    pub counts: i64,
    /// `SAMPLE_VALID` and future status bits.
    pub flags: u32,
    /// The run this sample belongs to: the `serial` of the `Reset` command that started it
    /// (0 before the first reset). In real time the simulator free-runs, so by the time the
    /// client looks, the run's first sample may have been overwritten; the client recognises
    /// the new run by this, not by `seq == 0`.
    pub run: u32,
}

/// Simulator -> daemon, evaluation only: the plant's true state at the same instant as the
/// sample with the same `seq`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("eha::Truth/1"))]
#[repr(C)]
pub struct TruthMsg {
    /// Sequence number of the sample this truth belongs to.
    pub seq: u64,
    /// Rig time of that sample [ns] since the start of the run.
    pub t_ns: u64,
    /// True piston position [m], before encoder quantisation and noise.
    pub x: f64,
    /// True piston velocity [m/s].
    pub v: f64,
    /// Pressure in chamber 1 [Pa].
    pub p1: f64,
    /// Pressure in chamber 2 [Pa].
    pub p2: f64,
    /// The command the plant actually received, after DAC quantisation and saturation [V].
    pub u_applied: f64,
}
