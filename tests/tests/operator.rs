//! Operator flows through `ehactl` against a real `ehad serve` (and its eha-sim) in lockstep:
//! arm, run a reference, switch controllers twice, record, stop, shut down; the recording
//! holds every period and agrees with the daemon's own counters.

#[path = "operator_harness/mod.rs"]
mod harness;

use std::path::Path;
use std::time::{Duration, Instant};

use eha_daemon::control_plane::{Client, OperatorCommand};
use harness::{Daemon, Options, ok, start, stderr, stdout};

fn json(d: &Daemon, args: &[&str]) -> serde_json::Value {
    let mut all = args.to_vec();
    all.push("--json");
    let text = ok(d, &all);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("ehactl {args:?} --json: {e}: {text}"))
}

/// Lets the loop run at least `ticks` more periods.
fn run_for(d: &Daemon, ticks: u64) {
    let now = d.status()["heartbeat"].as_u64().unwrap();
    d.wait_heartbeat_past(now + ticks);
}

#[test]
fn arm_reference_two_switches_record_stop_and_shutdown() {
    let mut d = start(&Options::default());

    // Status, human and JSON; it shows the scheduling the loop got.
    let human = ok(&d, &["status"]);
    assert!(
        human.contains("state ") && human.contains("scheduling "),
        "{human}"
    );
    let s = json(&d, &["status"]);
    assert_eq!(s["protocol"], 1);
    assert_eq!(s["lifecycle"], "inactive", "{s}");
    let policy = s["scheduling"]["policy"].as_str().unwrap();
    assert!(!policy.is_empty() && human.contains(policy), "{human}");

    let list = json(&d, &["controller", "list"]);
    let names: Vec<String> = list
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["ready"] == true)
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    let active = s["controller"].as_str().unwrap().to_string();
    let others: Vec<&String> = names.iter().filter(|n| **n != active).collect();
    assert!(
        others.len() >= 2,
        "need two other ready controllers: {names:?}"
    );

    ok(&d, &["arm"]);
    assert_eq!(json(&d, &["status"])["lifecycle"], "armed");
    let csv = d.recordings.join("flow.csv");
    let started = ok(&d, &["record", "start", "--name", "flow"]);
    assert!(started.contains("flow.csv"), "{started}");
    ok(&d, &["reference", "set", "d4", "--scale", "0.2"]);
    run_for(&d, 300);
    ok(&d, &["controller", "set", others[0]]);
    run_for(&d, 300);
    ok(&d, &["controller", "set", others[1]]);
    run_for(&d, 300);
    let during = json(&d, &["status"]);
    assert_eq!(during["controller"], others[1].as_str());
    assert!(
        during["recording"]["records"].as_u64().unwrap() > 0,
        "{during}"
    );
    let summary = json(&d, &["record", "stop"]);
    ok(&d, &["reference", "stop"]);
    ok(&d, &["disarm"]);
    assert_eq!(json(&d, &["status"])["lifecycle"], "inactive");
    let stats = json(&d, &["stats"]);
    let human_stats = ok(&d, &["stats"]);
    assert!(human_stats.contains("lateness"), "{human_stats}");

    // The recording: every period, in order, and the daemon's counts of it.
    let records = eha_daemon::recording::read_csv(Path::new(summary["path"].as_str().unwrap()))
        .expect("the recording reads back");
    let n = records.len() as u64;
    assert!(n >= 900, "{n} records");
    for w in records.windows(2) {
        assert_eq!(
            w[1].k,
            w[0].k + 1,
            "gap in the recording after tick {}",
            w[0].k
        );
    }
    assert_eq!(summary["records"].as_u64().unwrap(), n);
    assert_eq!(summary["dropped"].as_u64().unwrap(), 0);
    assert_eq!(summary["first_tick"].as_u64().unwrap(), records[0].k);
    assert_eq!(
        summary["last_tick"].as_u64().unwrap(),
        records[n as usize - 1].k
    );
    assert_eq!(stats["dropped_records"].as_u64().unwrap(), 0);
    // Two switches, both inside the recording, each at a tick boundary.
    let switched: Vec<u64> = records.iter().filter(|r| r.switched).map(|r| r.k).collect();
    assert_eq!(switched.len(), 2, "switch ticks {switched:?}");
    assert!(stats["switches"].as_u64().unwrap() >= 2, "{stats}");
    let ids: Vec<u8> = {
        let mut v: Vec<u8> = records.iter().map(|r| r.controller).collect();
        v.dedup();
        v
    };
    assert_eq!(ids.len(), 3, "controllers over the recording: {ids:?}");
    // The sidecar names them as the daemon does, and its counts agree.
    let csv_path = Path::new(summary["path"].as_str().unwrap());
    let (_, meta) = eha_daemon::recording::companion_paths(csv_path);
    let sidecar = eha_daemon::recording::Sidecar::read(&meta).expect("sidecar");
    assert!(sidecar.complete);
    assert_eq!(sidecar.records, n);
    assert_eq!(sidecar.missing_ticks, 0);
    let named: Vec<&str> = ids
        .iter()
        .map(|&i| sidecar.meta.controllers[usize::from(i)].as_str())
        .collect();
    assert_eq!(
        named,
        [active.as_str(), others[0].as_str(), others[1].as_str()]
    );

    // The figure of the recording.
    let svg = d.dir.path().join("flow.svg");
    let plotted = ok(
        &d,
        &[
            "plot",
            csv.to_str().unwrap(),
            "--out",
            svg.to_str().unwrap(),
        ],
    );
    assert!(plotted.contains("flow.svg"), "{plotted}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("<svg") && text.contains("tracking error"),
        "not the figure"
    );

    // Shutdown through ehactl: the daemon exits 0 and removes its socket.
    assert!(ok(&d, &["shutdown"]).contains("shutting down"));
    let status = d.wait_exit();
    assert!(
        status.success(),
        "ehad serve exited {status}:\n{}",
        d.log_text()
    );
    assert!(!d.socket.exists(), "socket left behind");
}

