//! Recordings of the service: the writer thread drains the loop's telemetry ring into a
//! [`RecordingWriter`], which writes
//!
//! - `NAME.csv`: the run CSV's columns (`telemetry.rs`), one row per period, nothing else;
//! - `NAME.meta.json`: the sidecar with what a reader needs (controller names by bank id,
//!   the period, the configuration TOML, the tool version, the wall-clock start, the column
//!   units, and at the end the record count, first/last tick and missing ticks);
//! - `NAME.mcap` (optional): the same records as JSON messages on one channel with a JSON
//!   schema, `log_time` = the period's `t` in ns since the first record, for PlotJuggler and
//!   Foxglove; the metadata again as an MCAP Metadata record.
//!
//! A sidecar rather than a commented CSV header: comment lines break readers that take the
//! first line as the header (PlotJuggler's CSV loader, spreadsheets, `pandas` without
//! `comment=`), the configuration is multi-line text, and the counts known only at the end
//! would mean rewriting the whole CSV.
//!
//! Nothing here runs in the loop thread. [`RecordingWriter::finish`] flushes and fsyncs every
//! file and the directory, so a finished recording survives a power cut.

mod columns;
mod csv_file;
mod mcap_file;
pub mod name;
mod sidecar;
#[cfg(test)]
mod tests;

use std::fs::File;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use columns::{COLUMNS, Kind, json_schema};
pub use csv_file::{CsvRead, read_csv, read_csv_tolerant};
pub use mcap_file::{McapRecording, read_mcap};
pub use sidecar::{Column, SIDECAR_VERSION, Sidecar};

use crate::telemetry::TickRecord;

/// MCAP topic of the records.
pub const TOPIC: &str = "/eha/tick";
/// MCAP schema name of the records.
pub const SCHEMA_NAME: &str = "eha.TickRecord";
/// Name of the MCAP Metadata record.
pub const METADATA_NAME: &str = "eha.recording";

/// What a reader of a recording needs besides the numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingMeta {
    /// Controller names by bank id (the `controller` column indexes this).
    pub controllers: Vec<String>,
    /// Control period Ts [s].
    pub period_s: f64,
    /// The configuration the service runs, as TOML text.
    pub config_toml: String,
    /// e.g. "ehad 0.1.0".
    pub tool_version: String,
    /// Wall clock at the start of the recording [ns since the Unix epoch].
    pub wall_clock_start_unix_ns: u64,
}

impl RecordingMeta {
    /// Metadata stamped with this build's version and the current wall clock.
    pub fn new(controllers: Vec<String>, period_s: f64, config_toml: String) -> Self {
        RecordingMeta {
            controllers,
            period_s,
            config_toml,
            tool_version: concat!("ehad ", env!("CARGO_PKG_VERSION")).to_string(),
            wall_clock_start_unix_ns: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
        }
    }
}

/// The files of a finished recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingFiles {
    /// The CSV.
    pub csv: PathBuf,
    /// The MCAP copy, when one was written.
    pub mcap: Option<PathBuf>,
    /// The sidecar `NAME.meta.json`.
    pub meta: PathBuf,
    /// Records in the files.
    pub records: u64,
    /// Tick of the first record (None: no record).
    pub first_tick: Option<u64>,
    /// Tick of the last record (None: no record).
    pub last_tick: Option<u64>,
    /// Ticks between first and last that never reached the writer (counted from the gaps in
    /// `k`; the producer's own drop counter should agree).
    pub missing_ticks: u64,
}

/// Errors of a recording; every one names its file.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// A file could not be created (it exists already, a symlink is in the way, or the
    /// directory is not writable).
    #[error("cannot create recording file {}: {source}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The error of creating it or setting its mode.
        #[source]
        source: std::io::Error,
    },
    /// A record or the sidecar could not be written.
    #[error("cannot write recording file {}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The writer's error, as text.
        message: String,
    },
    /// A file or the directory could not be flushed or fsynced.
    #[error("cannot flush or fsync recording file {}: {source}", path.display())]
    Sync {
        /// The file or directory.
        path: PathBuf,
        /// The error of flushing or syncing it.
        #[source]
        source: std::io::Error,
    },
    /// A recording file could not be read back or parsed.
    #[error("cannot read recording file {}: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A file was read but is not laid out as an eha recording (wrong header, schema or
    /// topic).
    #[error("{} is not an eha recording: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What does not match.
        message: String,
    },
    /// A recording was refused at creation: its path or a metadata value is not usable.
    #[error("recording {}: `{field}` = {value}: expected {expected}", path.display())]
    BadMeta {
        /// The CSV path asked for.
        path: PathBuf,
        /// The refused setting, e.g. `period_s`.
        field: &'static str,
        /// Its value, as text.
        value: String,
        /// What the field must be instead.
        expected: &'static str,
    },
}

