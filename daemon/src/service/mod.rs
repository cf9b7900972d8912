//! The service mode of ehad: the loop running until shutdown under the supervisor, and the
//! API its control plane uses.
//!
//! [`Service::start`] builds everything outside the loop thread (the rig connection, starting
//! the simulator when configured, the controller bank, the EKF), starts the telemetry writer
//! and the loop thread, and returns at once; the loop starts `Inactive` (rig held at zero pump
//! speed) and runs until [`ServiceApi::shutdown`] (or the stop flag). [`Service::api`] is what
//! the control plane calls; [`Service::wait`] ends it all in order: safe state, loop joined,
//! rig shut down, recordings finished (flushed and fsynced).

pub mod api;
mod files;
mod handle;
mod peer_loss;
mod recorder;
mod trip_log;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use eha_config::{Config, GainsFile, SimMode};
use eha_hal::Rig;
use eha_supervisor::{Supervisor, TripEvent};

pub use api::{
    ControllerInfo, RecordingStatus, RecordingSummary, Refusal, Scheduling, ServiceApi, Stats,
    Status, SupervisorState, Trip, TripReason,
};
pub use handle::ServiceHandle;
pub use recorder::{COMPUTE_WINDOW, LATENESS_BOUNDS_US, RecorderReport};

use crate::assemble::{self, AssembleError};
use crate::control_loop::{self, LoopFault, LoopSettings, LoopStats, StatusBoard};
use crate::recording::RecordingMeta;
use crate::rt::{self, RtReport};
use crate::run::RunError;
use crate::sim_process::SimProcess;
use handle::{Exclusive, Info};
use recorder::{Recorder, RecorderView};

/// Pending operator requests the loop's mailbox holds.
const MAILBOX: usize = 8;

/// What to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub config: Config,
    /// The simulator binary to start when `backend.sim.spawn` is set (default: next to ehad).
    pub sim_bin: Option<PathBuf>,
    /// Gains files applied to the configuration at start, in order (as `ehad --gains`);
    /// `reload_gains` re-reads them. (Pass them here rather than applying them to `config`
    /// first, or `reload_gains` does not know them.)
    pub gains: Vec<PathBuf>,
    /// Where the service writes the configuration a spawned simulator reads. Default: a
    /// directory of its own under the system's temporary directory.
    pub work_dir: Option<PathBuf>,
}

impl ServeOptions {
    pub fn new(config: Config, sim_bin: Option<PathBuf>) -> Self {
        ServeOptions {
            config,
            sim_bin,
            gains: Vec::new(),
            work_dir: None,
        }
    }
}

/// Why the service could not start (or ended badly).
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    #[error(transparent)]
    Config(#[from] eha_config::ConfigError),
    #[error(transparent)]
    Rig(#[from] RunError),
    #[error("cannot {what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("the control loop thread died outside its panic guard")]
    LoopThread,
    #[error("the recorder thread panicked")]
    Recorder,
}

/// How a service ended.
#[derive(Debug)]
pub struct ServiceReport {
    pub stats: LoopStats,
    /// The supervisor's last state, and its trips.
    pub lifecycle: SupervisorState,
    pub trips: u64,
    pub trip: Option<Trip>,
    pub last_trip: Option<Trip>,
    /// Why the loop ended early (a panic), if it did.
    pub fault: Option<String>,
    /// Error of the final safe-state write, if it failed.
    pub safe_state_error: Option<String>,
    /// The recording that was active at shutdown, finished.
    pub recordings: Vec<RecordingSummary>,
    pub recorder_errors: Vec<String>,
    pub uptime_s: f64,
    /// The simulator died while the service ran (`ehad serve` then exits non-zero).
    pub peer_lost: bool,
}

impl std::fmt::Display for ServiceReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.stats;
        write!(
            f,
            "{} periods ({} overruns, {} missed, {} records dropped), {} trips, {:.1} s up",
            s.ticks, s.overruns, s.missed_periods, s.dropped_records, self.trips, self.uptime_s
        )?;
        if let Some(t) = self.trip.as_ref().or(self.last_trip.as_ref()) {
            write!(f, "; last trip at period {}: {}", t.tick, t.detail)?;
        }
        for r in &self.recordings {
            write!(
                f,
                "; recording {} finished ({} records, {} dropped)",
                r.path.display(),
                r.records,
                r.dropped
            )?;
        }
        if self.peer_lost {
            write!(f, "; THE SIMULATOR DIED")?;
        }
        for e in &self.recorder_errors {
            write!(f, "; RECORDING ERROR: {e}")?;
        }
        if let Some(e) = &self.fault {
            write!(f, "; FAULT: {e}")?;
        }
        if let Some(e) = &self.safe_state_error {
            write!(f, "; safe state not confirmed: {e}")?;
        }
        Ok(())
    }
}

