//! [`ShmRig`]: the client side of the protocol in [`protocol`](super::protocol).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, EntryHandleMutError, Writer, WriterCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::BlackboardOpenError;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::{blackboard, event, publish_subscribe};

use super::error::{Channel, InstanceName, IpcCause, ShmError};
use super::liveness::{self, PeerHooks};
use super::protocol::{self, ServiceNames, ShmMode, ShmService};
use super::wait;
use crate::msg::{CommandKind, CommandMsg, SAMPLE_VALID, SampleMsg, TruthMsg};
use crate::pacing::RigPacing;
use crate::{
    Actuator, ErrorType, Lifecycle, LifecycleState, PositionSensor, Rig, Sample, SampleStatus,
    TruthState, TruthTap, Unsupported,
};

/// Settings of a [`ShmRig`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShmConfig {
    /// Names the services (`backend.sim.instance`).
    pub instance: String,
    /// Whether the simulator runs in lockstep or real time (`backend.sim.mode`); must match
    /// the simulator's, or `connect` fails with `ShmError::ModeMismatch`.
    pub mode: ShmMode,
    /// Encoder resolution [m per count] (`sensor.resolution`), to turn counts into metres.
    pub resolution_m: f64,
    /// How long `connect` waits for a simulator to serve the instance.
    pub connect_timeout: Duration,
    /// Lockstep: how long `read` waits for a sample; real time: how old the newest sample may
    /// get before `read` reports it.
    pub sample_timeout: Duration,
    /// Commands are clamped to +/- this before they are sent [V] (`actuator.max_volts`).
    pub max_volts: f64,
    /// Lockstep: how long `read` polls for the sample before it blocks on the wake-up event
    /// (see [`wait`](super::wait)); zero blocks at once. At most [`protocol::MAX_SPIN`].
    /// Spinning makes a lockstep period several times shorter but burns CPU for up to this
    /// long per wait; use zero when the daemon runs at SCHED_FIFO on the simulator's core.
    pub spin: Duration,
}

impl ShmConfig {
    /// [`protocol::DEFAULT_SPIN`].
    pub const DEFAULT_SPIN: Duration = protocol::DEFAULT_SPIN;
}

/// Pause between attempts while waiting for a simulator to appear.
const CONNECT_RETRY: Duration = Duration::from_millis(10);

type Sub<T> = Subscriber<ShmService, T, ()>;

/// The iceoryx2 client of `eha-sim`. Implements the HAL traits (hence `Rig`).
///
/// Lockstep (the rig paces the loop, [`RigPacing`]): every `write`/`write_safe` ends the
/// current period (the simulator advances one period and publishes the next sample);
/// `await_period` blocks until that sample has arrived and `read` returns it. Reading twice
/// in a period returns the same sample (same `seq`, `stale`); writing twice is refused
/// (`AlreadyCommanded`); `write_safe` after a `write` in the same period does nothing (the
/// plant only moves on a command, and the next one will be zero unless the rig is active
/// again). Real time (no rig pacing: the loop keeps time): `read` returns the newest sample
/// and `write` replaces the command the simulator holds.
///
/// `read`, `write`, `write_safe` and `truth` neither allocate nor log; only their error paths
/// (a timeout's check whether the simulator is still alive) may allocate.
pub struct ShmRig {
    /// Dropped first: stops the watcher before the ports go.
    peer_watch: Option<liveness::PeerWatch>,
    /// Raised by the watcher when the simulator is dead or gone.
    peer_gone: Arc<AtomicBool>,
    /// Longest single blocking wait in lockstep, so that `peer_gone` is looked at.
    peer_slice: Duration,
    cfg: ShmConfig,
    instance: InstanceName,
    state: LifecycleState,
    /// Latest sample received (lockstep: the current period's, once `awaiting` is false).
    current: Option<SampleMsg>,
    /// Lockstep: a command for `current` was sent and the next sample is not yet read.
    awaiting: bool,
    /// The sequence number `read` returned last (for `status.stale`).
    last_read: Option<u64>,
    /// Real time: when `current` last changed.
    last_new_sample: Instant,
    /// Truth of the latest period whose sample has been read.
    latest_truth: Option<TruthMsg>,
    /// Newest truth received for a period whose sample has not been read yet (lockstep: the
    /// simulator runs one period ahead of `read` after a `write`).
    pending_truth: Option<TruthMsg>,
    /// Samples dropped because they were older than the one expected.
    stale_samples: u64,
    /// Times a wait for a sample blocked on the wake-up event.
    blocked_waits: u64,
    /// Lockstep waits for a sample: spin `cfg.spin`, then block.
    sample_wait: wait::HybridWait,
    /// Serial of the last command sent.
    serial: u32,
    // Ports before services before the node: fields drop in declaration order.
    command_entry: EntryHandleMut<ShmService, u64, CommandMsg>,
    _command_writer: Writer<ShmService, u64>,
    command_wake: Notifier<ShmService>,
    sample_sub: Sub<SampleMsg>,
    truth_sub: Sub<TruthMsg>,
    sample_wake: Listener<ShmService>,
    command_board: blackboard::PortFactory<ShmService, u64>,
    sample_service: publish_subscribe::PortFactory<ShmService, SampleMsg, ()>,
    _truth_service: publish_subscribe::PortFactory<ShmService, TruthMsg, ()>,
    command_wake_service: event::PortFactory<ShmService>,
    _sample_wake_service: event::PortFactory<ShmService>,
    _node: Node<ShmService>,
}

