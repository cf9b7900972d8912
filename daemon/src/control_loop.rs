//! The fixed-rate control loop (docs/architecture.md §3, "One control period").
//!
//! Runs on its own thread and owns the rig while it runs. Inside a period it does not
//! allocate, lock, log or block on anything but the HAL: errors leave the loop as plain
//! `Copy` values and are only formatted after the rig is in the safe state.
//!
//! Controllers are switched at a tick boundary (see [`bank`], [`switching`], [`schedule`]):
//! the incoming one is reset, initialised bumplessly from this tick's input and the command
//! applied last, and stepped in the same tick.
//!
//! Every period goes through the [supervisor](eha_supervisor): only an armed loop applies
//! the controller's output, and a trip makes the period's write (or, for a condition found
//! after it, the next one) 0 V. Operator requests arrive through [`mailbox`] and are answered
//! on the [`board`], which the loop updates every period; the loop never waits for either.

pub mod bank;
pub mod board;
pub mod mailbox;
mod period;
pub mod safety;
pub mod schedule;
#[cfg(test)]
mod switch_tests;
pub mod switching;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64};

use eha_config::{Config, OverrunPolicy};
use eha_control::estimator::Ekf;
use eha_control::reference::Reference;
pub use eha_hal::HalCall;
use eha_hal::pacing::{Overrun, Pacer, RigPaced, WallClock};
use eha_hal::{EnableOutput as _, ErrorKind, Rig};
use eha_supervisor::{Limits, Supervisor};

use crate::rt::{self, RtReport};
use crate::telemetry::TickRecord;
pub use bank::{ControllerBank, ControllerId};
pub use board::{Ack, AckResult, LoopStatus, StatusBoard};
pub use mailbox::{Command, CommandHandle, CommandPort, ReferenceSlot, Request, SendError};
pub use safety::{SafetyAck, SafetyLane};
pub use schedule::{ScheduledSwitch, SwitchAt};
pub use switching::{SwitchError, SwitchHandle, SwitchPort};

/// Timing, limits and mode of the loop.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// Control period Ts [ns].
    pub period_ns: u64,
    /// Number of periods to run (`u64::MAX`: until stopped).
    pub periods: u64,
    /// What the loop's clock does after an overrun (when the loop keeps time; a rig that
    /// paces the loop is waited for instead, see [`eha_hal::pacing`]).
    pub overrun_policy: OverrunPolicy,
    /// SCHED_FIFO priority of the loop thread when the loop keeps time
    /// (`control_loop.priority`).
    pub priority: i32,
    /// CPU to pin the loop thread to (`control_loop.cpu`); `None`: not pinned.
    pub cpu: Option<usize>,
    /// The supervisor's limits (the command saturation `max_volts` among them).
    pub supervisor: Limits,
    /// Arm at tick 0 (a run of `ehad`: the operator asked for the run by starting it).
    pub auto_arm: bool,
    /// End the run at the first trip, after the safe command went out (a run of `ehad`); the
    /// service instead stays in `Fault` until reset.
    pub stop_on_trip: bool,
    /// After the loop, push one more record for the final safe write (0 V from the tick
    /// after the last period), so a recording shows how the rig was left (the service).
    pub record_final_write: bool,
}

impl LoopSettings {
    /// A run of `ehad`: `periods` periods at the configured rate and limits, armed at tick 0,
    /// ending at the first trip.
    pub fn for_run(config: &Config, periods: u64) -> Self {
        LoopSettings {
            period_ns: (1e9 / config.control_loop.rate_hz).round() as u64,
            periods,
            overrun_policy: config.control_loop.overrun_policy,
            priority: config.control_loop.priority,
            cpu: config.control_loop.cpu,
            supervisor: config.supervisor_limits(),
            auto_arm: true,
            stop_on_trip: true,
            record_final_write: false,
        }
    }

    /// The service: runs until stopped, starts inactive, stays up through trips.
    pub fn for_service(config: &Config) -> Self {
        LoopSettings {
            periods: u64::MAX,
            auto_arm: false,
            stop_on_trip: false,
            record_final_write: true,
            ..Self::for_run(config, u64::MAX)
        }
    }
}

