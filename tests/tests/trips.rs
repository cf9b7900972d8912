//! Trips seen from the operator's side: `ehad serve` (lockstep) with faults injected into its
//! simulator or commanded through `ehactl`; `ehactl status` names the reason, `arm` is refused
//! until `reset`, and `reset` is refused while the cause persists. (Every trip kind, with the
//! exact tick counts, is tested through the service API in daemon/tests/service_faults.rs.)

#[path = "operator_harness/mod.rs"]
mod harness;

use std::time::Instant;

use harness::{Daemon, Options, PATIENCE, ok, start, stderr, stdout};

/// `ehactl ARGS` is refused by the daemon (exit 1); returns its message.
fn refused(d: &Daemon, args: &[&str]) -> String {
    let o = d.ehactl(args);
    assert_eq!(o.status.code(), Some(1), "ehactl {args:?}: {}", stdout(&o));
    stderr(&o)
}

fn status(d: &Daemon) -> serde_json::Value {
    let text = ok(d, &["status", "--json"]);
    serde_json::from_str(&text).unwrap()
}

/// Polls `ehactl status` until the rig is in fault (a hang guard, not a measurement).
fn wait_fault(d: &Daemon) -> serde_json::Value {
    let start = Instant::now();
    loop {
        let s = status(d);
        if s["lifecycle"] == "fault" {
            return s;
        }
        assert!(start.elapsed() < PATIENCE, "no trip: {s}\n{}", d.log_text());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn estop_latches_until_reset_and_arm_is_refused_meanwhile() {
    let mut d = start(&Options::default());
    ok(&d, &["arm"]);
    ok(&d, &["estop"]);
    let s = wait_fault(&d);
    assert_eq!(s["trip"]["reason"], "e_stop", "{s}");
    assert!(s["estop_latched"] == true);
    let t = &s["trip"];
    let (tick, safe) = (
        t["tick"].as_u64().unwrap(),
        t["safe_at_tick"].as_u64().unwrap(),
    );
    assert!(safe <= tick + 1, "safe state at {safe}, trip at {tick}");
    let human = ok(&d, &["status"]);
    assert!(human.contains("e_stop"), "{human}");
    let why = refused(&d, &["arm"]);
    assert!(why.contains("reset"), "{why}");
    ok(&d, &["reset"]);
    assert_eq!(status(&d)["lifecycle"], "inactive");
    ok(&d, &["arm"]);
    assert_eq!(status(&d)["lifecycle"], "armed");
    ok(&d, &["shutdown"]);
    assert!(d.wait_exit().success());
}

#[test]
fn a_nan_sample_trips_within_two_periods_and_reset_waits_for_it_to_clear() {
    // NaN for sensor periods 3000..102999 of the simulator (lockstep: one per loop tick; the
    // loop runs some 100 periods per ms, so the window is long enough to ask `reset` in it).
    let mut d = start(&Options {
        own_sim: true,
        sim_faults: vec!["nan@3000+100000".into()],
        ..Options::default()
    });
    ok(&d, &["arm"]);
    let s = wait_fault(&d);
    let t = &s["trip"];
    assert_eq!(t["reason"], "sensor_not_finite", "{s}");
    let (tick, safe) = (
        t["tick"].as_u64().unwrap(),
        t["safe_at_tick"].as_u64().unwrap(),
    );
    // The loop's ticks and the simulator's periods can differ by the connection's start-up
    // periods; the trip is at the first NaN the loop sees, and 0 V follows within 2 periods.
    assert!(safe <= tick + 2, "safe state at {safe}, trip at {tick}");
    assert!(refused(&d, &["arm"]).contains("reset"));
    // While the NaN lasts, reset is refused naming the cause; afterwards it works.
    let why = refused(&d, &["reset"]);
    assert!(why.contains("persists"), "{why}");
    assert!(
        d.status()["heartbeat"].as_u64().unwrap() < 103_000,
        "the NaN window ended before the refused reset was checked"
    );
    d.wait_heartbeat_past(103_100);
    ok(&d, &["reset"]);
    ok(&d, &["arm"]);
    ok(&d, &["shutdown"]);
    assert!(d.wait_exit().success());
}

#[test]
fn a_killed_simulator_trips_and_reset_is_refused_while_it_is_gone() {
    let mut d = start(&Options {
        own_sim: true,
        sample_timeout_ms: Some(300),
        on_peer_loss: Some(eha_config::PeerLossPolicy::Fault),
        ..Options::default()
    });
    ok(&d, &["arm"]);
    d.sim.as_mut().unwrap().kill();
    let s = wait_fault(&d);
    assert_eq!(s["trip"]["reason"], "backend_error", "{s}");
    assert_eq!(s["command_volts"].as_f64(), Some(0.0), "{s}");
    assert!(refused(&d, &["arm"]).contains("reset"));
    let why = refused(&d, &["reset"]);
    assert!(why.contains("persists"), "{why}");
    ok(&d, &["shutdown"]);
    d.wait_exit();
}

/// Waits until the daemon's log contains `what` (a hang guard, not a measurement).
fn wait_log(d: &Daemon, what: &str) -> String {
    let start = Instant::now();
    loop {
        let log = d.log_text();
        if log.contains(what) {
            return log;
        }
        assert!(start.elapsed() < PATIENCE, "no {what:?} in the log:\n{log}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn each_trip_is_logged_when_it_happens_and_listed_by_status_and_trips() {
    let mut d = start(&Options::default());
    let mut ticks = Vec::new();
    for _ in 0..2 {
        ok(&d, &["arm"]);
        ok(&d, &["estop"]);
        let s = wait_fault(&d);
        let tick = s["trip"]["tick"].as_u64().unwrap();
        // Logged while the daemon runs, with its fields (journald gets them as fields).
        let log = wait_log(&d, &format!("trip at tick {tick}"));
        let line = log
            .lines()
            .find(|l| l.contains(&format!("trip at tick {tick}")))
            .unwrap();
        assert!(line.contains("reason=e_stop"), "{line}");
        assert!(line.contains(&format!("tick={tick}")), "{line}");
        ticks.push(tick);
        ok(&d, &["reset"]);
    }
    let recent = status(&d)["recent_trips"].clone();
    let listed: Vec<u64> = recent
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["tick"].as_u64().unwrap())
        .collect();
    assert_eq!(listed, ticks, "{recent}");
    let json: serde_json::Value = serde_json::from_str(&ok(&d, &["trips", "--json"])).unwrap();
    assert_eq!(json, recent);
    let human = ok(&d, &["trips"]);
    assert_eq!(human.lines().count(), 2, "{human}");
    assert!(
        human.lines().all(|l| l.starts_with("e_stop at tick")),
        "{human}"
    );
    ok(&d, &["shutdown"]);
    d.wait_exit();
}

/// The children of process `pid` (all its threads').
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let text = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        out.extend(
            text.split_whitespace()
                .filter_map(|p| p.parse::<u32>().ok()),
        );
    }
    out
}

#[test]
fn a_killed_spawned_simulator_in_real_time_is_a_backend_error_and_ehad_exits_non_zero() {
    // Neither the stale-sample check (100 s) nor the sample timeout (5 min) can notice it
    // before the hang guard gives up: only the liveness watch can. (Also keeps a loaded
    // machine, where a real-time simulator misses periods, from tripping the rig first.)
    let mut d = start(&Options {
        realtime: true,
        stale_periods: Some(100_000),
        sample_timeout_ms: Some(300_000),
        ..Options::default()
    });
    ok(&d, &["record", "start", "--name", "blind"]);
    let before = status(&d)["tick"].as_u64().unwrap();
    d.wait_heartbeat_past(before + 300);
    assert_eq!(status(&d)["lifecycle"], "inactive", "{}", d.log_text());
    let sims = children(d.child.id());
    assert_eq!(sims.len(), 1, "ehad's children: {sims:?}");
    harness::signal(sims[0], libc::SIGKILL);
    // Restart=on-failure needs a non-zero exit; the hang guard is wait_exit's.
    let exit = d.wait_exit();
    assert!(!exit.success(), "ehad exited {exit}:\n{}", d.log_text());
    let log = d.log_text();
    assert!(log.contains("is gone"), "{log}");
    // How it ended: from the watcher's probe, or when ehad reaped it at the end.
    assert!(
        log.contains("killed by signal 9") || log.contains("eha-sim exited: signal: 9"),
        "{log}"
    );
    let line = log
        .lines()
        .find(|l| l.contains("trip at tick"))
        .unwrap_or_else(|| panic!("no trip logged:\n{log}"));
    assert!(line.contains("reason=backend_error"), "{line}");
    // Periods on the last sample before the trip (sample_seq unchanged), for the record.
    let rows = eha_daemon::recording::read_csv(&d.recordings.join("blind.csv")).unwrap();
    let last_fresh = rows
        .windows(2)
        .filter(|w| w[1].sample_seq != w[0].sample_seq)
        .map(|w| w[1].k)
        .max()
        .unwrap();
    println!("{line}\nlast fresh sample at tick {last_fresh}");
}