/// What the loop thread hands back (the rig is shut down on it).
struct LoopEnd {
    stats: LoopStats,
    fault: Option<(LoopFault, String)>,
    safe_state_error: Option<String>,
    supervisor: Supervisor,
}

/// A running service.
pub struct Service {
    handle: Arc<ServiceHandle>,
    heartbeat: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    loop_thread: JoinHandle<LoopEnd>,
    recorder: JoinHandle<RecorderReport>,
    trip_log: JoinHandle<()>,
    trip_log_done: Arc<AtomicBool>,
    sim: Option<SimProcess>,
    /// Set when the service watches its simulator (`Service::start`).
    peer: Option<Arc<peer_loss::PeerLoss>>,
    /// The work directory the service made itself (removed at the end).
    own_work_dir: Option<PathBuf>,
    _dma_guard: Option<rt::DmaLatencyGuard>,
    started: Instant,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("handle", &self.handle)
            .field("sim", &self.sim)
            .finish_non_exhaustive()
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ServeError {
    let what = what.into();
    move |source| ServeError::Io { what, source }
}

/// The scheduling the loop thread got, in the protocol's words.
fn scheduling(lockstep: bool, thread: &RtReport, process: &RtReport) -> Scheduling {
    let policy = if lockstep {
        "SCHED_OTHER (lockstep: real-time scheduling not requested)".to_string()
    } else {
        match &thread.sched_fifo {
            Ok(p) => format!("SCHED_FIFO {p}"),
            Err(e) => format!("SCHED_OTHER (SCHED_FIFO refused: {e})"),
        }
    };
    Scheduling {
        policy,
        cpu: thread
            .affinity
            .as_ref()
            .and_then(|a| a.as_ref().ok().copied()),
        memory_locked: process.mlockall.is_ok(),
    }
}

impl Service {
    /// Connects to the configured rig (starting the simulator when `backend.sim.spawn` says
    /// so) and serves it.
    pub fn start(opts: ServeOptions) -> Result<Service, ServeError> {
        let config = with_gains(&opts)?;
        // Build the loop's parts before touching the rig: a bad setting fails first.
        assemble::parts(&config)?;
        let own = opts.work_dir.is_none();
        let work_dir = match &opts.work_dir {
            Some(d) => d.clone(),
            None => std::env::temp_dir().join(format!(
                "ehad-{}-{}",
                std::process::id(),
                config.backend.sim.instance
            )),
        };
        std::fs::create_dir_all(&work_dir).map_err(io(format!(
            "create the work directory {}",
            work_dir.display()
        )))?;
        let config_path = work_dir.join("config.toml");
        std::fs::write(&config_path, config.to_toml_string())
            .map_err(io(format!("write {}", config_path.display())))?;
        let crate::backend::Connected { rig, sim } =
            crate::backend::connect(&config, &config_path, opts.sim_bin.as_deref())?;
        let crate::backend::Backend::Sim(mut shm) = rig;
        // A dead simulator is noticed within a period by a watcher off the loop thread.
        let peer = peer_loss::PeerLoss::new(
            config.backend.sim.on_peer_loss,
            Duration::from_secs_f64(config.period()),
        );
        let instance = config.backend.sim.instance.clone();
        let on_gone = {
            let peer = peer.clone();
            Box::new(move || peer.on_gone(&instance))
        };
        // The simulator we spawned: its exit is known at once (iceoryx2 is slower to tell).
        let child = sim.as_ref().and_then(SimProcess::pid);
        let dead = Box::new(move || {
            child
                .and_then(crate::sim_process::peek_exit)
                .inspect(|how| tracing::error!("eha-sim (pid {}) {how}", child.unwrap_or(0)))
                .is_some()
        });
        // In real time the watcher runs at SCHED_FIFO just below the loop: a safety check a
        // busy machine could starve would be no check.
        let priority = (config.backend.sim.mode == SimMode::Realtime)
            .then(|| (config.control_loop.priority - 1).max(1));
        let setup = Box::new(move || {
            rt::prepare_thread(priority, None, &mut rt::RtReport::default());
        });
        let hooks = eha_hal::shm::PeerHooks {
            setup,
            dead,
            on_gone,
        };
        shm.watch_peer(Duration::from_secs_f64(config.period()), hooks)
            .map_err(|e| RunError::Rig(format!("watching the simulator: {e}")))?;
        let mut service = Self::start_on(crate::backend::Backend::Sim(shm), config, opts.gains)?;
        peer.attach(service.stop.clone());
        service.peer = Some(peer);
        service.sim = sim;
        service.own_work_dir = own.then_some(work_dir);
        Ok(service)
    }

