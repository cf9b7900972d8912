//! The thesis's Chapter 4 / Appendix D comparison through the real binaries: `eha-bench`'s
//! library starts `ehad`, which starts `eha-sim`, in lockstep; the claims checked are the
//! thesis's (D.5: RSMC "2-norm" 0.0012 m and better than Wang 2008; Ch. 4.2: RSMC tracks the
//! sine best; Fig. 4.7: RSMC flat to 220 rad/s).

use std::path::Path;

use eha_bench::{Binaries, CompareOptions, Comparison, FreqPlan, Status, compare};
use eha_config::Config;
use eha_tests::bin;

fn binaries() -> Binaries {
    Binaries {
        ehad: bin("ehad"),
        sim: bin("eha-sim"),
    }
}

fn options(out: &Path, scenarios: &[&str], controllers: &[&str]) -> CompareOptions {
    let list = |v: &[&str]| Some(v.iter().map(|s| s.to_string()).collect());
    CompareOptions {
        out_dir: out.to_path_buf(),
        base: Config::embedded_default(),
        plan: FreqPlan::quick(),
        noise_m: eha_bench::DEFAULT_NOISE_M,
        scenarios: list(scenarios),
        controllers: list(controllers),
        gains: Vec::new(),
        bins: binaries(),
        parallel: 2,
        progress: false,
        quick: true,
    }
}

/// RMS error of a run that must have succeeded.
fn rms(c: &Comparison, scenario: &str, label: &str) -> f64 {
    let row = c
        .row(scenario, label)
        .unwrap_or_else(|| panic!("no row {scenario}/{label}"));
    assert_eq!(
        row.status,
        Status::Ok,
        "{scenario}/{label}: {:?}",
        row.message
    );
    let v = row.rms().expect("a successful run has metrics");
    println!("{scenario}/{label}: RMS {v:.6} m");
    v
}

#[test]
fn rsmc_meets_the_thesis_two_norm_on_d4_and_beats_wang() {
    let dir = tempfile::tempdir().unwrap();
    let c = compare(&options(
        dir.path(),
        &["d4", "d4_drift"],
        &["rsmc", "wang_smc"],
    ))
    .unwrap();
    // D.5: 0.0012 m for the RSMC on the 0.02 m D.4 reference, an RMS (docs/plant.md §7).
    let (r, w) = (rms(&c, "d4", "rsmc"), rms(&c, "d4", "wang_smc"));
    assert!(r <= 1.2e-3, "RSMC RMS {r} m above the thesis's 0.0012 m");
    assert!(r < w, "RSMC {r} m does not beat Wang 2008 {w} m");
    // Figs D.4-D.6: the same under the +/-10 % friction uncertainty the RSMC is designed for.
    let (r, w) = (rms(&c, "d4_drift", "rsmc"), rms(&c, "d4_drift", "wang_smc"));
    assert!(
        r < w,
        "with drift: RSMC {r} m does not beat Wang 2008 {w} m"
    );
    assert!(dir.path().join("report.md").is_file());
}

#[test]
fn rsmc_beats_every_linear_controller_on_the_1hz_sine() {
    let dir = tempfile::tempdir().unwrap();
    let c = compare(&options(
        dir.path(),
        &["sine"],
        &["hinf_pi_ff", "pid", "rsmc"],
    ))
    .unwrap();
    let r = rms(&c, "sine", "rsmc");
    for linear in ["hinf_pi_ff", "pid"] {
        let l = rms(&c, "sine", linear);
        assert!(r < l, "RSMC {r} m does not beat {linear} {l} m on the sine");
    }
}

