//! The service's telemetry writer thread: drains the loop's ring all the time (so the loop
//! never finds it full for long), keeps the statistics `ehactl stats` shows, and while a
//! recording is active writes every record through [`RecordingWriter`].
//!
//! Drops are the loop's: it counts every record it could not push. A recording reports the
//! loop's count over its own span (read from the status board at its start and stop), and the
//! ticks missing between its first and last record.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::api::{RecordingStatus, RecordingSummary, Refusal};
use crate::control_loop::StatusBoard;
use crate::recording::{RecordingMeta, RecordingWriter};
use crate::telemetry::TickRecord;

/// Requests to the writer thread, each with its reply channel.
#[derive(Debug)]
pub(crate) enum RecorderMsg {
    Start {
        path: PathBuf,
        reply: Sender<Result<PathBuf, Refusal>>,
    },
    Stop {
        reply: Sender<Result<RecordingSummary, Refusal>>,
    },
}

/// Buckets of the lateness histogram: 1 us wide to 100 us, 10 us to 1 ms, 100 us to 20 ms
/// (fine enough that percentiles from it compare with cyclictest's 1 us histogram).
const LATENESS_BUCKETS: usize = 100 + 90 + 190;

/// Upper edges of the lateness histogram [us]; the last bucket is everything above.
pub const LATENESS_BOUNDS_US: [f64; LATENESS_BUCKETS] = lateness_bounds();

const fn lateness_bounds() -> [f64; LATENESS_BUCKETS] {
    let mut b = [0.0; LATENESS_BUCKETS];
    let mut i = 0;
    while i < LATENESS_BUCKETS {
        b[i] = if i < 100 {
            (i + 1) as f64
        } else if i < 190 {
            100.0 + 10.0 * (i - 99) as f64
        } else {
            1000.0 + 100.0 * (i - 189) as f64
        };
        i += 1;
    }
    b
}
/// Ticks over which the compute-time percentiles are taken.
pub const COMPUTE_WINDOW: usize = 4096;

/// The statistics the writer keeps from the records it sees.
#[derive(Debug, Clone)]
pub(crate) struct Window {
    pub lateness_counts: [u64; LATENESS_BOUNDS_US.len() + 1],
    /// Largest lateness seen [us].
    pub lateness_max_us: f64,
    compute: Vec<u64>,
    next: usize,
}

impl Default for Window {
    fn default() -> Self {
        Window {
            lateness_counts: [0; LATENESS_BOUNDS_US.len() + 1],
            lateness_max_us: 0.0,
            compute: Vec::with_capacity(COMPUTE_WINDOW),
            next: 0,
        }
    }
}

impl Window {
    fn push(&mut self, r: &TickRecord) {
        let us = r.lateness_ns as f64 * 1e-3;
        self.lateness_max_us = self.lateness_max_us.max(us);
        let bucket = LATENESS_BOUNDS_US.partition_point(|&b| b < us);
        self.lateness_counts[bucket] += 1;
        if self.compute.len() < COMPUTE_WINDOW {
            self.compute.push(r.compute_ns);
        } else {
            self.compute[self.next] = r.compute_ns;
        }
        self.next = (self.next + 1) % COMPUTE_WINDOW;
    }

    /// p50, p99 and max of the per-tick compute time over the window [ns].
    pub fn compute_percentiles(&self) -> [f64; 3] {
        if self.compute.is_empty() {
            return [0.0; 3];
        }
        let mut v = self.compute.clone();
        v.sort_unstable();
        let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)] as f64;
        [at(0.5), at(0.99), v[v.len() - 1] as f64]
    }
}

/// What the API reads of the writer (a lock shared with the writer thread only, never with
/// the loop).
#[derive(Debug, Default)]
pub(crate) struct RecorderView {
    pub active: Option<RecordingStatus>,
    pub window: Window,
}

/// The writer thread's result.
#[derive(Debug, Default)]
pub struct RecorderReport {
    /// Recordings finished at shutdown (one at most: the active one).
    pub finished_at_shutdown: Vec<RecordingSummary>,
    /// Records the writer saw.
    pub records_seen: u64,
    /// Errors of recordings that could not be written (each also ended its recording).
    pub errors: Vec<String>,
}

struct Active {
    writer: RecordingWriter,
    dropped_at_start: u64,
}

