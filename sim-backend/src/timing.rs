//! An absolute-time periodic clock on CLOCK_MONOTONIC: `clock_nanosleep(TIMER_ABSTIME)` to
//! each deadline, so sleeping never accumulates drift (docs/architecture.md §4: never sleep
//! relative).

const NS_PER_S: i64 = 1_000_000_000;

fn now() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

// `time_t` and `c_long` are i64 here but not on every target.
#[allow(clippy::unnecessary_cast)]
fn to_ns(ts: &libc::timespec) -> i64 {
    ts.tv_sec as i64 * NS_PER_S + ts.tv_nsec as i64
}

fn from_ns(ns: i64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / NS_PER_S) as libc::time_t,
        tv_nsec: (ns % NS_PER_S) as _,
    }
}

/// Deadlines t0 + k * period.
#[derive(Debug)]
pub struct AbsoluteClock {
    period_ns: i64,
    next_ns: i64,
}

impl AbsoluteClock {
    /// The first deadline is one period from now.
    pub fn start(period_s: f64) -> Self {
        let period_ns = ((period_s * 1e9).round() as i64).max(1);
        Self {
            period_ns,
            next_ns: to_ns(&now()) + period_ns,
        }
    }

    /// Sleeps until the next deadline and moves it one period on. Returns true on an overrun
    /// (the deadline had passed by more than a period): the clock then skips to the next
    /// period boundary from now instead of running the missed periods back to back.
    pub fn sleep_until_next(&mut self) -> bool {
        let t = to_ns(&now());
        let overrun = t > self.next_ns + self.period_ns;
        if overrun {
            let missed = (t - self.next_ns) / self.period_ns;
            self.next_ns += missed * self.period_ns;
        }
        let deadline = from_ns(self.next_ns);
        loop {
            // SAFETY: `deadline` is a valid timespec; a null remainder is allowed with
            // TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &deadline,
                    core::ptr::null_mut(),
                )
            };
            // EINTR: a signal; the caller looks at its stop flag after this period.
            if rc == 0 || rc != libc::EINTR || crate::signal::stop_requested().is_some() {
                break;
            }
        }
        self.next_ns += self.period_ns;
        overrun
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_advance_by_whole_periods() {
        let mut c = AbsoluteClock::start(1e-4);
        let first = c.next_ns;
        for _ in 0..5 {
            c.sleep_until_next();
        }
        // No overrun can make it fall behind the schedule: always first + k * period.
        assert_eq!((c.next_ns - first) % c.period_ns, 0);
        assert!(c.next_ns - first >= 5 * c.period_ns);
    }

    #[test]
    fn timespec_round_trip() {
        let ns = 12 * NS_PER_S + 345_678_901;
        let ts = from_ns(ns);
        assert_eq!(ts.tv_sec, 12);
        assert_eq!(ts.tv_nsec, 345_678_901);
        assert_eq!(to_ns(&ts), ns);
    }
}
