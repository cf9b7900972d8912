//! Switching controllers in a running loop, in lockstep on the in-process rig.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use eha_config::{
    Config, ControllerKind, H2Config, OverrunPolicy, ReferenceConfig, StateSpaceConfig,
};
use eha_hal::Lifecycle;
use eha_sim::{InProcessRig, SimRigConfig};

use super::schedule::{self, SwitchAt};
use super::{ControllerBank, LoopParts, LoopSettings, LoopStats, run, run_on_current_thread};
use crate::report::{self, SWITCH_WINDOW, SwitchReport};
use crate::telemetry::TickRecord;

/// A hand-made H2 pair for the switching mechanics (not a synthesis result): a first-order
/// reference model with a 10 ms time constant and unit DC gain, and a PI on e2 = yr - y with
/// the default PID's Kp = 2000 V/m and Ki = 20000 V/(m s) (Ki Ts per sample).
fn hand_h2(ts: f64) -> H2Config {
    let a = (-ts / 0.01_f64).exp();
    H2Config {
        reference_model: StateSpaceConfig {
            a: vec![vec![a]],
            b: vec![vec![1.0 - a]],
            c: vec![vec![1.0]],
            d: vec![vec![0.0]],
        },
        feedback: StateSpaceConfig {
            a: vec![vec![1.0]],
            b: vec![vec![1.0]],
            c: vec![vec![20000.0 * ts]],
            d: vec![vec![2000.0]],
        },
    }
}

/// Steady tracking of r = A (1 - cos 2 pi f t), 5 mm at 0.5 Hz, every controller built.
pub(crate) fn switching_config() -> Config {
    let mut c = Config::embedded_default();
    c.reference = ReferenceConfig::Sine {
        amplitude: 0.005,
        freq_hz: 0.5,
    };
    c.controller.h2 = Some(hand_h2(c.period()));
    c.check("test").unwrap();
    c
}

/// A held level: 0 -> 5 mm by a 50 ms quintic ramp at 0.1 s, then held.
pub(crate) fn held_level_config() -> Config {
    let mut c = switching_config();
    c.reference = ReferenceConfig::QuasiStep {
        steps: vec![[0.1, 0.005]],
        ramp: 0.05,
    };
    c.check("test").unwrap();
    c
}

fn settings(config: &Config, periods: u64) -> LoopSettings {
    LoopSettings {
        overrun_policy: OverrunPolicy::Skip,
        cpu: None,
        ..LoopSettings::for_run(config, periods)
    }
}

