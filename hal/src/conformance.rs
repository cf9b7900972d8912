//! The behaviour every backend must show, as a suite a backend's own tests run (cargo
//! feature `conformance`). Generic cases run on every rig; cases for an optional capability
//! run when the rig (or its test harness) has it and are otherwise reported as skipped, with
//! the reason. No case sleeps and none knows a simulator's constants: what can only be seen
//! from outside the HAL (the command the actuator holds, an e-stop button) comes from the
//! backend's [`Harness`]. A failing case panics with its name. See docs/hal.md.

use crate::pacing::RigPacing;
use crate::{
    Actuator, EnableOutput, Error, ErrorKind, EstopInput, Lifecycle, LifecycleState,
    PositionSensor, Rig, Sample, TruthTap,
};

/// What a backend's test provides to the suite.
pub trait Harness {
    /// The backend.
    type Rig: Rig;
    /// A fresh, unconfigured rig (a new peer where the backend needs one).
    fn rig(&mut self) -> Self::Rig;
    /// The command the actuator holds now [V], as seen from outside the HAL (a simulator's
    /// applied command, the DAC's register, the last frame on the bus), once the rig has
    /// applied what it was last given (a rig-paced rig: after its next period). `None`:
    /// this harness cannot see it, and the safe-state cases are skipped.
    fn applied_volts(&mut self, rig: &mut Self::Rig) -> Option<f64>;
    /// Asserts or releases the rig's hardware e-stop input from outside. `false`: this
    /// harness cannot, and the e-stop case is skipped.
    fn set_estop(&mut self, _asserted: bool) -> bool {
        false
    }
    /// The enable output as seen from outside. `None`: cannot see it.
    fn enable_seen(&mut self, _rig: &mut Self::Rig) -> Option<bool> {
        None
    }
}

/// How one case went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// It ran and held.
    Passed,
    /// It did not run, and why.
    Skipped(&'static str),
}

/// The suite's result: every case by name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Report {
    /// `(case, outcome)` in the order run.
    pub cases: Vec<(&'static str, Outcome)>,
}

impl Report {
    /// The names of the cases that were skipped.
    pub fn skipped(&self) -> Vec<&'static str> {
        self.cases
            .iter()
            .filter(|(_, o)| matches!(o, Outcome::Skipped(_)))
            .map(|(n, _)| *n)
            .collect()
    }

    /// The names of the cases that ran and held.
    pub fn passed(&self) -> Vec<&'static str> {
        self.cases
            .iter()
            .filter(|(_, o)| *o == Outcome::Passed)
            .map(|(n, _)| *n)
            .collect()
    }
}

impl core::fmt::Display for Report {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        for (name, outcome) in &self.cases {
            match outcome {
                Outcome::Passed => writeln!(f, "conformance {name}: passed")?,
                Outcome::Skipped(why) => writeln!(f, "conformance {name}: SKIPPED ({why})")?,
            }
        }
        Ok(())
    }
}

/// Runs every case on fresh rigs from `h`; prints the report (so that skips are visible in
/// the test output) and returns it.
pub fn run<H: Harness>(h: &mut H) -> Report {
    type Case<H> = (&'static str, fn(&mut H) -> Outcome);
    let cases: [Case<H>; 9] = [
        ("lifecycle", lifecycle),
        ("refusals", refusals),
        ("sample_sequence_and_status", sample_sequence_and_status),
        ("safe_state_on_deactivate", safe_state_on_deactivate),
        ("safe_state_on_shutdown", safe_state_on_shutdown),
        ("rig_pacing", rig_pacing),
        ("truth", truth),
        ("enable_output", enable_output),
        ("estop_input", estop_input),
    ];
    let mut report = Report::default();
    for (name, case) in cases {
        report.cases.push((name, case(h)));
    }
    println!("{report}");
    report
}

fn kind<T: core::fmt::Debug, E: Error>(case: &str, what: &str, r: Result<T, E>) -> ErrorKind {
    match r {
        Ok(v) => panic!("{case}: {what} should have been refused, gave {v:?}"),
        Err(e) => e.kind(),
    }
}

fn ok<T, E: Error>(case: &str, what: &str, r: Result<T, E>) -> T {
    r.unwrap_or_else(|e| panic!("{case}: {what} failed: {e} ({})", e.kind()))
}

/// One period on: waits for the rig if it paces, then reads.
fn next_sample<R: Rig>(case: &str, rig: &mut R) -> Sample {
    if let Some(mut p) = rig.rig_pacing() {
        ok(case, "await_period", p.await_period());
    }
    ok(case, "read", rig.read())
}

/// Lifecycle: unconfigured -> inactive -> active -> inactive -> finalized, and nothing after.
fn lifecycle<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "lifecycle";
    let mut rig = h.rig();
    assert_eq!(rig.state(), LifecycleState::Unconfigured, "{C}: a new rig");
    assert_eq!(
        kind(C, "read unconfigured", rig.read()),
        ErrorKind::NotActive
    );
    assert_eq!(
        kind(C, "activate unconfigured", rig.activate()),
        ErrorKind::NotActive
    );
    ok(C, "write_safe unconfigured", rig.write_safe());
    ok(C, "configure", rig.configure());
    assert_eq!(rig.state(), LifecycleState::Inactive, "{C}: configured");
    ok(C, "read configured", rig.read());
    ok(C, "activate", rig.activate());
    assert_eq!(rig.state(), LifecycleState::Active, "{C}: activated");
    ok(C, "deactivate", rig.deactivate());
    assert_eq!(rig.state(), LifecycleState::Inactive, "{C}: deactivated");
    // Configuring again starts afresh; a rig that paces is still at its first period.
    ok(C, "configure again", rig.configure());
    assert_eq!(
        rig.state(),
        LifecycleState::Inactive,
        "{C}: configured again"
    );
    let first = ok(C, "read", rig.read());
    if rig.rig_pacing().is_some() {
        assert_eq!(first.seq, 0, "{C}: a new run starts at 0");
    }
    ok(C, "shutdown", rig.shutdown());
    assert_eq!(rig.state(), LifecycleState::Finalized, "{C}: shut down");
    assert_eq!(kind(C, "read finalized", rig.read()), ErrorKind::NotActive);
    assert_eq!(
        kind(C, "write_safe finalized", rig.write_safe()),
        ErrorKind::NotActive
    );
    assert_eq!(
        kind(C, "configure finalized", rig.configure()),
        ErrorKind::NotActive
    );
    ok(C, "shutdown twice", rig.shutdown());
    Outcome::Passed
}

