//! One control period, as ARCHITECTURE.md draws it, with the supervisor between the HAL read
//! and the HAL write. Nothing here allocates, locks, logs or formats (the one exception is the
//! text of a HAL error on the way out of a run that ends on it).

use std::sync::atomic::{AtomicBool, Ordering};

use eha_config::OverrunPolicy;
use eha_control::controller::ControlInput;
use eha_control::reference::Reference;
use eha_hal::{Error as _, HalCall, Rig};
use eha_supervisor::{Accepted, Refused, Supervisor, SupervisorState};

use super::board::{Ack, AckResult, LoopStatus};
use super::mailbox::{ReferenceSlot, Request};
use super::safety::SafetyAck;
use super::switching::SwitchRequest;
use super::{LoopFault, LoopParts, LoopSettings, LoopStats};
use crate::rt;
use crate::telemetry::TickRecord;

/// Requests taken per period at most, so that a flood cannot stretch a period.
const MAX_REQUESTS_PER_TICK: usize = 4;

/// What the loop carries from period to period.
pub(super) struct LoopState {
    pub k: u64,
    pub stats: LoopStats,
    pub supervisor: Supervisor,
    pub first_error: Option<(LoopFault, String)>,
    reference: ReferenceSlot,
    u_prev: f64,
    last_seq: u64,
    last_position: f64,
    next_scheduled: usize,
    ack: Ack,
    safety: SafetyAck,
    status: LoopStatus,
    /// A reference taken out of use with no port to send it out through (a run of `ehad`):
    /// kept, to be freed with the state after the loop.
    retired: Option<Reference>,
    /// The record of the last period (the final safe write's record starts from it).
    last_record: TickRecord,
}

impl LoopState {
    pub fn new(s: &LoopSettings, parts: &mut LoopParts) -> Self {
        let ts = s.period_ns as f64 * 1e-9;
        LoopState {
            k: 0,
            stats: LoopStats::default(),
            supervisor: Supervisor::new(s.supervisor),
            first_error: None,
            reference: ReferenceSlot::new(parts.reference.take(), 0.0, ts),
            u_prev: 0.0,
            last_seq: u64::MAX,
            last_position: f64::NAN,
            next_scheduled: 0,
            ack: Ack::default(),
            safety: SafetyAck::default(),
            status: LoopStatus::default(),
            retired: None,
            last_record: TickRecord::default(),
        }
    }

    /// The record of the final safe write: tick `k` (the one after the last period) with
    /// 0 V commanded, no new measurement (NaN), reference and estimate as last seen.
    pub fn final_safe_record(&self, period_ns: u64) -> TickRecord {
        let ts = period_ns as f64 * 1e-9;
        TickRecord {
            k: self.k,
            t: self.k as f64 * ts,
            y: f64::NAN,
            x_true: f64::NAN,
            v_true: f64::NAN,
            p1: f64::NAN,
            p2: f64::NAN,
            e: f64::NAN,
            u_raw: 0.0,
            u: 0.0,
            saturated: false,
            switched: false,
            lateness_ns: 0,
            compute_ns: 0,
            ..self.last_record
        }
    }

    /// The board's last word: the loop has stopped (after the final safe write).
    pub fn publish_final(&mut self, parts: &LoopParts) {
        self.status.running = false;
        self.status.lifecycle = self.supervisor.state();
        self.status.trip = self.supervisor.trip();
        self.status.last_trip = self.supervisor.last_trip();
        self.status.trips = self.supervisor.trips();
        self.status.command = 0.0;
        self.status.stats = self.stats;
        if let Some(board) = &parts.board {
            board.publish(&self.status);
        }
    }
}

