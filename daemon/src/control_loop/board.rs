//! The status board: the loop publishes a `Copy` snapshot of itself at the end of every period,
//! and any number of threads read the latest one at any rate, without ever making the loop
//! wait (a sequence lock over atomic words: the one writer never blocks or retries, readers
//! retry while a write is in progress).
//!
//! The snapshot is stored as `u64` words in `AtomicU64`s, so a reader racing the writer only
//! ever sees whole words and the sequence check throws the torn snapshot away: no `unsafe`.

use std::sync::atomic::{AtomicU64, Ordering, fence};

use super::LoopStats;
use crate::supervisor::{Accepted, Lifecycle, Refused, TripEvent, reason_code, reason_from_code};

/// The reply of the loop to one request, by the request's id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ack {
    /// Id of the last request the loop took (0: none yet).
    pub id: u64,
    pub result: AckResult,
}

/// What became of a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AckResult {
    #[default]
    Done,
    Unchanged,
    Refused(Refused),
}

impl From<Result<Accepted, Refused>> for AckResult {
    fn from(r: Result<Accepted, Refused>) -> Self {
        match r {
            Ok(Accepted::Changed) => AckResult::Done,
            Ok(Accepted::Unchanged) => AckResult::Unchanged,
            Err(e) => AckResult::Refused(e),
        }
    }
}

/// What the loop publishes every period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopStatus {
    /// The period just completed, and its time [s].
    pub tick: u64,
    pub t: f64,
    /// Periods completed (the heartbeat).
    pub heartbeat: u64,
    pub lifecycle: Lifecycle,
    pub estop_latched: bool,
    pub trip: Option<TripEvent>,
    pub last_trip: Option<TripEvent>,
    pub trips: u64,
    pub position: f64,
    pub reference: f64,
    pub command: f64,
    /// Bank id of the active controller.
    pub controller: u8,
    /// Id of the running reference (0: holding `reference`).
    pub reference_id: u64,
    pub stats: LoopStats,
    pub ack: Ack,
    /// Safety-lane requests carried out so far.
    pub safety: super::safety::SafetyAck,
    /// False once the loop has ended.
    pub running: bool,
}

impl Default for LoopStatus {
    fn default() -> Self {
        LoopStatus {
            tick: 0,
            t: 0.0,
            heartbeat: 0,
            lifecycle: Lifecycle::Unconfigured,
            estop_latched: false,
            trip: None,
            last_trip: None,
            trips: 0,
            position: f64::NAN,
            reference: f64::NAN,
            command: 0.0,
            controller: 0,
            reference_id: 0,
            stats: LoopStats::default(),
            ack: Ack::default(),
            safety: super::safety::SafetyAck::default(),
            running: false,
        }
    }
}

/// Words of an encoded [`LoopStatus`].
const WORDS: usize = 35;

struct Enc {
    w: [u64; WORDS],
    i: usize,
}

impl Enc {
    #[inline]
    fn u(&mut self, v: u64) {
        self.w[self.i] = v;
        self.i += 1;
    }
    #[inline]
    fn f(&mut self, v: f64) {
        self.u(v.to_bits());
    }
    #[inline]
    fn trip(&mut self, t: Option<TripEvent>) {
        match t {
            None => {
                self.u(0);
                self.i += 6;
            }
            Some(t) => {
                self.u(1 | u64::from(reason_code(t.reason)) << 8);
                self.u(t.tick);
                self.u(t.safe_at_tick.map_or(u64::MAX, |s| s));
                for v in t.values {
                    self.f(v);
                }
                self.u(t.count);
            }
        }
    }
}

struct Dec<'a> {
    w: &'a [u64; WORDS],
    i: usize,
}

impl Dec<'_> {
    fn u(&mut self) -> u64 {
        self.i += 1;
        self.w[self.i - 1]
    }
    fn f(&mut self) -> f64 {
        f64::from_bits(self.u())
    }
    fn trip(&mut self) -> Option<TripEvent> {
        let head = self.u();
        if head & 1 == 0 {
            self.i += 6;
            return None;
        }
        let reason = reason_from_code((head >> 8) as u8);
        let tick = self.u();
        let safe = self.u();
        let values = [self.f(), self.f(), self.f()];
        Some(TripEvent {
            reason,
            tick,
            safe_at_tick: (safe != u64::MAX).then_some(safe),
            values,
            count: self.u(),
        })
    }
}

