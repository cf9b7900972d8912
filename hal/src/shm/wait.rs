//! Hybrid waiting: poll the shared-memory data for a bounded spin window, then block on the
//! iceoryx2 event as before.
//!
//! Why: an iceoryx2 event is a Unix datagram plus bookkeeping, so a round trip in which both
//! sides block on events is slower than a plain datagram exchange. In lockstep the answer
//! usually comes within microseconds (the simulator's plant step is ~3 us), so the waiting
//! side first polls the data itself (`std::hint::spin_loop` between polls, the clock read
//! every [`POLLS_PER_CLOCK_CHECK`] polls) and only blocks once the window has passed.
//!
//! The trade-off: a waiting side burns up to one window of CPU per wait, and while it spins
//! a peer on the same core cannot run to produce what is being waited for: at SCHED_FIFO the
//! peer is starved for the whole window, and even at normal priority the scheduler rarely
//! preempts the spinner, so two peers sharing a core pay a full window per wait. The window
//! is bounded, and [`HybridWait`] stops spinning when it does not pay (a window that ran out
//! without the data makes it skip spinning for the next 1, 2, 4 ... up to [`MAX_BACKOFF`]
//! waits, which block at once; a window that finds the data resets that), so an idle peer, a
//! peer on the same core or a peer slower than the window costs one window per
//! [`MAX_BACKOFF`] waits once the back-off has grown. A zero window blocks at once, exactly as
//! without spinning; use it when both processes share a core at real-time priority.
//!
//! Spinning pays only when the two processes run on different cores. Left alone, the Linux
//! scheduler tends to keep a ping-pong pair that blocks on each other on one core (a woken
//! task goes to its waker's CPU), where the back-off then leaves the waits blocking as
//! before; pin the two to different CPUs (`taskset`, `sched_setaffinity`) for the speed-up.
//!
//! No lost wake-ups: the peer publishes the data before it notifies; the waiter polls the
//! data after every wake-up and once more right before it blocks (after
//! [`HybridWait::before_blocking`] has drained stale notifications), so a notification sent
//! after that last poll finds the listener about to block and wakes it.
//!
//! Stale notifications: when spinning finds the data, its notification is left pending (not
//! read, which would cost a system call on every period). iceoryx2 coalesces them: a
//! notifier only sends while the listener is idle, so at most one is ever pending per
//! listener, and while one is pending the peer's `notify` costs an atomic operation instead
//! of a system call. It is drained before the waiter next blocks after spinning, so that a
//! stale notification cannot end that blocking wait early.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};

use super::protocol::ShmService;

/// Polls between two readings of the clock while spinning. One poll of a subscriber or a
/// blackboard entry plus a `spin_loop` hint takes well under 0.1 us, so the window is
/// overshot by a few microseconds at most.
pub const POLLS_PER_CLOCK_CHECK: u32 = 32;

/// Longest run of waits that skip spinning after windows that ran out. Long enough that the
/// probes of two peers stuck on one core (one window each per this many waits) stay out of
/// the 99th percentile of their round trips.
pub const MAX_BACKOFF: u32 = 512;

/// Calls `poll` until it returns `Some` or `window` has passed (`None`), with
/// `std::hint::spin_loop` between calls. A zero window returns `None` without polling. Never
/// allocates, never makes a system call other than reading the clock (vDSO on Linux).
pub fn spin_poll<R>(window: Duration, mut poll: impl FnMut() -> Option<R>) -> Option<R> {
    if window.is_zero() {
        return None;
    }
    let start = Instant::now();
    loop {
        for _ in 0..POLLS_PER_CLOCK_CHECK {
            if let Some(r) = poll() {
                return Some(r);
            }
            std::hint::spin_loop();
        }
        if start.elapsed() >= window {
            return None;
        }
    }
}

/// The spinning half of a spin-then-block wait, with its back-off (see the module doc). One
/// per waiting port; `Copy`, no allocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HybridWait {
    window: Duration,
    /// Waits left that skip spinning.
    skip: u32,
    /// Length of the next run of skipped waits after a miss (0: none missed lately).
    backoff: u32,
}

