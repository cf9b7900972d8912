//! [`SimServer`]: serves a [`SimRig`] over iceoryx2 with the protocol of
//! `eha_hal::shm::protocol` (lockstep or real time), until it is told to stop or its client
//! goes away.

use std::time::{Duration, Instant};

use eha_hal::msg::{CommandKind, CommandMsg, SampleMsg, TruthMsg};
use eha_hal::shm::ShmMode;
use eha_hal::shm::protocol::{self, ServiceNames, ShmService};
use eha_hal::shm::wait;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::BlackboardCreateError;
use iceoryx2::service::port_factory::{blackboard, event, publish_subscribe};
use thiserror::Error;
use tracing::{info, warn};

use crate::rig::{Output, SimRig};
use crate::signal;
use crate::timing::AbsoluteClock;

/// How the server runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeConfig {
    /// Names the services.
    pub instance: String,
    /// Lockstep (one period per command) or real time (free-running on the plant clock).
    pub mode: ShmMode,
    /// Lockstep: exit when a connected client has sent nothing for this long (`None`: never).
    pub peer_timeout: Option<Duration>,
    /// How often the server looks for a departed client (and, idle, for a stop signal).
    pub liveness_interval: Duration,
    /// Lockstep: how long to poll the command entry before blocking on the wake-up event
    /// (see `eha_hal::shm::wait`); zero blocks at once. At most `protocol::MAX_SPIN`.
    pub spin: Duration,
}

/// Why the server stopped; all of them are a clean exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitReason {
    /// The client sent `Shutdown`.
    Shutdown,
    /// SIGINT or SIGTERM.
    Signal(i32),
    /// The client that had connected is gone (dropped its rig, or died).
    PeerGone,
    /// Lockstep: the connected client sent nothing for `peer_timeout`.
    PeerTimeout,
}

/// Why the server could not start or go on.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimServeError {
    /// The instance name (given here) is empty, too long or has characters outside
    /// `A-Z a-z 0-9 _ -`.
    #[error("instance name {0:?}: expected 1 to 64 characters from A-Z a-z 0-9 _ -")]
    InvalidInstance(String),
    /// The services of the instance (given here) exist already: another eha-sim serves it,
    /// or a client still holds the services of one that has not exited.
    #[error(
        "instance {0} is already served by another eha-sim (or a client still holds the \
         services of one that has not exited)"
    )]
    AlreadyServed(String),
    /// iceoryx2 failed underneath.
    #[error("instance {instance}: iceoryx2 failure while {op}: {detail}")]
    Ipc {
        /// The instance being served.
        instance: String,
        /// What the server was doing, e.g. `creating the node`.
        op: &'static str,
        /// The iceoryx2 error, formatted.
        detail: String,
    },
    /// A duration of [`ServeConfig`] that must be positive is zero (its name is given).
    #[error("{0} must be longer than zero")]
    ZeroDuration(&'static str),
    /// The spin window is longer than `protocol::MAX_SPIN`.
    #[error("spin window {spin_us} us: expected at most {max_us} us (0: block at once)")]
    SpinTooLong {
        /// The requested window [us].
        spin_us: u128,
        /// The longest accepted window [us].
        max_us: u128,
    },
}

/// Counters of a serving run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Plant periods stepped.
    pub periods: u64,
    /// `Reset` commands acted on.
    pub resets: u64,
    /// Lockstep `Drive`s whose seq was not the current one (ignored).
    pub stale_commands: u64,
    /// Commands with an unknown kind (ignored).
    pub unknown_commands: u64,
    /// Real time: periods whose deadline had already passed by more than a period.
    pub overruns: u64,
}

/// Warnings about ignored commands stop after this many (the counters go on).
const MAX_COMMAND_WARNINGS: u64 = 10;

/// The serving side: the rig and its ports.
pub struct SimServer {
    cfg: ServeConfig,
    rig: SimRig,
    stats: ServeStats,
    client_connected: bool,
    /// Serial of the last command acted on.
    /// The serial of the `Reset` that started the current run, stamped on every sample.
    run: u32,
    last_serial: u32,
    /// Lockstep waits for a command: spin `cfg.spin`, then block.
    command_wait: wait::HybridWait,
    // Ports before services before the node: fields drop in declaration order.
    command_entry: EntryHandle<ShmService, u64, CommandMsg>,
    _command_reader: Reader<ShmService, u64>,
    command_wake: Listener<ShmService>,
    sample_pub: Publisher<ShmService, SampleMsg, ()>,
    truth_pub: Publisher<ShmService, TruthMsg, ()>,
    sample_wake: Notifier<ShmService>,
    command_board: blackboard::PortFactory<ShmService, u64>,
    _sample_service: publish_subscribe::PortFactory<ShmService, SampleMsg, ()>,
    _truth_service: publish_subscribe::PortFactory<ShmService, TruthMsg, ()>,
    _command_wake_service: event::PortFactory<ShmService>,
    _sample_wake_service: event::PortFactory<ShmService>,
    _node: Node<ShmService>,
}

