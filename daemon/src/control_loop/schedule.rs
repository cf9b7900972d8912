//! A fixed switch schedule (`ehad --switch T:NAME`, `RunOptions::switches`): for lockstep runs
//! and tests, where a switch must fall on the same tick every time. The switch at time T
//! happens at tick k = round(T / Ts).

use std::fmt;
use std::str::FromStr;

use super::bank::{ControllerBank, ControllerId};

/// One `--switch T:NAME` as given.
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchAt {
    /// Time of the switch [s] since the start of the run.
    pub t: f64,
    /// Name of the controller to switch to.
    pub controller: String,
}

/// A switch the loop makes at the start of tick `tick`, before stepping the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScheduledSwitch {
    /// Period index of the switch: round(T / Ts).
    pub tick: u64,
    /// The controller switched to.
    pub to: ControllerId,
}

/// A `--switch` value that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--switch {value}: {problem}; expected {expected}")]
pub struct ScheduleError {
    /// The value as given.
    pub value: String,
    /// What is wrong with it.
    pub problem: String,
    /// What a value must look like.
    pub expected: String,
}

const FORM: &str = "T:NAME, T the time in seconds from the start of the run (e.g. 0.5:pid)";

impl fmt::Display for SwitchAt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.t, self.controller)
    }
}

impl FromStr for SwitchAt {
    type Err = ScheduleError;

    fn from_str(s: &str) -> Result<Self, ScheduleError> {
        let bad = |problem: String| ScheduleError {
            value: s.to_string(),
            problem,
            expected: FORM.to_string(),
        };
        let Some((t, name)) = s.split_once(':') else {
            return Err(bad("no `:` between the time and the controller".into()));
        };
        let t: f64 = t
            .trim()
            .parse()
            .map_err(|_| bad(format!("`{t}` is not a number of seconds")))?;
        if !t.is_finite() {
            return Err(bad(format!("time {t} is not finite")));
        }
        let name = name.trim();
        if name.is_empty() {
            return Err(bad("no controller name after the `:`".into()));
        }
        Ok(SwitchAt {
            t,
            controller: name.to_string(),
        })
    }
}

/// Resolves switches against the bank and the run: each at tick round(t / ts), inside the run
/// (1 <= tick < periods), one per tick, each to a built controller other than the one active
/// at that time. Returns them sorted by tick; the order given does not matter.
pub fn resolve(
    switches: &[SwitchAt],
    bank: &ControllerBank,
    ts: f64,
    periods: u64,
) -> Result<Vec<ScheduledSwitch>, ScheduleError> {
    let mut out: Vec<(ScheduledSwitch, &SwitchAt)> = Vec::with_capacity(switches.len());
    for s in switches {
        let bad = |problem: String, expected: String| ScheduleError {
            value: s.to_string(),
            problem,
            expected,
        };
        let known = || bank.names().collect::<Vec<_>>().join(", ");
        let built = || bank.built().collect::<Vec<_>>().join(", ");
        let id = bank.id_of(&s.controller).ok_or_else(|| {
            bad(
                format!("unknown controller `{}`", s.controller),
                format!("one of {}", known()),
            )
        })?;
        if !bank.is_built(id) {
            return Err(bad(
                format!(
                    "controller `{}` is not built in this configuration: {}",
                    s.controller,
                    bank.missing_reason(id)
                ),
                format!("one of {}", built()),
            ));
        }
        let k = (s.t / ts).round();
        if !(k >= 1.0 && k < periods as f64) {
            return Err(bad(
                format!(
                    "{} s is tick {k} of a run of {periods} ticks (Ts = {ts} s), outside the run",
                    s.t
                ),
                format!(
                    "a time that rounds to ticks 1 to {} (about {ts} s to {} s)",
                    periods.saturating_sub(1),
                    periods.saturating_sub(1) as f64 * ts
                ),
            ));
        }
        out.push((
            ScheduledSwitch {
                tick: k as u64,
                to: id,
            },
            s,
        ));
    }
    out.sort_by_key(|(sw, _)| sw.tick);
    let mut active = bank.active();
    for (i, (sw, given)) in out.iter().enumerate() {
        if i > 0 && out[i - 1].0.tick == sw.tick {
            return Err(ScheduleError {
                value: given.to_string(),
                problem: format!("tick {} already has a switch ({})", sw.tick, out[i - 1].1),
                expected: "at most one switch per tick".into(),
            });
        }
        if sw.to == active {
            return Err(ScheduleError {
                value: given.to_string(),
                problem: format!(
                    "`{}` is already the active controller at tick {}",
                    given.controller, sw.tick
                ),
                expected: "a switch to another controller".into(),
            });
        }
        active = sw.to;
    }
    Ok(out.into_iter().map(|(sw, _)| sw).collect())
}