impl HybridWait {
    /// Spins for up to `window` per wait; zero never spins.
    pub fn new(window: Duration) -> Self {
        Self {
            window,
            skip: 0,
            backoff: 0,
        }
    }

    /// The configured window.
    pub fn window(&self) -> Duration {
        self.window
    }

    /// Whether the coming wait skips spinning because recent windows ran out.
    pub fn backing_off(&self) -> bool {
        self.skip > 0
    }

    /// Spins on `poll` for the window, unless backing off or the window is zero (`None` at
    /// once, without polling).
    pub fn spin<R>(&mut self, poll: impl FnMut() -> Option<R>) -> Option<R> {
        let window = self.next_window();
        if window.is_zero() {
            return None;
        }
        let got = spin_poll(window, poll);
        self.record(got.is_some());
        got
    }

    /// The part of a wait before blocking on `listener`: [`spin`](Self::spin); if that ran
    /// out, drains the notifications pending at `listener` and polls once more. `Ok(None)`:
    /// block on `listener` now (a notification sent after the last poll wakes it), then poll
    /// again. Without spinning (zero window, backing off) nothing is polled nor drained.
    pub fn before_blocking<R>(
        &mut self,
        listener: &Listener<ShmService>,
        mut poll: impl FnMut() -> Option<R>,
    ) -> Result<Option<R>, ListenerWaitError> {
        let window = self.next_window();
        if window.is_zero() {
            return Ok(None);
        }
        if let Some(r) = spin_poll(window, &mut poll) {
            self.record(true);
            return Ok(Some(r));
        }
        match listener.try_wait(|_| {}) {
            // A signal during a non-blocking read: nothing drained, the blocking wait that
            // follows at worst returns early once.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(e),
        }
        // Data that came with the last drained notification still counts as found spinning.
        let got = poll();
        self.record(got.is_some());
        Ok(got)
    }

    fn next_window(&mut self) -> Duration {
        if self.skip > 0 {
            self.skip -= 1;
            return Duration::ZERO;
        }
        self.window
    }

