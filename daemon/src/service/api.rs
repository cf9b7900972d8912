//! What the running service offers its control plane: the operator's requests and the views
//! of the rig they get back. The service core implements [`ServiceApi`]; the Unix-socket
//! server (and tests) call it. Every type here is also the JSON of the control protocol
//! (serde), so changing a field changes the protocol: bump `PROTOCOL_VERSION`.
//!
//! Nothing here runs in the loop thread. Implementations forward requests to the loop through
//! lock-free mailboxes and read its state from a lock-free status board; they never make the
//! loop wait.

use std::path::{Path, PathBuf};

use eha_config::ReferenceConfig;
use eha_supervisor::{Limits, TripEvent};
use serde::{Deserialize, Serialize};

/// Version of the control protocol (the JSON of these types).
pub const PROTOCOL_VERSION: u32 = 1;

/// The rig's state (`lifecycle` in the JSON) and the reasons of trips are the supervisor's
/// own types, with their JSON names.
pub use eha_supervisor::{SupervisorState, TripReason};

/// A trip as recorded by the supervisor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trip {
    pub reason: TripReason,
    /// Loop tick at which the condition was detected.
    pub tick: u64,
    /// Tick at which the safe command (0 V) was first written.
    pub safe_at_tick: u64,
    /// Measured values that caused it, human readable (e.g. "following error 3.2 mm > limit 2.0 mm").
    pub detail: String,
}

impl Trip {
    /// The protocol's view of a trip the loop recorded, in the words of `limits`;
    /// `controllers` names the bank ids. A trip not yet made safe reports the next tick,
    /// where the loop writes 0 V (it cannot write anything else once in fault).
    pub fn from_event(event: &TripEvent, limits: &Limits, controllers: &[&str]) -> Trip {
        Trip {
            reason: event.reason(),
            tick: event.tick,
            safe_at_tick: event.safe_at_tick.unwrap_or(event.tick + 1),
            detail: event.describe(limits, controllers).to_string(),
        }
    }
}

/// One controller of the bank.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerInfo {
    pub name: String,
    /// Built and ready to switch to.
    pub ready: bool,
    pub active: bool,
    /// Where its gains came from: "config" or the gains file path.
    pub gains: String,
}

/// What the loop actually got from the OS (the real-time properties granted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scheduling {
    /// e.g. "SCHED_FIFO 80" or "SCHED_OTHER (SCHED_FIFO refused: EPERM ...)".
    pub policy: String,
    pub cpu: Option<usize>,
    pub memory_locked: bool,
}

/// An active recording, or one a write error stopped (until `record stop` acknowledges it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingStatus {
    pub path: PathBuf,
    /// Records written (after an error: whole rows in the CSV).
    pub records: u64,
    pub dropped: u64,
    /// The write error (ENOSPC, EIO, ...) that stopped the recording; None while it runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Records lost to that error: those not in the file, and every record of the loop since
    /// (counted until `record stop`).
    #[serde(default)]
    pub lost: u64,
}

/// A finished recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingSummary {
    /// The CSV file (and the MCAP file next to it, when written).
    pub path: PathBuf,
    pub mcap: Option<PathBuf>,
    pub records: u64,
    /// Records the loop could not hand to the writer (ring full): counted, never silent.
    pub dropped: u64,
    /// Loop ticks of the first and last record.
    pub first_tick: u64,
    pub last_tick: u64,
}

/// A snapshot of the rig, as `ehactl status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub protocol: u32,
    pub lifecycle: SupervisorState,
    pub estop_latched: bool,
    /// The trip that put the rig in `Fault` (the last one, kept after `reset` as `last_trip`).
    pub trip: Option<Trip>,
    pub last_trip: Option<Trip>,
    /// Loop ticks so far and the loop's time [s].
    pub tick: u64,
    pub t: f64,
    /// Heartbeat: ticks completed (the watchdog is petted only while it advances).
    pub heartbeat: u64,
    pub position: f64,
    pub reference: f64,
    pub command_volts: f64,
    pub controller: String,
    /// The active reference, human readable ("D.4 x0.2", "held at 0.0123 m", ...).
    pub reference_kind: String,
    pub scheduling: Scheduling,
    pub recording: Option<RecordingStatus>,
    /// The last trips, oldest first (at most `trip_log::HISTORY`), as logged when they
    /// happened.
    #[serde(default)]
    pub recent_trips: Vec<Trip>,
}

