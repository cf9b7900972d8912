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
    Command,
    CommandWake,
    Sample,
    Truth,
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
    Node(NodeCreationFailure),
    OpenBoard(BlackboardOpenError),
    OpenService(PublishSubscribeOpenError),
    OpenEvent(EventOpenError),
    Writer(WriterCreateError),
    Entry(EntryHandleMutError),
    Subscriber(SubscriberCreateError),
    Notifier(NotifierCreateError),
    Listener(ListenerCreateError),
    Receive(ReceiveError),
    Notify(NotifierNotifyError),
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
    InvalidInstance { instance: InstanceName },
    #[error("shm config `{field}` = {value}: expected {expected}")]
    InvalidConfig {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "no simulator serving instance {instance} (waited {waited_ms} ms): is eha-sim running?"
    )]
    NoSimulator {
        instance: InstanceName,
        waited_ms: u64,
    },
    #[error(
        "instance {instance} already has a client (only one may drive a simulator): \
         is another ehad connected?"
    )]
    InstanceBusy { instance: InstanceName },
    #[error(
        "the simulator serving instance {instance} has an incompatible `{channel}` service \
         ({cause}): build eha-sim and ehad from the same sources"
    )]
    Incompatible {
        instance: InstanceName,
        channel: Channel,
        cause: IpcCause,
    },
    #[error(
        "the simulator serving instance {instance} does not run in {} mode like this client: \
         give both the same backend.sim.mode",
        mode.name()
    )]
    ModeMismatch {
        instance: InstanceName,
        mode: ShmMode,
    },
    #[error("the simulator serving instance {instance} went away")]
    SimulatorGone { instance: InstanceName },
    #[error("no sample {expected_seq} within {waited_ms} ms")]
    Timeout { expected_seq: u64, waited_ms: u64 },
    #[error("sample sequence gap: expected {expected}, got {got}")]
    SequenceGap { expected: u64, got: u64 },
    #[error("`{op}` refused in state {state:?}: {needs}")]
    NotActive {
        op: &'static str,
        state: LifecycleState,
        needs: &'static str,
    },
    #[error("pump command {volts} V is not a finite number")]
    NonFiniteCommand { volts: f64 },
    #[error(
        "period {seq} is already commanded: in lockstep read the next sample before writing again"
    )]
    AlreadyCommanded { seq: u64 },
    #[error("iceoryx2 failure on `{channel}` while {op}: {cause}")]
    Ipc {
        channel: Channel,
        op: &'static str,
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
