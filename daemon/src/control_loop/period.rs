//! One control period, as docs/architecture.md §3 draws it, with the supervisor between the HAL
//! read and the HAL write. Nothing here allocates, locks, logs or formats (the one exception is the
//! text of a HAL error on the way out of a run that ends on it).

use std::sync::atomic::{AtomicBool, Ordering};

use eha_control::controller::ControlInput;
use eha_control::estimator::StateEstimate;
use eha_control::reference::Reference;
use eha_hal::pacing::{Pacer, Wake, now_ns};
use eha_hal::{EnableOutput as _, EstopInput as _, HalCall, Rig, TruthState};

use super::board::{Ack, AckResult, LoopStatus};
use super::mailbox::{ReferenceSlot, Request};
use super::safety::SafetyAck;
use super::switching::SwitchRequest;
use super::{LoopFault, LoopParts, LoopSettings, LoopStats};
use crate::telemetry::TickRecord;
use eha_supervisor::{Accepted, Refused, Supervisor, SupervisorState};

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
    /// The enable output is set (a rig without one: never).
    pub enabled: bool,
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
            enabled: false,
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

/// The run ends here: `first_error` says why.
pub(super) struct Halt;

/// What the read step found.
#[derive(Clone, Copy)]
struct Measured {
    y: f64,
    seq: u64,
    /// A new sample (a stale one is last period's position: for the EKF, no measurement).
    fresh: bool,
}

/// What happened at the tick boundary.
#[derive(Clone, Copy)]
struct Boundary {
    /// Another controller (or a new one) runs from this tick.
    switched: bool,
    /// The rig was armed at this tick by a request (not by the run's auto-arm at tick 0).
    armed_now: bool,
}

/// The periods themselves.
pub(super) fn run_periods<R: Rig>(
    rig: &mut R,
    parts: &mut LoopParts,
    s: &LoopSettings,
    pacer: &Pacer,
    producer: &mut rtrb::Producer<TickRecord>,
    stop: &AtomicBool,
    st: &mut LoopState,
) {
    while st.k < s.periods && !stop.load(Ordering::Relaxed) {
        if one_period(rig, parts, s, pacer, producer, st).is_err() {
            return;
        }
    }
}

/// One period: wait, read, check, take requests, estimate, control, supervise, write,
/// record, account. The supervisor sees each step's result once.
#[inline]
fn one_period<R: Rig>(
    rig: &mut R,
    parts: &mut LoopParts,
    s: &LoopSettings,
    pacer: &Pacer,
    producer: &mut rtrb::Producer<TickRecord>,
    st: &mut LoopState,
) -> Result<(), Halt> {
    let k = st.k;
    let wake = wait(rig, pacer, s, st, k)?;
    let m = read(rig, s, st, k)?;
    check_estop_input(rig, s, st, k)?;
    let truth = rig.truth_state();
    let c0 = now_ns();
    let boundary = take_boundary(parts, s, st, k);
    let reference = st.reference.at(k);
    let estimate = parts
        .ekf
        .step(if m.fresh { m.y } else { f64::NAN }, st.u_prev);
    let u_raw = control(parts, st, s, k, &m, estimate, boundary);
    let u = st.supervisor.command(
        k,
        u_raw,
        reference.r,
        reference.dr,
        m.y,
        parts.bank.active(),
    );
    let compute_ns = now_ns() - c0;
    write(rig, s, st, k, u)?;
    let facts = Facts {
        k,
        m,
        truth,
        estimate,
        u_raw,
        boundary,
        wake,
        compute_ns,
    };
    record(parts, s, pacer, producer, st, &facts);
    account(pacer, st, k);
    publish(parts, st, k, k as f64 * ts(s), m.y, reference.r, st.u_prev);
    if s.stop_on_trip && st.supervisor.state() == SupervisorState::Fault {
        // No formatting here: the run's report words the trip.
        st.first_error = Some((LoopFault::Tripped { at_tick: k }, String::new()));
        return Err(Halt);
    }
    Ok(())
}

