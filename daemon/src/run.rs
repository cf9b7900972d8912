//! One run of the main job: configuration -> simulator -> HAL -> loop -> recording -> report.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use eha_config::{Config, SimMode};
use eha_hal::Lifecycle;

use crate::assemble::{self, AssembleError};
use crate::control_loop::schedule::{self, ScheduleError, SwitchAt};
use crate::control_loop::{self, LoopSettings};
use crate::plot;
use crate::report::{self, RunSummary};
use crate::rt::{self, RtReport};
use crate::service::Trip;
use crate::sim_process::SimProcessError;
use crate::telemetry::{self, TelemetryError};

/// Records held in the ring: 16 s at 1 kHz, far more than the writer ever lags.
const RING_CAPACITY: usize = 1 << 14;

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The daemon configuration: rig, controllers, reference, backend.
    pub config: Config,
    /// Where the run's files go (created if missing).
    pub out_dir: PathBuf,
    /// The simulator binary to start when `backend.sim.spawn` is set.
    pub sim_bin: Option<PathBuf>,
    /// Controller switches at fixed times (`ehad --switch T:NAME`), in any order.
    pub switches: Vec<SwitchAt>,
}

impl RunOptions {
    /// A run of `config` into `out_dir`: default simulator binary, no switches.
    pub fn new(config: Config, out_dir: impl Into<PathBuf>) -> Self {
        RunOptions {
            config,
            out_dir: out_dir.into(),
            sim_bin: None,
            switches: Vec::new(),
        }
    }
}