impl ShmRig {
    /// Opens the services of `cfg.instance`, waiting up to `cfg.connect_timeout` for a
    /// simulator to serve them. No simulator: `Disconnected`.
    pub fn connect(cfg: ShmConfig) -> Result<ShmRig, ShmError> {
        let instance = InstanceName::new(&cfg.instance);
        validate(&cfg, instance)?;
        let names =
            ServiceNames::new(&cfg.instance).ok_or(ShmError::InvalidInstance { instance })?;
        let node = protocol::node(protocol::CLIENT_NODE_NAME).map_err(|e| ShmError::Ipc {
            channel: Channel::Command,
            op: "creating the node",
            cause: IpcCause::Node(e),
        })?;

        let started = Instant::now();
        let gave_up = || ShmError::NoSimulator {
            instance,
            waited_ms: started.elapsed().as_millis() as u64,
        };
        loop {
            match Services::open(&node, &names, instance, cfg.mode) {
                Ok(services) if services.simulator_ready() => {
                    return Self::with_services(cfg, instance, node, services);
                }
                Ok(_) | Err(OpenOutcome::Absent) => {}
                Err(OpenOutcome::Failed(e)) => return Err(e),
            }
            if started.elapsed() >= cfg.connect_timeout {
                return Err(gave_up());
            }
            std::thread::sleep(CONNECT_RETRY);
        }
    }

    fn with_services(
        cfg: ShmConfig,
        instance: InstanceName,
        node: Node<ShmService>,
        s: Services,
    ) -> Result<ShmRig, ShmError> {
        let ipc = |channel, op, cause| ShmError::Ipc { channel, op, cause };
        let command_writer = match s.command.writer_builder().create() {
            Ok(w) => w,
            Err(WriterCreateError::ExceedsMaxSupportedWriters) => {
                return Err(ShmError::InstanceBusy { instance });
            }
            Err(e) => {
                return Err(ipc(
                    Channel::Command,
                    "creating the writer",
                    IpcCause::Writer(e),
                ));
            }
        };
        let command_entry = match command_writer.entry::<CommandMsg>(&protocol::COMMAND_KEY) {
            Ok(e) => e,
            // The key or the value type differs: another protocol version.
            Err(e @ EntryHandleMutError::EntryDoesNotExist) => {
                return Err(ShmError::Incompatible {
                    instance,
                    channel: Channel::Command,
                    cause: IpcCause::Entry(e),
                });
            }
            Err(e) => {
                return Err(ipc(
                    Channel::Command,
                    "opening the entry",
                    IpcCause::Entry(e),
                ));
            }
        };
        let command_wake = s.command_wake.notifier_builder().create().map_err(|e| {
            ipc(
                Channel::CommandWake,
                "creating the notifier",
                IpcCause::Notifier(e),
            )
        })?;
        let sample_sub = s
            .sample
            .subscriber_builder()
            .buffer_size(protocol::SAMPLE_BUFFER)
            .create()
            .map_err(|e| {
                ipc(
                    Channel::Sample,
                    "creating the subscriber",
                    IpcCause::Subscriber(e),
                )
            })?;
        let truth_sub = s
            .truth
            .subscriber_builder()
            .buffer_size(protocol::SAMPLE_BUFFER)
            .create()
            .map_err(|e| {
                ipc(
                    Channel::Truth,
                    "creating the subscriber",
                    IpcCause::Subscriber(e),
                )
            })?;
        let sample_wake = s.sample_wake.listener_builder().create().map_err(|e| {
            ipc(
                Channel::SampleWake,
                "creating the listener",
                IpcCause::Listener(e),
            )
        })?;
        let sample_wait = wait::HybridWait::new(cfg.spin.min(cfg.sample_timeout));
        Ok(ShmRig {
            peer_watch: None,
            peer_gone: Arc::new(AtomicBool::new(false)),
            peer_slice: Duration::MAX,
            cfg,
            instance,
            state: LifecycleState::Unconfigured,
            current: None,
            awaiting: false,
            last_read: None,
            last_new_sample: Instant::now(),
            latest_truth: None,
            pending_truth: None,
            stale_samples: 0,
            blocked_waits: 0,
            sample_wait,
            serial: initial_serial(),
            command_entry,
            _command_writer: command_writer,
            command_wake,
            sample_sub,
            truth_sub,
            sample_wake,
            command_board: s.command,
            sample_service: s.sample,
            _truth_service: s.truth,
            command_wake_service: s.command_wake,
            _sample_wake_service: s.sample_wake,
            _node: node,
        })
    }

