//! A small in-memory `ServiceApi` for the control plane's tests: a lifecycle state machine,
//! a "loop" thread advancing the heartbeat, and hooks that panic or block on purpose.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};

use eha_config::ReferenceConfig;

use crate::service::api::*;

#[derive(Debug)]
struct State {
    lifecycle: SupervisorState,
    estop: bool,
    controller: String,
    reference: String,
    recording: Option<PathBuf>,
    calls: Vec<String>,
}

#[derive(Debug)]
pub struct Fake {
    state: Mutex<State>,
    pub heartbeat: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    pub shutdowns: AtomicU64,
    /// `set_controller("block")` waits for a message here.
    release: Mutex<Option<mpsc::Receiver<()>>>,
    /// Told when `set_controller("block")` has started waiting.
    blocked: Mutex<Option<mpsc::Sender<()>>>,
}

pub const CONTROLLERS: [&str; 3] = ["hinf_pi_ff", "pid", "rsmc"];

impl Fake {
    pub fn new() -> Arc<Fake> {
        let fake = Arc::new(Fake {
            state: Mutex::new(State {
                lifecycle: SupervisorState::Inactive,
                estop: false,
                controller: "hinf_pi_ff".into(),
                reference: "D.4 x0.2".into(),
                recording: None,
                calls: Vec::new(),
            }),
            heartbeat: Arc::new(AtomicU64::new(0)),
            stop: Arc::new(AtomicBool::new(false)),
            shutdowns: AtomicU64::new(0),
            release: Mutex::new(None),
            blocked: Mutex::new(None),
        });
        let (hb, stop) = (fake.heartbeat.clone(), fake.stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                hb.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        });
        fake
    }

    /// Arms the "block" hook: returns (started, release).
    pub fn block_hook(&self) -> (mpsc::Receiver<()>, mpsc::Sender<()>) {
        let (release_tx, release_rx) = mpsc::channel();
        let (started_tx, started_rx) = mpsc::channel();
        *self.release.lock().unwrap() = Some(release_rx);
        *self.blocked.lock().unwrap() = Some(started_tx);
        (started_rx, release_tx)
    }

    pub fn calls(&self) -> Vec<String> {
        self.state.lock().unwrap().calls.clone()
    }

    fn log(&self, call: &str) -> std::sync::MutexGuard<'_, State> {
        let mut s = self.state.lock().unwrap();
        s.calls.push(call.to_string());
        s
    }
}

impl Drop for Fake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn state_name(l: SupervisorState) -> String {
    format!("{l:?}").to_lowercase()
}

impl ServiceApi for Fake {
    fn status(&self) -> Status {
        let s = self.state.lock().unwrap();
        let hb = self.heartbeat.load(Ordering::Relaxed);
        Status {
            protocol: PROTOCOL_VERSION,
            lifecycle: s.lifecycle,
            estop_latched: s.estop,
            trip: None,
            last_trip: None,
            tick: hb,
            t: hb as f64 * 1e-3,
            heartbeat: hb,
            position: 0.01,
            reference: 0.0123,
            command_volts: -1.5,
            controller: s.controller.clone(),
            reference_kind: s.reference.clone(),
            scheduling: Scheduling {
                policy: "SCHED_OTHER (fake)".into(),
                cpu: Some(1),
                memory_locked: false,
            },
            recording: s.recording.as_ref().map(|p| RecordingStatus {
                path: p.clone(),
                records: 10,
                dropped: 0,
                error: None,
                lost: 0,
            }),
            recent_trips: Vec::new(),
        }
    }

    fn stats(&self) -> Stats {
        Stats {
            ticks: self.heartbeat.load(Ordering::Relaxed),
            overruns: 0,
            missed_periods: 0,
            max_overrun_ns: 0,
            stale_samples: 0,
            dropped_records: 0,
            lateness_bounds_us: vec![10.0, 100.0],
            lateness_counts: vec![5, 2, 1],
            lateness_max_us: 150.0,
            compute_ns: [1000.0, 2000.0, 3000.0],
            trips: 0,
            switches: 0,
        }
    }