fn lifecycle_code(l: Lifecycle) -> u64 {
    match l {
        Lifecycle::Unconfigured => 0,
        Lifecycle::Inactive => 1,
        Lifecycle::Armed => 2,
        Lifecycle::Fault => 3,
    }
}

fn lifecycle_from(c: u64) -> Lifecycle {
    match c {
        1 => Lifecycle::Inactive,
        2 => Lifecycle::Armed,
        3 => Lifecycle::Fault,
        _ => Lifecycle::Unconfigured,
    }
}

fn ack_code(r: AckResult) -> u64 {
    let (kind, reason) = match r {
        AckResult::Done => (0, 0),
        AckResult::Unchanged => (1, 0),
        AckResult::Refused(Refused::InFault(t)) => (2, reason_code(t)),
        AckResult::Refused(Refused::EStopLatched) => (3, 0),
        AckResult::Refused(Refused::ConditionActive(t)) => (4, reason_code(t)),
        AckResult::Refused(Refused::NotArmed) => (5, 0),
        AckResult::Refused(Refused::NotConfigured) => (6, 0),
        AckResult::Refused(Refused::Busy) => (7, 0),
    };
    kind << 8 | u64::from(reason)
}

fn ack_from(c: u64) -> AckResult {
    let reason = reason_from_code((c & 0xff) as u8);
    match c >> 8 {
        0 => AckResult::Done,
        1 => AckResult::Unchanged,
        2 => AckResult::Refused(Refused::InFault(reason)),
        3 => AckResult::Refused(Refused::EStopLatched),
        4 => AckResult::Refused(Refused::ConditionActive(reason)),
        5 => AckResult::Refused(Refused::NotArmed),
        6 => AckResult::Refused(Refused::NotConfigured),
        _ => AckResult::Refused(Refused::Busy),
    }
}

impl LoopStatus {
    fn encode(&self) -> [u64; WORDS] {
        let mut e = Enc {
            w: [0; WORDS],
            i: 0,
        };
        e.u(self.tick);
        e.f(self.t);
        e.u(self.heartbeat);
        e.u(lifecycle_code(self.lifecycle)
            | u64::from(self.estop_latched) << 8
            | u64::from(self.running) << 9
            | u64::from(self.controller) << 16);
        e.trip(self.trip);
        e.trip(self.last_trip);
        e.u(self.trips);
        e.f(self.position);
        e.f(self.reference);
        e.f(self.command);
        e.u(self.reference_id);
        let s = &self.stats;
        for v in [
            s.ticks,
            s.overruns,
            s.missed_periods,
            s.max_overrun_ns,
            s.dropped_records,
            s.stale_samples,
            s.switches,
            s.ignored_switches,
        ] {
            e.u(v);
        }
        e.u(self.ack.id);
        e.u(ack_code(self.ack.result));
        e.u(self.safety.estop);
        e.u(self.safety.disarm);
        debug_assert_eq!(e.i, WORDS);
        e.w
    }

    fn decode(w: &[u64; WORDS]) -> LoopStatus {
        let mut d = Dec { w, i: 0 };
        let tick = d.u();
        let t = d.f();
        let heartbeat = d.u();
        let flags = d.u();
        let trip = d.trip();
        let last_trip = d.trip();
        let trips = d.u();
        let position = d.f();
        let reference = d.f();
        let command = d.f();
        let reference_id = d.u();
        let stats = LoopStats {
            ticks: d.u(),
            overruns: d.u(),
            missed_periods: d.u(),
            max_overrun_ns: d.u(),
            dropped_records: d.u(),
            stale_samples: d.u(),
            switches: d.u(),
            ignored_switches: d.u(),
        };
        let ack = Ack {
            id: d.u(),
            result: ack_from(d.u()),
        };
        let safety = super::safety::SafetyAck {
            estop: d.u(),
            disarm: d.u(),
        };
        LoopStatus {
            tick,
            t,
            heartbeat,
            lifecycle: lifecycle_from(flags & 0xff),
            estop_latched: flags >> 8 & 1 == 1,
            running: flags >> 9 & 1 == 1,
            controller: (flags >> 16 & 0xff) as u8,
            trip,
            last_trip,
            trips,
            position,
            reference,
            command,
            reference_id,
            stats,
            ack,
            safety,
        }
    }
}