#[inline]
fn ts(s: &LoopSettings) -> f64 {
    s.period_ns as f64 * 1e-9
}

/// A HAL call failed: the supervisor hears of it; a run of `ehad` ends on it.
#[inline]
fn hal_failed<E: eha_hal::Error>(
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
    during: HalCall,
    e: &E,
) -> Result<(), Halt> {
    match during {
        HalCall::Write | HalCall::Enable => st.supervisor.on_write_error(k, e.kind()),
        _ => st.supervisor.on_read_error(k, e.kind()),
    }
    if s.stop_on_trip {
        let fault = LoopFault::Hal {
            during,
            kind: e.kind(),
            at_tick: k,
        };
        st.first_error = Some((fault, format!("{fault}: {e}")));
        return Err(Halt);
    }
    Ok(())
}

/// Waits for the period to start: on the loop's clock, or for the rig.
#[inline]
fn wait<R: Rig>(
    rig: &mut R,
    pacer: &Pacer,
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
) -> Result<Wake, Halt> {
    match pacer.wait(rig, k) {
        Ok(w) => Ok(w),
        Err(e) => {
            hal_failed(s, st, k, HalCall::AwaitPeriod, &e)?;
            let now = now_ns();
            Ok(Wake {
                scheduled_ns: now,
                woke_ns: now,
            })
        }
    }
}

/// Reads the sample; the supervisor checks it.
#[inline]
fn read<R: Rig>(
    rig: &mut R,
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
) -> Result<Measured, Halt> {
    let m = match rig.read() {
        Ok(sample) => {
            if sample.status.stale {
                st.stats.stale_samples += 1;
            }
            st.last_seq = sample.seq;
            st.supervisor.on_sample(k, &sample);
            Measured {
                y: sample.position,
                seq: sample.seq,
                fresh: !sample.status.stale,
            }
        }
        Err(e) => {
            hal_failed(s, st, k, HalCall::Read, &e)?;
            Measured {
                y: f64::NAN,
                seq: st.last_seq,
                fresh: true,
            }
        }
    };
    if m.y.is_finite() {
        st.last_position = m.y;
    }
    Ok(m)
}

/// The hardware e-stop input, on a rig that has one.
#[inline]
fn check_estop_input<R: Rig>(
    rig: &mut R,
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
) -> Result<(), Halt> {
    let Some(mut input) = rig.estop_input() else {
        return Ok(());
    };
    match input.estop_asserted() {
        Ok(asserted) => {
            st.supervisor.on_estop_input(k, asserted);
            Ok(())
        }
        Err(e) => hal_failed(s, st, k, HalCall::EstopInput, &e),
    }
}

/// Requests at the tick boundary: lifecycle, references, controller switches.
#[inline]
fn take_boundary(parts: &mut LoopParts, s: &LoopSettings, st: &mut LoopState, k: u64) -> Boundary {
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
    Boundary {
        switched,
        armed_now,
    }
}

/// The active controller's command, when the supervisor lets commands through.
#[inline]
fn control(
    parts: &mut LoopParts,
    st: &mut LoopState,
    s: &LoopSettings,
    k: u64,
    m: &Measured,
    estimate: StateEstimate,
    b: Boundary,
) -> f64 {
    if !st.supervisor.applies_command() {
        return 0.0;
    }
    let input = ControlInput {
        t: k as f64 * ts(s),
        reference: st.reference.at(k),
        reference_next: st.reference.at(k + 1),
        measured: m.y,
        estimate,
        u_prev: st.u_prev,
    };
    let controller = parts.bank.active_mut();
    if b.armed_now || b.switched {
        // Bank entries come back with the state of their last stint: start afresh, from
        // the command applied last (0 V when arming).
        controller.reset();
        controller.init_bumpless(&input, st.u_prev);
    }
    controller.step(&input)
}