impl core::fmt::Debug for SimServer {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SimServer")
            .field("cfg", &self.cfg)
            .field("rig", &self.rig)
            .field("stats", &self.stats)
            .field("client_connected", &self.client_connected)
            .finish_non_exhaustive()
    }
}

impl SimServer {
    /// Creates the services and ports of `cfg.instance`. When this returns, a client can
    /// connect.
    pub fn new(rig: SimRig, cfg: ServeConfig) -> Result<Self, SimServeError> {
        if cfg.liveness_interval.is_zero() {
            return Err(SimServeError::ZeroDuration("liveness interval"));
        }
        if cfg.peer_timeout.is_some_and(|t| t.is_zero()) {
            return Err(SimServeError::ZeroDuration("peer timeout"));
        }
        if cfg.spin > protocol::MAX_SPIN {
            return Err(SimServeError::SpinTooLong {
                spin_us: cfg.spin.as_micros(),
                max_us: protocol::MAX_SPIN.as_micros(),
            });
        }
        let names = ServiceNames::new(&cfg.instance)
            .ok_or_else(|| SimServeError::InvalidInstance(cfg.instance.clone()))?;
        let instance = cfg.instance.clone();
        let ipc = |op: &'static str, detail: String| SimServeError::Ipc {
            instance: instance.clone(),
            op,
            detail,
        };
        let busy = || SimServeError::AlreadyServed(instance.clone());

        let node = protocol::node(protocol::SIM_NODE_NAME)
            .map_err(|e| ipc("creating the node", format!("{e:?}")))?;
        let command_board = match protocol::command_board_creator(
            node.service_builder(&names.command)
                .blackboard_creator::<u64>(),
        )
        .create()
        {
            Ok(b) => b,
            // Held open by a client of an earlier simulator (or served by another one, which
            // the publisher limits below tell).
            Err(BlackboardCreateError::AlreadyExists) => protocol::command_board_opener(
                node.service_builder(&names.command)
                    .blackboard_opener::<u64>(),
            )
            .open()
            .map_err(|e| ipc("opening eha/*/command", format!("{e:?}")))?,
            Err(e) => return Err(ipc("creating eha/*/command", format!("{e:?}"))),
        };
        let sample_service = protocol::sample_qos(
            node.service_builder(&names.sample)
                .publish_subscribe::<SampleMsg>(),
        )
        .open_or_create_with_attributes(&protocol::mode_attribute(cfg.mode))
        .map_err(|e| ipc("opening eha/*/sample", format!("{e:?}")))?;
        let truth_service = protocol::truth_qos(
            node.service_builder(&names.truth)
                .publish_subscribe::<TruthMsg>(),
        )
        .open_or_create()
        .map_err(|e| ipc("opening eha/*/truth", format!("{e:?}")))?;
        let command_wake_service =
            protocol::wake_qos(node.service_builder(&names.command_wake).event())
                .open_or_create()
                .map_err(|e| ipc("opening eha/*/command/wake", format!("{e:?}")))?;
        let sample_wake_service =
            protocol::wake_qos(node.service_builder(&names.sample_wake).event())
                .open_or_create()
                .map_err(|e| ipc("opening eha/*/sample/wake", format!("{e:?}")))?;
        // Ports a dead simulator left behind would count against the limits below.
        sample_service.try_cleanup_dead_nodes();
        command_board.try_cleanup_dead_nodes();

        let command_reader = command_board
            .reader_builder()
            .create()
            .map_err(|e| ipc("creating the command reader", format!("{e:?}")))?;
        let command_entry = command_reader
            .entry::<CommandMsg>(&protocol::COMMAND_KEY)
            .map_err(|e| ipc("opening the command entry", format!("{e:?}")))?;
        // Whatever the entry holds now was meant for an earlier simulator.
        let last_serial = command_entry.get().serial;
        let command_wake = command_wake_service
            .listener_builder()
            .create()
            .map_err(|e| ipc("creating the command listener", format!("{e:?}")))?;
        let sample_pub = match sample_service.publisher_builder().create() {
            Ok(p) => p,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => return Err(busy()),
            Err(e) => return Err(ipc("creating the sample publisher", format!("{e:?}"))),
        };
        let truth_pub = match truth_service.publisher_builder().create() {
            Ok(p) => p,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => return Err(busy()),
            Err(e) => return Err(ipc("creating the truth publisher", format!("{e:?}"))),
        };
        let sample_wake = sample_wake_service
            .notifier_builder()
            .create()
            .map_err(|e| ipc("creating the sample notifier", format!("{e:?}")))?;