    /// The settings this rig was connected with.
    pub fn config(&self) -> &ShmConfig {
        &self.cfg
    }

    /// Samples dropped because they were older than the one expected.
    pub fn stale_samples(&self) -> u64 {
        self.stale_samples
    }

    /// Times a wait for a sample blocked on the wake-up event: with a spin window, after the
    /// window ran out or while backing off (see [`wait::HybridWait`]), a measure of whether
    /// `spin` pays; without, every wait that did not find the sample already there.
    pub fn blocked_waits(&self) -> u64 {
        self.blocked_waits
    }

    /// The last sample received, as the wire carried it.
    pub fn last_sample_msg(&self) -> Option<SampleMsg> {
        self.current
    }

    fn decode(&self, m: &SampleMsg) -> Sample {
        let valid = m.flags & SAMPLE_VALID != 0;
        Sample {
            seq: m.seq,
            t: m.t_ns as f64 * 1e-9,
            position: if valid {
                m.counts as f64 * self.cfg.resolution_m
            } else {
                f64::NAN
            },
            status: SampleStatus {
                valid,
                stale: self.last_read == Some(m.seq),
                device_fault: None,
            },
        }
    }

    /// Stores the command in the blackboard entry (a lock-free store, no allocation) and
    /// wakes the simulator.
    fn send(&mut self, kind: CommandKind, seq: u64, volts: f64) -> Result<(), ShmError> {
        self.serial = protocol::next_serial(self.serial);
        let cmd = CommandMsg {
            seq,
            volts,
            kind: kind as u32,
            serial: self.serial,
        };
        self.command_entry.update_with_copy(cmd);
        self.command_wake.notify().map_err(|e| ShmError::Ipc {
            channel: Channel::CommandWake,
            op: "notifying",
            cause: IpcCause::Notify(e),
        })?;
        Ok(())
    }

    /// Takes every queued sample; returns the newest, if any.
    fn drain_samples(&mut self) -> Result<Option<SampleMsg>, ShmError> {
        let mut newest = None;
        loop {
            match self.sample_sub.receive() {
                Ok(Some(s)) => newest = Some(*s.payload()),
                Ok(None) => return Ok(newest),
                Err(e) => {
                    return Err(ShmError::Ipc {
                        channel: Channel::Sample,
                        op: "receiving",
                        cause: IpcCause::Receive(e),
                    });
                }
            }
        }
    }

    /// Waits until the sample `expected` (or, with `run`, the first of that run) arrives:
    /// polls for up to `cfg.spin`, then blocks on the wake-up event (polling again after every
    /// wake-up), until `cfg.sample_timeout`.
    fn await_sample(&mut self, expected: u64, run: Option<u32>) -> Result<SampleMsg, ShmError> {
        let deadline = Instant::now() + self.cfg.sample_timeout;
        loop {
            if let Some(msg) = self.take_sample(expected, run)? {
                return Ok(msg);
            }
            if self.peer_gone.load(Ordering::Acquire) {
                return Err(ShmError::SimulatorGone {
                    instance: self.instance,
                });
            }
            // Taken apart so the poll can borrow the rest of `self` mutably.
            let listener = &self.sample_wake;
            let mut poll = || {
                take_sample_from(&self.sample_sub, &mut self.stale_samples, expected, run)
                    .transpose()
            };
            match self.sample_wait.before_blocking(listener, &mut poll) {
                Ok(Some(Ok(TakeOutcome::Expected(msg)))) => return Ok(msg),
                Ok(Some(Ok(TakeOutcome::Gap(msg)))) => return Err(self.resync(expected, msg)),
                Ok(Some(Err(e))) => return Err(e),
                Ok(None) => {}
                Err(e) => return Err(wait_error(e)),
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(self.timeout_or_gone(expected));
            }
            self.blocked_waits += 1;
            // In slices, so that the watcher's flag is seen within one.
            match self
                .sample_wake
                .timed_wait(|_| {}, (deadline - now).min(self.peer_slice))
            {
                // A signal for the daemon: keep waiting until the deadline, the daemon checks
                // its own flags when `read` returns.
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(wait_error(e)),
            }
        }
    }