#[test]
fn sigterm_stops_the_service_cleanly_and_finishes_the_recording() {
    let mut d = start(&Options::default());
    ok(&d, &["arm"]);
    let csv = d.recordings.join("term.csv");
    ok(&d, &["record", "start", "--name", "term"]);
    run_for(&d, 200);
    let status = d.terminate();
    assert!(
        status.success(),
        "exit after SIGTERM: {status}:\n{}",
        d.log_text()
    );
    let records = eha_daemon::recording::read_csv(&csv).expect("the recording was finished");
    assert!(records.len() >= 200);
    for w in records.windows(2) {
        assert_eq!(w[1].k, w[0].k + 1, "gap after tick {}", w[0].k);
    }
    assert!(!d.socket.exists(), "socket left behind");
}

#[test]
fn errors_are_clear_for_verbs_parameters_refusals_and_a_missing_daemon() {
    let d = start(&Options::default());
    let o = d.ehactl(&["fly"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unrecognized subcommand 'fly'"),
        "{}",
        stderr(&o)
    );

    let o = d.ehactl(&["reference", "set", "d4", "--scale", "big"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--scale"), "{}", stderr(&o));

    let o = d.ehactl(&["reference", "set", "steps", "--steps", "0.5-0.01"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("T:LEVEL"), "{}", stderr(&o));

    let o = d.ehactl(&["controller", "set", "pid", "--gains", "/no/such/gains.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/no/such/gains.toml"), "{}", stderr(&o));

    // Refused by the daemon: exit 1 with its reason.
    let o = d.ehactl(&["controller", "set", "no_such_controller"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("no_such_controller"), "{}", stderr(&o));

    let o = d.ehactl(&[
        "reference",
        "set",
        "sine",
        "--amplitude",
        "-1",
        "--freq",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("amplitude"), "{}", stderr(&o));

    let o = d.ehactl(&["record", "stop"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));

    // No daemon there.
    let gone = d.dir.path().join("nobody.sock");
    let o = harness::ehactl_cmd(&gone, &["status"]).output().unwrap();
    assert_eq!(o.status.code(), Some(3));
    let e = stderr(&o);
    assert!(
        e.contains("cannot connect to") && e.contains("nobody.sock") && e.contains("ehad serve"),
        "{e}"
    );
    // The environment variable names the socket too.
    let o = std::process::Command::new(eha_tests::bin("ehactl"))
        .arg("status")
        .env("EHA_SOCKET", &d.socket)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn watch_streams_live_values() {
    let d = start(&Options::default());
    let o = d.ehactl(&["watch", "--hz", "100", "--count", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    // A header and five samples.
    assert_eq!(text.lines().count(), 6, "{text}");
    let o = d.ehactl(&["watch", "--hz", "100", "--count", "3", "--json"]);
    let ticks: Vec<u64> = stdout(&o)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["tick"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(ticks.len(), 3);
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
    let o = d.ehactl(&["watch", "--hz", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("`hz`"), "{}", stderr(&o));
}

/// Status polled at 100 Hz while the loop runs: the round trip through the socket, measured
/// and printed (not asserted: wall-clock figures depend on the machine), and the loop keeps
/// going meanwhile.
#[test]
fn status_round_trip_at_100_hz() {
    let d = start(&Options::default());
    let mut c = Client::connect(&d.socket, Some(Duration::from_secs(10))).unwrap();
    let before = c.call(&OperatorCommand::Stats).unwrap();
    let mut rtt = Vec::new();
    let mut beats = Vec::new();
    let period = Duration::from_millis(10);
    let mut next = Instant::now();
    for _ in 0..300 {
        let t = Instant::now();
        let s = c.call(&OperatorCommand::Status).unwrap();
        rtt.push(t.elapsed().as_secs_f64() * 1e6);
        beats.push(s["heartbeat"].as_u64().unwrap());
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let after = c.call(&OperatorCommand::Stats).unwrap();
    rtt.sort_by(f64::total_cmp);
    let q = |p: f64| rtt[((rtt.len() - 1) as f64 * p).round() as usize];
    println!(
        "status round trip over {} polls at 100 Hz: p50 {:.0} us, p99 {:.0} us, max {:.0} us; \
         loop ticks {} -> {}, overruns {} -> {}",
        rtt.len(),
        q(0.5),
        q(0.99),
        q(1.0),
        before["ticks"],
        after["ticks"],
        before["overruns"],
        after["overruns"]
    );
    assert!(beats.windows(2).all(|w| w[0] <= w[1]));
    assert!(
        beats.last() > beats.first(),
        "the loop did not run while polled"
    );
}

#[test]
fn a_second_daemon_on_the_same_socket_is_refused_before_it_touches_a_rig() {
    let d = start(&Options::default());
    let o = std::process::Command::new(eha_tests::bin("ehad"))
        .args(["serve", "--config"])
        .arg(&d.config)
        .args(["--mode", "lockstep", "--instance"])
        .arg(eha_tests::unique_instance("second"))
        .env("RUST_LOG", "info")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("INVOCATION_ID")
        .env_remove("JOURNAL_STREAM")
        .output()
        .unwrap();
    let log = format!("{}{}", stdout(&o), stderr(&o));
    assert!(!o.status.success(), "second daemon ran:\n{log}");
    assert!(log.contains("another daemon is listening on"), "{log}");
    assert!(
        !log.contains("eha-sim"),
        "the second daemon started a simulator:\n{log}"
    );
    // The first one is unharmed.
    let beat = d.status()["heartbeat"].as_u64().unwrap();
    d.wait_heartbeat_past(beat);
}