/// Writes the command when the supervisor applies it, else the safe command; the enable
/// output goes up before a driven write and down after a safe one.
#[inline]
fn write<R: Rig>(
    rig: &mut R,
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
    u: f64,
) -> Result<(), Halt> {
    if st.supervisor.wants_enable() && !st.enabled {
        set_enable(rig, s, st, k, true)?;
    }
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
            hal_failed(s, st, k, HalCall::Write, &e)?;
            // A failed write may leave the last command in force: command 0 V.
            if rig.write_safe().is_ok() {
                st.supervisor.on_safe_written_after_error(k);
            }
            st.u_prev = 0.0;
        }
    }
    if !st.supervisor.wants_enable() && st.enabled {
        set_enable(rig, s, st, k, false)?;
    }
    Ok(())
}

/// Sets the enable output of a rig that has one.
#[inline]
fn set_enable<R: Rig>(
    rig: &mut R,
    s: &LoopSettings,
    st: &mut LoopState,
    k: u64,
    on: bool,
) -> Result<(), Halt> {
    let Some(mut output) = rig.enable_output() else {
        return Ok(());
    };
    match output.set_enabled(on) {
        Ok(()) => {
            st.enabled = on;
            Ok(())
        }
        Err(e) => hal_failed(s, st, k, HalCall::Enable, &e),
    }
}

/// What a period's record is made of, beside the loop state.
#[derive(Clone, Copy)]
struct Facts {
    k: u64,
    m: Measured,
    truth: Option<TruthState>,
    estimate: StateEstimate,
    u_raw: f64,
    boundary: Boundary,
    wake: Wake,
    compute_ns: u64,
}

/// The period's telemetry record.
#[inline]
fn record(
    parts: &LoopParts,
    s: &LoopSettings,
    pacer: &Pacer,
    producer: &mut rtrb::Producer<TickRecord>,
    st: &mut LoopState,
    f: &Facts,
) {
    let Facts {
        k,
        m,
        truth,
        estimate,
        u_raw,
        boundary: b,
        wake,
        compute_ns,
    } = *f;
    let reference = st.reference.at(k);
    let (x_true, v_true, p1, p2) = match truth {
        Some(tr) => (tr.x, tr.v, tr.p1, tr.p2),
        None => (f64::NAN, f64::NAN, f64::NAN, f64::NAN),
    };
    let x_for_error = if x_true.is_finite() { x_true } else { m.y };
    let record = TickRecord {
        k,
        t: k as f64 * ts(s),
        r: reference.r,
        dr: reference.dr,
        y: m.y,
        sample_seq: m.seq,
        x_hat: estimate.x,
        v_hat: estimate.v,
        a_hat: estimate.a,
        x_true,
        v_true,
        p1,
        p2,
        u_raw,
        u: st.u_prev,
        e: reference.r - x_for_error,
        saturated: u_raw.abs() >= s.supervisor.max_volts || !u_raw.is_finite(),
        controller: parts.bank.active(),
        switched: b.switched,
        lateness_ns: wake.lateness_ns(),
        compute_ns,
    };
    st.last_record = record;
    push_record(producer, record, pacer.real_time(), &mut st.stats);
}

/// Counts the period, and an overrun into the next one; the supervisor hears of both.
#[inline]
fn account(pacer: &Pacer, st: &mut LoopState, k: u64) {
    st.stats.ticks += 1;
    let end = pacer.end(k + 1);
    if end.overran() {
        st.stats.overruns += 1;
        st.stats.max_overrun_ns = st.stats.max_overrun_ns.max(end.overrun_ns);
        st.stats.missed_periods += end.next - (k + 1);
    }
    st.k = end.next;
    st.supervisor.on_period_end(k, end.overran());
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

/// A loop that is not held to wall-clock time (a lockstep simulator paces it) waits for the
/// writer, so no record is lost. In real time a full ring drops the record and counts it.
#[inline]
pub(super) fn push_record(
    producer: &mut rtrb::Producer<TickRecord>,
    mut record: TickRecord,
    real_time: bool,
    stats: &mut LoopStats,
) {
    loop {
        match producer.push(record) {
            Ok(()) => return,
            Err(rtrb::PushError::Full(back)) if !real_time && !producer.is_abandoned() => {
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
