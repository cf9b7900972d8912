//! The status board: the loop publishes a `Copy` snapshot of itself at the end of every period,
//! and any number of threads read the latest one at any rate, without ever making the loop
//! wait (a sequence lock over atomic words: the one writer never blocks or retries, readers
//! retry while a write is in progress).
//!
//! The snapshot is stored as `u64` words in `AtomicU64`s, so a reader racing the writer only
//! ever sees whole words and the sequence check throws the torn snapshot away: no `unsafe`.

use std::sync::atomic::{AtomicU64, Ordering, fence};

use eha_hal::{ErrorKind, HalCall};
use eha_supervisor::{
    Accepted, Refused, SoftLimitSource, StaleCause, SupervisorState, TripDetail, TripEvent,
    TripReason,
};

use super::LoopStats;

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
    pub lifecycle: SupervisorState,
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
            lifecycle: SupervisorState::Unconfigured,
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
const WORDS: usize = 33;

/// Words of an encoded `Option<TripEvent>`: the head (present, reason, the detail's small
/// fields), tick, safe tick and three payload words (see [`encode_detail`]).
const TRIP_WORDS: usize = 6;

/// A reason's code on the board: its index in [`TripReason::ALL`].
fn reason_code(reason: TripReason) -> u8 {
    TripReason::ALL
        .iter()
        .position(|r| *r == reason)
        .unwrap_or(0) as u8
}

fn reason_from_code(code: u8) -> TripReason {
    TripReason::ALL
        .get(usize::from(code))
        .copied()
        .unwrap_or(TripReason::LoopPanic)
}

const HAL_CALLS: [HalCall; 5] = [
    HalCall::Read,
    HalCall::Write,
    HalCall::AwaitPeriod,
    HalCall::Enable,
    HalCall::EstopInput,
];

const KINDS: [ErrorKind; 6] = [
    ErrorKind::Disconnected,
    ErrorKind::Timeout,
    ErrorKind::InvalidData,
    ErrorKind::NotActive,
    ErrorKind::Io,
    ErrorKind::Other,
];

fn index_of<T: PartialEq>(all: &[T], x: &T, default: usize) -> u64 {
    all.iter().position(|a| a == x).unwrap_or(default) as u64
}

/// A trip detail as words: the head's share (a tag in bits 16..24, a HAL error kind in bits
/// 24..32, a `u32` in bits 32..64; the caller adds the present bit and the reason in bits
/// 8..16) and three payload words (`f64` bits or counts). No allocation.
fn encode_detail(d: &TripDetail) -> (u64, [u64; 3]) {
    let f = f64::to_bits;
    let head = |tag: u64, kind: u64, n: u32| tag << 16 | kind << 24 | u64::from(n) << 32;
    match *d {
        TripDetail::EStop | TripDetail::EStopInput | TripDetail::LoopPanic => (0, [0; 3]),
        TripDetail::FollowingError {
            error_m,
            limit_m,
            dr_m_per_s,
        } => (0, [f(error_m), f(limit_m), f(dr_m_per_s)]),
        TripDetail::SoftLimit {
            which,
            value_m,
            min_m,
            max_m,
        } => {
            let tag = match which {
                SoftLimitSource::Position => 0,
                SoftLimitSource::Reference => 1,
            };
            (head(tag, 0, 0), [f(value_m), f(min_m), f(max_m)])
        }
        TripDetail::SensorStale {
            cause: StaleCause::NoSample { periods },
        } => (head(0, 0, periods), [0; 3]),
        TripDetail::SensorStale {
            cause:
                StaleCause::Frozen {
                    periods,
                    position_m,
                    command_v,
                },
        } => (head(1, 0, periods), [f(position_m), f(command_v), 0]),
        TripDetail::SensorNotFinite { position_m } => (0, [f(position_m), 0, 0]),
        TripDetail::DeviceFault { code } => (head(0, 0, code), [0; 3]),
        TripDetail::PositionJump {
            jump_m,
            limit_m,
            periods,
        } => (0, [f(jump_m), f(limit_m), periods]),
        TripDetail::CommandSaturation {
            requested_v,
            periods,
        } => (0, [f(requested_v), periods, 0]),
        TripDetail::SlewRate { command_v, periods } => (0, [f(command_v), periods, 0]),
        TripDetail::Backend { during, kind } => {
            let call = index_of(&HAL_CALLS, &during, 0);
            let kind = index_of(&KINDS, &kind, KINDS.len() - 1);
            (head(call, kind, 0), [0; 3])
        }
        TripDetail::OverrunBurst { overruns, window } => {
            (head(0, 0, overruns), [u64::from(window), 0, 0])
        }
        TripDetail::CommandNotFinite { controller, value } => {
            (head(0, 0, u32::from(controller)), [f(value), 0, 0])
        }
    }
}

