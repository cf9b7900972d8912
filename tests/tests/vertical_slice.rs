//! The vertical slice end to end: `ehad` starts `eha-sim` as a separate process, drives it
//! over iceoryx2 shared memory in lockstep and writes the run's files.

use std::path::Path;

use eha_control::EhaParams;
use eha_control::model::design::appendix_c_zoh;
use eha_tests::{ehad, ehad_release, summary, unique_instance};

/// The real-time demo runs alone: the lockstep tests of this binary run in parallel and, on a
/// 2-core machine, starve its simulator (stale samples, then a following-error trip), which
/// says nothing about the demo. Every other test takes the lock shared.
static REAL_TIME: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    REAL_TIME.read().unwrap_or_else(|e| e.into_inner())
}

fn run_lockstep(out: &Path, extra: &[&str]) -> std::process::Output {
    let instance = unique_instance("slice");
    let mut args = vec![
        "--mode",
        "lockstep",
        "--duration",
        "1.0",
        "--instance",
        &instance,
    ];
    let out_s = out.to_str().unwrap();
    args.extend(["--out", out_s]);
    args.extend(extra);
    ehad(&args)
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// (D.4) at scale 0.2, written out here independently of the reference module.
fn d4_02(t: f64) -> f64 {
    let r = if t <= 0.0 {
        0.0
    } else if t <= 0.1 {
        5.0 * t * t
    } else if t <= 0.2 {
        -5.0 * t * t + 2.0 * t - 0.1
    } else {
        0.1
    };
    0.2 * r
}

/// RMS error the thesis's PI+FF (C.10) should give on D.4 at 0.02 m, predicted on the linear
/// ZOH design model with the same +/-10 V saturation: an independent computation on a
/// different model (no friction, no check valves, no quantisation).
fn linear_prediction_rms() -> f64 {
    let p = EhaParams::THESIS;
    let m = appendix_c_zoh(&p, 1e-3).expect("the thesis parameters are valid");
    let (kp, ki, kff, g): (f64, f64, f64, f64) = (2428.6, 20.2, 2.8e4, 1.0);
    let mut x = nalgebra::Vector3::<f64>::zeros();
    let (mut sum_e, mut r_prev, mut sq): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..1000 {
        let r = d4_02(k as f64 * 1e-3);
        let e = r - x[0];
        let u: f64 = (kp * e + ki * sum_e + kff * g * (r_prev - r)).clamp(-10.0, 10.0);
        sq += e * e;
        sum_e += e;
        r_prev = r;
        x = m.a * x + m.b * u;
    }
    (sq / 1000.0).sqrt()
}

#[test]
fn lockstep_run_tracks_d4_is_deterministic_and_writes_its_files() {
    let _shared = shared();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let run_a = run_lockstep(&a, &[]);
    assert!(run_a.status.success(), "ehad failed: {}", stderr(&run_a));
    let run_b = run_lockstep(&b, &[]);
    assert!(run_b.status.success(), "ehad failed: {}", stderr(&run_b));

    // Two runs, two simulator processes: identical recordings to the byte.
    let csv_a = std::fs::read(a.join("run.csv")).unwrap();
    let csv_b = std::fs::read(b.join("run.csv")).unwrap();
    assert!(csv_a == csv_b, "lockstep runs differ");

    // Every period recorded, in order, each from the sample of its own period.
    let mut reader = csv::Reader::from_reader(csv_a.as_slice());
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (ck, cseq, ce, cr, cx) = (
        col("k"),
        col("sample_seq"),
        col("e"),
        col("r"),
        col("x_true"),
    );
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 1000);
    let mut sq = 0.0;
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row[ck].parse::<u64>().unwrap(), i as u64);
        assert_eq!(row[cseq].parse::<u64>().unwrap(), i as u64);
        let (e, r, x): (f64, f64, f64) = (
            row[ce].parse().unwrap(),
            row[cr].parse().unwrap(),
            row[cx].parse().unwrap(),
        );
        assert!(
            (r - d4_02(i as f64 * 1e-3)).abs() < 1e-12,
            "reference at row {i}"
        );
        assert!((e - (r - x)).abs() < 1e-12, "error column at row {i}");
        sq += e * e;
    }
    let rms = (sq / rows.len() as f64).sqrt();

    // The report agrees with the recording.
    let s = summary(&a);
    let reported = s["tracking"]["rms"].as_f64().unwrap();
    assert!(
        (reported - rms).abs() < 1e-12,
        "summary RMS {reported} vs CSV {rms}"
    );
    assert!(a.join("run.svg").exists());

    // Closed loop: within a factor 2 of the linear ZOH prediction either way. The truth plant
    // adds friction and check valves the linear model lacks, hence the margin; a broken loop
    // (no command) leaves e = r with RMS about 17 mm, far outside it, and a plant without the
    // pump's speed limit would track far better than the saturated prediction.
    let predicted = linear_prediction_rms();
    assert!(
        rms < 2.0 * predicted && rms > 0.5 * predicted,
        "RMS {rms:.6} m vs linear prediction {predicted:.6} m"
    );
}

