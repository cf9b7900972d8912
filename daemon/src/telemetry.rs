//! Telemetry: the loop pushes one fixed-size record per period into a lock-free SPSC ring;
//! a non-real-time writer thread drains it into the run's CSV file and keeps the series for
//! the report.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// One control period as the loop saw it. Plain data: pushing it never allocates.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TickRecord {
    /// Period index.
    pub k: u64,
    /// Scheduled time of the period since the start of the run [s].
    pub t: f64,
    /// Reference position [m].
    pub r: f64,
    /// Reference velocity [m/s].
    pub dr: f64,
    /// Measured position [m] (NaN: missing sample).
    pub y: f64,
    /// Sequence number of the rig sample used.
    pub sample_seq: u64,
    /// EKF position estimate [m].
    pub x_hat: f64,
    /// EKF velocity estimate [m/s].
    pub v_hat: f64,
    /// EKF acceleration estimate [m/s^2].
    pub a_hat: f64,
    /// True position from the simulator [m] (NaN on a real rig).
    pub x_true: f64,
    /// True velocity from the simulator [m/s] (NaN on a real rig).
    pub v_true: f64,
    /// Simulated pressure in chamber 1 [Pa] (NaN on a real rig).
    pub p1: f64,
    /// Simulated pressure in chamber 2 [Pa] (NaN on a real rig).
    pub p2: f64,
    /// Controller output before the supervisor's limits [V].
    pub u_raw: f64,
    /// The pump command written to the rig [V].
    pub u: f64,
    /// Tracking error r - x_true (or r - y on a real rig) [m].
    pub e: f64,
    /// The command hit the saturation limit.
    pub saturated: bool,
    /// Bank id of the controller that ran this tick (names in the run summary).
    pub controller: u8,
    /// A switch to that controller happened at the start of this tick.
    pub switched: bool,
    /// Wall-clock figures; kept out of the CSV so that lockstep runs are reproducible to the byte.
    /// How late the period started after its scheduled time [ns].
    #[serde(skip)]
    pub lateness_ns: u64,
    /// Time the loop spent computing the period [ns].
    #[serde(skip)]
    pub compute_ns: u64,
}

/// The records of a run, kept in memory by the writer for the end-of-run report.
#[derive(Debug, Default, Clone)]
pub struct Series {
    /// Every record the writer drained, in period order.
    pub records: Vec<TickRecord>,
}

/// What the writer did.
#[derive(Debug)]
pub struct WriterReport {
    /// The records, for the report.
    pub series: Series,
    /// Where the CSV was written.
    pub csv_path: PathBuf,
    /// Data rows written to the CSV (the header not counted).
    pub rows_written: u64,
}

/// Errors of the recording side.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// The CSV file or the writer thread could not be created.
    #[error("cannot create recording {path}: {source}")]
    Create {
        /// The CSV's path.
        path: String,
        /// The error of creating the file or spawning the thread.
        #[source]
        source: std::io::Error,
    },
    /// A record could not be written to the CSV.
    #[error("cannot write recording {path}: {source}")]
    Write {
        /// The CSV's path.
        path: String,
        /// The CSV writer's error.
        source: csv::Error,
    },
    /// The CSV could not be flushed or fsynced at the end of the run.
    #[error("cannot flush recording {path}: {source}")]
    Flush {
        /// The CSV's path.
        path: String,
        /// The error of flushing or syncing.
        #[source]
        source: std::io::Error,
    },
    /// The writer thread panicked; the recording is incomplete.
    #[error("the telemetry writer thread panicked")]
    WriterPanicked,
}

/// Creates the ring; capacity in records.
pub fn ring(capacity: usize) -> (rtrb::Producer<TickRecord>, rtrb::Consumer<TickRecord>) {
    rtrb::RingBuffer::new(capacity)
}

/// Starts the writer thread. It stops when `done` is set and the ring is empty, or when the
/// producer is gone.
pub fn spawn_writer(
    mut consumer: rtrb::Consumer<TickRecord>,
    csv_path: &Path,
    done: Arc<AtomicBool>,
) -> Result<JoinHandle<Result<WriterReport, TelemetryError>>, TelemetryError> {
    let path = csv_path.to_path_buf();
    let file = File::create(&path).map_err(|source| TelemetryError::Create {
        path: path.display().to_string(),
        source,
    })?;
    let handle = std::thread::Builder::new()
        .name("eha-telemetry".into())
        .spawn(move || {
            let shown = path.display().to_string();
            let mut csv = csv::Writer::from_writer(BufWriter::with_capacity(1 << 20, file));
            let mut series = Series::default();
            let mut rows = 0u64;
            loop {
                let mut drained = false;
                while let Ok(rec) = consumer.pop() {
                    csv.serialize(rec).map_err(|source| TelemetryError::Write {
                        path: shown.clone(),
                        source,
                    })?;
                    series.records.push(rec);
                    rows += 1;
                    drained = true;
                }
                if consumer.is_abandoned() || done.load(Ordering::Acquire) {
                    if consumer.is_empty() {
                        break;
                    }
                } else if !drained {
                    std::thread::sleep(Duration::from_micros(500));
                }
            }
            let mut inner = csv.into_inner().map_err(|e| TelemetryError::Flush {
                path: shown.clone(),
                source: e.into_error(),
            })?;
            inner.flush().map_err(|source| TelemetryError::Flush {
                path: shown.clone(),
                source,
            })?;
            inner
                .get_ref()
                .sync_all()
                .map_err(|source| TelemetryError::Flush {
                    path: shown.clone(),
                    source,
                })?;
            Ok(WriterReport {
                series,
                csv_path: path,
                rows_written: rows,
            })
        })
        .map_err(|source| TelemetryError::Create {
            path: csv_path.display().to_string(),
            source,
        })?;
    Ok(handle)
}
