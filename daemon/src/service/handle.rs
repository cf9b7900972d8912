//! [`ServiceHandle`]: the [`ServiceApi`] of a running service. Requests go to the loop through
//! its mailboxes and are answered on its status board; `status` and `stats` only read the
//! board. One request at a time (a mutex outside the loop serialises them); each waits for
//! the loop's answer for at most [`ServiceHandle::reply_timeout`], the loop never waits.
//! E-stop and disarm take neither that mutex nor the mailbox: they go through the loop's
//! safety lane. Files are read (see [`super::files`]) before the mutex is taken.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use eha_config::{Config, ControllerKind, GainsFile, ReferenceConfig};
use eha_supervisor::{Limits, Refused};

use super::api::{
    ControllerInfo, PROTOCOL_VERSION, RecordingSummary, Refusal, Scheduling, ServiceApi, Stats,
    Status, SupervisorState, Trip,
};
use super::files::{self, FilePolicy};
use super::recorder::{LATENESS_BOUNDS_US, RecorderMsg, RecorderView};
use crate::assemble;
use crate::control_loop::{
    AckResult, Command, CommandHandle, LoopStatus, Request, SafetyLane, SendError, StatusBoard,
    SwitchError, SwitchHandle,
};

/// What only one request at a time touches (held while it waits for the loop's answer).
pub(crate) struct Exclusive {
    pub commands: CommandHandle,
    pub switches: SwitchHandle,
    pub next_id: u64,
    /// The configuration controllers and references are built from (with the gains applied).
    pub config: Config,
    /// The gains files to re-read on `reload_gains`, by controller.
    pub gains_files: Vec<(ControllerKind, PathBuf)>,
}

/// What `status` and `controllers` show besides the board (held only for a copy).
#[derive(Debug, Clone)]
pub(crate) struct Info {
    /// Label of the reference with this id.
    pub reference_label: (u64, String),
    /// Where each bank slot's gains came from: "config" or a gains file.
    pub gains_source: Vec<String>,
    /// Whether each bank slot holds a controller.
    pub built: Vec<bool>,
}

/// The API of a running service; `Clone` through `Arc`, `Send + Sync`.
pub struct ServiceHandle {
    pub(crate) board: Arc<StatusBoard>,
    pub(crate) heartbeat: Arc<AtomicU64>,
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) exclusive: Mutex<Exclusive>,
    pub(crate) info: Mutex<Info>,
    pub(crate) recorder: Mutex<mpsc::Sender<RecorderMsg>>,
    pub(crate) recorder_view: Arc<Mutex<RecorderView>>,
    pub(crate) limits: Limits,
    pub(crate) controller_names: Vec<&'static str>,
    pub(crate) scheduling: Arc<OnceLock<Scheduling>>,
    pub(crate) recording_dir: PathBuf,
    /// The last trips, kept by the trip log thread.
    pub(crate) trip_history: super::trip_log::History,
    pub(crate) reply_timeout: Duration,
    /// E-stop and disarm, past the mailbox and the mutex.
    pub(crate) safety: Arc<SafetyLane>,
    pub(crate) gains_policy: FilePolicy,
    pub(crate) reference_policy: FilePolicy,
    /// The gains files the daemon was started with (its administrator's choice: read from
    /// wherever they are).
    pub(crate) startup_gains: Vec<PathBuf>,
}

impl std::fmt::Debug for ServiceHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServiceHandle")
            .field("tick", &self.board.read().tick)
            .field("controllers", &self.controller_names)
            .finish_non_exhaustive()
    }
}

/// The loop has published its last word (before its first period the board is blank:
/// `Unconfigured`, not running).
fn loop_ended(s: &LoopStatus) -> bool {
    !s.running && s.lifecycle != SupervisorState::Unconfigured
}

