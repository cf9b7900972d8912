//! Fault injection at the sensor output, for tests of the daemon's supervisor.
//!
//! A fault is written `KIND@START[+LENGTH]` (the `eha-sim --inject` syntax):
//! - `KIND`: `nan` (the sample is flagged invalid: the daemon sees NaN), `freeze` (the counter
//!   keeps reporting the reading of the period the fault starts), or `jump=METRES` (the reading is offset);
//! - `START`, `LENGTH`: a period index (`500`) or a time in seconds (`0.5s`); without a
//!   length the fault lasts until the next reset.
//!
//! Faults act on what the counter reports, after the transport delay.

use thiserror::Error;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The sample is flagged invalid.
    Nan,
    /// The counter keeps reporting the reading of the period the fault starts.
    Freeze,
    /// The reading is offset by this many metres.
    Jump(f64),
}

/// A point in a run: a period index or a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunTime {
    /// A period index, counted from the last reset (`500`).
    Period(u64),
    /// A run time [s] from the last reset (`0.5s`), rounded to the nearest period.
    Seconds(f64),
}

impl RunTime {
    /// The period index for a plant period of `period` seconds.
    pub fn period_index(self, period: f64) -> u64 {
        match self {
            RunTime::Period(k) => k,
            RunTime::Seconds(t) => (t / period).round() as u64,
        }
    }
}

/// One fault and when it is active.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// What the fault does to the reading.
    pub kind: FaultKind,
    /// When the fault becomes active.
    pub start: RunTime,
    /// How long it stays active, measured from `start`; `None`: until the next reset.
    pub length: Option<RunTime>,
}

/// Why a fault specification was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "fault `{input}`: {reason}; expected KIND@START[+LENGTH] with KIND nan, freeze or jump=METRES and START, LENGTH a period index (500) or seconds (0.5s)"
)]
pub struct FaultParseError {
    /// The refused specification, as given.
    pub input: String,
    /// What is wrong with it, e.g. `unknown fault kind`.
    pub reason: &'static str,
}

impl core::str::FromStr for FaultSpec {
    type Err = FaultParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |reason| FaultParseError {
            input: s.to_string(),
            reason,
        };
        let (kind, when) = s.split_once('@').ok_or_else(|| err("no `@`"))?;
        let kind = match kind.trim() {
            "nan" => FaultKind::Nan,
            "freeze" => FaultKind::Freeze,
            k => match k.strip_prefix("jump=") {
                Some(m) => {
                    let d: f64 = m.parse().map_err(|_| err("the jump is not a number"))?;
                    if !d.is_finite() {
                        return Err(err("the jump is not finite"));
                    }
                    FaultKind::Jump(d)
                }
                None => return Err(err("unknown fault kind")),
            },
        };
        let (start, length) = match when.split_once('+') {
            Some((a, b)) => (a, Some(b)),
            None => (when, None),
        };
        let start = parse_time(start).ok_or_else(|| err("bad start"))?;
        let length = match length {
            Some(l) => Some(parse_time(l).ok_or_else(|| err("bad length"))?),
            None => None,
        };
        Ok(FaultSpec {
            kind,
            start,
            length,
        })
    }
}

fn parse_time(s: &str) -> Option<RunTime> {
    let s = s.trim();
    if let Some(secs) = s.strip_suffix('s') {
        let t: f64 = secs.parse().ok()?;
        (t.is_finite() && t >= 0.0).then_some(RunTime::Seconds(t))
    } else {
        s.parse().ok().map(RunTime::Period)
    }
}

/// A fault resolved to period indices.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    kind: FaultKind,
    from: u64,
    /// Exclusive; `u64::MAX`: open-ended.
    until: u64,
}

/// The faults of a run, resolved to period indices. Allocates once, at construction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    windows: Vec<Window>,
    /// The reading frozen by an active `Freeze`.
    frozen: Option<i64>,
}

/// What the counter reports after the faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Faulted {
    /// Encoder counts from the reference mark, after any jump or freeze.
    pub counts: i64,
    /// False when the reading is invalid (the sample goes out without `SAMPLE_VALID`).
    pub valid: bool,
}