/// Commands are refused unless active; a non-finite command is invalid data.
fn refusals<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "refusals";
    let mut rig = h.rig();
    assert_eq!(
        kind(C, "write unconfigured", rig.write(1.0)),
        ErrorKind::NotActive
    );
    ok(C, "configure", rig.configure());
    assert_eq!(
        kind(C, "write inactive", rig.write(1.0)),
        ErrorKind::NotActive
    );
    ok(C, "activate", rig.activate());
    assert_eq!(
        kind(C, "write NaN", rig.write(f64::NAN)),
        ErrorKind::InvalidData
    );
    assert_eq!(
        kind(C, "write infinity", rig.write(f64::INFINITY)),
        ErrorKind::InvalidData
    );
    ok(C, "write 0 V", rig.write(0.0));
    ok(C, "write_safe after a write", rig.write_safe());
    ok(C, "deactivate", rig.deactivate());
    assert_eq!(
        kind(C, "write deactivated", rig.write(1.0)),
        ErrorKind::NotActive
    );
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}

/// Sequence numbers never go back; `stale` is set exactly when the sequence did not move;
/// `valid` goes with a finite position and its absence with NaN.
fn sample_sequence_and_status<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "sample_sequence_and_status";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    ok(C, "activate", rig.activate());
    let mut last: Option<Sample> = None;
    for i in 0..20 {
        // Alternate: read twice in a period, then command and move on.
        let s = if i % 2 == 0 {
            ok(C, "read", rig.read())
        } else {
            ok(C, "write", rig.write(0.0));
            next_sample(C, &mut rig)
        };
        assert_eq!(
            s.status.valid,
            s.position.is_finite(),
            "{C}: valid iff the position is finite: {s:?}"
        );
        assert!(s.t.is_finite() && s.t >= 0.0, "{C}: sample time {s:?}");
        if let Some(l) = last {
            assert!(s.seq >= l.seq, "{C}: sequence went back: {l:?} then {s:?}");
            assert_eq!(
                s.status.stale,
                s.seq == l.seq,
                "{C}: stale iff the sequence did not move: {l:?} then {s:?}"
            );
            assert!(s.t >= l.t, "{C}: time went back: {l:?} then {s:?}");
        }
        last = Some(s);
    }
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}

/// Commands `volts`, lets the rig apply it, and returns what the harness sees.
fn drive<H: Harness>(c: &str, h: &mut H, rig: &mut H::Rig, volts: f64) -> Option<f64> {
    ok(c, "write", rig.write(volts));
    if let Some(mut p) = rig.rig_pacing() {
        ok(c, "await_period", p.await_period());
    }
    h.applied_volts(rig)
}

/// After `deactivate` the actuator holds 0 V (once the rig applied it).
fn safe_state_on_deactivate<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "safe_state_on_deactivate";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    ok(C, "activate", rig.activate());
    let Some(applied) = drive(C, h, &mut rig, 2.0) else {
        return Outcome::Skipped("the harness cannot see the applied command");
    };
    assert!(
        (applied - 2.0).abs() < 0.05,
        "{C}: 2 V commanded, {applied} V applied"
    );
    ok(C, "deactivate", rig.deactivate());
    // A rig-paced rig moves on when commanded: the safe command ends the period.
    ok(C, "write_safe", rig.write_safe());
    if let Some(mut p) = rig.rig_pacing() {
        ok(C, "await_period", p.await_period());
    }
    let after = h.applied_volts(&mut rig);
    assert_eq!(after, Some(0.0), "{C}: after deactivate");
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}