/// What the loop runs: built outside the loop thread, moved in.
#[derive(Debug)]
pub struct LoopParts {
    /// Every controller the loop may switch to; its active entry runs.
    pub bank: ControllerBank,
    /// The extended Kalman filter estimating position, velocity and acceleration.
    pub ekf: Ekf,
    /// The reference run from tick 0 (a run of `ehad`); `None`: hold the position until a
    /// reference is set (the service).
    pub reference: Option<Reference>,
    /// Switches at fixed ticks, sorted by tick (see [`schedule::resolve`]).
    pub schedule: Vec<ScheduledSwitch>,
    /// Switch requests from another thread (see [`switching::channel`]).
    pub port: Option<SwitchPort>,
    /// Operator requests from another thread (see [`mailbox::channel`]).
    pub commands: Option<CommandPort>,
    /// E-stop and disarm requests that do not queue (see [`safety`]).
    pub safety: Option<Arc<SafetyLane>>,
    /// Where the loop publishes its status every period.
    pub board: Option<Arc<StatusBoard>>,
    /// Incremented at the end of every period.
    pub heartbeat: Option<Arc<AtomicU64>>,
}

impl LoopParts {
    /// The request ends for these parts: the handle goes to the sender's thread.
    pub fn switch_channel(&mut self, capacity: usize) -> SwitchHandle {
        let (handle, port) = switching::channel(&self.bank, capacity);
        self.port = Some(port);
        handle
    }

    /// The operator's request ends for these parts.
    pub fn command_channel(&mut self, capacity: usize) -> CommandHandle {
        let (handle, port) = mailbox::channel(capacity);
        self.commands = Some(port);
        handle
    }
}

/// Counters of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LoopStats {
    /// Periods executed.
    pub ticks: u64,
    /// Periods whose work ended after the next period's start.
    pub overruns: u64,
    /// Periods skipped under the `skip` overrun policy.
    pub missed_periods: u64,
    /// Largest overrun [ns].
    pub max_overrun_ns: u64,
    /// Telemetry records dropped because the ring was full (real-time mode only; lockstep waits).
    pub dropped_records: u64,
    /// Periods in which the sample's sequence number did not advance (real-time mode).
    pub stale_samples: u64,
    /// Controller switches made.
    pub switches: u64,
    /// Switch requests that changed nothing (to the active controller, or to an empty slot).
    pub ignored_switches: u64,
}

/// Why the loop stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopFault {
    /// A HAL call failed.
    Hal {
        /// The call that failed.
        during: HalCall,
        /// What the rig's error said happened.
        kind: ErrorKind,
        /// Period index of the failure.
        at_tick: u64,
    },
    /// The loop body panicked; the rig was put in the safe state.
    Panicked {
        /// Period index of the panic.
        at_tick: u64,
    },
    /// The supervisor tripped (a run of `ehad` ends there); the trip is in
    /// `LoopOutcome::supervisor`.
    Tripped {
        /// Period index of the trip.
        at_tick: u64,
    },
}

impl std::fmt::Display for LoopFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoopFault::Hal {
                during,
                kind,
                at_tick,
            } => write!(f, "rig error ({kind}) while {during} at period {at_tick}"),
            LoopFault::Panicked { at_tick } => {
                write!(f, "the control loop panicked at period {at_tick}")
            }
            LoopFault::Tripped { at_tick } => {
                write!(f, "the supervisor tripped at period {at_tick}")
            }
        }
    }
}

/// The loop's result: the rig comes back so that the caller can shut it down.
#[derive(Debug)]
pub struct LoopOutcome<R> {
    /// The rig, after the final safe-state write.
    pub rig: R,
    /// The loop's counters.
    pub stats: LoopStats,
    /// What the operating system granted the loop thread.
    pub rt: RtReport,
    /// Why the run ended early, with its text (formatted after the loop stopped).
    pub fault: Option<(LoopFault, String)>,
    /// Error of the final safe-state write, if it failed.
    pub safe_state_error: Option<String>,
    /// The EKF's innovation statistics over the run.
    pub innovation: eha_control::estimator::InnovationStats,
    /// The supervisor as the loop left it (trips, state).
    pub supervisor: Supervisor,
}

/// Runs the loop on a new thread and waits for it.
pub fn run<R: Rig + 'static>(
    rig: R,
    parts: LoopParts,
    settings: LoopSettings,
    producer: rtrb::Producer<TickRecord>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<LoopOutcome<R>> {
    let handle = std::thread::Builder::new()
        .name("eha-loop".into())
        .spawn(move || run_on_current_thread(rig, parts, settings, producer, &stop))?;
    handle
        .join()
        .map_err(|_| std::io::Error::other("loop thread died outside its panic guard"))
}