fn lifecycle_name(l: SupervisorState) -> &'static str {
    match l {
        SupervisorState::Unconfigured => "unconfigured",
        SupervisorState::Inactive => "inactive",
        SupervisorState::Armed => "armed",
        SupervisorState::Fault => "fault",
    }
}

/// Unix time as `YYYY-MM-DDTHH-MM-SS` (UTC), for default recording names.
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}-{:02}-{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

impl ServiceHandle {
    /// How long a request waits for the loop's answer.
    pub fn reply_timeout(&self) -> Duration {
        self.reply_timeout
    }

    /// The loop's latest snapshot, as published at the end of its last period.
    pub fn loop_status(&self) -> LoopStatus {
        self.board.read()
    }

    fn lock(&self) -> MutexGuard<'_, Exclusive> {
        // A panic while holding it leaves nothing half-done that matters: carry on.
        self.exclusive.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn info(&self) -> MutexGuard<'_, Info> {
        self.info.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn state_name(&self) -> String {
        lifecycle_name(self.board.read().lifecycle).to_string()
    }

    fn refusal(&self, r: Refused) -> Refusal {
        let status = self.board.read();
        let state = lifecycle_name(status.lifecycle).to_string();
        let reason = match r {
            Refused::InFault(reason) => format!(
                "the rig is in fault after a trip ({}): `reset` first",
                reason.name()
            ),
            Refused::EStopLatched => "the e-stop is latched: `reset` first".to_string(),
            Refused::ConditionActive(reason) => format!(
                "the trip condition persists ({}): clear its cause first",
                reason.name()
            ),
            Refused::NotArmed => "this moves the rig: `arm` first".to_string(),
            Refused::NotConfigured => "the rig's I/O is not open".to_string(),
            Refused::Busy => {
                return Refusal::Failed("the loop is busy: try again".to_string());
            }
        };
        Refusal::WrongState { state, reason }
    }

    /// Waits, boundedly, until the board satisfies `done`; `LoopGone` if the loop ended.
    fn wait_board(&self, done: impl Fn(&LoopStatus) -> bool) -> Result<LoopStatus, Refusal> {
        let deadline = Instant::now() + self.reply_timeout;
        loop {
            let s = self.board.read();
            if done(&s) {
                return Ok(s);
            }
            if loop_ended(&s) {
                return Err(Refusal::LoopGone);
            }
            if Instant::now() >= deadline {
                return Err(Refusal::Failed(format!(
                    "the loop did not answer within {} ms (it is at period {}); the request \
                     is queued and is carried out at its next period",
                    self.reply_timeout.as_millis(),
                    s.tick
                )));
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Sends a request and waits for the loop's answer.
    fn request(&self, request: Request) -> Result<AckResult, Refusal> {
        let mut ex = self.lock();
        self.request_locked(&mut ex, request)
    }

    fn request_locked(&self, ex: &mut Exclusive, request: Request) -> Result<AckResult, Refusal> {
        self.check_running()?;
        let id = ex.next_id;
        ex.next_id += 1;
        ex.commands
            .send(Command { id, request })
            .map_err(|e| match e {
                SendError::LoopGone => Refusal::LoopGone,
                full @ SendError::Full(_) => Refusal::Failed(full.to_string()),
            })?;
        let s = self.wait_board(|s| s.ack.id >= id)?;
        Ok(s.ack.result)
    }

    fn check_running(&self) -> Result<(), Refusal> {
        let s = self.board.read();
        if self.stop.load(Ordering::Relaxed) || loop_ended(&s) {
            return Err(Refusal::LoopGone);
        }
        Ok(())
    }

    fn answer(&self, r: AckResult) -> Result<(), Refusal> {
        match r {
            AckResult::Done | AckResult::Unchanged => Ok(()),
            AckResult::Refused(r) => Err(self.refusal(r)),
        }
    }

    fn switch_error(e: SwitchError) -> Refusal {
        match e {
            SwitchError::Unknown { name, known } => Refusal::BadRequest {
                field: "controller".into(),
                value: name,
                expected: format!("one of {known}"),
            },
            SwitchError::NotBuilt { name, why, built } => Refusal::BadRequest {
                field: "controller".into(),
                value: format!("{name} ({why})"),
                expected: format!("one of {built}, or a gains file for it"),
            },
            e @ SwitchError::Full { .. } => Refusal::Failed(e.to_string()),
            SwitchError::LoopGone => Refusal::LoopGone,
        }
    }

    /// Reads and parses the gains file `path` (beneath `[control] gains_dirs` unless it is
    /// one the daemon was started with). Holds no lock.
    fn load_gains(&self, path: &Path) -> Result<GainsFile, Refusal> {
        let contained = !self.startup_gains.iter().any(|p| p == path);
        let bytes = self.gains_policy.read(path, contained)?;
        let text = files::text(&self.gains_policy, path, bytes)?;
        let shown = path.display().to_string();
        GainsFile::from_toml_str(&text, &shown).map_err(|e| Refusal::BadRequest {
            field: "gains".into(),
            value: format!("{shown:?}"),
            expected: gains_problem(&e),
        })
    }

    /// Builds controller `kind` with the gains of `file` (read from `path`) applied to
    /// `config`; returns it and `config` with those gains (the active kind unchanged).
    fn build_from_gains(
        config: &Config,
        kind: ControllerKind,
        path: &Path,
        file: &GainsFile,
    ) -> Result<(Box<dyn eha_control::controller::Controller>, Config), Refusal> {
        let shown = path.display().to_string();
        let bad = |expected: String| Refusal::BadRequest {
            field: "gains".into(),
            value: shown.clone(),
            expected,
        };
        let file_kind = file.gains.controller();
        if kind != file_kind {
            return Err(bad(format!(
                "gains for `{}` (this file holds gains for `{}`)",
                kind.name(),
                file_kind.name()
            )));
        }
        let mut with = config.clone();
        with.apply_gains(file, &shown)
            .map_err(|e| bad(format!("gains designed for this plant ({e})")))?;
        with.controller.kind = config.controller.kind;
        let controller = assemble::controller(&with, kind)
            .map_err(|e| bad(format!("gains the controller accepts ({e})")))?;
        Ok((controller, with))
    }

    /// A CSV reference from a file beneath `[control] reference_dirs`.
    fn csv_reference(&self, path: &Path) -> Result<eha_control::reference::Reference, Refusal> {
        let policy = &self.reference_policy;
        let bytes = policy.read(path, true)?;
        let text = files::text(policy, path, bytes)?;
        eha_control::reference::TableRef::from_csv_str(&text)
            .map(eha_control::reference::Reference::Table)
            .map_err(|e| Refusal::BadRequest {
                field: "reference.path".into(),
                value: format!("{:?}", path.display().to_string()),
                expected: format!("a reference CSV ({})", csv_problem(&e)),
            })
    }

    fn controller_id(&self, name: &str) -> Option<u8> {
        self.controller_names
            .iter()
            .position(|n| *n == name)
            .map(|i| i as u8)
    }

    /// The file name of a new recording in the recording directory.
    fn default_recording_path(&self) -> PathBuf {
        let stamp = utc_stamp();
        let mut path = self.recording_dir.join(format!("ehad-{stamp}.csv"));
        let mut n = 1;
        while path.symlink_metadata().is_ok() {
            path = self.recording_dir.join(format!("ehad-{stamp}-{n}.csv"));
            n += 1;
        }
        path
    }
}

impl ServiceApi for ServiceHandle {
    fn status(&self) -> Status {
        let s = self.board.read();
        let names = &self.controller_names;
        let controller = names
            .get(usize::from(s.controller))
            .copied()
            .unwrap_or("?")
            .to_string();
        let reference_kind = if s.reference_id == 0 {
            format!("held at {:.6} m", s.reference)
        } else {
            let info = self.info();
            if info.reference_label.0 == s.reference_id {
                info.reference_label.1.clone()
            } else {
                format!("reference #{}", s.reference_id)
            }
        };
        let recording = self
            .recorder_view
            .lock()
            .ok()
            .and_then(|v| v.active.clone());
        Status {
            protocol: PROTOCOL_VERSION,
            lifecycle: s.lifecycle,
            estop_latched: s.estop_latched,
            trip: s.trip.map(|t| Trip::from_event(&t, &self.limits, names)),
            last_trip: s
                .last_trip
                .map(|t| Trip::from_event(&t, &self.limits, names)),
            tick: s.tick,
            t: s.t,
            heartbeat: self.heartbeat.load(Ordering::Acquire),
            position: s.position,
            reference: s.reference,
            command_volts: s.command,
            controller,
            reference_kind,
            scheduling: self.scheduling.get().cloned().unwrap_or(Scheduling {
                policy: "not started".into(),
                cpu: None,
                memory_locked: false,
            }),
            recording,
            recent_trips: self
                .trip_history
                .lock()
                .map(|h| h.iter().cloned().collect())
                .unwrap_or_default(),
        }
    }

    fn stats(&self) -> Stats {
        let s = self.board.read();
        let (lateness_counts, lateness_max_us, compute_ns) = match self.recorder_view.lock() {
            Ok(v) => (
                v.window.lateness_counts.to_vec(),
                v.window.lateness_max_us,
                v.window.compute_percentiles(),
            ),
            Err(_) => (vec![0; LATENESS_BOUNDS_US.len() + 1], 0.0, [0.0; 3]),
        };
        Stats {
            ticks: s.stats.ticks,
            overruns: s.stats.overruns,
            missed_periods: s.stats.missed_periods,
            max_overrun_ns: s.stats.max_overrun_ns,
            stale_samples: s.stats.stale_samples,
            dropped_records: s.stats.dropped_records,
            lateness_bounds_us: LATENESS_BOUNDS_US.to_vec(),
            lateness_counts,
            lateness_max_us,
            compute_ns,
            trips: s.trips,
            switches: s.stats.switches,
        }
    }

    fn arm(&self) -> Result<(), Refusal> {
        let r = self.request(Request::Arm)?;
        self.answer(r)
    }

    fn disarm(&self) -> Result<(), Refusal> {
        self.check_running()?;
        let n = self.safety.request_disarm();
        self.wait_board(|s| s.safety.disarm >= n).map(|_| ())
    }

    fn estop(&self) -> Result<(), Refusal> {
        let n = self.estop_begin()?;
        self.estop_confirm(n)
    }

    fn estop_begin(&self) -> Result<u64, Refusal> {
        self.check_running()?;
        Ok(self.safety.request_estop())
    }

    fn estop_confirm(&self, ticket: u64) -> Result<(), Refusal> {
        self.wait_board(|s| s.safety.estop >= ticket).map(|_| ())
    }

    fn tick(&self) -> u64 {
        self.board.read().tick
    }

    fn reset(&self) -> Result<(), Refusal> {
        let r = self.request(Request::Reset)?;
        self.answer(r)
    }

    fn controllers(&self) -> Vec<ControllerInfo> {
        let active = self.board.read().controller;
        let info = self.info().clone();
        self.controller_names
            .iter()
            .enumerate()
            .map(|(i, name)| ControllerInfo {
                name: name.to_string(),
                ready: info.built.get(i).copied().unwrap_or(false),
                active: i == usize::from(active),
                gains: info.gains_source.get(i).cloned().unwrap_or_default(),
            })
            .collect()
    }

    fn set_controller(&self, name: &str, gains: Option<&Path>) -> Result<(), Refusal> {
        self.check_running()?;
        // The file first, with no lock held: a slow one delays only this request.
        let file = gains.map(|p| self.load_gains(p)).transpose()?;
        let mut ex = self.lock();
        let Some(id) = self.controller_id(name) else {
            return Err(Refusal::BadRequest {
                field: "controller".into(),
                value: name.to_string(),
                expected: format!("one of {}", self.controller_names.join(", ")),
            });
        };
        let before = self.board.read().stats;
        match gains.zip(file) {
            None => {
                if self.board.read().controller == id {
                    return Ok(());
                }
                ex.switches.switch_to(name).map_err(Self::switch_error)?;
            }
            Some((path, file)) => {
                let kind = ControllerKind::from_name(name).map_err(|_| Refusal::BadRequest {
                    field: "controller".into(),
                    value: name.to_string(),
                    expected: format!("one of {}", self.controller_names.join(", ")),
                })?;
                let (controller, config) = Self::build_from_gains(&ex.config, kind, path, &file)?;
                ex.switches
                    .install(controller)
                    .map_err(Self::switch_error)?;
                ex.config = config;
                ex.gains_files.retain(|(k, _)| *k != kind);
                ex.gains_files.push((kind, path.to_path_buf()));
                let mut info = self.info();
                let i = usize::from(id);
                if let Some(src) = info.gains_source.get_mut(i) {
                    *src = path.display().to_string();
                }
                if let Some(b) = info.built.get_mut(i) {
                    *b = true;
                }
            }
        }
        self.wait_board(|s| s.controller == id && s.stats.switches > before.switches)
            .map(|_| ())
    }

    fn set_reference(&self, reference: ReferenceConfig) -> Result<(), Refusal> {
        let mut checked = self.lock().config.clone();
        checked.reference = reference.clone();
        if let Err(e) = checked.check("request") {
            return Err(match e {
                eha_config::ConfigError::Invalid {
                    field,
                    value,
                    expected,
                    ..
                } => Refusal::BadRequest {
                    field,
                    value,
                    expected,
                },
                other => Refusal::BadRequest {
                    field: "reference".into(),
                    value: format!("{reference:?}"),
                    expected: other.to_string(),
                },
            });
        }
        // Built with no lock held: a CSV is read from disk.
        let built = match &reference {
            ReferenceConfig::Csv { path } => self.csv_reference(Path::new(path))?,
            other => assemble::reference_from(other).map_err(|e| Refusal::BadRequest {
                field: "reference".into(),
                value: assemble::label_of(other),
                expected: e.to_string(),
            })?,
        };
        let mut ex = self.lock();
        let id = ex.next_id;
        let result = self.request_locked(&mut ex, Request::SetReference(built))?;
        if result == AckResult::Done {
            self.info().reference_label = (id, assemble::label_of(&reference));
        }
        self.answer(result)
    }

    fn stop_reference(&self) -> Result<(), Refusal> {
        let r = self.request(Request::StopReference)?;
        self.answer(r)
    }

    fn reload_gains(&self) -> Result<(), Refusal> {
        self.check_running()?;
        let files = self.lock().gains_files.clone();
        // Read all first, with no lock held.
        let mut loaded = Vec::with_capacity(files.len());
        for (kind, path) in &files {
            loaded.push((*kind, path.clone(), self.load_gains(path)?));
        }
        let mut ex = self.lock();
        if ex.gains_files.is_empty() {
            return Err(Refusal::WrongState {
                state: self.state_name(),
                reason: "every controller's gains come from the configuration, not from a \
                         gains file: nothing to reload"
                    .into(),
            });
        }
        // Build all first: a bad file changes nothing.
        let mut built = Vec::with_capacity(loaded.len());
        let mut config = ex.config.clone();
        for (kind, path, file) in &loaded {
            let (controller, with) = Self::build_from_gains(&config, *kind, path, file)?;
            built.push(controller);
            config = with;
        }
        let before = self.board.read().stats;
        let sent = built.len() as u64;
        for c in built {
            ex.switches.replace(c).map_err(Self::switch_error)?;
        }
        ex.config = config;
        self.wait_board(|s| {
            s.stats.switches + s.stats.ignored_switches
                >= before.switches + before.ignored_switches + sent
        })
        .map(|_| ())
    }

    fn record_start(&self, name: Option<&str>) -> Result<PathBuf, Refusal> {
        self.check_running()?;
        // A name, never a path: recordings go only into the recording directory.
        let file = name
            .map(|n| {
                crate::recording::name::csv_file_name(n).map_err(|rule| Refusal::BadRequest {
                    field: "name".into(),
                    value: format!("{n:?}"),
                    expected: rule.into(),
                })
            })
            .transpose()?;
        std::fs::create_dir_all(&self.recording_dir).map_err(|e| {
            Refusal::Failed(format!(
                "cannot create the recording directory {}: {e}",
                self.recording_dir.display()
            ))
        })?;
        let path = match file {
            Some(f) => self.recording_dir.join(f),
            None => self.default_recording_path(),
        };
        // symlink_metadata: a symlink (even a dangling one) under the name counts as taken.
        if path.symlink_metadata().is_ok() {
            return Err(Refusal::BadRequest {
                field: "name".into(),
                value: format!("{:?}", name.unwrap_or_default()),
                expected: format!(
                    "a name not used yet ({} exists; recordings never overwrite)",
                    path.display()
                ),
            });
        }
        let (tx, rx) = mpsc::channel();
        self.recorder
            .lock()
            .map_err(|_| Refusal::Failed("the recorder is gone".into()))?
            .send(RecorderMsg::Start { path, reply: tx })
            .map_err(|_| Refusal::LoopGone)?;
        rx.recv_timeout(RECORDER_REPLY)
            .map_err(|_| Refusal::Failed("the recorder did not answer".into()))?
    }

    fn record_stop(&self) -> Result<RecordingSummary, Refusal> {
        let (tx, rx) = mpsc::channel();
        self.recorder
            .lock()
            .map_err(|_| Refusal::Failed("the recorder is gone".into()))?
            .send(RecorderMsg::Stop { reply: tx })
            .map_err(|_| Refusal::LoopGone)?;
        rx.recv_timeout(RECORDER_REPLY)
            .map_err(|_| Refusal::Failed("the recorder did not answer".into()))?
    }

    fn shutdown(&self) {
        self.stop.store(true, Ordering::Release);
    }
}

/// How long a recording request waits for the writer (creating or fsyncing files).
const RECORDER_REPLY: Duration = Duration::from_secs(10);

/// What is wrong with a gains file, without quoting it (a TOML error shows the offending
/// line; serde's names the unknown key): where, and that it is not a gains file.
fn gains_problem(e: &eha_config::ConfigError) -> String {
    match e {
        eha_config::ConfigError::Parse { message, .. } => {
            let at = message
                .lines()
                .next()
                .and_then(|l| l.strip_prefix("TOML parse error "))
                .map(|l| format!(" ({l})"))
                .unwrap_or_default();
            format!("a gains file this build reads: not TOML of the gains schema{at}")
        }
        // Field names, numbers and hashes the schema defines: no file text.
        eha_config::ConfigError::Invalid {
            field,
            value,
            expected,
            ..
        } => format!("a gains file this build reads (`{field}` = {value}: expected {expected})"),
        eha_config::ConfigError::Read { source, .. } => format!("a readable gains file ({source})"),
    }
}

/// What is wrong with a reference CSV, without quoting its text.
fn csv_problem(e: &eha_control::reference::ReferenceError) -> String {
    use eha_control::reference::ReferenceError as E;
    match e {
        E::UnknownColumn { line, .. } => {
            format!("line {line}: a header field that is not t, r, dr or d2r")
        }
        E::Parse { line, column, .. } => {
            format!("line {line}, column `{column}`: a field that is not a number")
        }
        other => other.to_string(),
    }
}