    /// Takes queued samples up to the one `expected`: `Ok(Some)` once it is there, `Ok(None)`
    /// when the queue ran dry first, `SequenceGap` for a newer one.
    fn take_sample(
        &mut self,
        expected: u64,
        run: Option<u32>,
    ) -> Result<Option<SampleMsg>, ShmError> {
        match take_sample_from(&self.sample_sub, &mut self.stale_samples, expected, run)? {
            None => Ok(None),
            Some(TakeOutcome::Expected(msg)) => Ok(Some(msg)),
            Some(TakeOutcome::Gap(msg)) => Err(self.resync(expected, msg)),
        }
    }

    /// Resynchronises on what the simulator sent, and says so once.
    fn resync(&mut self, expected: u64, got: SampleMsg) -> ShmError {
        self.current = Some(got);
        self.awaiting = false;
        ShmError::SequenceGap {
            expected,
            got: got.seq,
        }
    }

    /// Error path only: tells a dead or departed simulator from a slow one.
    fn timeout_or_gone(&self, expected_seq: u64) -> ShmError {
        if !self.simulator_alive() {
            return ShmError::SimulatorGone {
                instance: self.instance,
            };
        }
        ShmError::Timeout {
            expected_seq,
            waited_ms: self.cfg.sample_timeout.as_millis() as u64,
        }
    }

    /// Reclaims dead nodes of the sample service, then checks that a simulator still
    /// publishes samples and listens for commands. Allocates; not for the hot path.
    pub fn simulator_alive(&self) -> bool {
        peer_alive(
            &self.sample_service,
            &self.command_board,
            &self.command_wake_service,
        )
    }

    /// Watches the simulator from a thread of its own every `interval` (one control period
    /// is right): once it is dead or gone, `read` fails with `SimulatorGone` at its next call
    /// (a lockstep wait looks every `interval`) and `on_gone` runs on the watcher thread.
    /// `dead` is asked first at every look (e.g. whether a spawned simulator process has
    /// exited, which is known at once; iceoryx2 reclaims a dead node only later). The loop
    /// thread pays one atomic load per `read`. `hooks.setup` runs first on the watcher
    /// thread (e.g. to give it real-time priority, so a loaded machine cannot starve it).
    pub fn watch_peer(&mut self, interval: Duration, hooks: PeerHooks) -> Result<(), ShmError> {
        let watch = liveness::spawn(
            self.instance,
            self.cfg.mode,
            interval,
            self.peer_gone.clone(),
            hooks,
        )?;
        self.peer_slice = interval.max(Duration::from_micros(100));
        self.peer_watch = Some(watch);
        Ok(())
    }

    /// Whether the watcher found the simulator gone.
    pub fn peer_gone(&self) -> bool {
        self.peer_gone.load(Ordering::Acquire)
    }

    fn require(
        &self,
        op: &'static str,
        ok: &[LifecycleState],
        needs: &'static str,
    ) -> Result<(), ShmError> {
        if ok.contains(&self.state) {
            Ok(())
        } else {
            Err(ShmError::NotActive {
                op,
                state: self.state,
                needs,
            })
        }
    }

    /// Sends a zero command unless the lockstep period is already commanded.
    fn command_zero(&mut self) -> Result<(), ShmError> {
        match self.cfg.mode {
            ShmMode::Realtime => {
                let seq = self.current.map_or(0, |c| c.seq);
                self.send(CommandKind::Drive, seq, 0.0)
            }
            ShmMode::Lockstep => {
                if self.awaiting {
                    return Ok(());
                }
                let Some(cur) = self.current else {
                    return Ok(());
                };
                self.send(CommandKind::Drive, cur.seq, 0.0)?;
                self.awaiting = true;
                Ok(())
            }
        }
    }
}