/// The inverse of [`encode_detail`], for the reason in the head.
fn decode_detail(reason: TripReason, head: u64, w: [u64; 3]) -> TripDetail {
    let f = f64::from_bits;
    let tag = (head >> 16 & 0xff) as usize;
    let kind = (head >> 24 & 0xff) as usize;
    let n = (head >> 32) as u32;
    match reason {
        TripReason::EStop => TripDetail::EStop,
        TripReason::EStopInput => TripDetail::EStopInput,
        TripReason::FollowingError => TripDetail::FollowingError {
            error_m: f(w[0]),
            limit_m: f(w[1]),
            dr_m_per_s: f(w[2]),
        },
        TripReason::SoftLimit => TripDetail::SoftLimit {
            which: if tag == 1 {
                SoftLimitSource::Reference
            } else {
                SoftLimitSource::Position
            },
            value_m: f(w[0]),
            min_m: f(w[1]),
            max_m: f(w[2]),
        },
        TripReason::SensorStale if tag == 1 => TripDetail::SensorStale {
            cause: StaleCause::Frozen {
                periods: n,
                position_m: f(w[0]),
                command_v: f(w[1]),
            },
        },
        TripReason::SensorStale => TripDetail::SensorStale {
            cause: StaleCause::NoSample { periods: n },
        },
        TripReason::SensorNotFinite => TripDetail::SensorNotFinite {
            position_m: f(w[0]),
        },
        TripReason::DeviceFault => TripDetail::DeviceFault { code: n },
        TripReason::PositionJump => TripDetail::PositionJump {
            jump_m: f(w[0]),
            limit_m: f(w[1]),
            periods: w[2],
        },
        TripReason::CommandSaturation => TripDetail::CommandSaturation {
            requested_v: f(w[0]),
            periods: w[1],
        },
        TripReason::SlewRate => TripDetail::SlewRate {
            command_v: f(w[0]),
            periods: w[1],
        },
        TripReason::BackendError => TripDetail::Backend {
            during: HAL_CALLS.get(tag).copied().unwrap_or(HalCall::Read),
            kind: KINDS.get(kind).copied().unwrap_or(ErrorKind::Other),
        },
        TripReason::OverrunBurst => TripDetail::OverrunBurst {
            overruns: n,
            window: w[0] as u32,
        },
        TripReason::CommandNotFinite => TripDetail::CommandNotFinite {
            controller: n as u8,
            value: f(w[0]),
        },
        // LoopPanic, and any reason newer than this board (the round-trip test covers
        // every one in `TripReason::ALL`).
        _ => TripDetail::LoopPanic,
    }
}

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
                self.i += TRIP_WORDS - 1;
            }
            Some(t) => {
                let (head, payload) = encode_detail(&t.detail);
                self.u(1 | u64::from(reason_code(t.reason())) << 8 | head);
                self.u(t.tick);
                self.u(t.safe_at_tick.map_or(u64::MAX, |s| s));
                for w in payload {
                    self.u(w);
                }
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
            self.i += TRIP_WORDS - 1;
            return None;
        }
        let reason = reason_from_code((head >> 8 & 0xff) as u8);
        let tick = self.u();
        let safe = self.u();
        let payload = [self.u(), self.u(), self.u()];
        Some(TripEvent {
            detail: decode_detail(reason, head, payload),
            tick,
            safe_at_tick: (safe != u64::MAX).then_some(safe),
        })
    }
}

fn lifecycle_code(l: SupervisorState) -> u64 {
    match l {
        SupervisorState::Unconfigured => 0,
        SupervisorState::Inactive => 1,
        SupervisorState::Armed => 2,
        SupervisorState::Fault => 3,
    }
}