/// Why a run could not be started or finished.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The controllers, estimator or reference could not be built from the configuration.
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    /// A `--switch` is not usable.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// The output directory could not be created.
    #[error("cannot create the run directory {path}: {source}")]
    OutDir {
        /// The directory.
        path: String,
        /// The error of creating it.
        #[source]
        source: std::io::Error,
    },
    /// The simulator process could not be started.
    #[error(transparent)]
    Sim(#[from] SimProcessError),
    /// The rig could not be connected, configured or activated (the reason is given).
    #[error("rig: {0}")]
    Rig(String),
    /// The configured backend is not available in this build (the reason is given).
    #[error("{0}")]
    Backend(String),
    /// The telemetry writer failed.
    #[error(transparent)]
    Telemetry(#[from] TelemetryError),
    /// The loop thread could not be spawned.
    #[error("cannot start the loop thread: {0}")]
    LoopThread(#[source] std::io::Error),
    /// An output file of the run (summary, report) could not be written.
    #[error("cannot write {path}: {source}")]
    Output {
        /// The file.
        path: String,
        /// The error of writing it.
        #[source]
        source: std::io::Error,
    },
    /// The figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
}

fn write_file(path: &Path, text: &str) -> Result<(), RunError> {
    std::fs::write(path, text).map_err(|source| RunError::Output {
        path: path.display().to_string(),
        source,
    })
}

/// Runs the job; the summary is returned even when the loop stopped on a fault (see
/// `RunSummary::fault`), so that the recording and the report are never lost.
pub fn run(opts: &RunOptions, stop: Arc<AtomicBool>) -> Result<RunSummary, RunError> {
    let config = &opts.config;
    let periods = (config.run.duration * config.control_loop.rate_hz).round() as u64;
    let mut parts = assemble::parts(config)?;
    parts.schedule = schedule::resolve(&opts.switches, &parts.bank, config.period(), periods)?;
    let controller_name = parts.bank.active_name().to_string();
    let controller_names: Vec<String> = parts.bank.names().map(str::to_string).collect();
    let initial_id = parts.bank.active();

    std::fs::create_dir_all(&opts.out_dir).map_err(|source| RunError::OutDir {
        path: opts.out_dir.display().to_string(),
        source,
    })?;
    // The exact configuration of the run, also what eha-sim reads.
    let config_path = opts.out_dir.join("config.toml");
    write_file(&config_path, &config.to_toml_string())?;

    let sim_cfg = &config.backend.sim;
    let lockstep = sim_cfg.mode == SimMode::Lockstep;
    let crate::backend::Connected { rig, mut sim } =
        crate::backend::connect(config, &config_path, opts.sim_bin.as_deref())?;

    let mut rt_report = RtReport::default();
    let _dma_guard = if lockstep {
        None
    } else {
        rt::prepare_process(&mut rt_report)
    };

    let csv_path = opts.out_dir.join("run.csv");
    let (producer, consumer) = telemetry::ring(RING_CAPACITY);
    let writer_done = Arc::new(AtomicBool::new(false));
    let writer = telemetry::spawn_writer(consumer, &csv_path, writer_done.clone())?;

    let period_ns = (1e9 / config.control_loop.rate_hz).round() as u64;
    let settings = LoopSettings::for_run(config, periods);
    tracing::info!(
        "loop: {} periods of {} us, {}",
        settings.periods,
        period_ns / 1000,
        sim_cfg.mode.name()
    );
    let started = Instant::now();
    let outcome = control_loop::run(rig, parts, settings, producer, stop.clone())
        .map_err(RunError::LoopThread)?;
    let wall = started.elapsed().as_secs_f64();
    writer_done.store(true, Ordering::Release);

    // Shut the rig down before anything that could fail on the reporting side.
    let mut rig = outcome.rig;
    if let Err(e) = rig.deactivate() {
        tracing::warn!("deactivate: {e}");
    }
    if let Err(e) = rig.shutdown() {
        tracing::warn!("shutdown: {e}");
    }
    drop(rig);
    if let Some(sim) = sim.as_mut()
        && let Some(status) = sim.finish(Duration::from_secs(3))
    {
        tracing::info!("eha-sim exited: {status}");
    }
    if let Some(e) = &outcome.safe_state_error {
        tracing::error!("could not command the safe state at the end of the run: {e}");
    }

    let written = writer
        .join()
        .map_err(|_| TelemetryError::WriterPanicked)??;
    let records = &written.series.records;
    let mut rt_text = if lockstep {
        "not requested (lockstep)".to_string()
    } else {
        String::new()
    };
    if !lockstep {
        let thread = outcome.rt;
        rt_report.sched_fifo = thread.sched_fifo;
        rt_report.affinity = thread.affinity;
        rt_report.timer_slack_ns = thread.timer_slack_ns;
        rt_text = rt_report.to_string();
    }
    let names: Vec<&str> = controller_names.iter().map(String::as_str).collect();
    let trip = outcome
        .supervisor
        .trip()
        .map(|t| Trip::from_event(&t, outcome.supervisor.limits(), &names));
    let sim_seconds = records.len() as f64 * config.period();
    let plot_path = opts.out_dir.join("run.svg");
    let summary = RunSummary {
        controller: controller_name,
        switches: report::switches(records, &controller_names, initial_id),
        controllers: controller_names,
        reference: assemble::reference_label(config),
        mode: sim_cfg.mode.name().to_string(),
        period_s: config.period(),
        duration_s: sim_seconds,
        tracking: report::tracking(records, config.sensor.resolution),
        timing: report::timing(records, outcome.stats),
        estimator: outcome.innovation.into(),
        realtime: rt_text,
        wall_time_s: wall,
        speed_vs_realtime: if wall > 0.0 { sim_seconds / wall } else { 0.0 },
        csv: written.csv_path.display().to_string(),
        plot: plot_path.display().to_string(),
        trip: trip.clone(),
        fault: match outcome.fault {
            Some((crate::control_loop::LoopFault::Tripped { .. }, _)) => trip.map(|t| {
                format!(
                    "supervisor trip at period {} ({}): {}",
                    t.tick,
                    t.reason.name(),
                    t.detail
                )
            }),
            other => other.map(|(_, text)| text),
        },
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| RunError::Output {
        path: "summary.json".into(),
        source: std::io::Error::other(e),
    })?;
    write_file(&opts.out_dir.join("summary.json"), &json)?;
    let title = format!(
        "{} on {} ({})",
        summary.controller, summary.reference, summary.mode
    );
    plot::draw(&plot_path, records, &title)?;
    if stop.load(Ordering::Relaxed) {
        tracing::warn!("stopped by signal after {} periods", records.len());
    }
    Ok(summary)
}