pub(crate) struct Recorder {
    consumer: rtrb::Consumer<TickRecord>,
    control: Receiver<RecorderMsg>,
    view: Arc<Mutex<RecorderView>>,
    board: Arc<StatusBoard>,
    mcap: bool,
    meta: RecordingMeta,
    active: Option<Active>,
    /// A recording a write error stopped, shown in status until `record stop`.
    failed: Option<RecordingStatus>,
    report: RecorderReport,
}

/// How often an active recording is handed to the OS (a crash loses at most this much).
const FLUSH_EVERY: Duration = Duration::from_secs(1);

impl Recorder {
    pub fn spawn(
        consumer: rtrb::Consumer<TickRecord>,
        control: Receiver<RecorderMsg>,
        view: Arc<Mutex<RecorderView>>,
        board: Arc<StatusBoard>,
        mcap: bool,
        meta: RecordingMeta,
    ) -> std::io::Result<JoinHandle<RecorderReport>> {
        let r = Recorder {
            consumer,
            control,
            view,
            board,
            mcap,
            meta,
            active: None,
            failed: None,
            report: RecorderReport::default(),
        };
        std::thread::Builder::new()
            .name("eha-recorder".into())
            .spawn(move || r.run())
    }

    fn run(mut self) -> RecorderReport {
        let mut last_flush = Instant::now();
        let mut batch: Vec<TickRecord> = Vec::with_capacity(1024);
        loop {
            while let Ok(msg) = self.control.try_recv() {
                self.handle(msg);
            }
            batch.clear();
            while batch.len() < batch.capacity() {
                match self.consumer.pop() {
                    Ok(r) => batch.push(r),
                    Err(_) => break,
                }
            }
            if !batch.is_empty() {
                self.take(&batch);
            }
            if last_flush.elapsed() >= FLUSH_EVERY {
                last_flush = Instant::now();
                if let Some(a) = self.active.as_mut()
                    && let Err(e) = a.writer.flush()
                {
                    self.fail(e);
                }
            }
            if self.consumer.is_abandoned() && self.consumer.is_empty() {
                break;
            }
            if batch.is_empty() {
                // Nothing queued: wait for a request or a little while.
                match self.control.recv_timeout(Duration::from_millis(1)) {
                    Ok(msg) => self.handle(msg),
                    Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
                }
            }
        }
        // The loop has ended: finish what is being recorded.
        if let Some(a) = self.active.take() {
            // An error is logged and in `errors` already.
            if let Ok(s) = self.finish(a) {
                self.report.finished_at_shutdown.push(s);
            }
        }
        self.view.lock().map(|mut v| v.active = None).ok();
        self.report
    }

    fn take(&mut self, batch: &[TickRecord]) {
        self.report.records_seen += batch.len() as u64;
        if let Ok(mut view) = self.view.lock() {
            for r in batch {
                view.window.push(r);
            }
        }
        for r in batch {
            self.record(r);
        }
        self.show();
    }

    /// One record into the active recording; after a write error, one more lost.
    fn record(&mut self, r: &TickRecord) {
        if let Some(a) = self.active.as_mut() {
            if let Err(e) = a.writer.write(r) {
                self.fail(e);
            }
        } else if let Some(f) = self.failed.as_mut() {
            f.lost += 1;
        }
    }

    /// The recording's counts, as status shows them.
    fn show(&self) {
        let Ok(mut view) = self.view.lock() else {
            return;
        };
        if let Some(a) = &self.active {
            let dropped = self.board.read().stats.dropped_records - a.dropped_at_start;
            if let Some(st) = view.active.as_mut() {
                st.records = a.writer.records();
                st.dropped = dropped;
            }
        } else if let Some(f) = &self.failed {
            view.active = Some(f.clone());
        }
    }

    /// A write error: the recording ends now (whole rows kept, sidecar marked incomplete),
    /// the log says so at once, and status shows the error and counts what is lost.
    fn fail(&mut self, e: crate::recording::RecordingError) {
        let Some(a) = self.active.take() else {
            return;
        };
        let error = e.to_string();
        let dropped = self.board.read().stats.dropped_records - a.dropped_at_start;
        let left = a.writer.abort(&error);
        tracing::error!(
            path = %left.csv.display(),
            records = left.records_in_file,
            lost = left.lost,
            error = %error,
            "recording stopped by a write error: {} whole records are in {}, {} lost",
            left.records_in_file,
            left.csv.display(),
            left.lost
        );
        if let Some(s) = &left.sidecar_error {
            tracing::warn!("the sidecar of {} was not updated: {s}", left.csv.display());
        }
        self.report.errors.push(error.clone());
        let status = RecordingStatus {
            path: left.csv,
            records: left.records_in_file,
            dropped,
            error: Some(error),
            lost: left.lost,
        };
        if let Ok(mut v) = self.view.lock() {
            v.active = Some(status.clone());
        }
        self.failed = Some(status);
    }