/// Loop statistics, as `ehactl stats` shows them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub ticks: u64,
    pub overruns: u64,
    pub missed_periods: u64,
    pub max_overrun_ns: u64,
    pub stale_samples: u64,
    pub dropped_records: u64,
    /// Lateness histogram: `lateness_bounds_us[i]` is the upper edge of bucket i (the last
    /// bucket is everything above the last edge), counts in `lateness_counts`.
    pub lateness_bounds_us: Vec<f64>,
    pub lateness_counts: Vec<u64>,
    /// Largest lateness seen [us].
    pub lateness_max_us: f64,
    /// Per-tick compute p50/p99/max over a recent window [ns].
    pub compute_ns: [f64; 3],
    pub trips: u64,
    pub switches: u64,
}

/// Why a request was refused. The control plane sends the text to the client.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
// Adjacently tagged: internal tagging cannot carry the newtype variants' strings.
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum Refusal {
    /// The client may not do this (e.g. not in the operator group).
    #[error("not permitted: {0}")]
    NotPermitted(String),
    /// Not in this state (e.g. `arm` while in fault, `reset` while the e-stop cause persists).
    #[error("refused in state {state}: {reason}")]
    WrongState { state: String, reason: String },
    /// A parameter is bad: names the field, the value and what is accepted.
    #[error("`{field}` = {value}: expected {expected}")]
    BadRequest {
        field: String,
        value: String,
        expected: String,
    },
    /// The request is valid but failed (e.g. a file could not be written).
    #[error("failed: {0}")]
    Failed(String),
    /// The loop is not running any more.
    #[error("the control loop has stopped")]
    LoopGone,
}

/// The service as the control plane sees it. All methods return promptly (no waiting on the
/// loop beyond a bounded reply wait of a few periods where the loop must acknowledge).
pub trait ServiceApi: Send + Sync + 'static {
    fn status(&self) -> Status;
    fn stats(&self) -> Stats;
    /// Inactive -> Armed; refused in Fault, with the e-stop latched, or before I/O is open.
    fn arm(&self) -> Result<(), Refusal>;
    /// Armed -> Inactive (zero pump speed).
    fn disarm(&self) -> Result<(), Refusal>;
    /// Latches the e-stop: Fault(EStop) within the same or the next period.
    fn estop(&self) -> Result<(), Refusal>;
    /// The last period the loop completed (cheap: what a request is stamped with).
    fn tick(&self) -> u64 {
        self.status().tick
    }
    /// The first half of [`Self::estop`]: hands the e-stop to the loop without waiting (never
    /// blocks); [`Self::estop_confirm`] with the ticket waits for the loop to carry it out.
    fn estop_begin(&self) -> Result<u64, Refusal> {
        Ok(0)
    }
    fn estop_confirm(&self, _ticket: u64) -> Result<(), Refusal> {
        self.estop()
    }
    /// Fault -> Inactive and unlatches the e-stop, refused while a trip condition persists.
    fn reset(&self) -> Result<(), Refusal>;
    fn controllers(&self) -> Vec<ControllerInfo>;
    /// Bumpless switch at the next tick boundary; with `gains`, builds the controller from
    /// that file first (refused if the file is for another plant).
    fn set_controller(&self, name: &str, gains: Option<&Path>) -> Result<(), Refusal>;
    /// A new reference, starting at the next tick from the current position (its time origin
    /// is the switch tick).
    fn set_reference(&self, reference: ReferenceConfig) -> Result<(), Refusal>;
    /// Hold the current reference value.
    fn stop_reference(&self) -> Result<(), Refusal>;
    /// Re-reads the gains files the bank was built from and switches bumplessly.
    fn reload_gains(&self) -> Result<(), Refusal>;
    /// Starts recording to `[recording] dir`/NAME.csv (and .mcap, .meta.json); `name` is a
    /// plain file name ([`csv_file_name`](crate::recording::name::csv_file_name)), default a
    /// time stamp. Returns the CSV's path.
    fn record_start(&self, name: Option<&str>) -> Result<PathBuf, Refusal>;
    fn record_stop(&self) -> Result<RecordingSummary, Refusal>;
    /// Safe state, stop the loop, flush recordings, exit.
    fn shutdown(&self);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_refusal_round_trips_through_json() {
        let all = [
            Refusal::NotPermitted("operator group eha-operator".into()),
            Refusal::WrongState {
                state: "fault".into(),
                reason: "reset first".into(),
            },
            Refusal::BadRequest {
                field: "reference.amplitude".into(),
                value: "-1".into(),
                expected: "a finite number > 0".into(),
            },
            Refusal::Failed("disk full".into()),
            Refusal::LoopGone,
        ];
        for r in all {
            let json = serde_json::to_string(&r).unwrap();
            let back: Refusal = serde_json::from_str(&json).unwrap();
            assert_eq!(back, r, "{json}");
        }
    }
}
