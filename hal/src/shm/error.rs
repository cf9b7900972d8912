//! Errors of the shared-memory backend: `Copy`, no `String`, so the hot path can return them
//! without allocating. The instance name travels as a fixed-size [`InstanceName`].

use core::fmt;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::writer::{EntryHandleMutError, WriterCreateError};
use iceoryx2::service::builder::blackboard::BlackboardOpenError;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use thiserror::Error;

use super::protocol::{MAX_INSTANCE_LEN, ShmMode};
use crate::{ErrorKind, LifecycleState};

/// An instance name in a fixed buffer (at most 64 bytes; longer input is cut at a character
/// boundary), so errors that name it stay `Copy`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct InstanceName {
    bytes: [u8; MAX_INSTANCE_LEN],
    len: u8,
}

impl InstanceName {
    /// Copies `s`, cut to at most 64 bytes at a character boundary; never fails.
    pub fn new(s: &str) -> Self {
        let mut end = s.len().min(MAX_INSTANCE_LEN);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; MAX_INSTANCE_LEN];
        bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        Self {
            bytes,
            len: end as u8,
        }
    }

    /// The stored name (possibly cut short, see [`new`](Self::new)).
    pub fn as_str(&self) -> &str {
        // Built from a `&str` cut at a character boundary.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl fmt::Display for InstanceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for InstanceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

/// Which service of an instance an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `eha/I/command`, the blackboard carrying the commands.
    Command,
    /// `eha/I/command/wake`, the event that wakes the simulator after a command.
    CommandWake,
    /// `eha/I/sample`, the publish-subscribe service of the encoder samples.
    Sample,
    /// `eha/I/truth`, the publish-subscribe service of the simulator's true state.
    Truth,
    /// `eha/I/sample/wake`, the event that wakes the client after a publication.
    SampleWake,
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Channel::Command => "command",
            Channel::CommandWake => "command/wake",
            Channel::Sample => "sample",
            Channel::Truth => "truth",
            Channel::SampleWake => "sample/wake",
        })
    }
}

/// The iceoryx2 failure underneath an [`ShmError::Ipc`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IpcCause {
    /// Creating the client's iceoryx2 node failed.
    Node(NodeCreationFailure),
    /// Opening the `command` blackboard failed.
    OpenBoard(BlackboardOpenError),
    /// Opening a publish-subscribe service (`sample` or `truth`) failed.
    OpenService(PublishSubscribeOpenError),
    /// Opening an event service (`command/wake` or `sample/wake`) failed.
    OpenEvent(EventOpenError),
    /// Creating the writer of the `command` blackboard failed.
    Writer(WriterCreateError),
    /// Getting the handle of the command entry failed (wrong key or value type: another
    /// protocol version).
    Entry(EntryHandleMutError),
    /// Creating a subscriber of `sample` or `truth` failed.
    Subscriber(SubscriberCreateError),
    /// Creating the notifier of `command/wake` failed.
    Notifier(NotifierCreateError),
    /// Creating the listener of `sample/wake` failed.
    Listener(ListenerCreateError),
    /// Receiving a sample or truth message failed.
    Receive(ReceiveError),
    /// Notifying the simulator on `command/wake` failed.
    Notify(NotifierNotifyError),
    /// Waiting on `sample/wake` failed.
    Wait(ListenerWaitError),
}

impl fmt::Display for IpcCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcCause::Node(e) => write!(f, "{e:?}"),
            IpcCause::OpenBoard(e) => write!(f, "{e:?}"),
            IpcCause::OpenService(e) => write!(f, "{e:?}"),
            IpcCause::OpenEvent(e) => write!(f, "{e:?}"),
            IpcCause::Writer(e) => write!(f, "{e:?}"),
            IpcCause::Entry(e) => write!(f, "{e:?}"),
            IpcCause::Subscriber(e) => write!(f, "{e:?}"),
            IpcCause::Notifier(e) => write!(f, "{e:?}"),
            IpcCause::Listener(e) => write!(f, "{e:?}"),
            IpcCause::Receive(e) => write!(f, "{e:?}"),
            IpcCause::Notify(e) => write!(f, "{e:?}"),
            IpcCause::Wait(e) => write!(f, "{e:?}"),
        }
    }
}