impl RecordingError {
    fn write(path: &Path, e: impl std::fmt::Display) -> Self {
        RecordingError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// Mode of every recording file: the service user writes, its group (viewers) reads.
pub const FILE_MODE: u32 = 0o640;

/// Creates a file that must not exist yet: a recording never overwrites another. O_EXCL and
/// O_NOFOLLOW: a symlink planted under the name fails the create instead of redirecting the
/// write. The mode is set explicitly afterwards, so the umask cannot widen or narrow it.
fn create_new(path: &Path) -> Result<File, RecordingError> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let create = |source| RecordingError::Create {
        path: path.to_path_buf(),
        source,
    };
    let file = File::options()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .mode(FILE_MODE)
        .open(path)
        .map_err(create)?;
    file.set_permissions(std::fs::Permissions::from_mode(FILE_MODE))
        .map_err(create)?;
    Ok(file)
}

/// fsyncs a directory, so that the names of new files in it are durable too.
fn sync_dir(dir: &Path) -> Result<(), RecordingError> {
    let sync = |source| RecordingError::Sync {
        path: dir.to_path_buf(),
        source,
    };
    File::open(dir).map_err(sync)?.sync_all().map_err(sync)
}

/// The MCAP and sidecar paths that go with a CSV path.
pub fn companion_paths(csv_path: &Path) -> (PathBuf, PathBuf) {
    (
        csv_path.with_extension("mcap"),
        csv_path.with_extension("meta.json"),
    )
}

/// Writes one recording. Create it, `write` every record in tick order, `finish` it.
pub struct RecordingWriter {
    csv: csv_file::CsvSink,
    mcap: Option<mcap_file::McapSink>,
    csv_path: PathBuf,
    mcap_path: Option<PathBuf>,
    meta_path: PathBuf,
    sidecar: Sidecar,
    /// Records handed to `write` (the sidecar counts those in the file).
    taken: u64,
}

/// What is left of a recording stopped by a write error ([`RecordingWriter::abort`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AbortedRecording {
    /// The CSV, kept with the rows it got.
    pub csv: PathBuf,
    /// Whole rows in the CSV.
    pub records_in_file: u64,
    /// Records taken that are not in the CSV.
    pub lost: u64,
    /// Why the sidecar could not be updated (it then still says `complete: false`).
    pub sidecar_error: Option<String>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("csv", &self.csv_path)
            .field("mcap", &self.mcap_path)
            .field("records", &self.sidecar.records)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter {
    /// Creates `csv_path` (which must end in `.csv`), its sidecar and, with `mcap`, the MCAP
    /// file next to it. None of them may exist; the directory must.
    pub fn create(
        csv_path: &Path,
        mcap: bool,
        meta: &RecordingMeta,
    ) -> Result<RecordingWriter, RecordingError> {
        let bad = |field, value: String, expected| RecordingError::BadMeta {
            path: csv_path.to_path_buf(),
            field,
            value,
            expected,
        };
        if csv_path.extension().is_none_or(|e| e != "csv") {
            return Err(bad(
                "path",
                csv_path.display().to_string(),
                "a file name ending in .csv",
            ));
        }
        if !(meta.period_s.is_finite() && meta.period_s > 0.0) {
            return Err(bad(
                "period_s",
                meta.period_s.to_string(),
                "a finite period > 0 s",
            ));
        }
        let (mcap_path, meta_path) = companion_paths(csv_path);
        let mcap_path = mcap.then_some(mcap_path);
        let sidecar = Sidecar::new(csv_path, mcap_path.as_deref(), meta);
        // Created one by one; on failure the ones already made are removed again, so a
        // refused start leaves nothing behind.
        let mut made: Vec<PathBuf> = Vec::new();
        let result = (|| {
            let csv = csv_file::CsvSink::create(csv_path)?;
            made.push(csv_path.to_path_buf());
            sidecar.create(&meta_path)?;
            made.push(meta_path.clone());
            let mcap = match &mcap_path {
                Some(p) => {
                    let sink = mcap_file::McapSink::create(p, meta)?;
                    made.push(p.clone());
                    Some(sink)
                }
                None => None,
            };
            Ok((csv, mcap))
        })();
        let (csv, mcap) = match result {
            Ok(v) => v,
            Err(e) => {
                for p in made {
                    let _ = std::fs::remove_file(p);
                }
                return Err(e);
            }
        };
        Ok(RecordingWriter {
            csv,
            mcap,
            csv_path: csv_path.to_path_buf(),
            mcap_path,
            meta_path,
            sidecar,
            taken: 0,
        })
    }

    /// Appends one record to every file.
    pub fn write(&mut self, r: &TickRecord) -> Result<(), RecordingError> {
        self.taken += 1;
        self.csv.write(r)?;
        if let Some(m) = &mut self.mcap {
            m.write(r)?;
        }
        let s = &mut self.sidecar;
        if s.first_tick.is_none() {
            s.first_tick = Some(r.k);
        }
        if let Some(last) = s.last_tick
            && r.k > last + 1
        {
            s.missing_ticks += r.k - last - 1;
        }
        s.last_tick = Some(s.last_tick.map_or(r.k, |last| last.max(r.k)));
        s.records += 1;
        Ok(())
    }

    /// Hands buffered data to the OS (no fsync): call about once a second so that a crash
    /// loses at most that much. Each call closes an MCAP chunk.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.csv.flush()?;
        if let Some(m) = &mut self.mcap {
            m.flush()?;
        }
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.sidecar.records
    }

