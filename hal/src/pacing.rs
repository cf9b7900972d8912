//! Who says when a period starts: the loop's own clock ([`WallClock`]) or the rig
//! ([`RigPaced`], for a rig with the [`RigPacing`] capability). The loop asks its [`Pacer`]
//! to wait for each period and to account for its end; it does not know which one it has.

use crate::{ErrorType, Rig};

/// The rig's own period: the loop waits for the rig instead of a clock (a lockstep simulator
/// advances one period per command; a CAN node answers a SYNC).
pub trait RigPacing: ErrorType {
    /// Blocks until the rig has advanced one period past the previous command, so that
    /// `read` has the new period's sample. Returns at once when no command is outstanding
    /// (before the first one, or twice in a period).
    fn await_period(&mut self) -> Result<(), Self::Error>;
    /// Whether the rig's periods keep wall-clock time (a node on its own oscillator), so that
    /// the loop must not stall on anything; `false` for a simulator that waits for the loop.
    fn real_time(&self) -> bool {
        false
    }
}

/// CLOCK_MONOTONIC in nanoseconds.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns`; never sleeps relative, so
/// wake-up errors do not accumulate.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// What to do after a period overran into the next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overrun {
    /// Resume at the next period boundary still ahead; the periods in between are missed.
    Skip,
    /// Run the missed periods at once, back to back.
    CatchUp,
}

/// When a period started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// When it was due [ns, CLOCK_MONOTONIC].
    pub scheduled_ns: u64,
    /// When the loop got going [ns]; the same as `scheduled_ns` when the rig paces.
    pub woke_ns: u64,
}

impl Wake {
    /// How late the loop woke [ns].
    pub fn lateness_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.scheduled_ns)
    }
}

/// How a period ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodEnd {
    /// By how much the period's work spilled into the next period [ns]; 0: on time.
    pub overrun_ns: u64,
    /// The next period to run (more than one ahead when periods were skipped).
    pub next: u64,
}

impl PeriodEnd {
    /// Whether the work spilled into the next period.
    pub fn overran(&self) -> bool {
        self.overrun_ns > 0
    }
}

/// The loop keeps time: absolute CLOCK_MONOTONIC deadlines `t0 + k * period`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallClock {
    period_ns: u64,
    periods: u64,
    policy: Overrun,
    t0: u64,
}

impl WallClock {
    /// A clock of `periods` periods of `period_ns`, started now.
    pub fn start(period_ns: u64, periods: u64, policy: Overrun) -> WallClock {
        WallClock {
            period_ns,
            periods,
            policy,
            t0: now_ns(),
        }
    }

    fn wait(&self, k: u64) -> Wake {
        let scheduled_ns = self.t0 + k * self.period_ns;
        sleep_until_ns(scheduled_ns);
        Wake {
            scheduled_ns,
            woke_ns: now_ns(),
        }
    }

    /// After the work of the period before `next`: did it spill into `next`?
    fn end(&self, next: u64) -> PeriodEnd {
        let end = now_ns();
        let next_start = self.t0 + next * self.period_ns;
        if end <= next_start {
            return PeriodEnd {
                overrun_ns: 0,
                next,
            };
        }
        let next = match self.policy {
            // The first boundary still ahead, never past the end of the run (so that the
            // periods run plus the periods missed are the run's periods).
            Overrun::Skip => (end - self.t0).div_ceil(self.period_ns).min(self.periods),
            Overrun::CatchUp => next,
        };
        PeriodEnd {
            overrun_ns: end - next_start,
            next,
        }
    }
}

/// The rig keeps time: each period starts when the rig has advanced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RigPaced {
    real_time: bool,
}

/// The rig cannot pace the loop (it has no [`RigPacing`], or not in its current mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "this rig cannot pace the loop (no rig pacing capability in its current mode): use the wall clock"
)]
pub struct NoRigPacing;

impl RigPaced {
    /// Pacing by `rig`, if it has the capability.
    pub fn new<R: Rig>(rig: &mut R) -> Result<RigPaced, NoRigPacing> {
        match rig.rig_pacing() {
            Some(p) => Ok(RigPaced {
                real_time: p.real_time(),
            }),
            None => Err(NoRigPacing),
        }
    }
}

/// The loop's pacer: one of the two, chosen when the loop starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacer {
    /// The loop's own clock.
    WallClock(WallClock),
    /// The rig's period.
    Rig(RigPaced),
}

impl Pacer {
    /// Whether periods are held to wall-clock time: then the loop runs at real-time priority
    /// and drops telemetry rather than wait for its reader.
    pub fn real_time(&self) -> bool {
        match self {
            Pacer::WallClock(_) => true,
            Pacer::Rig(r) => r.real_time,
        }
    }

    /// Whether the loop itself keeps time (and so can overrun).
    pub fn keeps_time(&self) -> bool {
        matches!(self, Pacer::WallClock(_))
    }

    /// Waits until period `k` may start.
    #[inline]
    pub fn wait<R: Rig>(&self, rig: &mut R, k: u64) -> Result<Wake, R::Error> {
        match self {
            Pacer::WallClock(c) => Ok(c.wait(k)),
            Pacer::Rig(_) => {
                if let Some(mut p) = rig.rig_pacing() {
                    p.await_period()?;
                }
                let now = now_ns();
                Ok(Wake {
                    scheduled_ns: now,
                    woke_ns: now,
                })
            }
        }
    }

    /// After the work of the period before `next`: whether it overran, and which period runs
    /// next. A rig-paced period never overruns: the rig waits.
    #[inline]
    pub fn end(&self, next: u64) -> PeriodEnd {
        match self {
            Pacer::WallClock(c) => c.end(next),
            Pacer::Rig(_) => PeriodEnd {
                overrun_ns: 0,
                next,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_end_skips_to_the_next_boundary_ahead_and_never_past_the_run() {
        let c = WallClock {
            period_ns: 1_000_000,
            periods: 10,
            policy: Overrun::Skip,
            t0: now_ns() - 3_500_000,
        };
        // Work of period 0 ended 2.5 periods after period 1 was due: resume at period 4.
        let e = c.end(1);
        assert!(e.overran());
        assert!(e.overrun_ns >= 2_500_000);
        assert_eq!(e.next, 4);
        let catch_up = WallClock {
            policy: Overrun::CatchUp,
            ..c
        };
        assert_eq!(catch_up.end(1).next, 1);
        let near_end = WallClock { periods: 2, ..c };
        assert_eq!(near_end.end(1).next, 2);
    }

    #[test]
    fn an_end_before_the_next_boundary_is_on_time() {
        let c = WallClock::start(1_000_000_000, 10, Overrun::Skip);
        let e = c.end(1);
        assert_eq!(
            e,
            PeriodEnd {
                overrun_ns: 0,
                next: 1
            }
        );
        assert!(!e.overran());
    }
}