    /// Serves a rig that is already configured and active (I/O open): for other backends and
    /// for tests with the in-process simulator. `gains` are the files already applied to
    /// `config` (for `reload_gains`).
    pub fn start_on<R: Rig + 'static>(
        rig: R,
        config: Config,
        gains: Vec<PathBuf>,
    ) -> Result<Service, ServeError> {
        let mut parts = assemble::parts(&config)?;
        // The service holds the position until a reference is set.
        parts.reference = None;
        let names: Vec<&'static str> = parts.bank.names().collect();
        let built: Vec<bool> = (0..parts.bank.len())
            .map(|i| parts.bank.is_built(i as u8))
            .collect();
        let mut gains_source: Vec<String> = vec!["config".to_string(); names.len()];
        let mut gains_files = Vec::new();
        for path in &gains {
            let file = GainsFile::load(path)?;
            let kind = file.gains.controller();
            if let Some(i) = names.iter().position(|n| *n == kind.name()) {
                gains_source[i] = path.display().to_string();
            }
            gains_files.retain(|(k, _)| *k != kind);
            gains_files.push((kind, path.clone()));
        }

        let board = Arc::new(StatusBoard::new());
        let heartbeat = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        parts.board = Some(board.clone());
        parts.heartbeat = Some(heartbeat.clone());
        let commands = parts.command_channel(MAILBOX);
        let safety = Arc::new(control_loop::SafetyLane::default());
        parts.safety = Some(safety.clone());
        let switches = parts.switch_channel(MAILBOX);

        let lockstep = config.backend.sim.mode == SimMode::Lockstep;
        let mut process_rt = RtReport::default();
        let dma_guard = if lockstep {
            None
        } else {
            rt::prepare_process(&mut process_rt)
        };

        let (producer, consumer) = crate::telemetry::ring(config.recording.ring_capacity);
        let (rec_tx, rec_rx) = mpsc::channel();
        let view = Arc::new(Mutex::new(RecorderView::default()));
        let meta = RecordingMeta::new(
            names.iter().map(|n| n.to_string()).collect(),
            config.period(),
            config.to_toml_string(),
        );
        let recorder = Recorder::spawn(
            consumer,
            rec_rx,
            view.clone(),
            board.clone(),
            config.recording.mcap,
            meta,
        )
        .map_err(io("start the recorder thread"))?;

        let settings = LoopSettings::for_service(&config);
        let limits = settings.supervisor;
        let period = Duration::from_nanos(settings.period_ns);
        let sched: Arc<OnceLock<Scheduling>> = Arc::new(OnceLock::new());
        let on_ready = {
            let sched = sched.clone();
            move |thread: &RtReport| {
                let _ = sched.set(scheduling(lockstep, thread, &process_rt));
            }
        };
        let loop_thread = std::thread::Builder::new()
            .name("eha-loop".into())
            .spawn({
                let stop = stop.clone();
                move || run_loop(rig, parts, settings, producer, stop, on_ready)
            })
            .map_err(io("start the loop thread"))?;

        let trip_history = trip_log::History::default();
        let trip_log_done = Arc::new(AtomicBool::new(false));
        let trip_log = trip_log::spawn(
            board.clone(),
            limits,
            names.clone(),
            trip_history.clone(),
            trip_log_done.clone(),
        )
        .map_err(io("start the trip log thread"))?;
        let handle = Arc::new(ServiceHandle {
            board,
            heartbeat: heartbeat.clone(),
            stop: stop.clone(),
            exclusive: Mutex::new(Exclusive {
                commands,
                switches,
                next_id: 1,
                config: config.clone(),
                gains_files,
            }),
            info: Mutex::new(Info {
                reference_label: (0, String::new()),
                gains_source,
                built,
            }),
            recorder: Mutex::new(rec_tx),
            recorder_view: view,
            limits,
            controller_names: names,
            scheduling: sched,
            recording_dir: PathBuf::from(&config.recording.dir),
            trip_history,
            reply_timeout: reply_timeout(&config, period),
            safety,
            gains_policy: file_policy(&config, "gains", "gains_dirs"),
            reference_policy: file_policy(&config, "reference.path", "reference_dirs"),
            startup_gains: gains.clone(),
        });
        tracing::info!(
            "service: loop started ({}, {} us periods), rig inactive until `arm`",
            config.backend.sim.mode.name(),
            period.as_micros()
        );
        Ok(Service {
            handle,
            heartbeat,
            stop,
            loop_thread,
            recorder,
            trip_log,
            trip_log_done,
            sim: None,
            peer: None,
            own_work_dir: None,
            _dma_guard: dma_guard,
            started: Instant::now(),
        })
    }

    /// The API for the control plane (and tests).
    pub fn api(&self) -> Arc<dyn ServiceApi> {
        self.handle.clone()
    }

