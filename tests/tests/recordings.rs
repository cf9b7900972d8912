//! Recordings under hostile and faulty conditions, through `ehad serve` (lockstep) and
//! `ehactl`: names instead of paths and planted symlinks (issue 10, item 4), a full disk
//! (item 6), a crash and a SIGTERM (item 7).

#[path = "operator_harness/mod.rs"]
mod harness;

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use harness::{Daemon, Options, PATIENCE, ok, start, stderr, stdout};

fn status(d: &Daemon) -> serde_json::Value {
    serde_json::from_str(&ok(d, &["status", "--json"])).unwrap()
}

/// `ehactl ARGS` is refused by the daemon (exit 1); returns its message.
fn refused(d: &Daemon, args: &[&str]) -> String {
    let o = d.ehactl(args);
    assert_eq!(o.status.code(), Some(1), "ehactl {args:?}: {}", stdout(&o));
    stderr(&o)
}

/// Polls status until `done` holds for its recording (a hang guard, not a measurement).
fn wait_recording(
    d: &Daemon,
    what: &str,
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let end = Instant::now() + PATIENCE;
    loop {
        let s = status(d);
        if done(&s["recording"]) {
            return s["recording"].clone();
        }
        assert!(Instant::now() < end, "{what}: {s}\n{}", d.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Arms, drives a 2 mm sine at `freq_hz` and starts a recording named `name`.
fn arm_sine_and_record(d: &Daemon, freq_hz: &str, name: &str) {
    ok(d, &["arm"]);
    let sine = [
        "reference",
        "set",
        "sine",
        "--amplitude",
        "0.002",
        "--freq",
        freq_hz,
    ];
    ok(d, &sine);
    ok(d, &["record", "start", "--name", name]);
}

#[test]
fn record_start_takes_a_name_and_a_planted_symlink_redirects_no_write() {
    let mut d = start(&Options::default());
    let outside = d.dir.path().join("outside.csv");
    for bad in [outside.to_str().unwrap(), "../x", "sub/x", "..", ".hidden"] {
        let why = refused(&d, &["record", "start", "--path", bad]);
        assert!(
            why.contains("`name`") && why.contains("no `/`"),
            "{bad}: {why}"
        );
    }
    assert!(!outside.exists());

    // The victim: a root-owned 0600 file; the trap: the sidecar's temporary file name.
    let victim = d.dir.path().join("victim");
    std::fs::write(&victim, "precious").unwrap();
    std::fs::set_permissions(&victim, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::os::unix::fs::symlink(&victim, d.recordings.join("x.meta.json.tmp")).unwrap();
    let started = ok(&d, &["record", "start", "--name", "x"]);
    assert!(
        started.contains(&d.recordings.join("x.csv").display().to_string()),
        "{started}"
    );
    wait_recording(&d, "records", |r| r["records"].as_u64().unwrap_or(0) > 20);
    ok(&d, &["record", "stop"]);
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    for f in ["x.csv", "x.mcap", "x.meta.json"] {
        let meta = std::fs::symlink_metadata(d.recordings.join(f)).unwrap();
        assert!(meta.is_file(), "{f}");
        assert_eq!(meta.permissions().mode() & 0o777, 0o640, "{f}");
    }
    // A symlink under the CSV's own name refuses the start, leaving it alone.
    std::os::unix::fs::symlink(&victim, d.recordings.join("y.csv")).unwrap();
    let why = refused(&d, &["record", "start", "--name", "y"]);
    assert!(why.contains("y.csv"), "{why}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    assert!(!d.recordings.join("y.meta.json").exists());
    ok(&d, &["shutdown"]);
    d.wait_exit();
}

/// A 1 MiB tmpfs over a directory, unmounted (lazily: the daemon may still hold a file) on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path) -> Option<Tmpfs> {
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m,mode=0755", "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_stops_the_recording_at_once_counts_the_loss_and_a_refused_start_leaves_nothing() {
    let mut d = start(&Options::default());
    let Some(_fs) = Tmpfs::mount(&d.recordings) else {
        assert!(!harness::is_root(), "root could not mount a tmpfs");
        eprintln!("skipped: mounting a tmpfs needs root");
        return;
    };
    ok(&d, &["record", "start", "--name", "big"]);
    // 1 MiB holds a few thousand rows: lockstep fills it within seconds.
    // The error shows at once; the loss counts from the records that arrive after it (at the
    // failing write itself every record so far may be in the CSV, when the MCAP file is the
    // one that hit the full disk), so wait for both.
    let failed = wait_recording(&d, "a write error and lost records", |r| {
        !r["error"].is_null() && r["lost"].as_u64().is_some_and(|n| n > 0)
    });
    let error = failed["error"].as_str().unwrap();
    assert!(error.contains("No space left"), "{failed}");
    let (in_file, lost) = (
        failed["records"].as_u64().unwrap(),
        failed["lost"].as_u64().unwrap(),
    );
    assert!(in_file > 0 && lost > 0, "{failed}");
    // The log has it while the daemon runs, not only at exit.
    assert!(
        d.log_text().contains("recording stopped by a write error"),
        "{}",
        d.log_text()
    );
    // Not a frozen count: every period since the error is counted as lost.
    let later = wait_recording(&d, "more lost", |r| {
        r["lost"].as_u64().unwrap_or(0) > lost + 100
    });
    assert_eq!(later["records"].as_u64(), Some(in_file), "{later}");
    // The CSV holds exactly the whole rows status counts.
    let rows = eha_daemon::recording::read_csv(&d.recordings.join("big.csv")).unwrap();
    assert_eq!(rows.len() as u64, in_file);
    let human = ok(&d, &["status"]);
    assert!(
        human.contains("No space left") && human.contains("lost"),
        "{human}"
    );
    let why = refused(&d, &["record", "stop"]);
    assert!(why.contains("write error") && why.contains("lost"), "{why}");
    assert!(status(&d)["recording"].is_null());

    // Fill what the cut-back left, then a start must be refused without leaving a file.
    let mut filler = std::fs::File::create(d.recordings.join("filler")).unwrap();
    while std::io::Write::write_all(&mut filler, &[0u8; 4096]).is_ok() {}
    drop(filler);
    let why = refused(&d, &["record", "start", "--name", "second"]);
    assert!(why.contains("second"), "{why}");
    for f in [
        "second.csv",
        "second.mcap",
        "second.meta.json",
        "second.meta.json.tmp",
    ] {
        assert!(!d.recordings.join(f).exists(), "{f} left behind");
    }
    ok(&d, &["shutdown"]);
    d.wait_exit();
}

#[test]
fn a_killed_daemon_leaves_whole_rows_and_plot_skips_a_cut_last_row_saying_so() {
    // Our own simulator: kill -9 of ehad must not leave a spawned one behind.
    let mut d = start(&Options {
        own_sim: true,
        ..Options::default()
    });
    arm_sine_and_record(&d, "1", "crash");
    // Several chunks handed to the OS (a chunk is about 250 rows).
    wait_recording(&d, "records", |r| r["records"].as_u64().unwrap_or(0) > 3000);
    harness::signal(d.child.id(), libc::SIGKILL);
    let _ = d.child.wait();
    let csv = d.recordings.join("crash.csv");
    let bytes = std::fs::read(&csv).unwrap();
    assert_eq!(bytes.last(), Some(&b'\n'), "the CSV ends mid-row");
    let rows = eha_daemon::recording::read_csv(&csv).unwrap();
    assert!(rows.len() > 1000, "{}", rows.len());

    // What a crash during a short write could leave: plot takes the whole rows.
    let mut cut = bytes.clone();
    cut.extend_from_slice(b"99999,99.999,0.00");
    let cut_csv = d.dir.path().join("cut.csv");
    std::fs::write(&cut_csv, &cut).unwrap();
    let svg = d.dir.path().join("cut.svg");
    let o = Command::new(eha_tests::bin("ehactl"))
        .arg("plot")
        .arg(&cut_csv)
        .arg("--out")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("incomplete"), "{}", stderr(&o));
    assert!(
        stdout(&o).contains(&format!("{} records", rows.len())),
        "{}",
        stdout(&o)
    );
    assert!(svg.exists());
}

#[test]
fn sigterm_records_the_final_safe_write() {
    let mut d = start(&Options::default());
    arm_sine_and_record(&d, "5", "term");
    wait_recording(&d, "records", |r| r["records"].as_u64().unwrap_or(0) > 300);
    let exit = d.terminate();
    assert!(exit.success(), "{exit}\n{}", d.log_text());
    let rows = eha_daemon::recording::read_csv(&d.recordings.join("term.csv")).unwrap();
    let (before, last) = (rows[rows.len() - 2], rows[rows.len() - 1]);
    assert_eq!(last.k, before.k + 1);
    assert!(
        before.u != 0.0,
        "the pump was driven before the stop: {before:?}"
    );
    assert_eq!(last.u, 0.0, "{last:?}");
    assert_eq!(last.u_raw, 0.0);
    assert!(
        last.y.is_nan(),
        "no measurement in the safe write's row: {last:?}"
    );
}