/// Dead nodes reclaimed, then: does a simulator still publish samples and listen for commands?
fn peer_alive(
    sample: &publish_subscribe::PortFactory<ShmService, SampleMsg, ()>,
    command: &blackboard::PortFactory<ShmService, u64>,
    command_wake: &event::PortFactory<ShmService>,
) -> bool {
    sample.try_cleanup_dead_nodes();
    command.try_cleanup_dead_nodes();
    sample.dynamic_config().number_of_publishers() > 0
        && command.dynamic_config().number_of_readers() > 0
        && command_wake.dynamic_config().number_of_listeners() > 0
}

/// What [`take_sample_from`] found in the queue.
enum TakeOutcome {
    Expected(SampleMsg),
    /// A sample newer than the one expected.
    Gap(SampleMsg),
}

/// Takes queued samples until the one wanted: with `run` (after a reset) the first of that
/// run, whatever its `seq` (others are dropped and counted); else the one `expected` (older
/// ones are dropped and counted, a newer one is a gap). `Ok(None)` when the queue runs dry
/// first.
fn take_sample_from(
    sub: &Sub<SampleMsg>,
    stale_samples: &mut u64,
    expected: u64,
    run: Option<u32>,
) -> Result<Option<TakeOutcome>, ShmError> {
    loop {
        let msg = match sub.receive() {
            Ok(Some(s)) => *s.payload(),
            Ok(None) => return Ok(None),
            Err(e) => {
                return Err(ShmError::Ipc {
                    channel: Channel::Sample,
                    op: "receiving",
                    cause: IpcCause::Receive(e),
                });
            }
        };
        if let Some(run) = run {
            if msg.run == run {
                return Ok(Some(TakeOutcome::Expected(msg)));
            }
            *stale_samples += 1;
            continue;
        }
        if msg.seq == expected {
            return Ok(Some(TakeOutcome::Expected(msg)));
        }
        if msg.seq < expected {
            *stale_samples += 1;
        } else {
            return Ok(Some(TakeOutcome::Gap(msg)));
        }
    }
}

fn wait_error(e: ListenerWaitError) -> ShmError {
    ShmError::Ipc {
        channel: Channel::SampleWake,
        op: "waiting",
        cause: IpcCause::Wait(e),
    }
}

fn validate(cfg: &ShmConfig, instance: InstanceName) -> Result<(), ShmError> {
    if !protocol::is_valid_instance(&cfg.instance) {
        return Err(ShmError::InvalidInstance { instance });
    }
    if !(cfg.resolution_m.is_finite() && cfg.resolution_m > 0.0) {
        return Err(ShmError::InvalidConfig {
            field: "resolution_m",
            value: cfg.resolution_m,
            expected: "a finite resolution > 0 m per count",
        });
    }
    if !(cfg.max_volts.is_finite() && cfg.max_volts > 0.0) {
        return Err(ShmError::InvalidConfig {
            field: "max_volts",
            value: cfg.max_volts,
            expected: "a finite voltage > 0 V",
        });
    }
    if cfg.sample_timeout.is_zero() {
        return Err(ShmError::InvalidConfig {
            field: "sample_timeout",
            value: 0.0,
            expected: "a duration > 0",
        });
    }
    if cfg.spin > protocol::MAX_SPIN {
        return Err(ShmError::InvalidConfig {
            field: "spin",
            value: cfg.spin.as_secs_f64(),
            expected: "at most 0.01 s (0: block at once)",
        });
    }
    Ok(())
}

/// The five services of an instance, opened with the simulator's QoS.
pub(super) struct Services {
    command: blackboard::PortFactory<ShmService, u64>,
    command_wake: event::PortFactory<ShmService>,
    sample: publish_subscribe::PortFactory<ShmService, SampleMsg, ()>,
    truth: publish_subscribe::PortFactory<ShmService, TruthMsg, ()>,
    sample_wake: event::PortFactory<ShmService>,
}

pub(super) enum OpenOutcome {
    /// Not (yet) served: keep waiting.
    Absent,
    Failed(ShmError),
}