        Ok(Self {
            command_wait: wait::HybridWait::new(cfg.spin),
            cfg,
            rig,
            stats: ServeStats::default(),
            client_connected: false,
            last_serial,
            run: 0,
            command_entry,
            _command_reader: command_reader,
            command_wake,
            sample_pub,
            truth_pub,
            sample_wake,
            command_board,
            _sample_service: sample_service,
            _truth_service: truth_service,
            _command_wake_service: command_wake_service,
            _sample_wake_service: sample_wake_service,
            _node: node,
        })
    }

    /// The counters so far.
    pub fn stats(&self) -> ServeStats {
        self.stats
    }

    /// The rig being served.
    pub fn rig(&self) -> &SimRig {
        &self.rig
    }

    /// Serves until `Shutdown`, a stop signal (see [`signal`]) or the client's departure.
    pub fn run(&mut self) -> Result<ExitReason, SimServeError> {
        let reason = match self.cfg.mode {
            ShmMode::Lockstep => self.run_lockstep(),
            ShmMode::Realtime => self.run_realtime(),
        }?;
        info!(?reason, stats = ?self.stats, "eha-sim stopping");
        Ok(reason)
    }

    fn run_lockstep(&mut self) -> Result<ExitReason, SimServeError> {
        let interval = self.cfg.liveness_interval;
        let mut last_command = Instant::now();
        let mut last_check = Instant::now();
        loop {
            if let Some(sig) = signal::stop_requested() {
                return Ok(ExitReason::Signal(sig));
            }
            while let Some(cmd) = self.new_command() {
                last_command = Instant::now();
                self.mark_connected();
                if let Some(exit) = self.handle_lockstep(cmd)? {
                    return Ok(exit);
                }
            }
            let now = Instant::now();
            if now.duration_since(last_check) >= interval {
                last_check = now;
                let was_connected = self.client_connected;
                if self.client_gone() {
                    return Ok(ExitReason::PeerGone);
                }
                if !was_connected && self.client_connected {
                    last_command = now;
                }
            }
            if let Some(timeout) = self.cfg.peer_timeout
                && self.client_connected
                && now.duration_since(last_command) >= timeout
            {
                warn!(
                    ?timeout,
                    "no command from the client within the peer timeout"
                );
                return Ok(ExitReason::PeerTimeout);
            }
            self.wait_for_command(interval)?;
        }
    }

    fn handle_lockstep(&mut self, cmd: CommandMsg) -> Result<Option<ExitReason>, SimServeError> {
        match CommandKind::from_wire(cmd.kind) {
            Some(CommandKind::Reset) => {
                self.stats.resets += 1;
                self.run = cmd.serial;
                let out = self.rig.reset();
                self.publish(&out)?;
            }
            Some(CommandKind::Drive) if cmd.seq == self.rig.seq() => {
                self.stats.periods += 1;
                let out = self.rig.step(cmd.volts);
                self.publish(&out)?;
            }
            Some(CommandKind::Drive) => {
                self.stats.stale_commands += 1;
                if self.stats.stale_commands <= MAX_COMMAND_WARNINGS {
                    warn!(
                        got = cmd.seq,
                        current = self.rig.seq(),
                        "ignoring a Drive for another period"
                    );
                }
            }
            Some(CommandKind::Shutdown) => return Ok(Some(ExitReason::Shutdown)),
            None => self.unknown_command(cmd),
        }
        Ok(None)
    }

    fn run_realtime(&mut self) -> Result<ExitReason, SimServeError> {
        let interval = self.cfg.liveness_interval;
        let mut clock = AbsoluteClock::start(self.rig.period());
        let mut held_volts = 0.0;
        let mut last_check = Instant::now();
        loop {
            if let Some(sig) = signal::stop_requested() {
                return Ok(ExitReason::Signal(sig));
            }
            // Wake-ups only say "look": the queue is read every period anyway.
            let _ = self.command_wake.try_wait(|_| {});
            let mut reset = false;
            if let Some(cmd) = self.new_command() {
                self.mark_connected();
                match CommandKind::from_wire(cmd.kind) {
                    Some(CommandKind::Reset) => {
                        reset = true;
                        self.run = cmd.serial;
                        held_volts = 0.0;
                    }
                    Some(CommandKind::Drive) => held_volts = cmd.volts,
                    Some(CommandKind::Shutdown) => return Ok(ExitReason::Shutdown),
                    None => self.unknown_command(cmd),
                }
            }
            let out = if reset {
                self.stats.resets += 1;
                self.rig.reset()
            } else {
                self.stats.periods += 1;
                self.rig.step(held_volts)
            };
            self.publish(&out)?;

            let now = Instant::now();
            if now.duration_since(last_check) >= interval {
                last_check = now;
                if self.client_gone() {
                    return Ok(ExitReason::PeerGone);
                }
            }
            if clock.sleep_until_next() {
                self.stats.overruns += 1;
            }
        }
    }

    /// The command in the entry, if the client has written one since the last call.
    fn new_command(&mut self) -> Option<CommandMsg> {
        let cmd = *self.command_entry.get();
        if cmd.serial == self.last_serial {
            return None;
        }
        self.last_serial = cmd.serial;
        Some(cmd)
    }

    /// Returns once a new command may be in the entry: polls the entry for up to `cfg.spin`
    /// unless backing off (then drains stale wake-ups and looks once more), then blocks on
    /// the wake-up event for up to `slice`. The caller looks at the entry after this returns,
    /// whatever the reason.
    fn wait_for_command(&mut self, slice: Duration) -> Result<(), SimServeError> {
        let entry = &self.command_entry;
        let last = self.last_serial;
        let arrived = || (entry.get().serial != last).then_some(());
        match self
            .command_wait
            .before_blocking(&self.command_wake, arrived)
        {
            Ok(Some(())) => return Ok(()),
            Ok(None) => {}
            Err(e) => return Err(self.ipc("draining wake-ups", format!("{e:?}"))),
        }
        match self.command_wake.timed_wait(|_| {}, slice) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(self.ipc("waiting for a command", format!("{e:?}"))),
        }
    }

    /// Truth first, then the sample, then the wake-up: a client woken for sample k finds
    /// truth k already queued.
    fn publish(&mut self, out: &Output) -> Result<(), SimServeError> {
        if let Err(e) = self.truth_pub.send_copy(out.truth) {
            return Err(self.ipc("publishing truth", format!("{e:?}")));
        }
        let sample = SampleMsg {
            run: self.run,
            ..out.sample
        };
        if let Err(e) = self.sample_pub.send_copy(sample) {
            return Err(self.ipc("publishing a sample", format!("{e:?}")));
        }
        if let Err(e) = self.sample_wake.notify() {
            return Err(self.ipc("notifying the client", format!("{e:?}")));
        }
        Ok(())
    }

    fn mark_connected(&mut self) {
        if !self.client_connected {
            self.client_connected = true;
            info!("client connected");
        }
    }

    /// Reclaims dead nodes, then counts command writers: the client is connected while it
    /// has one. True once a connected client has none left.
    fn client_gone(&mut self) -> bool {
        let cleaned = self.command_board.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            info!(
                nodes = cleaned.cleanups,
                "reclaimed the resources of dead nodes"
            );
        }
        let clients = self.command_board.dynamic_config().number_of_writers();
        if clients > 0 {
            self.mark_connected();
            false
        } else if self.client_connected {
            info!("client gone");
            true
        } else {
            false
        }
    }

    fn unknown_command(&mut self, cmd: CommandMsg) {
        self.stats.unknown_commands += 1;
        if self.stats.unknown_commands <= MAX_COMMAND_WARNINGS {
            warn!(kind = cmd.kind, "ignoring a command of unknown kind");
        }
    }

    fn ipc(&self, op: &'static str, detail: String) -> SimServeError {
        SimServeError::Ipc {
            instance: self.cfg.instance.clone(),
            op,
            detail,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimRigConfig;

    fn serve_config(spin: Duration) -> ServeConfig {
        ServeConfig {
            instance: format!("srv_unit_{}", std::process::id()),
            mode: ShmMode::Lockstep,
            peer_timeout: None,
            liveness_interval: Duration::from_millis(100),
            spin,
        }
    }

    #[test]
    fn a_spin_window_beyond_the_limit_is_refused_before_any_service_exists() {
        let rig = SimRig::new(SimRigConfig::default()).unwrap();
        let e = SimServer::new(
            rig,
            serve_config(protocol::MAX_SPIN + Duration::from_micros(1)),
        )
        .unwrap_err();
        assert_eq!(
            e,
            SimServeError::SpinTooLong {
                spin_us: 10_001,
                max_us: 10_000
            }
        );
        assert!(e.to_string().contains("at most 10000 us"), "{e}");
    }
}