    fn record(&mut self, found: bool) {
        if found {
            self.backoff = 0;
        } else {
            self.backoff = (self.backoff * 2).clamp(1, MAX_BACKOFF);
            self.skip = self.backoff;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::protocol;
    use iceoryx2::port::notifier::Notifier;
    use iceoryx2::prelude::*;
    use iceoryx2::service::port_factory::event;

    #[test]
    fn spin_poll_returns_the_first_value_and_stops_polling() {
        let mut calls = 0;
        let got = spin_poll(Duration::from_secs(60), || {
            calls += 1;
            (calls == 5).then_some(calls * 10)
        });
        assert_eq!(got, Some(50));
        assert_eq!(calls, 5);
    }

    #[test]
    fn spin_poll_gives_up_after_the_window_having_polled() {
        let mut calls = 0u64;
        let got: Option<()> = spin_poll(Duration::from_micros(200), || {
            calls += 1;
            None
        });
        assert_eq!(got, None);
        // At least one full batch before the first look at the clock.
        assert!(calls >= u64::from(POLLS_PER_CLOCK_CHECK), "{calls}");
        assert_eq!(calls % u64::from(POLLS_PER_CLOCK_CHECK), 0);
    }

    #[test]
    fn a_zero_window_never_polls() {
        let mut calls = 0;
        let got: Option<()> = spin_poll(Duration::ZERO, || {
            calls += 1;
            None
        });
        assert_eq!((got, calls), (None, 0));
    }

    /// A notifier and a listener of one event service (ports before service before node).
    struct EventPair {
        notifier: Notifier<ShmService>,
        listener: Listener<ShmService>,
        _service: event::PortFactory<ShmService>,
        _node: Node<ShmService>,
    }

    fn event_pair(tag: &str) -> EventPair {
        let node = protocol::node("eha-hal-wait-test").unwrap();
        let name = format!("eha/test_wait_{}_{tag}/wake", std::process::id());
        let service = protocol::wake_qos(
            node.service_builder(&ServiceName::new(&name).unwrap())
                .event(),
        )
        .open_or_create()
        .unwrap();
        EventPair {
            notifier: service.notifier_builder().create().unwrap(),
            listener: service.listener_builder().create().unwrap(),
            _service: service,
            _node: node,
        }
    }

    #[test]
    fn data_found_while_spinning_leaves_the_notification_for_later() {
        let EventPair {
            notifier, listener, ..
        } = &event_pair("found");
        notifier.notify().unwrap();
        let got = HybridWait::new(Duration::from_millis(1))
            .before_blocking(listener, || Some(7))
            .unwrap();
        assert_eq!(got, Some(7));
        // Not drained on the fast path: still pending.
        assert_eq!(listener.try_wait(|_| {}).unwrap(), 1);
    }

    #[test]
    fn stale_notifications_are_drained_before_blocking() {
        let EventPair {
            notifier, listener, ..
        } = &event_pair("stale");
        // Three notifications for data the waiter has already taken.
        for _ in 0..3 {
            notifier.notify().unwrap();
        }
        let mut polls = 0u32;
        let mut wait = HybridWait::new(Duration::from_micros(100));
        let got: Option<()> = wait
            .before_blocking(listener, || {
                polls += 1;
                None
            })
            .unwrap();
        assert_eq!(got, None);
        // Spun, drained, then polled once more.
        assert_eq!(polls % POLLS_PER_CLOCK_CHECK, 1, "{polls}");
        // Nothing left that would end the blocking wait early.
        assert_eq!(listener.try_wait(|_| {}).unwrap(), 0);
        // And a notification sent now still wakes the listener.
        notifier.notify().unwrap();
        assert_eq!(
            listener.timed_wait(|_| {}, Duration::from_secs(5)).unwrap(),
            1
        );
    }

    #[test]
    fn a_zero_window_neither_polls_nor_drains() {
        let EventPair {
            notifier, listener, ..
        } = &event_pair("zero");
        notifier.notify().unwrap();
        let mut polls = 0;
        let got: Option<()> = HybridWait::new(Duration::ZERO)
            .before_blocking(listener, || {
                polls += 1;
                None
            })
            .unwrap();
        assert_eq!((got, polls), (None, 0));
        assert_eq!(listener.try_wait(|_| {}).unwrap(), 1);
    }

    /// Which of `n` waits spun, when no data ever comes.
    fn spun_waits(wait: &mut HybridWait, n: usize) -> Vec<bool> {
        (0..n)
            .map(|_| {
                let mut polled = false;
                let got: Option<()> = wait.spin(|| {
                    polled = true;
                    None
                });
                assert_eq!(got, None);
                polled
            })
            .collect()
    }

    #[test]
    fn windows_that_run_out_back_off_exponentially_and_a_found_one_resets() {
        let mut wait = HybridWait::new(Duration::from_micros(20));
        let (t, f) = (true, false);
        assert_eq!(
            spun_waits(&mut wait, 11),
            [t, f, t, f, f, t, f, f, f, f, t],
            "skip 1, 2, then 4 waits"
        );
        assert!(wait.backing_off());
        // Back-off runs out; the next window finds the data, which resets it.
        spun_waits(&mut wait, 8);
        assert!(!wait.backing_off());
        assert_eq!(wait.spin(|| Some(1)), Some(1));
        assert_eq!(spun_waits(&mut wait, 3), [t, f, t]);
    }

    #[test]
    fn the_back_off_is_capped() {
        let mut wait = HybridWait::new(Duration::from_micros(20));
        let spun = spun_waits(&mut wait, 3000);
        let at: Vec<usize> = (0..spun.len()).filter(|&i| spun[i]).collect();
        let gaps: Vec<usize> = at.windows(2).map(|w| w[1] - w[0] - 1).collect();
        assert_eq!(gaps[..10], [1, 2, 4, 8, 16, 32, 64, 128, 256, 512]);
        assert!(gaps.len() > 10, "{gaps:?}");
        assert!(
            gaps[9..].iter().all(|&g| g == MAX_BACKOFF as usize),
            "{gaps:?}"
        );
    }

    #[test]
    fn a_zero_window_never_spins_nor_backs_off() {
        let mut wait = HybridWait::new(Duration::ZERO);
        assert_eq!(spun_waits(&mut wait, 4), [false; 4]);
        assert!(!wait.backing_off());
    }
}