/// After `shutdown` from active the actuator holds 0 V.
fn safe_state_on_shutdown<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "safe_state_on_shutdown";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    ok(C, "activate", rig.activate());
    let Some(applied) = drive(C, h, &mut rig, -3.0) else {
        return Outcome::Skipped("the harness cannot see the applied command");
    };
    assert!(
        (applied + 3.0).abs() < 0.05,
        "{C}: -3 V commanded, {applied} V applied"
    );
    ok(C, "write_safe", rig.write_safe());
    ok(C, "shutdown", rig.shutdown());
    match h.applied_volts(&mut rig) {
        Some(v) => assert_eq!(v, 0.0, "{C}: after shutdown"),
        None => return Outcome::Skipped("the harness cannot see the rig after shutdown"),
    }
    Outcome::Passed
}

/// A rig that paces advances exactly one period per command, and not without one.
fn rig_pacing<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "rig_pacing";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    if rig.rig_pacing().is_none() {
        ok(C, "shutdown", rig.shutdown());
        return Outcome::Skipped("the rig does not pace (the loop keeps time)");
    }
    let s0 = ok(C, "read", rig.read());
    // No command outstanding: waiting returns at once and nothing moves.
    let s = next_sample(C, &mut rig);
    assert_eq!(s.seq, s0.seq, "{C}: no command, no new period");
    assert!(s.status.stale, "{C}: the same sample again is stale");
    for i in 1..=5u64 {
        ok(C, "write_safe", rig.write_safe());
        let s = next_sample(C, &mut rig);
        assert_eq!(s.seq, s0.seq + i, "{C}: one period per command");
        assert!(!s.status.stale, "{C}: a new period's sample is fresh");
    }
    ok(C, "activate", rig.activate());
    ok(C, "write", rig.write(0.5));
    // The safe command after a command in the same period does not add a period.
    ok(C, "write_safe", rig.write_safe());
    let s = next_sample(C, &mut rig);
    assert_eq!(
        s.seq,
        s0.seq + 6,
        "{C}: a write and a write_safe are one period"
    );
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}

/// The truth never runs ahead of the last sample read and lines up with it.
fn truth<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "truth";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    if rig.truth_tap().is_none() {
        ok(C, "shutdown", rig.shutdown());
        return Outcome::Skipped("the rig has no truth tap (real hardware)");
    }
    ok(C, "activate", rig.activate());
    for _ in 0..5 {
        let s = ok(C, "read", rig.read());
        if let Some(t) = rig.truth_tap().and_then(|mut t| t.truth()) {
            assert!(
                t.seq <= s.seq,
                "{C}: truth {} ahead of sample {}",
                t.seq,
                s.seq
            );
            assert!(
                t.x.is_finite() && t.v.is_finite() && t.u_applied.is_finite(),
                "{C}: {t:?}"
            );
        }
        ok(C, "write", rig.write(1.0));
        // Not yet waited for the period: the truth stays with the sample read.
        if let Some(t) = rig.truth_state() {
            assert!(
                t.seq <= s.seq,
                "{C}: truth {} ahead of sample {}",
                t.seq,
                s.seq
            );
        }
        next_sample(C, &mut rig);
    }
    if rig.rig_pacing().is_some() {
        let s = ok(C, "read", rig.read());
        let t = rig
            .truth_state()
            .expect("a paced simulator knows the truth of its period");
        assert_eq!(t.seq, s.seq, "{C}: truth and sample of the same period");
    }
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}

/// The enable output follows what it is set to, as seen from outside.
fn enable_output<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "enable_output";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    if rig.enable_output().is_none() {
        ok(C, "shutdown", rig.shutdown());
        return Outcome::Skipped("the rig has no enable output");
    }
    for want in [true, false, true] {
        let set = rig.enable_output().expect("still there").set_enabled(want);
        ok(C, "set_enabled", set);
        if let Some(seen) = h.enable_seen(&mut rig) {
            assert_eq!(seen, want, "{C}: enable output");
        }
    }
    ok(C, "shutdown", rig.shutdown());
    if let Some(seen) = h.enable_seen(&mut rig) {
        assert!(!seen, "{C}: shutdown drops the enable output");
    }
    Outcome::Passed
}

/// The e-stop input reads what the harness asserts.
fn estop_input<H: Harness>(h: &mut H) -> Outcome {
    const C: &str = "estop_input";
    let mut rig = h.rig();
    ok(C, "configure", rig.configure());
    if rig.estop_input().is_none() {
        ok(C, "shutdown", rig.shutdown());
        return Outcome::Skipped("the rig has no e-stop input");
    }
    for asserted in [true, false] {
        if !h.set_estop(asserted) {
            ok(C, "shutdown", rig.shutdown());
            return Outcome::Skipped("the harness cannot drive the e-stop input");
        }
        let mut e = rig.estop_input().expect("still there");
        assert_eq!(
            ok(C, "estop_asserted", e.estop_asserted()),
            asserted,
            "{C}: e-stop input"
        );
    }
    ok(C, "shutdown", rig.shutdown());
    Outcome::Passed
}
