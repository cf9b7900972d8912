use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use super::*;

/// A fresh directory under the system temp dir, removed on drop.
pub(crate) struct TestDir(PathBuf);

impl TestDir {
    pub(crate) fn new(name: &str) -> TestDir {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "eha-rec-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir).unwrap();
        TestDir(dir)
    }
    pub(crate) fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn meta() -> RecordingMeta {
    RecordingMeta {
        controllers: vec!["hinf_pi_ff".into(), "pid".into()],
        period_s: 0.001,
        config_toml: "schema = 1\n[loop]\nrate_hz = 1000.0\n".into(),
        tool_version: "ehad test".into(),
        wall_clock_start_unix_ns: 1_700_000_000_123_456_789,
    }
}

/// Records k0..k0+n with every field distinct and some NaN (missing sample, no truth).
fn records(k0: u64, n: u64) -> Vec<TickRecord> {
    (k0..k0 + n)
        .map(|k| {
            let t = k as f64 * 0.001;
            TickRecord {
                k,
                t,
                r: 0.02 * (t * 3.0).sin(),
                dr: 0.06 * (t * 3.0).cos(),
                y: if k % 7 == 3 {
                    f64::NAN
                } else {
                    1e-7 * k as f64
                },
                sample_seq: k + 5,
                x_hat: 1.25e-3 + t,
                v_hat: -2.5e-4,
                a_hat: 1.0 / 3.0,
                x_true: if k % 11 == 0 { f64::NAN } else { t / 9.0 },
                v_true: f64::INFINITY,
                p1: 344738.0 + k as f64,
                p2: 1e6 / 7.0,
                u_raw: 12.5,
                u: 10.0,
                e: -1e-9 * k as f64,
                saturated: k % 2 == 0,
                controller: (k % 2) as u8,
                switched: k % 5 == 0,
                lateness_ns: 1234,
                compute_ns: 5678,
            }
        })
        .collect()
}

/// Equality through JSON (NaN compares as null on both sides); the wall-clock fields are
/// not part of a recording.
fn json(r: &[TickRecord]) -> Vec<String> {
    r.iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect()
}

/// Same records, reporting only the first difference.
fn assert_same(back: &[TickRecord], written: &[TickRecord]) {
    assert_eq!(back.len(), written.len(), "record count");
    let (b, w) = (json(back), json(written));
    if let Some(i) = (0..b.len()).find(|&i| b[i] != w[i]) {
        panic!("record {i} differs:\n read  {}\n wrote {}", b[i], w[i]);
    }
}

/// As `assert_same`, but floats may differ by one unit in the last place: serde_json's
/// default float parser (without its `float_roundtrip` feature) is not exact.
fn assert_same_to_an_ulp(back: &[TickRecord], written: &[TickRecord]) {
    assert_eq!(back.len(), written.len(), "record count");
    for (i, (b, w)) in back.iter().zip(written).enumerate() {
        let (bv, wv) = (
            serde_json::to_value(b).unwrap(),
            serde_json::to_value(w).unwrap(),
        );
        for (key, wx) in wv.as_object().unwrap() {
            let bx = &bv[key];
            let close = match (bx.as_f64(), wx.as_f64()) {
                (Some(x), Some(y)) if !(bx.is_u64() && wx.is_u64()) => {
                    x == y || (x - y).abs() <= f64::EPSILON * x.abs().max(y.abs())
                }
                _ => bx == wx,
            };
            assert!(close, "record {i} field {key}: read {bx}, wrote {wx}");
        }
    }
}

fn write_all(csv: &Path, mcap: bool, recs: &[TickRecord]) -> RecordingFiles {
    let mut w = RecordingWriter::create(csv, mcap, &meta()).unwrap();
    for r in recs {
        w.write(r).unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn columns_are_the_run_csv_columns() {
    // The header the run CSV writer (csv::Writer::serialize of TickRecord) produces.
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(TickRecord::default()).unwrap();
    let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(header, columns::names().collect::<Vec<_>>());
}

#[test]
fn csv_round_trip_and_run_csv_compatibility() {
    let dir = TestDir::new("csv");
    let csv = dir.path("a.csv");
    let recs = records(100, 500);
    let files = write_all(&csv, false, &recs);
    assert_eq!(files.records, 500);
    assert_eq!(files.mcap, None);
    let back = read_csv(&csv).unwrap();
    assert_same(&back, &recs);
    // Byte for byte what the run CSV writer writes for the same records.
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &recs {
        w.serialize(r).unwrap();
    }
    assert_eq!(std::fs::read(&csv).unwrap(), w.into_inner().unwrap());
}

#[test]
fn n_records_read_back_as_n_consecutive_ticks() {
    let dir = TestDir::new("n");
    let csv = dir.path("n.csv");
    let n = 2500;
    let files = write_all(&csv, true, &records(7, n));
    assert_eq!(files.records, n);
    assert_eq!(
        (files.first_tick, files.last_tick),
        (Some(7), Some(7 + n - 1))
    );
    assert_eq!(files.missing_ticks, 0);
    let back = read_csv(&csv).unwrap();
    assert_eq!(back.len() as u64, n);
    assert!(back.windows(2).all(|w| w[1].k == w[0].k + 1));
    let m = read_mcap(files.mcap.as_deref().unwrap()).unwrap();
    assert_eq!(m.records.len() as u64, n);
    assert!(m.records.windows(2).all(|w| w[1].k == w[0].k + 1));
}

#[test]
fn mcap_round_trip_with_the_mcap_reader() {
    let dir = TestDir::new("mcap");
    let csv = dir.path("m.csv");
    let recs = records(1000, 3000);
    let files = write_all(&csv, true, &recs);
    let path = files.mcap.clone().unwrap();
    assert_eq!(path, dir.path("m.mcap"));
    let bytes = std::fs::read(&path).unwrap();

    // The summary the reader finds: one schema, one channel, every message.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, 3000);
    assert_eq!(summary.channels.len(), 1);
    let channel = summary.channels.values().next().unwrap();
    assert_eq!(channel.topic, TOPIC);
    assert_eq!(channel.message_encoding, "json");
    let schema = channel.schema.as_ref().unwrap();
    assert_eq!(schema.encoding, "jsonschema");
    assert_eq!(schema.name, SCHEMA_NAME);
    let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
    let props = schema["properties"].as_object().unwrap();
    assert_eq!(props.len(), COLUMNS.len());
    assert_eq!(props["y"]["type"], serde_json::json!(["number", "null"]));

    // Every message, in order: its bytes exactly the JSON of the record written (NaN and
    // infinities as null), and the records parsed back from it.
    let payloads: Vec<Vec<u8>> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap().data.into_owned())
        .collect();
    assert_eq!(payloads.len(), recs.len());
    for (p, r) in payloads.iter().zip(&recs) {
        assert_eq!(p, &serde_json::to_vec(r).unwrap(), "tick {}", r.k);
    }
    let m = read_mcap(&path).unwrap();
    assert_same_to_an_ulp(&m.records, &recs);
    // log_time: the tick's time since the first record, in ns (t = k ms here).
    for (r, &lt) in recs.iter().zip(&m.log_times) {
        assert_eq!(lt, (r.k - 1000) * 1_000_000, "tick {}", r.k);
    }
    assert_eq!(stats.message_start_time, 0);
    assert_eq!(stats.message_end_time, 2999 * 1_000_000);

    // The metadata a reader needs.
    assert_eq!(m.metadata["controllers"], r#"["hinf_pi_ff","pid"]"#);
    assert_eq!(m.metadata["period_s"], "0.001");
    assert_eq!(m.metadata["config_toml"], meta().config_toml);
    assert_eq!(
        m.metadata["wall_clock_start_unix_ns"],
        "1700000000123456789"
    );
}

#[test]
fn sidecar_is_written_at_start_and_completed_at_finish() {
    let dir = TestDir::new("side");
    let csv = dir.path("s.csv");
    let mut w = RecordingWriter::create(&csv, true, &meta()).unwrap();
    let meta_path = dir.path("s.meta.json");
    let first = Sidecar::read(&meta_path).unwrap();
    assert!(!first.complete);
    assert_eq!(first.meta, meta());
    assert_eq!(first.mcap.as_deref(), Some("s.mcap"));
    for r in records(0, 10) {
        w.write(&r).unwrap();
    }
    let files = w.finish().unwrap();
    assert_eq!(files.meta, meta_path);
    let done = Sidecar::read(&meta_path).unwrap();
    assert!(done.complete);
    assert_eq!(done.records, 10);
    assert_eq!((done.first_tick, done.last_tick), (Some(0), Some(9)));
    assert_eq!(done.columns.len(), COLUMNS.len());
    assert!(!dir.path("s.meta.json.tmp").exists());
}

#[test]
fn gaps_in_k_are_counted_as_missing_ticks() {
    let dir = TestDir::new("gap");
    let csv = dir.path("g.csv");
    let mut recs = records(0, 100);
    // Drop 10..20 and 50 (11 ticks), as a full ring would.
    recs.retain(|r| !(10..20).contains(&r.k) && r.k != 50);
    let files = write_all(&csv, false, &recs);
    assert_eq!(files.records, 89);
    assert_eq!(files.missing_ticks, 11);
    assert_eq!(files.last_tick, Some(99));
}

#[test]
fn flush_makes_rows_visible_before_finish() {
    let dir = TestDir::new("flush");
    let csv = dir.path("f.csv");
    let mut w = RecordingWriter::create(&csv, true, &meta()).unwrap();
    for r in records(0, 25) {
        w.write(&r).unwrap();
    }
    w.flush().unwrap();
    // Readable mid-recording (as after a crash): the CSV fully, the MCAP up to its last
    // closed chunk through the linear reader, which stops with an error where the file ends
    // without its summary.
    assert_eq!(read_csv(&csv).unwrap().len(), 25);
    let bytes = std::fs::read(w.mcap_path().unwrap()).unwrap();
    let n = mcap::MessageStream::new(&bytes)
        .unwrap()
        .take_while(Result::is_ok)
        .count();
    assert_eq!(n, 25);
    w.finish().unwrap();
}

#[test]
fn existing_files_are_never_overwritten_and_nothing_is_left_behind() {
    let dir = TestDir::new("exists");
    let csv = dir.path("x.csv");
    std::fs::write(dir.path("x.mcap"), b"precious").unwrap();
    let err = RecordingWriter::create(&csv, true, &meta()).err().unwrap();
    let text = err.to_string();
    assert!(text.contains("x.mcap"), "{text}");
    assert_eq!(std::fs::read(dir.path("x.mcap")).unwrap(), b"precious");
    assert!(!csv.exists());
    assert!(!dir.path("x.meta.json").exists());
}

#[test]
fn bad_input_names_the_field_or_the_file() {
    let dir = TestDir::new("bad");
    let mut m = meta();
    m.period_s = 0.0;
    let e = RecordingWriter::create(&dir.path("p.csv"), false, &m)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("period_s") && e.contains("> 0"), "{e}");
    let e = RecordingWriter::create(&dir.path("p.txt"), false, &meta())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("p.txt") && e.contains(".csv"), "{e}");
    let missing = dir.path("no/such/dir/r.csv");
    let e = RecordingWriter::create(&missing, false, &meta())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no/such/dir/r.csv"), "{e}");

    // A CSV with other columns, and one with a bad value.
    let other = dir.path("other.csv");
    std::fs::write(&other, "a,b\n1,2\n").unwrap();
    let e = read_csv(&other).err().unwrap().to_string();
    assert!(
        e.contains("other.csv") && e.contains("expected [k,t,"),
        "{e}"
    );
    let bad = dir.path("badrow.csv");
    let names: Vec<_> = columns::names().collect();
    let mut row = vec!["1"; names.len()];
    row[16] = "maybe"; // saturated
    std::fs::write(&bad, format!("{}\n{}\n", names.join(","), row.join(","))).unwrap();
    let e = read_csv(&bad).err().unwrap().to_string();
    assert!(e.contains("badrow.csv") && e.contains("line 2"), "{e}");
}

#[test]
fn fsync_of_a_missing_directory_names_it() {
    let e = sync_dir(Path::new("/nonexistent-eha-dir")).err().unwrap();
    assert!(e.to_string().contains("/nonexistent-eha-dir"), "{e}");
    // And the real path: a finished recording's directory syncs.
    let dir = TestDir::new("sync");
    sync_dir(&dir.0).unwrap();
}

#[test]
fn a_symlink_planted_under_any_file_name_is_never_followed() {
    use std::os::unix::fs::{PermissionsExt, symlink};
    for planted in ["x.csv", "x.mcap", "x.meta.json", "x.meta.json.tmp"] {
        let dir = TestDir::new("symlink");
        let victim = dir.path("victim");
        std::fs::write(&victim, "precious").unwrap();
        symlink(&victim, dir.path(planted)).unwrap();
        let csv = dir.path("x.csv");
        // Refused at start, or (the temporary file) replaced at finish without following it.
        if let Ok(mut w) = RecordingWriter::create(&csv, true, &meta()) {
            for r in records(0, 5) {
                w.write(&r).unwrap();
            }
            let files = w.finish().unwrap();
            let mode = std::fs::metadata(&files.meta).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, FILE_MODE, "{planted}");
        }
        assert_eq!(
            std::fs::read_to_string(&victim).unwrap(),
            "precious",
            "{planted}"
        );
    }
}

