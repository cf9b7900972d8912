//! The shared-memory protocol between `ehad` (through [`ShmRig`](super::ShmRig)) and `eha-sim`:
//! service names, QoS, and the iceoryx2 service flavour. Both processes build their services
//! through these functions, so their settings cannot drift apart.
//!
//! Services of instance `I` (the messaging pattern is part of an iceoryx2 service's identity,
//! but distinct names keep `iox2 service list` readable):
//!
//! | name                  | pattern    | payload           | writer -> reader |
//! |-----------------------|------------|-------------------|------------------|
//! | `eha/I/command`       | blackboard | `CommandMsg` (key 0) | daemon -> sim    |
//! | `eha/I/command/wake`  | event      |                   | daemon -> sim    |
//! | `eha/I/sample`        | pub-sub    | `SampleMsg`       | sim -> daemon    |
//! | `eha/I/truth`         | pub-sub    | `TruthMsg`        | sim -> daemon    |
//! | `eha/I/sample/wake`   | event      |                   | sim -> daemon    |
//!
//! The command is a latest-value entry (a blackboard), not a queue: the real-time simulator
//! holds the newest command, which is what a blackboard is; in lockstep there is never more
//! than one command in flight (the client waits for the answer before the next). And a
//! blackboard update is a lock-free store, while an iceoryx2 0.10 publisher allocates a small
//! shared state for every loaned sample, which the daemon's loop thread must not do. Each
//! command carries a fresh `serial`, so the simulator acts on each exactly once.
//!
//! Lockstep: the sim waits on `command/wake` (spinning on the entry first, see
//! [`wait`](super::wait)). `Reset` resets the plant and publishes truth
//! then sample with seq 0; `Drive { seq: k }` applies the volts for one period and publishes
//! truth then sample with seq k + 1 (a `Drive` whose seq is not the sim's current seq is
//! stale and ignored); `Shutdown` makes it exit 0. Every publication is followed by one
//! notification on `sample/wake`, and every command by one on `command/wake`, whether or not
//! the peer is spinning: the data always comes first, the notification after.
//!
//! Real time: the sim free-runs at the plant rate on an absolute clock, holding the last
//! `Drive`'s volts and publishing truth and sample every period with its own seq (`Reset`
//! restarts it at 0).
//!
//! The sample service carries the attribute `eha.mode` = `lockstep` | `realtime`; a client
//! that expects the other mode fails to open it (`ShmError::ModeMismatch`).
//!
//! Peers: the sim counts the writers of `command` (at most one: a second client is refused);
//! once a client has connected, a count of zero (the client dropped its rig, or died and its
//! node was reclaimed) makes it exit 0.

use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::{blackboard, event, publish_subscribe};

use crate::msg::{CommandKind, CommandMsg, SampleMsg, TruthMsg};

/// The iceoryx2 service flavour of both processes. The thread-safe variant, because the HAL's
/// `Rig` must be `Send` (the daemon builds it on one thread and runs the loop on another);
/// its ports take an uncontended mutex that only the loop thread ever touches.
pub type ShmService = ipc_threadsafe::Service;

/// Longest accepted instance name.
pub const MAX_INSTANCE_LEN: usize = 64;

/// How the simulator advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShmMode {
    /// One plant period per command; `read` blocks until the period's sample arrives.
    Lockstep,
    /// The simulator free-runs on its own clock; `read` returns the newest sample.
    Realtime,
}

impl ShmMode {
    /// The mode as the `eha.mode` attribute and the configuration spell it: `lockstep` or
    /// `realtime`.
    pub fn name(self) -> &'static str {
        match self {
            ShmMode::Lockstep => "lockstep",
            ShmMode::Realtime => "realtime",
        }
    }
}

/// Attribute of `eha/I/sample` that says how the simulator runs, so that a client of the
/// other mode fails to open it instead of misreading the protocol.
pub const MODE_ATTRIBUTE: &str = "eha.mode";

