//! The fixed-rate control loop (ARCHITECTURE.md, "One control period").
//!
//! Runs on its own thread and owns the rig while it runs. Inside a period it does not
//! allocate, lock, log or block on anything but the HAL: errors leave the loop as plain
//! `Copy` values and are only formatted after the rig is in the safe state.
//!
//! Controllers are switched at a tick boundary (see [`bank`], [`switching`], [`schedule`]):
//! the incoming one is reset, initialised bumplessly from this tick's input and the command
//! applied last, and stepped in the same tick.

pub mod bank;
pub mod schedule;
#[cfg(test)]
mod switch_tests;
pub mod switching;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use eha_config::OverrunPolicy;
use eha_control::controller::ControlInput;
use eha_control::estimator::Ekf;
use eha_control::reference::Reference;
use eha_hal::{Error as _, ErrorKind, Rig};

use crate::rt::{self, RtReport};
use crate::telemetry::TickRecord;
pub use bank::{ControllerBank, ControllerId};
pub use schedule::{ScheduledSwitch, SwitchAt};
use switching::SwitchRequest;
pub use switching::{SwitchError, SwitchHandle, SwitchPort};

/// Timing and limits of the loop.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    pub period_ns: u64,
    /// Number of periods to run.
    pub periods: u64,
    /// Lockstep: no sleeping; each HAL read waits for the simulator to advance.
    pub lockstep: bool,
    pub max_volts: f64,
    pub overrun_policy: OverrunPolicy,
    pub priority: i32,
    pub cpu: Option<usize>,
}

/// What the loop runs: built outside the loop thread, moved in.
#[derive(Debug)]
pub struct LoopParts {
    /// Every controller the loop may switch to; its active entry runs.
    pub bank: ControllerBank,
    pub ekf: Ekf,
    pub reference: Reference,
    /// Switches at fixed ticks, sorted by tick (see [`schedule::resolve`]).
    pub schedule: Vec<ScheduledSwitch>,
    /// Switch requests from another thread (see [`switching::channel`]).
    pub port: Option<SwitchPort>,
}

impl LoopParts {
    /// The request ends for these parts: the handle goes to the sender's thread.
    pub fn switch_channel(&mut self, capacity: usize) -> SwitchHandle {
        let (handle, port) = switching::channel(&self.bank, capacity);
        self.port = Some(port);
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
        during: HalCall,
        kind: ErrorKind,
        at_tick: u64,
    },
    /// The loop body panicked; the rig was put in the safe state.
    Panicked { at_tick: u64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HalCall {
    Read,
    Write,
}

impl std::fmt::Display for LoopFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoopFault::Hal {
                during,
                kind,
                at_tick,
            } => {
                let what = match during {
                    HalCall::Read => "reading the sensor",
                    HalCall::Write => "writing the actuator",
                };
                write!(f, "rig error ({kind}) while {what} at period {at_tick}")
            }
            LoopFault::Panicked { at_tick } => {
                write!(f, "the control loop panicked at period {at_tick}")
            }
        }
    }
}

/// The loop's result: the rig comes back so that the caller can shut it down.
#[derive(Debug)]
pub struct LoopOutcome<R> {
    pub rig: R,
    pub stats: LoopStats,
    pub rt: RtReport,
    /// The first HAL error's text, formatted after the loop stopped.
    pub fault: Option<(LoopFault, String)>,
    /// Error of the final safe-state write, if it failed.
    pub safe_state_error: Option<String>,
    /// The EKF's innovation statistics over the run.
    pub innovation: eha_control::estimator::InnovationStats,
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
    mut rig: R,
    mut parts: LoopParts,
    settings: LoopSettings,
    mut producer: rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
) -> LoopOutcome<R> {
    let mut report = RtReport::default();
    let priority = (!settings.lockstep).then_some(settings.priority);
    rt::prepare_thread(priority, settings.cpu, &mut report);
    let mut stats = LoopStats::default();
    let mut first_error: Option<(LoopFault, String)> = None;

    let result = catch_unwind(AssertUnwindSafe(|| {
        run_periods(
            &mut rig,
            &mut parts,
            &settings,
            &mut producer,
            stop,
            &mut stats,
            &mut first_error,
        )
    }));
    let fault = match result {
        Ok(()) => first_error,
        Err(_) => Some((
            LoopFault::Panicked {
                at_tick: stats.ticks,
            },
            format!(
                "{}",
                LoopFault::Panicked {
                    at_tick: stats.ticks
                }
            ),
        )),
    };
    // Safe state before anything else, whatever happened above.
    let safe_state_error = rig.write_safe().err().map(|e| e.to_string());
    LoopOutcome {
        rig,
        stats,
        rt: report,
        fault,
        safe_state_error,
        innovation: parts.ekf.innovation_stats(),
    }
}