    /// Ends a recording after a write error: keeps the whole rows the CSV holds, closes the
    /// MCAP as far as the disk lets it, and marks the sidecar incomplete with the error and
    /// the count of records lost. Never fails: what could not be done is in the result.
    pub fn abort(mut self, error: &str) -> AbortedRecording {
        // The error may have been the MCAP's: the CSV's buffered rows may still fit.
        let _ = self.csv.flush();
        let records_in_file = self.csv.rows_in_file();
        let lost = self.taken - records_in_file;
        let csv = self.csv.abandon();
        if let Some(m) = self.mcap.take() {
            let _ = m.finish();
        }
        let mut sidecar = self.sidecar;
        sidecar.records = records_in_file;
        sidecar.lost = lost;
        sidecar.error = Some(error.to_string());
        sidecar.complete = false;
        let sidecar_error = sidecar
            .replace(&self.meta_path)
            .err()
            .map(|e| e.to_string());
        AbortedRecording {
            csv,
            records_in_file,
            lost,
            sidecar_error,
        }
    }

    /// Ticks missing between the first and the last record so far.
    pub fn missing_ticks(&self) -> u64 {
        self.sidecar.missing_ticks
    }

    /// Where the CSV is written.
    pub fn csv_path(&self) -> &Path {
        &self.csv_path
    }

    /// Where the MCAP copy is written, when one is.
    pub fn mcap_path(&self) -> Option<&Path> {
        self.mcap_path.as_deref()
    }

    /// Flushes and fsyncs the CSV and the MCAP (with its summary), writes the final sidecar,
    /// and fsyncs the directory.
    pub fn finish(self) -> Result<RecordingFiles, RecordingError> {
        let csv = self.csv.finish()?;
        let mcap = self.mcap.map(|m| m.finish()).transpose()?;
        let mut sidecar = self.sidecar;
        sidecar.complete = true;
        sidecar.replace(&self.meta_path)?;
        let dir = match csv.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        sync_dir(&dir)?;
        Ok(RecordingFiles {
            csv,
            mcap,
            meta: self.meta_path,
            records: sidecar.records,
            first_tick: sidecar.first_tick,
            last_tick: sidecar.last_tick,
            missing_ticks: sidecar.missing_ticks,
        })
    }
}