    fn arm(&self) -> Result<(), Refusal> {
        let mut s = self.log("arm");
        match s.lifecycle {
            SupervisorState::Inactive if !s.estop => {
                s.lifecycle = SupervisorState::Armed;
                Ok(())
            }
            l => Err(Refusal::WrongState {
                state: state_name(l),
                reason: "arm needs inactive without the e-stop latched".into(),
            }),
        }
    }

    fn disarm(&self) -> Result<(), Refusal> {
        let mut s = self.log("disarm");
        if s.lifecycle == SupervisorState::Armed {
            s.lifecycle = SupervisorState::Inactive;
        }
        Ok(())
    }

    fn estop(&self) -> Result<(), Refusal> {
        let mut s = self.log("estop");
        s.estop = true;
        s.lifecycle = SupervisorState::Fault;
        Ok(())
    }

    fn reset(&self) -> Result<(), Refusal> {
        let mut s = self.log("reset");
        s.estop = false;
        s.lifecycle = SupervisorState::Inactive;
        Ok(())
    }

    fn controllers(&self) -> Vec<ControllerInfo> {
        let s = self.state.lock().unwrap();
        CONTROLLERS
            .iter()
            .map(|n| ControllerInfo {
                name: n.to_string(),
                ready: true,
                active: *n == s.controller,
                gains: "config".into(),
            })
            .collect()
    }

    fn set_controller(&self, name: &str, gains: Option<&Path>) -> Result<(), Refusal> {
        match name {
            "panic" => panic!("the fake service panics on purpose"),
            "block" => {
                let release = self.release.lock().unwrap().take();
                if let Some(tx) = self.blocked.lock().unwrap().take() {
                    let _ = tx.send(());
                }
                if let Some(rx) = release {
                    let _ = rx.recv();
                }
                return Ok(());
            }
            _ => {}
        }
        let mut s = self.log(&format!("set_controller {name} {gains:?}"));
        if !CONTROLLERS.contains(&name) {
            return Err(Refusal::BadRequest {
                field: "name".into(),
                value: name.into(),
                expected: format!("one of {}", CONTROLLERS.join(", ")),
            });
        }
        if let Some(g) = gains
            && !g.exists()
        {
            return Err(Refusal::Failed(format!("cannot read {}", g.display())));
        }
        s.controller = name.to_string();
        Ok(())
    }

    fn set_reference(&self, reference: ReferenceConfig) -> Result<(), Refusal> {
        let mut s = self.log("set_reference");
        match reference {
            ReferenceConfig::D4 { scale } if !(scale > 0.0 && scale <= 1.0) => {
                Err(Refusal::BadRequest {
                    field: "reference.scale".into(),
                    value: scale.to_string(),
                    expected: "a scale in (0, 1]".into(),
                })
            }
            r => {
                s.reference = format!("{r:?}");
                Ok(())
            }
        }
    }

    fn stop_reference(&self) -> Result<(), Refusal> {
        self.log("stop_reference").reference = "held".into();
        Ok(())
    }

    fn reload_gains(&self) -> Result<(), Refusal> {
        drop(self.log("reload_gains"));
        Ok(())
    }

    fn record_start(&self, name: Option<&str>) -> Result<PathBuf, Refusal> {
        let mut s = self.log("record_start");
        if s.recording.is_some() {
            return Err(Refusal::WrongState {
                state: "recording".into(),
                reason: "a recording is already running".into(),
            });
        }
        let p = PathBuf::from("/tmp").join(name.unwrap_or("fake.csv"));
        s.recording = Some(p.clone());
        Ok(p)
    }

    fn record_stop(&self) -> Result<RecordingSummary, Refusal> {
        let mut s = self.log("record_stop");
        match s.recording.take() {
            Some(path) => Ok(RecordingSummary {
                path,
                mcap: None,
                records: 10,
                dropped: 0,
                first_tick: 1,
                last_tick: 10,
            }),
            None => Err(Refusal::WrongState {
                state: "idle".into(),
                reason: "no recording is running".into(),
            }),
        }
    }

    fn shutdown(&self) {
        drop(self.log("shutdown"));
        self.shutdowns.fetch_add(1, Ordering::Relaxed);
    }
}