/// Runs the loop on the calling thread (which gets the real-time settings): for callers that
/// manage the thread themselves, and for the allocation test.
pub fn run_on_current_thread<R: Rig>(
    rig: R,
    parts: LoopParts,
    settings: LoopSettings,
    producer: rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
) -> LoopOutcome<R> {
    run_with(rig, parts, settings, producer, stop, |_| {})
}

/// As [`run_on_current_thread`]; `on_ready` runs with the thread's real-time report once the
/// thread is prepared, before the first period.
pub fn run_with<R: Rig>(
    mut rig: R,
    mut parts: LoopParts,
    settings: LoopSettings,
    mut producer: rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
    on_ready: impl FnOnce(&RtReport),
) -> LoopOutcome<R> {
    let mut report = RtReport::default();
    // A rig that can pace the loop does; otherwise the loop keeps time, at real-time priority.
    let rig_paced = RigPaced::new(&mut rig).ok();
    let real_time = rig_paced.is_none_or(|p| Pacer::Rig(p).real_time());
    rt::prepare_thread(
        real_time.then_some(settings.priority),
        settings.cpu,
        &mut report,
    );
    on_ready(&report);
    let mut state = period::LoopState::new(&settings, &mut parts);
    let pacer = match rig_paced {
        Some(p) => Pacer::Rig(p),
        None => Pacer::WallClock(WallClock::start(
            settings.period_ns,
            settings.periods,
            match settings.overrun_policy {
                OverrunPolicy::Skip => Overrun::Skip,
                OverrunPolicy::CatchUp => Overrun::CatchUp,
            },
        )),
    };

    let result = catch_unwind(AssertUnwindSafe(|| {
        period::run_periods(
            &mut rig,
            &mut parts,
            &settings,
            &pacer,
            &mut producer,
            stop,
            &mut state,
        )
    }));
    // Safe state before anything else, whatever happened above: 0 V, then the enable
    // output down.
    let safe_state_error = match rig.write_safe() {
        Ok(()) => {
            state.supervisor.on_safe_state(state.k);
            if settings.record_final_write {
                let last = state.final_safe_record(settings.period_ns);
                period::push_record(&mut producer, last, pacer.real_time(), &mut state.stats);
            }
            None
        }
        Err(e) => Some(e.to_string()),
    };
    let safe_state_error = match rig.enable_output().map(|mut o| o.set_enabled(false)) {
        Some(Err(e)) if safe_state_error.is_none() => {
            Some(format!("dropping the enable output: {e}"))
        }
        _ => safe_state_error,
    };
    state.enabled = false;
    let fault = match result {
        Ok(()) => state.first_error.take(),
        Err(_) => {
            state.supervisor.on_panic(state.k);
            let fault = LoopFault::Panicked { at_tick: state.k };
            Some((fault, fault.to_string()))
        }
    };
    state.publish_final(&parts);
    LoopOutcome {
        rig,
        stats: state.stats,
        rt: report,
        fault,
        safe_state_error,
        innovation: parts.ekf.innovation_stats(),
        supervisor: state.supervisor,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_config::Config;
    use eha_control::controller::{ControlInput, Controller};
    use eha_hal::pacing::RigPacing;
    use eha_hal::{Lifecycle, PositionSensor, TruthTap};
    use eha_sim::{InProcessRig, SimRigConfig};

    /// A controller that misbehaves on purpose at a given tick.
    struct Faulty {
        at: u64,
        k: u64,
        nan: bool,
    }

    impl Controller for Faulty {
        fn name(&self) -> &'static str {
            "faulty"
        }
        fn step(&mut self, _: &ControlInput) -> f64 {
            self.k += 1;
            if self.k > self.at {
                if self.nan {
                    return f64::NAN;
                }
                panic!("controller defect injected at tick {}", self.at);
            }
            5.0
        }
        fn reset(&mut self) {}
        fn init_bumpless(&mut self, _: &ControlInput, _: f64) {}
    }

    fn setup(controller: Box<dyn Controller>) -> (InProcessRig, LoopParts, LoopSettings) {
        let mut config = Config::embedded_default();
        config.backend.sim.mode = eha_config::SimMode::Lockstep;
        let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
        rig.configure().unwrap();
        rig.activate().unwrap();
        let mut parts = crate::assemble::parts(&config).unwrap();
        parts.bank = ControllerBank::single(controller);
        let settings = LoopSettings {
            period_ns: 1_000_000,
            cpu: None,
            ..LoopSettings::for_run(&config, 50)
        };
        (rig, parts, settings)
    }

    fn drain(mut c: rtrb::Consumer<TickRecord>) -> Vec<TickRecord> {
        std::iter::from_fn(|| c.pop().ok()).collect()
    }

    #[test]
    fn lockstep_loop_records_every_period_in_order() {
        let config = Config::embedded_default();
        let (rig, _, settings) = setup(Box::new(Faulty {
            at: u64::MAX,
            k: 0,
            nan: false,
        }));
        let parts = crate::assemble::parts(&config).unwrap();
        // A ring far smaller than the run: in lockstep the loop waits instead of dropping.
        let (tx, rx) = crate::telemetry::ring(8);
        let reader = std::thread::spawn(move || {
            let mut rx = rx;
            let mut got = Vec::new();
            while !(rx.is_abandoned() && rx.is_empty()) {
                if let Ok(r) = rx.pop() {
                    got.push(r);
                }
            }
            got
        });
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(false))).unwrap();
        let got = reader.join().unwrap();
        assert!(out.fault.is_none(), "{:?}", out.fault);
        assert_eq!(out.stats.ticks, 50);
        assert_eq!(out.stats.dropped_records, 0);
        assert_eq!(got.len(), 50);
        for (i, r) in got.iter().enumerate() {
            assert_eq!((r.k, r.sample_seq), (i as u64, i as u64));
        }
    }

    #[test]
    fn a_panicking_controller_ends_in_the_safe_state() {
        let (rig, parts, settings) = setup(Box::new(Faulty {
            at: 7,
            k: 0,
            nan: false,
        }));
        let (tx, rx) = crate::telemetry::ring(1024);
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(false))).unwrap();
        assert_eq!(
            out.fault.as_ref().map(|f| f.0),
            Some(LoopFault::Panicked { at_tick: 7 })
        );
        assert!(out.safe_state_error.is_none());
        assert_eq!(drain(rx).len(), 7);
        // The plant's next period runs on the safe command: zero pump speed.
        let mut rig = out.rig;
        rig.await_period().unwrap();
        rig.read().unwrap();
        assert_eq!(rig.truth().unwrap().u_applied, 0.0);
    }

    #[test]
    fn a_non_finite_command_trips_and_the_rig_gets_zero_that_tick() {
        let (rig, parts, settings) = setup(Box::new(Faulty {
            at: 3,
            k: 0,
            nan: true,
        }));
        let (tx, rx) = crate::telemetry::ring(1024);
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(false))).unwrap();
        assert_eq!(
            out.fault.as_ref().map(|f| f.0),
            Some(LoopFault::Tripped { at_tick: 3 })
        );
        let trip = out.supervisor.trip().unwrap();
        assert_eq!(trip.reason(), eha_supervisor::TripReason::CommandNotFinite);
        assert_eq!((trip.tick, trip.safe_at_tick), (3, Some(3)));
        let recs = drain(rx);
        assert_eq!(recs.len(), 4, "the run ends at the trip");
        assert_eq!(recs[2].u, 5.0);
        assert!(recs[3].u_raw.is_nan());
        assert_eq!(recs[3].u, 0.0);
        assert!(recs[3].saturated);
        // The plant's next period runs on the safe command.
        let mut rig = out.rig;
        rig.await_period().unwrap();
        rig.read().unwrap();
        assert_eq!(rig.truth().unwrap().u_applied, 0.0);
    }

    #[test]
    fn a_rig_that_is_not_active_stops_the_loop_with_a_typed_fault() {
        let (mut rig, parts, settings) = setup(Box::new(Faulty {
            at: u64::MAX,
            k: 0,
            nan: false,
        }));
        rig.deactivate().unwrap();
        let (tx, _rx) = crate::telemetry::ring(1024);
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(false))).unwrap();
        let (fault, text) = out.fault.unwrap();
        assert_eq!(
            fault,
            LoopFault::Hal {
                during: HalCall::Write,
                kind: ErrorKind::NotActive,
                at_tick: 0
            }
        );
        assert!(
            text.contains("writing the actuator") && text.contains("not active"),
            "{text}"
        );
    }

    #[test]
    fn the_stop_flag_ends_the_run_early() {
        let (rig, parts, settings) = setup(Box::new(Faulty {
            at: u64::MAX,
            k: 0,
            nan: false,
        }));
        let (tx, _rx) = crate::telemetry::ring(1024);
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(true))).unwrap();
        assert_eq!(out.stats.ticks, 0);
        assert!(out.fault.is_none());
    }
}