/// Everything that can go wrong with [`ShmRig`](super::ShmRig).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
pub enum ShmError {
    #[error("instance name {instance:?}: expected 1 to 64 characters from A-Z a-z 0-9 _ -")]
    /// The instance name is empty, longer than 64 characters, or has characters outside
    /// `A-Z a-z 0-9 _ -`; no service was opened.
    InvalidInstance {
        /// The rejected name (cut to 64 bytes).
        instance: InstanceName,
    },
    #[error("shm config `{field}` = {value}: expected {expected}")]
    /// A field of [`ShmConfig`](super::ShmConfig) is out of range; nothing was connected.
    InvalidConfig {
        /// Name of the offending field, e.g. `resolution_m`.
        field: &'static str,
        /// Its value, in the field's unit (seconds for durations).
        value: f64,
        /// What the field must be instead.
        expected: &'static str,
    },
    #[error(
        "no simulator serving instance {instance} (waited {waited_ms} ms): is eha-sim running?"
    )]
    /// No simulator served the instance within `connect_timeout`.
    NoSimulator {
        /// The instance the client tried to connect to.
        instance: InstanceName,
        /// How long the client waited [ms].
        waited_ms: u64,
    },
    #[error(
        "instance {instance} already has a client (only one may drive a simulator): \
         is another ehad connected?"
    )]
    /// Another client already writes the instance's `command` blackboard (a simulator
    /// serves one client at a time).
    InstanceBusy {
        /// The instance that is taken.
        instance: InstanceName,
    },
    #[error(
        "the simulator serving instance {instance} has an incompatible `{channel}` service \
         ({cause}): build eha-sim and ehad from the same sources"
    )]
    /// A service of the instance exists but with other settings or payload types: the
    /// simulator speaks another protocol version.
    Incompatible {
        /// The instance whose simulator is incompatible.
        instance: InstanceName,
        /// The service that did not match.
        channel: Channel,
        /// What iceoryx2 reported when opening it.
        cause: IpcCause,
    },
    #[error(
        "the simulator serving instance {instance} does not run in {} mode like this client: \
         give both the same backend.sim.mode",
        mode.name()
    )]
    /// The simulator runs in the other mode (its `eha.mode` attribute differs).
    ModeMismatch {
        /// The instance whose simulator runs in the other mode.
        instance: InstanceName,
        /// The mode this client expected.
        mode: ShmMode,
    },
    #[error("the simulator serving instance {instance} went away")]
    /// The simulator that served the instance exited or died after the client connected.
    SimulatorGone {
        /// The instance that lost its simulator.
        instance: InstanceName,
    },
    #[error("no sample {expected_seq} within {waited_ms} ms")]
    /// The simulator is alive but no sample arrived in time: in lockstep the period's sample
    /// did not come within `sample_timeout`; in real time no new sample came for that long.
    Timeout {
        /// Sequence number of the sample waited for.
        expected_seq: u64,
        /// How long the client waited [ms].
        waited_ms: u64,
    },
    #[error("sample sequence gap: expected {expected}, got {got}")]
    /// A sample arrived with another sequence number than the one expected (samples were
    /// lost or the simulator was reset); the client has resynchronised on it and reports
    /// the gap once.
    SequenceGap {
        /// Sequence number the client expected.
        expected: u64,
        /// Sequence number that arrived instead.
        got: u64,
    },
    #[error("`{op}` refused in state {state:?}: {needs}")]
    /// An operation was called in a lifecycle state that does not allow it.
    NotActive {
        /// The refused operation, e.g. `write`.
        op: &'static str,
        /// The state the rig was in.
        state: LifecycleState,
        /// What the operation requires, e.g. the state to reach first.
        needs: &'static str,
    },
    #[error("pump command {volts} V is not a finite number")]
    /// A pump command was NaN or infinite; nothing was sent.
    NonFiniteCommand {
        /// The rejected command [V].
        volts: f64,
    },
    #[error(
        "period {seq} is already commanded: in lockstep read the next sample before writing again"
    )]
    /// Lockstep: a second `write` in a period that already has its command; the period
    /// ends with the first one.
    AlreadyCommanded {
        /// The period that was already commanded.
        seq: u64,
    },
    #[error("iceoryx2 failure on `{channel}` while {op}: {cause}")]
    /// iceoryx2 failed underneath, for a reason other than those above.
    Ipc {
        /// The service the failure is about.
        channel: Channel,
        /// What the client was doing, e.g. `receiving`.
        op: &'static str,
        /// The iceoryx2 error.
        cause: IpcCause,
    },
}

impl crate::Error for ShmError {
    fn kind(&self) -> ErrorKind {
        match self {
            ShmError::NoSimulator { .. } | ShmError::SimulatorGone { .. } => {
                ErrorKind::Disconnected
            }
            ShmError::Timeout { .. } => ErrorKind::Timeout,
            ShmError::Incompatible { .. }
            | ShmError::SequenceGap { .. }
            | ShmError::NonFiniteCommand { .. }
            | ShmError::AlreadyCommanded { .. } => ErrorKind::InvalidData,
            ShmError::NotActive { .. } => ErrorKind::NotActive,
            ShmError::Ipc { .. } => ErrorKind::Io,
            ShmError::InvalidInstance { .. }
            | ShmError::InvalidConfig { .. }
            | ShmError::InstanceBusy { .. }
            | ShmError::ModeMismatch { .. } => ErrorKind::Other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error as _;

    #[test]
    fn instance_name_is_cut_at_a_char_boundary() {
        assert_eq!(InstanceName::new("eha").as_str(), "eha");
        let long = "é".repeat(40); // 80 bytes
        let cut = InstanceName::new(&long);
        assert_eq!(cut.as_str().len(), 64);
        assert!(long.starts_with(cut.as_str()));
    }

    #[test]
    fn no_simulator_names_the_instance_and_is_disconnected() {
        let e = ShmError::NoSimulator {
            instance: InstanceName::new("rig3"),
            waited_ms: 250,
        };
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        let s = e.to_string();
        assert!(s.contains("no simulator serving instance rig3"), "{s}");
        assert!(s.contains("is eha-sim running?"), "{s}");
    }
}