fn lifecycle_from(c: u64) -> SupervisorState {
    match c {
        1 => SupervisorState::Inactive,
        2 => SupervisorState::Armed,
        3 => SupervisorState::Fault,
        _ => SupervisorState::Unconfigured,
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
    use std::sync::Arc;

    fn sample(i: u64) -> LoopStatus {
        LoopStatus {
            tick: i,
            t: i as f64 * 1e-3,
            heartbeat: i + 1,
            lifecycle: SupervisorState::Fault,
            estop_latched: true,
            trip: Some(TripEvent {
                detail: TripDetail::FollowingError {
                    error_m: 0.013,
                    limit_m: 0.012,
                    dr_m_per_s: -0.5,
                },
                tick: i,
                safe_at_tick: Some(i),
            }),
            last_trip: Some(TripEvent {
                detail: TripDetail::OverrunBurst {
                    overruns: 10,
                    window: 100,
                },
                tick: 3,
                safe_at_tick: None,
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
        assert_eq!(board.read().lifecycle, SupervisorState::Unconfigured);
        let s = sample(11);
        board.publish(&s);
        assert_eq!(board.read(), s);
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
        for reason in TripReason::ALL {
            assert_eq!(reason_from_code(reason_code(reason)), reason);
            let result = AckResult::Refused(Refused::ConditionActive(reason));
            assert_eq!(ack_from(ack_code(result)), result);
        }
    }

    /// One detail of every reason, every sub-kind, every HAL call; NaN and extreme values.
    fn every_detail() -> Vec<TripDetail> {
        let mut all = vec![
            TripDetail::EStop,
            TripDetail::EStopInput,
            TripDetail::LoopPanic,
            TripDetail::FollowingError {
                error_m: 0.0131,
                limit_m: 0.012,
                dr_m_per_s: -0.25,
            },
            TripDetail::SensorStale {
                cause: StaleCause::NoSample { periods: 100 },
            },
            TripDetail::SensorStale {
                cause: StaleCause::Frozen {
                    periods: u32::MAX,
                    position_m: 0.0012345,
                    command_v: 2.5,
                },
            },
            TripDetail::SensorNotFinite {
                position_m: f64::NAN,
            },
            TripDetail::SensorNotFinite {
                position_m: f64::NEG_INFINITY,
            },
            TripDetail::DeviceFault { code: 0xdead_beef },
            TripDetail::PositionJump {
                jump_m: 0.01,
                limit_m: 4.1e-4,
                periods: u64::MAX,
            },
            TripDetail::CommandSaturation {
                requested_v: -25.0,
                periods: 501,
            },
            TripDetail::SlewRate {
                command_v: 1.5,
                periods: 4,
            },
            TripDetail::OverrunBurst {
                overruns: 64,
                window: 1_000_000,
            },
            TripDetail::CommandNotFinite {
                controller: 255,
                value: f64::INFINITY,
            },
        ];
        for which in [SoftLimitSource::Position, SoftLimitSource::Reference] {
            all.push(TripDetail::SoftLimit {
                which,
                value_m: 0.0551,
                min_m: -0.055,
                max_m: 0.055,
            });
        }
        for during in HAL_CALLS {
            for kind in KINDS {
                all.push(TripDetail::Backend { during, kind });
            }
        }
        all
    }

    #[test]
    fn every_trip_detail_round_trips() {
        let details = every_detail();
        for reason in TripReason::ALL {
            assert!(
                details.iter().any(|d| d.reason() == reason),
                "no detail of {reason:?} in the round trip"
            );
        }
        for (i, detail) in details.into_iter().enumerate() {
            for safe_at_tick in [None, Some(i as u64 + 1)] {
                let trip = Some(TripEvent {
                    detail,
                    tick: i as u64,
                    safe_at_tick,
                });
                let mut e = Enc {
                    w: [0; WORDS],
                    i: 0,
                };
                e.trip(trip);
                e.trip(None);
                assert_eq!(e.i, 2 * TRIP_WORDS);
                let mut d = Dec { w: &e.w, i: 0 };
                let back = d.trip();
                assert_eq!(d.trip(), None);
                assert_eq!(d.i, 2 * TRIP_WORDS);
                // Debug, not ==: NaN is not equal to itself.
                assert_eq!(format!("{back:?}"), format!("{trip:?}"));
            }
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