/// The simulator defines, and a client requires, [`MODE_ATTRIBUTE`] = `mode.name()`.
pub fn mode_attribute(mode: ShmMode) -> AttributeVerifier {
    let with = || -> Option<AttributeVerifier> {
        let key = MODE_ATTRIBUTE.try_into().ok()?;
        let value = mode.name().try_into().ok()?;
        AttributeVerifier::new().require(&key, &value).ok()
    };
    // Short constant strings always fit; the unit test checks it.
    with().unwrap_or_default()
}

/// Key of the one entry of the `command` blackboard.
pub const COMMAND_KEY: u64 = 0;
/// What the command entry holds before a client writes; clients never send serial 0.
pub const NO_COMMAND: CommandMsg = CommandMsg {
    seq: 0,
    volts: 0.0,
    kind: CommandKind::Drive as u32,
    serial: 0,
};
/// Readers of the command entry (the simulator, and a spare for diagnostics).
pub const MAX_COMMAND_READERS: usize = 2;
/// Capacity of the sample and truth queues at a client (safe overflow: the oldest is dropped).
pub const SAMPLE_BUFFER: usize = 8;
/// Readers of samples and truth (the daemon plus observers such as a recorder).
pub const MAX_SAMPLE_READERS: usize = 4;
/// Ports per event service (a spare one for iceoryx2's own dead-node notification).
pub const MAX_EVENT_PORTS: usize = 4;
/// Default spin window of a lockstep wait, on both sides (see [`wait`](super::wait)): covers
/// the simulator's plant step (~3 us) and a daemon period's work with room to spare, and is
/// short enough that an idle or preempted peer costs little CPU.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(50);
/// Longest accepted spin window: longer ones buy nothing and burn CPU.
pub const MAX_SPIN: Duration = Duration::from_millis(10);

/// Node name of the simulator process.
pub const SIM_NODE_NAME: &str = "eha-sim";
/// Node name of a client process.
pub const CLIENT_NODE_NAME: &str = "eha-hal-shm";

/// Whether `instance` may name a set of services: 1 to 64 characters from `A-Z a-z 0-9 _ -`
/// (the alphabet `eha-config` accepts for `backend.sim.instance`).
pub fn is_valid_instance(instance: &str) -> bool {
    !instance.is_empty()
        && instance.len() <= MAX_INSTANCE_LEN
        && instance
            .bytes()
            .all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-')
}

/// The names of all services of one instance.
#[derive(Debug, Clone)]
pub struct ServiceNames {
    /// `eha/I/command`: the blackboard holding the latest `CommandMsg` (daemon -> sim).
    pub command: ServiceName,
    /// `eha/I/command/wake`: the event notified after every command (daemon -> sim).
    pub command_wake: ServiceName,
    /// `eha/I/sample`: the publish-subscribe service of `SampleMsg` (sim -> daemon).
    pub sample: ServiceName,
    /// `eha/I/truth`: the publish-subscribe service of `TruthMsg` (sim -> daemon).
    pub truth: ServiceName,
    /// `eha/I/sample/wake`: the event notified after every publication (sim -> daemon).
    pub sample_wake: ServiceName,
}

impl ServiceNames {
    /// `None` when `instance` is not valid (see [`is_valid_instance`]).
    pub fn new(instance: &str) -> Option<Self> {
        if !is_valid_instance(instance) {
            return None;
        }
        let name = |suffix: &str| ServiceName::new(&format!("eha/{instance}/{suffix}")).ok();
        Some(Self {
            command: name("command")?,
            command_wake: name("command/wake")?,
            sample: name("sample")?,
            truth: name("truth")?,
            sample_wake: name("sample/wake")?,
        })
    }
}

/// `eha/I/command` as the simulator creates it: one entry, [`NO_COMMAND`] at key
/// [`COMMAND_KEY`]. A blackboard has exactly one writer: the one client.
pub fn command_board_creator<S: iceoryx2::service::Service>(
    b: blackboard::Creator<u64, S>,
) -> blackboard::Creator<u64, S> {
    b.max_readers(MAX_COMMAND_READERS)
        .add::<CommandMsg>(COMMAND_KEY, NO_COMMAND)
}