/// The periods themselves.
pub(super) fn run_periods<R: Rig>(
    rig: &mut R,
    parts: &mut LoopParts,
    s: &LoopSettings,
    producer: &mut rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
    st: &mut LoopState,
) {
    let ts = s.period_ns as f64 * 1e-9;
    let t0 = rt::now_ns();
    while st.k < s.periods && !stop.load(Ordering::Relaxed) {
        let k = st.k;
        let scheduled = t0 + k * s.period_ns;
        if !s.lockstep {
            rt::sleep_until_ns(scheduled);
        }
        let woke = rt::now_ns();

        // Read, and check the sample.
        let mut fresh = true;
        let (y, seq) = match rig.read() {
            Ok(sample) => {
                if sample.seq == st.last_seq {
                    st.stats.stale_samples += 1;
                    fresh = false;
                }
                st.last_seq = sample.seq;
                st.supervisor.on_sample(k, &sample);
                (sample.position, sample.seq)
            }
            Err(e) => {
                st.supervisor.on_read_error(k, e.kind());
                if s.stop_on_trip {
                    let fault = LoopFault::Hal {
                        during: HalCall::Read,
                        kind: e.kind(),
                        at_tick: k,
                    };
                    st.first_error = Some((fault, format!("{fault}: {e}")));
                    return;
                }
                (f64::NAN, st.last_seq)
            }
        };
        if y.is_finite() {
            st.last_position = y;
        }
        let truth = rig.truth();
        let c0 = rt::now_ns();

        // Requests at the tick boundary: lifecycle, references, controller switches.
        let was_armed = st.supervisor.applies_command();
        if s.auto_arm && k == 0 {
            // The run's controllers are freshly built: their initial state is the start from
            // rest, so no bumpless initialisation (and the run is the same as before).
            let _ = st.supervisor.arm(k);
        }
        // While the rig is not driven (from the period after it stopped being armed) the
        // reference holds where the piston is, so that arming starts from there; without a
        // valid position it holds its own current value.
        if !st.supervisor.applies_command() {
            let hold = if st.last_position.is_finite() {
                st.last_position
            } else {
                st.reference.at(k).r
            };
            if let Some(old) = st.reference.hold(hold) {
                retire(parts, st, old);
            }
        }
        take_requests(parts, st, k);
        take_safety(parts, st, k);
        let switched = switch_due(k, parts, &mut st.next_scheduled, &mut st.stats);
        let armed_now = st.supervisor.applies_command() && !was_armed && !(s.auto_arm && k == 0);

        let reference = st.reference.at(k);
        let reference_next = st.reference.at(k + 1);
        let t = k as f64 * ts;
        // A stale sample (real time: the simulator's period and ours are not synchronised) is
        // last period's position: for the EKF it is a missing measurement, not a new one.
        let estimate = parts.ekf.step(if fresh { y } else { f64::NAN }, st.u_prev);
        let input = ControlInput {
            t,
            reference,
            reference_next,
            measured: y,
            estimate,
            u_prev: st.u_prev,
        };
        let u_raw = if st.supervisor.applies_command() {
            let controller = parts.bank.active_mut();
            if armed_now || switched {
                // Bank entries come back with the state of their last stint: start afresh,
                // from the command applied last (0 V when arming).
                controller.reset();
                controller.init_bumpless(&input, st.u_prev);
            }
            controller.step(&input)
        } else {
            0.0
        };
        let u = st
            .supervisor
            .command(k, u_raw, reference.r, reference.dr, y, parts.bank.active());
        let compute_ns = rt::now_ns() - c0;

        // Write: the controller's command when armed, else the safe command.
        let written = if st.supervisor.applies_command() {
            rig.write(u).map(|()| u)
        } else {
            rig.write_safe().map(|()| 0.0)
        };
        match written {
            Ok(v) => {
                st.supervisor.on_written(k, v);
                st.u_prev = v;
            }
            Err(e) => {
                st.supervisor.on_write_error(k, e.kind());
                if s.stop_on_trip {
                    let fault = LoopFault::Hal {
                        during: HalCall::Write,
                        kind: e.kind(),
                        at_tick: k,
                    };
                    st.first_error = Some((fault, format!("{fault}: {e}")));
                    return;
                }
                // The period may still be open (lockstep refuses a second write only after
                // a successful one): end it with the safe command.
                if rig.write_safe().is_ok() {
                    st.supervisor.on_safe_written_after_error(k);
                }
                st.u_prev = 0.0;
            }
        }
        let u_written = st.u_prev;

        let (x_true, v_true, p1, p2) = match truth {
            Some(tr) => (tr.x, tr.v, tr.p1, tr.p2),
            None => (f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        };
        let x_for_error = if x_true.is_finite() { x_true } else { y };
        let record = TickRecord {
            k,
            t,
            r: reference.r,
            dr: reference.dr,
            y,
            sample_seq: seq,
            x_hat: estimate.x,
            v_hat: estimate.v,
            a_hat: estimate.a,
            x_true,
            v_true,
            p1,
            p2,
            u_raw,
            u: u_written,
            e: reference.r - x_for_error,
            saturated: u_raw.abs() >= s.supervisor.max_volts || !u_raw.is_finite(),
            controller: parts.bank.active(),
            switched,
            lateness_ns: if s.lockstep {
                0
            } else {
                woke.saturating_sub(scheduled)
            },
            compute_ns,
        };
        st.last_record = record;
        push_record(producer, record, s.lockstep, &mut st.stats);

        st.stats.ticks += 1;
        st.k += 1;
        let overran = !s.lockstep && account_overrun(t0, &mut st.k, s, &mut st.stats);
        st.supervisor.on_period_end(k, overran);
        publish(parts, st, k, t, y, reference.r, u_written);
        if s.stop_on_trip && st.supervisor.state() == SupervisorState::Fault {
            let fault = LoopFault::Tripped { at_tick: k };
            // No formatting here: the run's report words the trip.
            st.first_error = Some((fault, String::new()));
            return;
        }
    }
}

/// A reference the loop no longer follows leaves without being freed here: out through the
/// request port, or kept until the loop ends.
#[inline]
fn retire(parts: &mut LoopParts, st: &mut LoopState, old: Reference) {
    match parts.commands.as_mut() {
        Some(port) => port.give_back(old),
        None if st.retired.is_none() => st.retired = Some(old),
        None => std::mem::forget(old),
    }
}

/// Takes up to [`MAX_REQUESTS_PER_TICK`] operator requests and answers the last on the board.
#[inline]
fn take_requests(parts: &mut LoopParts, st: &mut LoopState, k: u64) {
    let Some(port) = parts.commands.as_mut() else {
        return;
    };
    for _ in 0..MAX_REQUESTS_PER_TICK {
        let Some(cmd) = port.take() else {
            return;
        };
        let sup = &mut st.supervisor;
        let result: Result<Accepted, Refused> = match cmd.request {
            Request::Arm => sup.arm(k),
            Request::Disarm => Ok(sup.disarm(k)),
            Request::EStop => Ok(sup.estop(k)),
            Request::Reset => sup.reset(k),
            Request::SetReference(reference) => {
                if sup.applies_command() {
                    let r_now = st.reference.at(k).r;
                    if let Some(old) = st.reference.start(reference, cmd.id, k, r_now) {
                        port.give_back(old);
                    }
                    Ok(Accepted::Changed)
                } else {
                    port.give_back(reference);
                    Err(Refused::NotArmed)
                }
            }
            Request::StopReference => {
                if st.reference.is_holding() {
                    Ok(Accepted::Unchanged)
                } else {
                    let r_now = st.reference.at(k).r;
                    if let Some(old) = st.reference.hold(r_now) {
                        port.give_back(old);
                    }
                    Ok(Accepted::Changed)
                }
            }
        };
        st.ack = Ack {
            id: cmd.id,
            result: AckResult::from(result),
        };
    }
}

/// E-stop and disarm from the safety lane, after the mailbox: whatever was queued there, the
/// safe request is the last word of this period.
#[inline]
fn take_safety(parts: &LoopParts, st: &mut LoopState, k: u64) {
    let Some(lane) = &parts.safety else {
        return;
    };
    let asked = lane.requested();
    if asked.disarm > st.safety.disarm {
        st.supervisor.disarm(k);
        st.safety.disarm = asked.disarm;
    }
    if asked.estop > st.safety.estop {
        st.supervisor.estop(k);
        st.safety.estop = asked.estop;
    }
}

/// The end-of-period snapshot on the board, and the heartbeat.
#[inline]
fn publish(parts: &LoopParts, st: &mut LoopState, k: u64, t: f64, y: f64, r: f64, u: f64) {
    if let Some(hb) = &parts.heartbeat {
        hb.fetch_add(1, Ordering::Release);
    }
    let Some(board) = &parts.board else {
        return;
    };
    let sup = &st.supervisor;
    st.status = LoopStatus {
        tick: k,
        t,
        heartbeat: st.stats.ticks,
        lifecycle: sup.state(),
        estop_latched: sup.estop_latched(),
        trip: sup.trip(),
        last_trip: sup.last_trip(),
        trips: sup.trips(),
        position: y,
        reference: r,
        command: u,
        controller: parts.bank.active(),
        reference_id: st.reference.id(),
        stats: st.stats,
        ack: st.ack,
        safety: st.safety,
        running: true,
    };
    board.publish(&st.status);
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
            Some(SwitchRequest::Replace { slot, controller }) => {
                let active = parts.bank.active();
                match parts.bank.replace(slot, controller) {
                    Ok(old) => {
                        if let Some(old) = old {
                            port.give_back(old);
                        }
                        // Only a new active controller needs the bumpless start.
                        slot == active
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
pub(super) fn push_record(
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
fn account_overrun(t0: u64, k: &mut u64, s: &LoopSettings, stats: &mut LoopStats) -> bool {
    let end = rt::now_ns();
    let next_start = t0 + *k * s.period_ns;
    if end <= next_start {
        return false;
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
    true
}