    /// The same, as its concrete type.
    pub fn handle(&self) -> Arc<ServiceHandle> {
        self.handle.clone()
    }

    /// Incremented by the loop at the end of every period.
    pub fn heartbeat(&self) -> Arc<AtomicU64> {
        self.heartbeat.clone()
    }

    /// Setting it asks the loop to stop (as `shutdown` does): for signal handlers.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Waits until the loop has ended (after `shutdown`, or by itself after a panic), then
    /// shuts the rig and the simulator down and finishes the recordings.
    pub fn wait(self) -> Result<ServiceReport, ServeError> {
        let end = self.loop_thread.join().map_err(|_| ServeError::LoopThread);
        // Whatever the loop did, no more requests reach it.
        self.stop.store(true, Ordering::Release);
        let end = end?;
        // The loop's last word is on the board: the trip log reads it once more and ends.
        self.trip_log_done.store(true, Ordering::Release);
        let _ = self.trip_log.join();
        let mut sim = self.sim;
        if let Some(sim) = sim.as_mut()
            && let Some(status) = sim.finish(Duration::from_secs(3))
        {
            tracing::info!("eha-sim exited: {status}");
        }
        if let Some(dir) = &self.own_work_dir {
            let _ = std::fs::remove_dir_all(dir);
        }
        let rec = self.recorder.join().map_err(|_| ServeError::Recorder)?;
        let names = &self.handle.controller_names;
        let limits = &self.handle.limits;
        let to_trip = |t: Option<TripEvent>| t.map(|t| Trip::from_event(&t, limits, names));
        let report = ServiceReport {
            stats: end.stats,
            lifecycle: end.supervisor.state(),
            trips: end.supervisor.trips(),
            trip: to_trip(end.supervisor.trip()),
            last_trip: to_trip(end.supervisor.last_trip()),
            fault: end.fault.map(|(_, text)| text),
            safe_state_error: end.safe_state_error,
            recordings: rec.finished_at_shutdown,
            recorder_errors: rec.errors,
            uptime_s: self.started.elapsed().as_secs_f64(),
            peer_lost: self.peer.as_ref().is_some_and(|p| p.lost()),
        };
        tracing::info!("service stopped: {report}");
        Ok(report)
    }
}

/// How long a request waits for the loop's answer: a few periods in real time (at least
/// 100 ms, for a loaded machine); in lockstep a period lasts as long as the simulator takes,
/// up to the sample timeout when it has gone, so twice that.
fn reply_timeout(config: &Config, period: Duration) -> Duration {
    let floor = match config.backend.sim.mode {
        SimMode::Realtime => Duration::from_millis(100),
        SimMode::Lockstep => Duration::from_millis(2 * config.backend.sim.sample_timeout_ms + 100)
            .max(Duration::from_millis(500)),
    };
    (period * 50).max(floor)
}

/// How request files of one kind are read (see [`files`]).
fn file_policy(config: &Config, field: &'static str, key: &'static str) -> files::FilePolicy {
    let c = &config.control;
    let dirs = if key == "gains_dirs" {
        &c.gains_dirs
    } else {
        &c.reference_dirs
    };
    files::FilePolicy::new(
        field,
        key,
        dirs,
        c.max_file_bytes,
        Duration::from_millis(c.file_timeout_ms),
    )
}

/// The configuration with the gains files applied in order.
fn with_gains(opts: &ServeOptions) -> Result<Config, ServeError> {
    let mut config = opts.config.clone();
    for path in &opts.gains {
        let file = GainsFile::load(path)?;
        config.apply_gains(&file, &path.display().to_string())?;
    }
    Ok(config)
}

/// The loop thread: the loop until stopped, then (still here, so that nothing else touches
/// the rig) the rig's orderly shutdown.
fn run_loop<R: Rig>(
    rig: R,
    parts: control_loop::LoopParts,
    settings: LoopSettings,
    producer: rtrb::Producer<crate::telemetry::TickRecord>,
    stop: Arc<AtomicBool>,
    on_ready: impl FnOnce(&RtReport),
) -> LoopEnd {
    let out = control_loop::run_with(rig, parts, settings, producer, &stop, on_ready);
    let mut rig = out.rig;
    if let Err(e) = rig.deactivate() {
        tracing::warn!("deactivate: {e}");
    }
    if let Err(e) = rig.shutdown() {
        tracing::warn!("shutdown: {e}");
    }
    if let Some((_, text)) = &out.fault {
        tracing::error!("the control loop ended: {text}");
    }
    LoopEnd {
        stats: out.stats,
        fault: out.fault,
        safe_state_error: out.safe_state_error,
        supervisor: out.supervisor,
    }
}