/// The board itself: one writer (the loop), any number of readers.
#[derive(Debug)]
pub struct StatusBoard {
    seq: AtomicU64,
    words: [AtomicU64; WORDS],
}

impl Default for StatusBoard {
    fn default() -> Self {
        let board = StatusBoard {
            seq: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
        };
        board.publish(&LoopStatus::default());
        board
    }
}

impl StatusBoard {
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes a snapshot. One writer only (the loop thread); never blocks, never allocates.
    #[inline]
    pub fn publish(&self, status: &LoopStatus) {
        let words = status.encode();
        let s = self.seq.load(Ordering::Relaxed);
        // Odd: a write in progress.
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, w) in self.words.iter().zip(words) {
            slot.store(w, Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The latest whole snapshot. Retries while the writer is in the middle of one (a few
    /// hundred nanoseconds at most); outside the loop thread only.
    pub fn read(&self) -> LoopStatus {
        let mut words = [0u64; WORDS];
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            for (w, slot) in words.iter_mut().zip(&self.words) {
                *w = slot.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return LoopStatus::decode(&words);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::TripReason;
    use std::sync::Arc;

    fn sample(i: u64) -> LoopStatus {
        LoopStatus {
            tick: i,
            t: i as f64 * 1e-3,
            heartbeat: i + 1,
            lifecycle: Lifecycle::Fault,
            estop_latched: true,
            trip: Some(TripEvent {
                reason: TripReason::FollowingError,
                tick: i,
                safe_at_tick: Some(i),
                values: [0.013, 0.012, -0.5],
                count: 7,
            }),
            last_trip: Some(TripEvent {
                reason: TripReason::OverrunBurst,
                tick: 3,
                safe_at_tick: None,
                values: [100.0, f64::NAN, 0.0],
                count: 10,
            }),
            trips: 2,
            position: 0.0123,
            reference: -0.004,
            command: 9.5,
            controller: 4,
            reference_id: 17,
            stats: LoopStats {
                ticks: i + 1,
                overruns: 2,
                missed_periods: 3,
                max_overrun_ns: 12345,
                dropped_records: 5,
                stale_samples: 6,
                switches: 8,
                ignored_switches: 9,
            },
            ack: Ack {
                id: 42,
                result: AckResult::Refused(Refused::ConditionActive(TripReason::SensorStale)),
            },
            safety: crate::control_loop::SafetyAck {
                estop: 3,
                disarm: 4,
            },
            running: true,
        }
    }

    #[test]
    fn a_snapshot_round_trips() {
        let board = StatusBoard::new();
        assert_eq!(board.read().lifecycle, Lifecycle::Unconfigured);
        let s = sample(11);
        board.publish(&s);
        let got = board.read();
        // NaN != NaN: compare the one NaN field by its bits.
        let nan = |t: &LoopStatus| t.last_trip.unwrap().values[1].to_bits();
        assert_eq!(nan(&got), nan(&s));
        let blank = |mut t: LoopStatus| {
            t.last_trip.as_mut().unwrap().values[1] = 0.0;
            t
        };
        assert_eq!(blank(got), blank(s));
        for result in [
            AckResult::Done,
            AckResult::Unchanged,
            AckResult::Refused(Refused::InFault(TripReason::CommandNotFinite)),
            AckResult::Refused(Refused::EStopLatched),
            AckResult::Refused(Refused::NotArmed),
            AckResult::Refused(Refused::NotConfigured),
            AckResult::Refused(Refused::Busy),
        ] {
            assert_eq!(ack_from(ack_code(result)), result);
        }
    }

    #[test]
    fn readers_never_see_a_torn_snapshot() {
        let board = Arc::new(StatusBoard::new());
        let writer = {
            let board = board.clone();
            std::thread::spawn(move || {
                for i in 0..200_000 {
                    board.publish(&sample(i));
                }
            })
        };
        let mut seen = 0;
        while !writer.is_finished() || seen == 0 {
            let s = board.read();
            if s.running {
                // Every field of one snapshot comes from the same `i`.
                assert_eq!(s.heartbeat, s.tick + 1);
                assert_eq!(s.stats.ticks, s.tick + 1);
                assert_eq!(s.trip.unwrap().tick, s.tick);
                assert_eq!(s.t, s.tick as f64 * 1e-3);
                seen += 1;
            }
        }
        writer.join().unwrap();
        assert!(seen > 0);
    }
}
