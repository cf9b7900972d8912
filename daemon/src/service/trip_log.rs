//! The trip log: a non-real-time thread that watches the loop's status board and logs every
//! trip when it happens (journald fields REASON, TICK, SAFE_AT_TICK, DATA (the typed detail,
//! e.g. `FollowingError { error_m: 0.0131, limit_m: 0.012, dr_m_per_s: 0.0 }`), DETAIL), and
//! keeps the last [`HISTORY`] trips for `ehactl status` and `ehactl trips`.
//!
//! The loop never logs: it records the trip on the board (lock-free, no allocation) as it
//! always did; this thread reads the board every [`POLL`]. The board holds the current trip
//! and the trip count, so a trip that came and went (reset) between two looks is counted
//! and reported as missed rather than silently skipped.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use eha_supervisor::{Limits, TripEvent};

use super::api::Trip;
use crate::control_loop::StatusBoard;

/// The reason as the protocol spells it (`following_error`, ...), for the REASON field.
fn wire_name(t: &Trip) -> String {
    serde_json::to_value(t.reason)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// Trips kept.
pub const HISTORY: usize = 16;

/// How often the board is read.
const POLL: Duration = Duration::from_millis(1);

/// The last trips, oldest first (shared with the API; never with the loop).
pub(crate) type History = Arc<Mutex<VecDeque<Trip>>>;

struct TripLog {
    board: Arc<StatusBoard>,
    limits: Limits,
    names: Vec<&'static str>,
    history: History,
    /// The board's trip count when last read.
    seen: u64,
    /// The last trip logged (its safe tick may become known later).
    last: Option<TripEvent>,
}

/// Starts the thread; it reads the board once more after `done` is set, then ends.
pub(crate) fn spawn(
    board: Arc<StatusBoard>,
    limits: Limits,
    names: Vec<&'static str>,
    history: History,
    done: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<()>> {
    let mut log = TripLog {
        board,
        limits,
        names,
        history,
        seen: 0,
        last: None,
    };
    std::thread::Builder::new()
        .name("eha-trips".into())
        .spawn(move || {
            while !done.load(Ordering::Acquire) {
                log.poll();
                std::thread::sleep(POLL);
            }
            log.poll();
        })
}

impl TripLog {
    fn poll(&mut self) {
        let s = self.board.read();
        let newest = s.trip.or(s.last_trip);
        if s.trips > self.seen {
            let missed = s.trips - self.seen - 1;
            self.seen = s.trips;
            if missed > 0 {
                tracing::warn!(
                    missed,
                    "{missed} trips came and went between two reads of the status board; \
                     only the newest is logged"
                );
            }
            if let Some(ev) = newest {
                self.record(ev);
            }
        } else if let (Some(ev), Some(last)) = (newest, self.last)
            && ev.tick == last.tick
            && ev.reason() == last.reason()
            && ev.safe_at_tick != last.safe_at_tick
        {
            // The same trip, now with the tick its 0 V went out.
            self.last = Some(ev);
            let trip = Trip::from_event(&ev, &self.limits, &self.names);
            if let Ok(mut h) = self.history.lock()
                && let Some(back) = h.back_mut()
            {
                *back = trip;
            }
        }
    }

    fn record(&mut self, ev: TripEvent) {
        self.last = Some(ev);
        let trip = Trip::from_event(&ev, &self.limits, &self.names);
        tracing::error!(
            reason = %wire_name(&trip),
            tick = trip.tick,
            safe_at_tick = trip.safe_at_tick,
            data = ?ev.detail,
            detail = %trip.detail,
            "trip at tick {}: {} ({})",
            trip.tick,
            trip.reason.name(),
            trip.detail
        );
        if let Ok(mut h) = self.history.lock() {
            if h.len() == HISTORY {
                h.pop_front();
            }
            h.push_back(trip);
        }
    }
}