fn rig(config: &Config) -> InProcessRig {
    let mut rig = InProcessRig::new(SimRigConfig::from_config(config)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    rig
}

struct Run {
    records: Vec<TickRecord>,
    stats: LoopStats,
    names: Vec<String>,
    initial: u8,
}

impl Run {
    fn switches(&self) -> Vec<SwitchReport> {
        report::switches(&self.records, &self.names, self.initial)
    }
}

/// A lockstep run of `periods` ticks starting with `first`, switching as `switches` says.
fn run_with(config: &Config, first: ControllerKind, switches: &[SwitchAt], periods: u64) -> Run {
    let mut config = config.clone();
    config.controller.kind = first;
    let mut parts = crate::assemble::parts(&config).unwrap();
    parts.schedule = schedule::resolve(switches, &parts.bank, config.period(), periods).unwrap();
    let names = parts.bank.names().map(str::to_string).collect();
    let initial = parts.bank.active();
    let (tx, mut rx) = crate::telemetry::ring(periods as usize);
    let stop = AtomicBool::new(false);
    let out = run_on_current_thread(rig(&config), parts, settings(&config, periods), tx, &stop);
    assert!(out.fault.is_none(), "{:?}", out.fault);
    let records = std::iter::from_fn(|| rx.pop().ok()).collect();
    Run {
        records,
        stats: out.stats,
        names,
        initial,
    }
}

fn at(t: f64, name: &str) -> SwitchAt {
    SwitchAt {
        t,
        controller: name.to_string(),
    }
}

fn is_linear(name: &str) -> bool {
    matches!(name, "hinf_pi_ff" | "pid" | "h2")
}

/// Every record finite, the piston inside its stroke.
fn assert_sane(run: &Run, config: &Config, what: &str) {
    let half = config.plant.stroke / 2.0;
    for r in &run.records {
        assert!(
            r.u.is_finite() && r.u_raw.is_finite() && r.x_true.is_finite() && r.x_hat.is_finite(),
            "{what}: non-finite record at tick {}: {r:?}",
            r.k
        );
        assert!(
            r.x_true.abs() < half,
            "{what}: piston at {} m at tick {}",
            r.x_true,
            r.k
        );
    }
}

fn print_switch(s: &SwitchReport) {
    // For a static (sliding-mode) law: is the jump within its own largest |du| after it?
    let note = match (is_linear(&s.to), s.jump <= s.after.max) {
        (true, _) => "",
        (false, true) => "  (within own max)",
        (false, false) => "  (ABOVE own max)",
    };
    println!(
        "  {:>10} -> {:<10} tick {:>4}  jump {:>9.3e} V   own |du| median {:>8.5} V, max {:>8.5} V ({} ticks){note}",
        s.from, s.to, s.tick, s.jump, s.after.median, s.after.max, s.after.ticks
    );
}

/// What a freshly built `kind` commands at record `i` of a run when it is switched in there:
/// `init_bumpless` and `step` on the input the loop had (rebuilt from the record).
fn fresh_command(config: &Config, kind: ControllerKind, records: &[TickRecord], i: usize) -> f64 {
    let reference = crate::assemble::reference(config).unwrap();
    let rec = &records[i];
    let u_prev = if i == 0 { 0.0 } else { records[i - 1].u };
    let input = eha_control::controller::ControlInput {
        t: rec.t,
        reference: reference.at(rec.t),
        reference_next: reference.at(rec.t + config.period()),
        measured: rec.y,
        estimate: eha_control::estimator::StateEstimate {
            x: rec.x_hat,
            v: rec.v_hat,
            a: rec.a_hat,
        },
        u_prev,
    };
    let mut c = crate::assemble::controller(config, kind).unwrap();
    c.init_bumpless(&input, u_prev);
    c.step(&input)
}

/// Every ordered pair of the five controllers, one switch at tick 600. Checked: the run stays
/// finite and inside the stroke; the incoming controller's first command is exactly what a
/// fresh one gives when initialised bumplessly on that tick's input and the last applied
/// command; a linear controller takes over within 0.5 V, a sliding-mode law (bumpless through
/// its decaying transfer offset) with a jump no larger than its own largest period-to-period
/// change over the 50 ticks after the switch. Printed: every jump next to that |du|.
fn every_ordered_pair(config: &Config, label: &str) {
    let bank = ControllerBank::from_config(config).unwrap();
    let built: Vec<&str> = bank.built().collect();
    assert_eq!(built.len(), ControllerKind::ALL.len(), "built: {built:?}");
    println!("{label}:");
    for from in ControllerKind::ALL {
        for to in ControllerKind::ALL {
            if from == to {
                continue;
            }
            let what = format!("{label}, {} -> {}", from.name(), to.name());
            let run = run_with(config, from, &[at(0.6, to.name())], 700);
            assert_sane(&run, config, &what);
            assert_eq!(run.stats.switches, 1, "{what}");
            let reports = run.switches();
            assert_eq!(reports.len(), 1, "{what}");
            let s = &reports[0];
            print_switch(s);
            assert_eq!(
                (s.tick, s.from.as_str(), s.to.as_str()),
                (600, from.name(), to.name())
            );
            assert_eq!(s.after.ticks, SWITCH_WINDOW);
            assert_eq!(
                run.records[600].u_raw,
                fresh_command(config, to, &run.records, 600),
                "{what}: first command of the incoming controller"
            );
            if is_linear(to.name()) {
                assert!(s.jump < 0.5, "{what}: jump {} V", s.jump);
            } else {
                assert!(
                    s.jump <= s.after.max,
                    "{what}: jump {} V above the law's own max |du| {} V",
                    s.jump,
                    s.after.max
                );
            }
        }
    }
}

/// On the 5 mm, 0.5 Hz sine at t = 0.6 s: r = 6.5 mm of its 10 mm swing, moving at 15 mm/s.
#[test]
fn every_ordered_pair_switches_bumplessly_on_a_moving_sine() {
    every_ordered_pair(
        &switching_config(),
        "switch at t = 0.6 s on the 5 mm 0.5 Hz sine",
    );
}

/// Held at 5 mm since 0.15 s: switch at t = 0.6 s.
#[test]
fn every_ordered_pair_switches_bumplessly_at_a_held_level() {
    every_ordered_pair(&held_level_config(), "switch at t = 0.6 s, held at 5 mm");
}

/// The same schedule through all five controllers twice: identical records (apart from the
/// wall-clock compute time, which is not part of the CSV).
#[test]
fn lockstep_runs_with_the_same_schedule_are_identical() {
    let config = switching_config();
    let schedule = [
        at(0.5, "wang_smc"),
        at(0.2, "pid"),
        at(0.35, "h2"),
        at(0.65, "hinf_pi_ff"),
        at(0.42, "rsmc"),
        at(0.8, "pid"),
    ];
    let strip = |mut r: Vec<TickRecord>| {
        r.iter_mut().for_each(|x| x.compute_ns = 0);
        r
    };
    let a = run_with(&config, ControllerKind::HinfPiFf, &schedule, 1000);
    let b = run_with(&config, ControllerKind::HinfPiFf, &schedule, 1000);
    assert_sane(&a, &config, "schedule");
    assert_eq!(a.stats.switches, 6);
    assert!(strip(a.records.clone()) == strip(b.records), "runs differ");
    let reports = a.switches();
    let seen: Vec<(u64, &str, &str)> = reports
        .iter()
        .map(|s| (s.tick, s.from.as_str(), s.to.as_str()))
        .collect();
    assert_eq!(
        seen,
        [
            (200, "hinf_pi_ff", "pid"),
            (350, "pid", "h2"),
            (420, "h2", "rsmc"),
            (500, "rsmc", "wang_smc"),
            (650, "wang_smc", "hinf_pi_ff"),
            (800, "hinf_pi_ff", "pid"),
        ]
    );
    // pid comes back at 800 after its stint at 200..350: reset, it starts like a fresh one.
    for s in &reports {
        let kind = ControllerKind::from_name(&s.to).unwrap();
        let i = s.tick as usize;
        assert_eq!(
            a.records[i].u_raw,
            fresh_command(&config, kind, &a.records, i),
            "{s:?}"
        );
    }
    println!("schedule through all five:");
    reports.iter().for_each(print_switch);
    // Per-tick ids agree with the schedule.
    let id = |name: &str| a.names.iter().position(|n| n == name).unwrap() as u8;
    assert_eq!(a.records[199].controller, id("hinf_pi_ff"));
    assert_eq!(a.records[200].controller, id("pid"));
    assert!(a.records[200].switched && !a.records[201].switched);
    assert_eq!(a.records[999].controller, id("pid"));
}

/// Requests from another thread while the loop runs: a switch to a bank entry and a freshly
/// built controller; the replaced one comes back to the sender.
#[test]
fn the_switch_handle_works_from_another_thread() {
    let config = switching_config();
    let mut parts: LoopParts = crate::assemble::parts(&config).unwrap();
    let names: Vec<String> = parts.bank.names().map(str::to_string).collect();
    let mut handle = parts.switch_channel(4);
    let (tx, rx) = crate::telemetry::ring(8);
    let reader = std::thread::spawn(move || {
        let mut rx = rx;
        let mut got = Vec::new();
        while !(rx.is_abandoned() && rx.is_empty()) {
            if let Ok(r) = rx.pop() {
                got.push(r);
            }
        }
        got
    });
    let fresh_pid = crate::assemble::controller(&config, ControllerKind::Pid).unwrap();
    let sender = std::thread::spawn(move || {
        handle.switch_to("rsmc").unwrap();
        handle.install(fresh_pid).unwrap();
        // Requests are refused before they reach the loop.
        assert!(matches!(
            handle.switch_to("fuzzy"),
            Err(super::SwitchError::Unknown { .. })
        ));
        handle
    });
    let mut handle = sender.join().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let out = run(rig(&config), parts, settings(&config, 600), tx, stop).unwrap();
    let records = reader.join().unwrap();
    assert!(out.fault.is_none());
    assert_eq!(out.stats.switches, 2);
    // The pid that was in the bank came back to be dropped here.
    assert_eq!(handle.collect(), 1);
    let reports = report::switches(&records, &names, 0);
    let seen: Vec<(&str, &str)> = reports
        .iter()
        .map(|s| (s.from.as_str(), s.to.as_str()))
        .collect();
    assert_eq!(seen, [("hinf_pi_ff", "rsmc"), ("rsmc", "pid")]);
    assert!(
        reports[1].jump < 0.5,
        "jump into the new pid {} V",
        reports[1].jump
    );
    // After the loop is gone the handle says so.
    assert_eq!(handle.switch_to("pid"), Err(super::SwitchError::LoopGone));
}

#[test]
fn schedule_errors_name_the_flag_the_value_and_what_is_accepted() {
    let config = Config::embedded_default(); // no [controller.h2]
    let bank = ControllerBank::from_config(&config).unwrap();
    let err = |given: &[&str]| {
        let parsed: Result<Vec<SwitchAt>, _> = given.iter().map(|s| s.parse()).collect();
        match parsed {
            Err(e) => e.to_string(),
            Ok(p) => schedule::resolve(&p, &bank, 0.001, 1000)
                .unwrap_err()
                .to_string(),
        }
    };
    let e = err(&["0.5:fuzzy"]);
    assert!(
        e.contains("--switch 0.5:fuzzy") && e.contains("hinf_pi_ff, pid, h2, rsmc, wang_smc"),
        "{e}"
    );
    let e = err(&["0.5:h2"]);
    assert!(
        e.contains("--switch 0.5:h2")
            && e.contains("[controller.h2]")
            && e.contains("hinf_pi_ff, pid, rsmc, wang_smc"),
        "{e}"
    );
    let e = err(&["1.2:pid"]);
    assert!(
        e.contains("--switch 1.2:pid")
            && e.contains("outside the run")
            && e.contains("ticks 1 to 999"),
        "{e}"
    );
    let e = err(&["-0.1:pid"]);
    assert!(e.contains("outside the run"), "{e}");
    let e = err(&["0.0001:pid"]);
    assert!(e.contains("tick 0"), "{e}");
    let e = err(&["abc"]);
    assert!(e.contains("--switch abc") && e.contains("T:NAME"), "{e}");
    let e = err(&["x:pid"]);
    assert!(e.contains("`x` is not a number"), "{e}");
    let e = err(&["nan:pid"]);
    assert!(e.contains("not finite"), "{e}");
    let e = err(&["0.5:"]);
    assert!(e.contains("no controller name"), "{e}");
    let e = err(&["0.5:pid", "0.5004:rsmc"]);
    assert!(e.contains("tick 500 already has a switch (0.5:pid)"), "{e}");
    let e = err(&["0.5:hinf_pi_ff"]);
    assert!(e.contains("already the active controller"), "{e}");
    let e = err(&["0.7:pid", "0.3:pid"]);
    assert!(
        e.contains("--switch 0.7:pid") && e.contains("already the active"),
        "{e}"
    );
    // Given out of order, returned by tick.
    let ok: Vec<SwitchAt> = vec![at(0.7, "hinf_pi_ff"), at(0.3, "pid")];
    let s = schedule::resolve(&ok, &bank, 0.001, 1000).unwrap();
    assert_eq!(s.iter().map(|x| x.tick).collect::<Vec<_>>(), [300, 700]);
}

#[test]
fn the_bank_holds_what_the_configuration_can_build() {
    let config = Config::embedded_default();
    let bank = ControllerBank::from_config(&config).unwrap();
    assert_eq!(
        bank.names().collect::<Vec<_>>(),
        ControllerKind::ALL.map(|k| k.name())
    );
    assert_eq!(
        bank.built().collect::<Vec<_>>(),
        ["hinf_pi_ff", "pid", "rsmc", "wang_smc"]
    );
    assert_eq!(bank.active_name(), "hinf_pi_ff");
    // Starting on h2 without its matrices is an error that says where they come from.
    let mut h2 = config.clone();
    h2.controller.kind = ControllerKind::H2;
    let e = ControllerBank::from_config(&h2).unwrap_err().to_string();
    assert!(
        e.contains("controller `h2`") && e.contains("[controller.h2]"),
        "{e}"
    );
    // A bad non-active controller fails the bank before the run, naming it.
    let mut bad = config.clone();
    bad.controller.rsmc.epsilon = -1.0;
    let e = ControllerBank::from_config(&bad).unwrap_err().to_string();
    assert!(e.contains("controller `rsmc`"), "{e}");
    // So does an H2 pair the run-time controller refuses (an unstable reference model).
    let mut bad = switching_config();
    bad.controller.h2.as_mut().unwrap().reference_model.a = vec![vec![1.5]];
    let e = ControllerBank::from_config(&bad).unwrap_err().to_string();
    assert!(e.contains("controller `h2`"), "{e}");
}

/// The report's figures on a hand-made recording: u = 0, 1, 3, 3.5, 3.5, 10 (a switch at
/// tick 3 from id 0 to id 1, another at tick 5 to id 0).
#[test]
fn the_report_measures_the_jump_and_the_change_after_it() {
    let names = vec!["a".to_string(), "b".to_string()];
    let u = [0.0, 1.0, 3.0, 3.5, 3.5, 10.0];
    let ids = [0, 0, 0, 1, 1, 0];
    let records: Vec<TickRecord> = (0..6)
        .map(|k| TickRecord {
            k: k as u64,
            t: k as f64 * 1e-3,
            u: u[k],
            controller: ids[k],
            switched: k == 3 || k == 5,
            ..TickRecord::default()
        })
        .collect();
    let r = report::switches(&records, &names, 0);
    assert_eq!(r.len(), 2);
    assert_eq!(
        (r[0].tick, r[0].from.as_str(), r[0].to.as_str()),
        (3, "a", "b")
    );
    assert_eq!(r[0].jump, 0.5);
    // Only tick 4 lies between the switch and the next one: |3.5 - 3.5| = 0.
    assert_eq!(
        (r[0].after.ticks, r[0].after.median, r[0].after.max),
        (1, 0.0, 0.0)
    );
    assert_eq!(
        (r[1].from.as_str(), r[1].to.as_str(), r[1].jump),
        ("b", "a", 6.5)
    );
    assert_eq!(r[1].after.ticks, 0);
    // A switch at tick 0 (a request waiting when the loop started): from the initial
    // controller, jump from the loop's u_{-1} = 0 V.
    let r = report::switches(&records[3..], &names, 0);
    assert_eq!((r[0].tick, r[0].from.as_str(), r[0].jump), (3, "a", 3.5));
    // Median of an even count: the mean of the middle two.
    let ramp: Vec<TickRecord> = [0.0, 1.0, 1.0, 3.0, 6.0, 10.0]
        .iter()
        .enumerate()
        .map(|(k, &u)| TickRecord {
            k: k as u64,
            u,
            controller: u8::from(k >= 1),
            ..TickRecord::default()
        })
        .collect();
    let r = report::switches(&ramp, &names, 0);
    // Changes after tick 1: 0, 2, 3, 4 -> median 2.5, max 4.
    assert_eq!(
        (r[0].after.ticks, r[0].after.median, r[0].after.max),
        (4, 2.5, 4.0)
    );
}

/// An `Install` waits while the return ring is full: the loop must not free the controller
/// it replaces. A `To` needs no room and is not held up.
#[test]
fn an_install_waits_for_room_to_send_the_old_controller_back() {
    let config = Config::embedded_default();
    let bank = ControllerBank::from_config(&config).unwrap();
    let (mut handle, mut port) = super::switching::channel(&bank, 1);
    let pid = || crate::assemble::controller(&config, ControllerKind::Pid).unwrap();
    handle.install(pid()).unwrap();
    port.give_back(pid()); // the return ring (capacity 1) is now full
    assert!(
        port.take().is_none(),
        "install taken with no room to send back"
    );
    assert_eq!(handle.pending(), 1);
    assert_eq!(handle.collect(), 1);
    assert!(matches!(
        port.take(),
        Some(super::switching::SwitchRequest::Install { .. })
    ));
    handle.switch_to("pid").unwrap();
    assert!(matches!(
        handle.switch_to("rsmc"),
        Err(super::SwitchError::Full { pending: 1 })
    ));
    port.give_back(pid());
    assert!(matches!(
        port.take(),
        Some(super::switching::SwitchRequest::To(1))
    ));
    let e = handle.switch_to("h2").unwrap_err().to_string();
    assert!(
        e.contains("`h2` is not built") && e.contains("[controller.h2]"),
        "{e}"
    );
}