impl Services {
    pub(super) fn open(
        node: &Node<ShmService>,
        names: &ServiceNames,
        instance: InstanceName,
        mode: ShmMode,
    ) -> Result<Self, OpenOutcome> {
        let ps = |channel, e| pubsub_open_outcome(instance, channel, e);
        let ev = |channel, e| event_open_outcome(instance, channel, e);
        let command = protocol::command_board_opener(
            node.service_builder(&names.command).blackboard_opener(),
        )
        .open()
        .map_err(|e| board_open_outcome(instance, e))?;
        let command_wake = protocol::wake_qos(node.service_builder(&names.command_wake).event())
            .open()
            .map_err(|e| ev(Channel::CommandWake, e))?;
        let sample = protocol::sample_qos(
            node.service_builder(&names.sample)
                .publish_subscribe::<SampleMsg>(),
        )
        .open_with_attributes(&protocol::mode_attribute(mode))
        .map_err(|e| match e {
            PublishSubscribeOpenError::IncompatibleAttributes => {
                OpenOutcome::Failed(ShmError::ModeMismatch { instance, mode })
            }
            e => ps(Channel::Sample, e),
        })?;
        let truth = protocol::truth_qos(
            node.service_builder(&names.truth)
                .publish_subscribe::<TruthMsg>(),
        )
        .open()
        .map_err(|e| ps(Channel::Truth, e))?;
        let sample_wake = protocol::wake_qos(node.service_builder(&names.sample_wake).event())
            .open()
            .map_err(|e| ev(Channel::SampleWake, e))?;
        Ok(Self {
            command,
            command_wake,
            sample,
            truth,
            sample_wake,
        })
    }

    /// Reclaims dead nodes, then checks that a simulator still publishes samples and listens
    /// for commands. Allocates; not for the loop thread.
    pub(super) fn peer_alive(&self) -> bool {
        peer_alive(&self.sample, &self.command, &self.command_wake)
    }

    /// The simulator creates its services first and its ports after: wait for the ports.
    fn simulator_ready(&self) -> bool {
        self.command.dynamic_config().number_of_readers() > 0
            && self.command_wake.dynamic_config().number_of_listeners() > 0
            && self.sample.dynamic_config().number_of_publishers() > 0
            && self.truth.dynamic_config().number_of_publishers() > 0
    }
}

fn board_open_outcome(instance: InstanceName, e: BlackboardOpenError) -> OpenOutcome {
    use BlackboardOpenError as E;
    let channel = Channel::Command;
    match e {
        E::DoesNotExist | E::HangsInCreation | E::IsMarkedForDestruction | E::Interrupt => {
            OpenOutcome::Absent
        }
        E::IncompatibleKeys
        | E::IncompatibleAttributes
        | E::IncompatibleMessagingPattern
        | E::DoesNotSupportRequestedAmountOfReaders
        | E::DoesNotSupportRequestedAmountOfNodes
        | E::VersionMismatch => OpenOutcome::Failed(ShmError::Incompatible {
            instance,
            channel,
            cause: IpcCause::OpenBoard(e),
        }),
        _ => OpenOutcome::Failed(ShmError::Ipc {
            channel,
            op: "opening the service",
            cause: IpcCause::OpenBoard(e),
        }),
    }
}

/// A serial unlikely to equal the last one a previous client left in the entry.
fn initial_serial() -> u32 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    std::process::id().wrapping_mul(2_654_435_761) ^ nanos
}

fn pubsub_open_outcome(
    instance: InstanceName,
    channel: Channel,
    e: PublishSubscribeOpenError,
) -> OpenOutcome {
    use PublishSubscribeOpenError as E;
    match e {
        // Not there yet, half created, or being torn down by a departing simulator.
        E::DoesNotExist | E::HangsInCreation | E::IsMarkedForDestruction | E::Interrupt => {
            OpenOutcome::Absent
        }
        E::IncompatibleTypes
        | E::IncompatibleMessagingPattern
        | E::IncompatibleAttributes
        | E::DoesNotSupportRequestedMinBufferSize
        | E::DoesNotSupportRequestedMinHistorySize
        | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
        | E::DoesNotSupportRequestedAmountOfPublishers
        | E::DoesNotSupportRequestedAmountOfSubscribers
        | E::DoesNotSupportRequestedAmountOfNodes
        | E::IncompatibleOverflowBehavior
        | E::VersionMismatch => OpenOutcome::Failed(ShmError::Incompatible {
            instance,
            channel,
            cause: IpcCause::OpenService(e),
        }),
        _ => OpenOutcome::Failed(ShmError::Ipc {
            channel,
            op: "opening the service",
            cause: IpcCause::OpenService(e),
        }),
    }
}