/// `eha/I/command` as a client opens it.
pub fn command_board_opener<S: iceoryx2::service::Service>(
    b: blackboard::Opener<u64, S>,
) -> blackboard::Opener<u64, S> {
    b.max_readers(MAX_COMMAND_READERS)
}

/// The next command serial after `s` (never 0, the serial of [`NO_COMMAND`]).
pub fn next_serial(s: u32) -> u32 {
    match s.wrapping_add(1) {
        0 => 1,
        n => n,
    }
}

/// QoS of `eha/I/sample`.
pub fn sample_qos<S: iceoryx2::service::Service>(
    b: publish_subscribe::Builder<SampleMsg, (), S>,
) -> publish_subscribe::Builder<SampleMsg, (), S> {
    b.max_publishers(1)
        .max_subscribers(MAX_SAMPLE_READERS)
        .subscriber_max_buffer_size(SAMPLE_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
}

/// QoS of `eha/I/truth`.
pub fn truth_qos<S: iceoryx2::service::Service>(
    b: publish_subscribe::Builder<TruthMsg, (), S>,
) -> publish_subscribe::Builder<TruthMsg, (), S> {
    b.max_publishers(1)
        .max_subscribers(MAX_SAMPLE_READERS)
        .subscriber_max_buffer_size(SAMPLE_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
}

/// QoS of both wake-up event services.
pub fn wake_qos<S: iceoryx2::service::Service>(b: event::Builder<S>) -> event::Builder<S> {
    b.max_notifiers(MAX_EVENT_PORTS)
        .max_listeners(MAX_EVENT_PORTS)
}

/// A node with iceoryx2's signal handling disabled (the daemon and the simulator handle
/// SIGINT/SIGTERM themselves) and iceoryx2's built-in default configuration. Never a config
/// file: iceoryx2 looks for one relative to the working directory first, so two processes
/// started from different directories could otherwise disagree on where shared memory lives.
pub fn node(name: &str) -> Result<Node<ShmService>, iceoryx2::node::NodeCreationFailure> {
    let builder = NodeBuilder::new()
        .config(&Config::default())
        .signal_handling_mode(SignalHandlingMode::Disabled);
    match NodeName::new(name) {
        Ok(n) => builder.name(&n).create::<ShmService>(),
        Err(_) => builder.create::<ShmService>(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_alphabet_matches_the_config_rule() {
        assert!(is_valid_instance("eha"));
        assert!(is_valid_instance("t_123-abc"));
        assert!(is_valid_instance(&"a".repeat(64)));
        assert!(!is_valid_instance(""));
        assert!(!is_valid_instance(&"a".repeat(65)));
        assert!(!is_valid_instance("a/b"));
        assert!(!is_valid_instance("a b"));
        assert!(!is_valid_instance("é"));
    }

    #[test]
    fn the_mode_attribute_is_required() {
        for mode in [ShmMode::Lockstep, ShmMode::Realtime] {
            let v = mode_attribute(mode);
            let attrs = v.required_attributes();
            assert_eq!(attrs.number_of_attributes(), 1);
            let key = MODE_ATTRIBUTE.try_into().unwrap();
            assert_eq!(attrs.key_value(&key, 0).unwrap().to_string(), mode.name());
        }
    }

    #[test]
    fn serials_skip_the_initial_value() {
        assert_eq!(next_serial(1), 2);
        assert_eq!(next_serial(u32::MAX), 1);
        assert_eq!(NO_COMMAND.serial, 0);
    }

    #[test]
    fn service_names_carry_the_instance() {
        let n = ServiceNames::new("rig7").unwrap();
        assert_eq!(n.command.as_str(), "eha/rig7/command");
        assert_eq!(n.command_wake.as_str(), "eha/rig7/command/wake");
        assert_eq!(n.sample.as_str(), "eha/rig7/sample");
        assert_eq!(n.truth.as_str(), "eha/rig7/truth");
        assert_eq!(n.sample_wake.as_str(), "eha/rig7/sample/wake");
        assert!(ServiceNames::new("no/slash").is_none());
    }
}