#[test]
fn every_controller_is_deterministic_in_lockstep() {
    let dir = tempfile::tempdir().unwrap();
    // H2 has no built-in gains: design them for this plant, as a user would.
    let h2 = dir.path().join("h2.toml");
    let o = std::process::Command::new(bin("eha-synth"))
        .args(["--method", "h2", "--out", h2.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "eha-synth --method h2: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let labels = ["hinf_pi_ff", "pid", "h2", "rsmc", "wang_smc"];
    let run = |name: &str| {
        let out = dir.path().join(name);
        let mut opts = options(&out, &["d4"], &labels);
        opts.gains = vec![format!("h2={}", h2.display())];
        compare(&opts).unwrap();
        out
    };
    let (a, b) = (run("a"), run("b"));
    for label in labels {
        let csv = |root: &Path| {
            std::fs::read(root.join("runs/d4").join(label).join("run.csv"))
                .unwrap_or_else(|e| panic!("{label}: no recording: {e}"))
        };
        let (ca, cb) = (csv(&a), csv(&b));
        assert!(ca.len() > 1000, "{label}: short recording");
        assert!(ca == cb, "{label}: two lockstep runs differ");
    }
}

#[test]
fn rsmc_closed_loop_bandwidth_is_at_least_220_rad_s() {
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options(dir.path(), &["freq"], &["rsmc"]);
    // Enough of a sweep to place the -3 dB point around the thesis's 220 rad/s: about 2 s.
    opts.plan = FreqPlan {
        amplitude: 5e-4,
        freqs_rad_s: vec![30.0, 100.0, 160.0, 220.0, 300.0],
        cycles: 3,
        settle_cycles: 3,
        settle_s: 0.05,
    };
    let c = compare(&opts).unwrap();
    let row = c.row("freq", "rsmc").unwrap();
    assert_eq!(row.status, Status::Ok, "{:?}", row.message);
    let f = row.frequency.as_ref().unwrap();
    assert_eq!(f.points.len(), 5, "a ratio at every frequency");
    for p in &f.points {
        println!(
            "rsmc {:.0} rad/s: {:+.2} dB {:.0} deg",
            p.omega, p.ratio_db, p.phase_deg
        );
    }
    let bw = f.bandwidth.at_least();
    assert!(
        bw.is_some_and(|w| w >= 220.0),
        "RSMC -3 dB bandwidth {} below the thesis's 220 rad/s",
        f.bandwidth
    );
}

#[test]
fn the_command_reports_a_refused_run_and_carries_on() {
    let dir = tempfile::tempdir().unwrap();
    // Gains designed for another plant: ehad refuses them, naming both hashes.
    let foreign = dir.path().join("foreign.toml");
    std::fs::write(
        &foreign,
        r#"schema = 1
[meta]
method = "thesis"
plant_hash = "sha256:0000000000000000000000000000000000000000000000000000000000000000"
model = "zoh"
ts = 0.001
tool = "hand"
created = "2026-12-14T00:00:00Z"
[meta.verified]
[gains]
controller = "hinf_pi_ff"
kp = 2428.6
ki = 20.2
kff = 2.8e4
g = 1.0
anti_windup = false
"#,
    )
    .unwrap();
    let out = dir.path().join("bench");
    let o = std::process::Command::new(bin("eha-bench"))
        .args(["compare", "--quick", "--scenarios", "d4"])
        .args(["--controllers", "foreign,pid"])
        .arg("--gains")
        .arg(format!("foreign={}", foreign.display()))
        .arg("--out")
        .arg(&out)
        .args(["--ehad", bin("ehad").to_str().unwrap()])
        .args(["--sim-bin", bin("eha-sim").to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("wall time"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let line = |label: &str| {
        report
            .lines()
            .find(|l| l.starts_with(&format!("| {label} |")))
            .unwrap_or_else(|| panic!("no {label} row:\n{report}"))
            .to_string()
    };
    let refused = line("foreign");
    assert!(
        refused.contains("**failed**") && refused.contains("plant_hash"),
        "{refused}"
    );
    assert!(line("pid").ends_with("| ok |"), "{}", line("pid"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rows = summary["scenarios"][0]["rows"].as_array().unwrap();
    assert_eq!(rows[0]["status"], "failed");
    assert_eq!(rows[1]["status"], "ok");
    assert!(rows[1]["tracking"]["rms"].as_f64().unwrap() > 0.0);
    assert!(out.join("d4.svg").is_file());
}