/// The README's first command, on the release binaries it builds: a real-time figure of the
/// debug build (50 times the compute, and a simulator that falls behind) says nothing about it.
#[test]
fn the_demo_command_runs_in_real_time_and_exits_zero() {
    let _alone = REAL_TIME.write().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let instance = unique_instance("demo");
    let o = ehad_release(&["--instance", &instance, "--out", out.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "demo failed ({}):\n{table}\n{}",
        o.status,
        stderr(&o)
    );
    for needle in [
        "RMS error",
        "max |e|",
        "settling",
        "max |u|",
        "saturated",
        "lateness p50/p99",
        "overruns",
        "recording:",
        "plot:",
    ] {
        assert!(
            table.contains(needle),
            "metrics table lacks {needle:?}:\n{table}"
        );
    }
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    // One second at 1 kHz: every period ran (skipped ones are counted as missed).
    let ticks = s["timing"]["stats"]["ticks"].as_u64().unwrap();
    let missed = s["timing"]["stats"]["missed_periods"].as_u64().unwrap();
    assert_eq!(ticks + missed, 1000);
    assert!(out.join("run.csv").exists() && out.join("run.svg").exists());
}

#[test]
fn malformed_config_is_a_clear_error() {
    let _shared = shared();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "schema = 1\n[plant\nmass = 20\n").unwrap();
    let o = ehad(&["--config", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("bad.toml") && err.contains("line 2"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    let out_of_range = dir.path().join("range.toml");
    let text = eha_test_support::shipped_toml_replacing("mass = 20.0", "mass = -20.0");
    std::fs::write(&out_of_range, text).unwrap();
    let o = ehad(&["--config", out_of_range.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("`plant.mass` = -20: expected a finite number > 0"),
        "{err}"
    );
}

#[test]
fn unknown_controller_is_a_clear_error() {
    let _shared = shared();
    let o = ehad(&["--controller", "fuzzy", "--mode", "lockstep"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("\"fuzzy\"") && err.contains("hinf_pi_ff, pid"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn unreachable_simulator_is_a_clear_error() {
    let _shared = shared();
    let dir = tempfile::tempdir().unwrap();
    let instance = unique_instance("nobody");
    let o = ehad(&[
        "--no-spawn-sim",
        "--mode",
        "lockstep",
        "--instance",
        &instance,
        "--connect-timeout-ms",
        "300",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains(&instance) && err.contains("eha-sim"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn gains_for_another_plant_are_refused_naming_both_hashes() {
    let _shared = shared();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gains.toml");
    let foreign = "sha256:0000000000000000000000000000000000000000000000000000000000000000";
    let text = format!(
        r#"schema = 1
[meta]
method = "thesis"
plant_hash = "{foreign}"
model = "zoh"
ts = 0.001
tool = "hand"
created = "2026-12-14T00:00:00Z"
[meta.verified]
spectral_radius = 0.99
[gains]
controller = "hinf_pi_ff"
kp = 2428.6
ki = 20.2
kff = 2.8e4
g = 1.0
anti_windup = false
"#
    );
    std::fs::write(&path, text).unwrap();
    let o = ehad(&["--gains", path.to_str().unwrap(), "--mode", "lockstep"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains(foreign) && err.contains("this configuration's plant, sha256:"),
        "{err}"
    );
}

#[test]
fn synthesised_gains_load_and_run_in_ehad() {
    let _shared = shared();
    let dir = tempfile::tempdir().unwrap();
    for (method, controller) in [("zn-pi", "hinf_pi_ff"), ("zn-pid", "pid")] {
        let gains = dir.path().join(format!("{method}.toml"));
        let o = std::process::Command::new(eha_tests::bin("eha-synth"))
            .args(["--method", method, "--out", gains.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "eha-synth {method}: {}", stderr(&o));
        let text = std::fs::read_to_string(&gains).unwrap();
        assert!(
            text.contains("plant_hash = \"sha256:") && text.contains("ziegler_nichols"),
            "{text}"
        );
        let out = dir.path().join(format!("run-{method}"));
        let o = run_lockstep(&out, &["--gains", gains.to_str().unwrap()]);
        assert!(o.status.success(), "ehad --gains {method}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["controller"], controller);
        // Z-N gains on this plant must still close a stable loop that follows D.4 at all.
        let rms = s["tracking"]["rms"].as_f64().unwrap();
        assert!(rms < 0.01, "{method}: RMS {rms}");
    }
}