impl FaultPlan {
    /// Resolves `specs` to period indices for a plant period of `period` [s].
    pub fn new(specs: &[FaultSpec], period: f64) -> Self {
        let windows = specs
            .iter()
            .map(|f| {
                let from = f.start.period_index(period);
                let until = match f.length {
                    Some(l) => from.saturating_add(l.period_index(period)),
                    None => u64::MAX,
                };
                Window {
                    kind: f.kind,
                    from,
                    until,
                }
            })
            .collect();
        Self {
            windows,
            frozen: None,
        }
    }

    /// Whether the plan has no faults at all (every reading passes unchanged).
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// Forgets the reading held by a freeze, as at the start of a run; the plan stays.
    pub fn reset(&mut self) {
        self.frozen = None;
    }

    /// Applies the faults active at period `seq` to a reading (`resolution` converts jumps).
    pub fn apply(&mut self, seq: u64, counts: i64, valid: bool, resolution: f64) -> Faulted {
        let mut out = Faulted { counts, valid };
        let mut freeze = false;
        for w in &self.windows {
            if !(w.from..w.until).contains(&seq) {
                continue;
            }
            match w.kind {
                FaultKind::Nan => out.valid = false,
                FaultKind::Freeze => freeze = true,
                FaultKind::Jump(d) => {
                    out.counts = out.counts.saturating_add((d / resolution).round() as i64);
                }
            }
        }
        if freeze {
            let held = *self.frozen.get_or_insert(out.counts);
            out.counts = held;
        } else {
            // The next freeze holds the reading of its own first period.
            self.frozen = None;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_cli_syntax() {
        let f: FaultSpec = "nan@500".parse().unwrap();
        assert_eq!(
            f,
            FaultSpec {
                kind: FaultKind::Nan,
                start: RunTime::Period(500),
                length: None
            }
        );
        let f: FaultSpec = "freeze@0.5s+10".parse().unwrap();
        assert_eq!(f.kind, FaultKind::Freeze);
        assert_eq!(f.start, RunTime::Seconds(0.5));
        assert_eq!(f.length, Some(RunTime::Period(10)));
        let f: FaultSpec = "jump=-0.002@100+0.1s".parse().unwrap();
        assert_eq!(f.kind, FaultKind::Jump(-0.002));
        assert_eq!(f.length, Some(RunTime::Seconds(0.1)));
    }

    #[test]
    fn rejects_bad_specs_with_a_reason() {
        for (s, reason) in [
            ("nan", "no `@`"),
            ("smoke@1", "unknown fault kind"),
            ("jump=x@1", "the jump is not a number"),
            ("nan@-1", "bad start"),
            ("nan@1+zz", "bad length"),
            ("nan@-1s", "bad start"),
        ] {
            let e = s.parse::<FaultSpec>().unwrap_err();
            assert_eq!(e.reason, reason, "{s}");
            assert!(e.to_string().contains(s));
        }
    }

    #[test]
    fn windows_resolve_seconds_with_the_period() {
        let specs = ["nan@0.01s+0.005s".parse().unwrap()];
        let mut plan = FaultPlan::new(&specs, 0.001);
        let valid: Vec<bool> = (0..20)
            .map(|k| plan.apply(k, 0, true, 1e-7).valid)
            .collect();
        let invalid: Vec<u64> = (0..20).filter(|&k| !valid[k as usize]).collect();
        assert_eq!(invalid, [10, 11, 12, 13, 14]);
    }

    #[test]
    fn freeze_holds_the_first_faulted_reading_and_jump_offsets() {
        let specs: Vec<FaultSpec> = vec![
            "freeze@3+2".parse().unwrap(),
            "jump=0.001@6".parse().unwrap(),
        ];
        let mut plan = FaultPlan::new(&specs, 0.001);
        let out: Vec<i64> = (0..8)
            .map(|k| plan.apply(k, k as i64, true, 1e-6).counts)
            .collect();
        assert_eq!(out, [0, 1, 2, 3, 3, 5, 1006, 1007]);
    }
}
