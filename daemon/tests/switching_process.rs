//! Switching controllers through the real daemon process: `ehad --switch` in lockstep against
//! the simulator's shared-memory server (run here on a thread, so that no other binary has to
//! be built first), and the errors of bad `--switch` values.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::thread::JoinHandle;
use std::time::Duration;

use eha_config::{Config, ReferenceConfig};
use eha_hal::shm::ShmMode;
use eha_sim::{ServeConfig, SimRig, SimRigConfig, SimServer};
use eha_test_support::{TestConfig, unique_instance};

fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(unique_instance(tag));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The 5 mm, 0.5 Hz sine with every controller built (a hand-made H2 pair).
fn config() -> Config {
    TestConfig::shipped()
        .reference(ReferenceConfig::Sine {
            amplitude: 0.005,
            freq_hz: 0.5,
        })
        .with_hand_made_h2()
        .build()
}

/// The simulator's server for one lockstep client, on a thread; it ends when ehad shuts the
/// rig down (or is gone).
fn serve(config: &Config, instance: &str) -> JoinHandle<()> {
    let rig = SimRig::new(SimRigConfig::from_config(config)).unwrap();
    let cfg = ServeConfig {
        instance: instance.to_string(),
        mode: ShmMode::Lockstep,
        peer_timeout: Some(Duration::from_secs(10)),
        liveness_interval: Duration::from_millis(100),
        spin: Duration::from_micros(50),
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let mut server = SimServer::new(rig, cfg).unwrap();
        ready_tx.send(()).unwrap();
        server.run().unwrap();
    });
    ready_rx.recv().expect("the server starts");
    handle
}

fn ehad(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ehad"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("ehad starts")
}

const SWITCHES: [&str; 5] = [
    "--switch=0.85:wang_smc",
    "--switch=0.3:pid",
    "--switch=0.5:h2",
    "--switch=0.7:rsmc",
    "--switch=0.95:hinf_pi_ff",
];

/// One lockstep run of 1 s with the switches; returns the JSON summary and the CSV bytes.
fn run(dir: &Path) -> (serde_json::Value, Vec<u8>) {
    std::fs::create_dir_all(dir).unwrap();
    let config = config();
    let config_path = dir.join("rig.toml");
    std::fs::write(&config_path, config.to_toml_string()).unwrap();
    let instance = unique_instance("sw");
    let server = serve(&config, &instance);
    let out = dir.join("run");
    let mut args = vec![
        "--config",
        config_path.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--duration",
        "1.0",
        "--no-spawn-sim",
        "--instance",
        &instance,
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(SWITCHES);
    let o = ehad(&args);
    assert!(
        o.status.success(),
        "ehad failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    server.join().unwrap();
    let summary = serde_json::from_slice(&o.stdout).expect("--json prints JSON");
    (summary, std::fs::read(out.join("run.csv")).unwrap())
}

#[test]
fn ehad_switches_on_schedule_and_reports_every_switch() {
    let dir = scratch("process");
    let (s, csv_a) = run(&dir.join("a"));
    let (_, csv_b) = run(&dir.join("b"));
    assert!(csv_a == csv_b, "two lockstep runs with one schedule differ");

    assert_eq!(s["controller"], "hinf_pi_ff");
    let names: Vec<&str> = s["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(names, ["hinf_pi_ff", "pid", "h2", "rsmc", "wang_smc"]);
    let switches = s["switches"].as_array().unwrap();
    let seen: Vec<(u64, &str, &str)> = switches
        .iter()
        .map(|w| {
            (
                w["tick"].as_u64().unwrap(),
                w["from"].as_str().unwrap(),
                w["to"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        seen,
        [
            (300, "hinf_pi_ff", "pid"),
            (500, "pid", "h2"),
            (700, "h2", "rsmc"),
            (850, "rsmc", "wang_smc"),
            (950, "wang_smc", "hinf_pi_ff"),
        ]
    );
    println!("ehad --switch, 5 mm 0.5 Hz sine:");
    for w in switches {
        let jump = w["jump"].as_f64().unwrap();
        println!(
            "  {:>10} -> {:<10} tick {:>4}  jump {jump:.5} V, then median {:.5} / max {:.5} V",
            w["from"].as_str().unwrap(),
            w["to"].as_str().unwrap(),
            w["tick"],
            w["after"]["median"].as_f64().unwrap(),
            w["after"]["max"].as_f64().unwrap()
        );
        assert!(jump.is_finite());
        if matches!(w["to"].as_str().unwrap(), "hinf_pi_ff" | "pid" | "h2") {
            assert!(jump < 0.5, "{w}");
        }
    }
    assert_eq!(s["timing"]["stats"]["switches"], 5);
    assert!(s["fault"].is_null());

    // The CSV's controller column follows the schedule, and the summary's jump is the CSV's.
    let mut reader = csv::Reader::from_reader(csv_a.as_slice());
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (cc, cu, cs) = (col("controller"), col("u"), col("switched"));
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 1000);
    let id_at = |k: usize| rows[k][cc].parse::<usize>().unwrap();
    let u_at = |k: usize| rows[k][cu].parse::<f64>().unwrap();
    for (k, expect) in [
        (299, 0),
        (300, 1),
        (499, 1),
        (500, 2),
        (700, 3),
        (850, 4),
        (999, 0),
    ] {
        assert_eq!(names[id_at(k)], names[expect], "controller at tick {k}");
    }
    assert_eq!(&rows[300][cs], "true");
    assert_eq!(&rows[301][cs], "false");
    let jump = (u_at(700) - u_at(699)).abs();
    assert_eq!(jump, switches[2]["jump"].as_f64().unwrap());
}

#[test]
fn bad_switch_values_are_clear_errors() {
    let check = |args: &[&str], wanted: &[&str]| {
        let o = ehad(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for w in wanted {
            assert!(err.contains(w), "{args:?}: `{w}` not in: {err}");
        }
    };
    check(
        &["--switch", "0.5:fuzzy"],
        &[
            "--switch 0.5:fuzzy",
            "unknown controller `fuzzy`",
            "hinf_pi_ff, pid, h2, rsmc, wang_smc",
        ],
    );
    check(
        &["--duration", "2", "--switch", "2.5:pid"],
        &["--switch 2.5:pid", "outside the run", "ticks 1 to 1999"],
    );
    // The built-in configuration has no H2 matrices.
    check(
        &["--switch", "0.5:h2"],
        &[
            "--switch 0.5:h2",
            "[controller.h2]",
            "hinf_pi_ff, pid, rsmc, wang_smc",
        ],
    );
    check(&["--switch", "half:pid"], &["--switch half:pid", "T:NAME"]);
}