fn event_open_outcome(instance: InstanceName, channel: Channel, e: EventOpenError) -> OpenOutcome {
    use EventOpenError as E;
    match e {
        E::DoesNotExist | E::HangsInCreation | E::IsMarkedForDestruction | E::Interrupt => {
            OpenOutcome::Absent
        }
        E::IncompatibleMessagingPattern
        | E::IncompatibleAttributes
        | E::IncompatibleDeadline
        | E::IncompatibleNotifierCreatedEvent
        | E::IncompatibleNotifierDroppedEvent
        | E::IncompatibleNotifierDeadEvent
        | E::DoesNotSupportRequestedAmountOfNotifiers
        | E::DoesNotSupportRequestedAmountOfListeners
        | E::DoesNotSupportRequestedMaxEventId
        | E::DoesNotSupportRequestedAmountOfNodes
        | E::VersionMismatch => OpenOutcome::Failed(ShmError::Incompatible {
            instance,
            channel,
            cause: IpcCause::OpenEvent(e),
        }),
        _ => OpenOutcome::Failed(ShmError::Ipc {
            channel,
            op: "opening the service",
            cause: IpcCause::OpenEvent(e),
        }),
    }
}

impl core::fmt::Debug for ShmRig {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ShmRig")
            .field("cfg", &self.cfg)
            .field("state", &self.state)
            .field("current", &self.current)
            .field("awaiting", &self.awaiting)
            .field("stale_samples", &self.stale_samples)
            .field("blocked_waits", &self.blocked_waits)
            .finish_non_exhaustive()
    }
}

impl ErrorType for ShmRig {
    type Error = ShmError;
}

const OPEN_STATES: [LifecycleState; 2] = [LifecycleState::Inactive, LifecycleState::Active];

impl PositionSensor for ShmRig {
    fn read(&mut self) -> Result<Sample, ShmError> {
        self.require("read", &OPEN_STATES, "configure the rig first")?;
        if self.peer_gone.load(Ordering::Acquire) {
            return Err(ShmError::SimulatorGone {
                instance: self.instance,
            });
        }
        if self.cfg.mode == ShmMode::Realtime {
            let now = Instant::now();
            match self.drain_samples()? {
                Some(m) => {
                    self.current = Some(m);
                    self.last_new_sample = now;
                }
                None if now.duration_since(self.last_new_sample) > self.cfg.sample_timeout => {
                    let expected = self.current.map_or(0, |c| c.seq + 1);
                    return Err(self.timeout_or_gone(expected));
                }
                None => {}
            }
        }
        match self.current {
            Some(m) => {
                let sample = self.decode(&m);
                self.last_read = Some(sample.seq);
                Ok(sample)
            }
            None => Err(ShmError::Timeout {
                expected_seq: 0,
                waited_ms: 0,
            }),
        }
    }
}

impl RigPacing for ShmRig {
    /// Lockstep: waits for the sample of the period the last command started.
    fn await_period(&mut self) -> Result<(), ShmError> {
        self.require("await_period", &OPEN_STATES, "configure the rig first")?;
        if self.peer_gone.load(Ordering::Acquire) {
            return Err(ShmError::SimulatorGone {
                instance: self.instance,
            });
        }
        if self.cfg.mode == ShmMode::Lockstep && self.awaiting {
            let expected = self.current.map_or(0, |c| c.seq + 1);
            let msg = self.await_sample(expected, None)?;
            self.current = Some(msg);
            self.awaiting = false;
        }
        Ok(())
    }
}

impl Rig for ShmRig {
    type Enable<'a> = Unsupported<ShmError>;
    type Estop<'a> = Unsupported<ShmError>;
    type Truth<'a> = &'a mut ShmRig;
    type Pacing<'a> = &'a mut ShmRig;

    fn enable_output(&mut self) -> Option<Self::Enable<'_>> {
        None
    }
    fn estop_input(&mut self) -> Option<Self::Estop<'_>> {
        None
    }
    fn truth_tap(&mut self) -> Option<Self::Truth<'_>> {
        Some(self)
    }
    /// Only in lockstep: in real time the simulator runs on its own clock and the loop
    /// keeps time.
    fn rig_pacing(&mut self) -> Option<Self::Pacing<'_>> {
        (self.cfg.mode == ShmMode::Lockstep).then_some(self)
    }
}