    /// The refusal that reports a recording a write error stopped.
    fn failure(f: &RecordingStatus) -> Refusal {
        Refusal::Failed(format!(
            "recording {} was stopped by a write error: {}; {} whole records are in the file, \
             {} records were lost",
            f.path.display(),
            f.error.as_deref().unwrap_or("?"),
            f.records,
            f.lost
        ))
    }

    fn handle(&mut self, msg: RecorderMsg) {
        match msg {
            RecorderMsg::Start { path, reply } => {
                let _ = reply.send(self.start(path));
            }
            RecorderMsg::Stop { reply } => {
                let result = match self.active.take() {
                    None => match self.failed.take() {
                        Some(f) => Err(Self::failure(&f)),
                        None => Err(Refusal::WrongState {
                            state: "not recording".into(),
                            reason: "no recording is active: `record start` first".into(),
                        }),
                    },
                    Some(a) => self.finish(a),
                };
                if let Ok(mut v) = self.view.lock() {
                    v.active = None;
                }
                let _ = reply.send(result);
            }
        }
    }

    fn start(&mut self, path: PathBuf) -> Result<PathBuf, Refusal> {
        if let Some(a) = &self.active {
            return Err(Refusal::WrongState {
                state: "recording".into(),
                reason: format!(
                    "already recording to {}: `record stop` first",
                    a.writer.csv_path().display()
                ),
            });
        }
        if let Some(f) = &self.failed {
            return Err(Refusal::WrongState {
                state: "recording failed".into(),
                reason: format!(
                    "{}; `record stop` to acknowledge it first",
                    Self::failure(f)
                ),
            });
        }
        // Stamped now: the wall clock of this recording's start.
        let meta = RecordingMeta::new(
            self.meta.controllers.clone(),
            self.meta.period_s,
            self.meta.config_toml.clone(),
        );
        let writer = RecordingWriter::create(&path, self.mcap, &meta)
            .map_err(|e| Refusal::Failed(e.to_string()))?;
        let dropped_at_start = self.board.read().stats.dropped_records;
        if let Ok(mut v) = self.view.lock() {
            v.active = Some(RecordingStatus {
                path: path.clone(),
                records: 0,
                dropped: 0,
                error: None,
                lost: 0,
            });
        }
        self.active = Some(Active {
            writer,
            dropped_at_start,
        });
        Ok(path)
    }

    /// Drains what the loop has pushed so far into the recording, then flushes and fsyncs it.
    fn finish(&mut self, a: Active) -> Result<RecordingSummary, Refusal> {
        self.active = Some(a);
        while let Ok(r) = self.consumer.pop() {
            self.report.records_seen += 1;
            if let Ok(mut v) = self.view.lock() {
                v.window.push(&r);
            }
            self.record(&r);
        }
        // A last flush that fails is a write error like any other (the rows are counted).
        if let Some(a) = self.active.as_mut()
            && let Err(e) = a.writer.flush()
        {
            self.fail(e);
        }
        let Some(a) = self.active.take() else {
            let f = self.failed.take();
            return Err(
                f.map_or(Refusal::Failed("the recording failed".into()), |f| {
                    Self::failure(&f)
                }),
            );
        };
        let dropped = self.board.read().stats.dropped_records - a.dropped_at_start;
        let files = a.writer.finish().map_err(|e| {
            let e = e.to_string();
            tracing::error!(error = %e, "recording not finished: {e}");
            self.report.errors.push(e.clone());
            Refusal::Failed(e)
        })?;
        Ok(RecordingSummary {
            path: files.csv,
            mcap: files.mcap,
            records: files.records,
            // Lost in the ring, by the loop's own count (ticks missing between the first and
            // the last record are these and, in real time, periods the loop skipped).
            dropped,
            first_tick: files.first_tick.unwrap_or(0),
            last_tick: files.last_tick.unwrap_or(0),
        })
    }
}