/// The periods themselves. `first_error` is filled (allocating) only on the way out.
fn run_periods<R: Rig>(
    rig: &mut R,
    parts: &mut LoopParts,
    s: &LoopSettings,
    producer: &mut rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
    stats: &mut LoopStats,
    first_error: &mut Option<(LoopFault, String)>,
) {
    let ts = s.period_ns as f64 * 1e-9;
    let t0 = rt::now_ns();
    let mut k: u64 = 0;
    let mut u_prev = 0.0;
    let mut last_seq = u64::MAX;
    let mut next_scheduled = 0;
    while k < s.periods && !stop.load(Ordering::Relaxed) {
        let scheduled = t0 + k * s.period_ns;
        if !s.lockstep {
            rt::sleep_until_ns(scheduled);
        }
        let woke = rt::now_ns();
        let sample = match rig.read() {
            Ok(sample) => sample,
            Err(e) => {
                let fault = LoopFault::Hal {
                    during: HalCall::Read,
                    kind: e.kind(),
                    at_tick: k,
                };
                *first_error = Some((fault, format!("{fault}: {e}")));
                return;
            }
        };
        if sample.seq == last_seq {
            stats.stale_samples += 1;
        }
        last_seq = sample.seq;
        let truth = rig.truth();

        let c0 = rt::now_ns();
        let t = k as f64 * ts;
        let reference = parts.reference.at(t);
        let reference_next = parts.reference.at(t + ts);
        let estimate = parts.ekf.step(sample.position, u_prev);
        let input = ControlInput {
            t,
            reference,
            reference_next,
            measured: sample.position,
            estimate,
            u_prev,
        };
        let switched = switch_due(k, parts, &mut next_scheduled, stats);
        let controller = parts.bank.active_mut();
        if switched {
            // Bank entries come back with the state of their last stint: start afresh.
            controller.reset();
            controller.init_bumpless(&input, u_prev);
        }
        let u_raw = controller.step(&input);
        // Limits: a non-finite command is a controller defect; the pump gets zero.
        let u = if u_raw.is_finite() {
            u_raw.clamp(-s.max_volts, s.max_volts)
        } else {
            0.0
        };
        let compute_ns = rt::now_ns() - c0;

        if let Err(e) = rig.write(u) {
            let fault = LoopFault::Hal {
                during: HalCall::Write,
                kind: e.kind(),
                at_tick: k,
            };
            *first_error = Some((fault, format!("{fault}: {e}")));
            return;
        }

        let (x_true, v_true, p1, p2) = match truth {
            Some(tr) => (tr.x, tr.v, tr.p1, tr.p2),
            None => (f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        };
        let x_for_error = if x_true.is_finite() {
            x_true
        } else {
            sample.position
        };
        let record = TickRecord {
            k,
            t,
            r: reference.r,
            dr: reference.dr,
            y: sample.position,
            sample_seq: sample.seq,
            x_hat: estimate.x,
            v_hat: estimate.v,
            a_hat: estimate.a,
            x_true,
            v_true,
            p1,
            p2,
            u_raw,
            u,
            e: reference.r - x_for_error,
            saturated: u_raw.abs() >= s.max_volts || !u_raw.is_finite(),
            controller: parts.bank.active(),
            switched,
            lateness_ns: if s.lockstep {
                0
            } else {
                woke.saturating_sub(scheduled)
            },
            compute_ns,
        };
        push_record(producer, record, s.lockstep, stats);

        u_prev = u;
        stats.ticks += 1;
        k += 1;
        if !s.lockstep {
            account_overrun(t0, &mut k, s, stats);
        }
    }
}

/// At the start of tick k: makes the scheduled switch that is due, else takes one request from
/// outside. True when another controller (or a new one) runs from this tick. Moves boxes
/// only; a replaced controller goes back out through the port.
#[inline]
fn switch_due(k: u64, parts: &mut LoopParts, next: &mut usize, stats: &mut LoopStats) -> bool {
    // `<=`: under the skip policy the due tick itself may have been skipped.
    let changed = if let Some(sw) = parts.schedule.get(*next)
        && sw.tick <= k
    {
        *next += 1;
        parts.bank.activate(sw.to)
    } else {
        let Some(port) = parts.port.as_mut() else {
            return false;
        };
        match port.take() {
            None => return false,
            Some(SwitchRequest::To(id)) => parts.bank.activate(id),
            Some(SwitchRequest::Install { slot, controller }) => {
                match parts.bank.install(slot, controller) {
                    Ok(old) => {
                        if let Some(old) = old {
                            port.give_back(old);
                        }
                        true
                    }
                    Err(refused) => {
                        port.give_back(refused);
                        false
                    }
                }
            }
        }
    };
    if changed {
        stats.switches += 1;
    } else {
        stats.ignored_switches += 1;
    }
    changed
}

/// Lockstep runs are not real-time: there the loop waits for the writer, so no record is
/// lost. In real time a full ring drops the record and counts it.
#[inline]
fn push_record(
    producer: &mut rtrb::Producer<TickRecord>,
    mut record: TickRecord,
    lockstep: bool,
    stats: &mut LoopStats,
) {
    loop {
        match producer.push(record) {
            Ok(()) => return,
            Err(rtrb::PushError::Full(back)) if lockstep && !producer.is_abandoned() => {
                record = back;
                std::thread::yield_now();
            }
            Err(_) => {
                stats.dropped_records += 1;
                return;
            }
        }
    }
}

/// After period k-1's work: did it spill into period k?
#[inline]
fn account_overrun(t0: u64, k: &mut u64, s: &LoopSettings, stats: &mut LoopStats) {
    let end = rt::now_ns();
    let next_start = t0 + *k * s.period_ns;
    if end <= next_start {
        return;
    }
    stats.overruns += 1;
    stats.max_overrun_ns = stats.max_overrun_ns.max(end - next_start);
    if s.overrun_policy == OverrunPolicy::Skip {
        // Resume at the first period boundary still ahead of us.
        // Never past the end of the run, so that ticks + missed periods = periods.
        let resume = (end - t0).div_ceil(s.period_ns).min(s.periods);
        stats.missed_periods += resume - *k;
        *k = resume;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_config::Config;
    use eha_control::controller::{ControlInput, Controller};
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
        let config = Config::embedded_default();
        let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
        rig.configure().unwrap();
        rig.activate().unwrap();
        let mut parts = crate::assemble::parts(&config).unwrap();
        parts.bank = ControllerBank::single(controller);
        let settings = LoopSettings {
            period_ns: 1_000_000,
            periods: 50,
            lockstep: true,
            max_volts: 10.0,
            overrun_policy: OverrunPolicy::Skip,
            priority: 80,
            cpu: None,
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
        rig.read().unwrap();
        assert_eq!(rig.truth().unwrap().u_applied, 0.0);
    }

    #[test]
    fn a_non_finite_command_is_replaced_by_zero() {
        let (rig, parts, settings) = setup(Box::new(Faulty {
            at: 3,
            k: 0,
            nan: true,
        }));
        let (tx, rx) = crate::telemetry::ring(1024);
        let out = run(rig, parts, settings, tx, Arc::new(AtomicBool::new(false))).unwrap();
        assert!(out.fault.is_none());
        let recs = drain(rx);
        assert_eq!(recs[2].u, 5.0);
        assert!(recs[3].u_raw.is_nan());
        assert_eq!(recs[3].u, 0.0);
        assert!(recs[3].saturated);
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