impl Actuator for ShmRig {
    fn write(&mut self, volts: f64) -> Result<(), ShmError> {
        self.require("write", &[LifecycleState::Active], "activate the rig first")?;
        if !volts.is_finite() {
            return Err(ShmError::NonFiniteCommand { volts });
        }
        let volts = volts.clamp(-self.cfg.max_volts, self.cfg.max_volts);
        let seq = self.current.map_or(0, |c| c.seq);
        match self.cfg.mode {
            ShmMode::Lockstep => {
                if self.awaiting {
                    return Err(ShmError::AlreadyCommanded { seq });
                }
                self.send(CommandKind::Drive, seq, volts)?;
                self.awaiting = true;
                Ok(())
            }
            ShmMode::Realtime => self.send(CommandKind::Drive, seq, volts),
        }
    }

    fn write_safe(&mut self) -> Result<(), ShmError> {
        match self.state {
            LifecycleState::Finalized => Err(ShmError::NotActive {
                op: "write_safe",
                state: self.state,
                needs: "an open rig (this one is shut down)",
            }),
            _ => self.command_zero(),
        }
    }
}

impl Lifecycle for ShmRig {
    fn state(&self) -> LifecycleState {
        self.state
    }

    /// Unconfigured or inactive -> inactive: resets the plant and waits for sample 0 (so a
    /// configured rig always has a sample). From inactive this starts a new run.
    fn configure(&mut self) -> Result<(), ShmError> {
        self.require(
            "configure",
            &[LifecycleState::Unconfigured, LifecycleState::Inactive],
            "an unconfigured or inactive rig",
        )?;
        // Drop what an earlier run left queued, then reset.
        self.drain_samples()?;
        while let Ok(Some(_)) = self.truth_sub.receive() {}
        self.latest_truth = None;
        self.pending_truth = None;
        self.send(CommandKind::Reset, 0, 0.0)?;
        // The run this reset starts is the one stamped with its serial.
        let first = self.await_sample(0, Some(self.serial))?;
        self.current = Some(first);
        self.awaiting = false;
        self.last_read = None;
        self.last_new_sample = Instant::now();
        self.state = LifecycleState::Inactive;
        Ok(())
    }

    fn activate(&mut self) -> Result<(), ShmError> {
        self.require("activate", &OPEN_STATES, "configure the rig first")?;
        self.state = LifecycleState::Active;
        Ok(())
    }

    /// Active -> inactive. Real time: commands zero. Lockstep: the plant only moves on a
    /// command and `write` is now refused, so nothing needs sending.
    fn deactivate(&mut self) -> Result<(), ShmError> {
        self.require("deactivate", &OPEN_STATES, "configure the rig first")?;
        self.state = LifecycleState::Inactive;
        if self.cfg.mode == ShmMode::Realtime {
            self.command_zero()?;
        }
        Ok(())
    }

    /// Any -> finalized: commands zero (real time) and asks the simulator to exit.
    fn shutdown(&mut self) -> Result<(), ShmError> {
        // The simulator leaves because we tell it to: no longer a loss to report.
        self.peer_watch = None;
        if self.state == LifecycleState::Finalized {
            return Ok(());
        }
        self.state = LifecycleState::Finalized;
        if self.cfg.mode == ShmMode::Realtime {
            // Best effort: the simulator exits on the next message anyway.
            let _ = self.send(CommandKind::Drive, 0, 0.0);
        }
        self.send(CommandKind::Shutdown, 0, 0.0)
    }
}

impl TruthTap for ShmRig {
    /// The truth of the period of the last sample read (never one ahead of it), so that
    /// truth and sample line up as with the in-process rig.
    fn truth(&mut self) -> Option<TruthState> {
        let current = self.current.map(|c| c.seq);
        let due = |t: &TruthMsg| current.is_some_and(|c| t.seq <= c);
        while let Ok(Some(s)) = self.truth_sub.receive() {
            let t = *s.payload();
            if t.seq == 0 {
                // A reset: whatever came before belongs to the previous run.
                self.latest_truth = None;
                self.pending_truth = None;
            }
            if due(&t) {
                self.latest_truth = Some(t);
            } else {
                self.pending_truth = Some(t);
            }
        }
        if let Some(p) = self.pending_truth
            && due(&p)
        {
            if self.latest_truth.is_none_or(|l| p.seq >= l.seq) {
                self.latest_truth = Some(p);
            }
            self.pending_truth = None;
        }
        self.latest_truth.map(|t| TruthState {
            seq: t.seq,
            x: t.x,
            v: t.v,
            p1: t.p1,
            p2: t.p2,
            u_applied: t.u_applied,
        })
    }
}