#[test]
fn every_file_gets_the_recording_mode_whatever_the_umask() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TestDir::new("mode");
    let files = write_all(&dir.path("m.csv"), true, &records(0, 3));
    for p in [files.csv, files.mcap.unwrap(), files.meta] {
        let mode = std::fs::metadata(&p).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, FILE_MODE, "{}", p.display());
    }
}

#[test]
fn rows_reach_the_file_whole_and_a_cut_last_row_is_skipped_and_reported() {
    let dir = TestDir::new("whole");
    let csv = dir.path("w.csv");
    let mut w = RecordingWriter::create(&csv, false, &meta()).unwrap();
    // More than one chunk: the writer hands rows to the OS by itself.
    let recs = records(0, 1500);
    for r in &recs {
        w.write(r).unwrap();
    }
    let on_disk = std::fs::read(&csv).unwrap();
    assert!(!on_disk.is_empty());
    assert_eq!(on_disk.last(), Some(&b'\n'), "a chunk ended mid-row");
    // What a crash mid-write leaves: part of a row.
    let mut cut = on_disk.clone();
    cut.extend_from_slice(b"1234,1.234,0.0");
    let crashed = dir.path("crashed.csv");
    std::fs::write(&crashed, &cut).unwrap();
    let got = read_csv_tolerant(&crashed).unwrap();
    let whole = got.records.len();
    assert!(whole > 0);
    assert_same(&got.records, &recs[..whole]);
    let why = got.truncated.expect("the cut row is reported");
    assert!(
        why.contains("incomplete") && why.contains("14 bytes"),
        "{why}"
    );
    let strict = read_csv(&crashed).unwrap_err().to_string();
    assert!(strict.contains("incomplete"), "{strict}");
    drop(w);
}

#[test]
fn a_failed_start_leaves_no_file_behind() {
    let dir = TestDir::new("nostart");
    std::fs::create_dir(dir.path("x.mcap")).unwrap();
    let csv = dir.path("x.csv");
    assert!(RecordingWriter::create(&csv, true, &meta()).is_err());
    assert!(!csv.exists());
    assert!(!dir.path("x.meta.json").exists());
}
