//! The service core on the in-process simulated rig, in lockstep (no processes, so these run
//! with the unit tests): lifecycle requests and their answers, references, switches,
//! recordings, a panicking loop. The same flows through a real `eha-sim` process are in
//! `daemon/tests/service_*.rs`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use eha_config::{Config, ReferenceConfig, SimMode};
use eha_control::controller::{ControlInput, Controller};
use eha_hal::Lifecycle as _;
use eha_sim::{InProcessRig, SimRigConfig};

use super::*;

fn config() -> Config {
    let mut c = Config::embedded_default();
    c.backend.sim.mode = SimMode::Lockstep;
    c.control_loop.cpu = None;
    c.check("test").unwrap();
    c
}

fn rig(config: &Config) -> InProcessRig {
    let mut rig = InProcessRig::new(SimRigConfig::from_config(config)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    rig
}

/// Waits (boundedly, in wall time only so that a broken loop cannot hang the test) until the
/// loop has completed `ticks` more periods.
fn periods(api: &Arc<dyn ServiceApi>, ticks: u64) -> Status {
    let from = api.status().heartbeat;
    let end = Instant::now() + Duration::from_secs(60);
    loop {
        let s = api.status();
        if s.heartbeat >= from + ticks {
            return s;
        }
        assert!(Instant::now() < end, "the loop stalled at {}", s.heartbeat);
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn wrong_state(r: Result<(), Refusal>, wanted: &str) {
    match r {
        Err(Refusal::WrongState { reason, .. }) => {
            assert!(reason.contains(wanted), "`{wanted}` not in `{reason}`")
        }
        other => panic!("expected a WrongState refusal, got {other:?}"),
    }
}

#[test]
fn operator_requests_move_through_the_lifecycle() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let mut config_rec = config.clone();
    config_rec.recording.dir = dir.path().display().to_string();
    config_rec.recording.mcap = false;
    let service = Service::start_on(rig(&config_rec), config_rec, Vec::new()).unwrap();
    let api = service.api();
    let s = periods(&api, 5);
    assert_eq!(s.lifecycle, SupervisorState::Inactive);
    assert_eq!(s.controller, "hinf_pi_ff");
    assert!(
        s.reference_kind.starts_with("held at"),
        "{}",
        s.reference_kind
    );
    assert_eq!(s.command_volts, 0.0);
    assert!(
        s.scheduling.policy.contains("lockstep"),
        "{:?}",
        s.scheduling
    );

    // A reference moves the rig: refused until armed.
    let step = ReferenceConfig::QuasiStep {
        steps: vec![[0.01, 0.005]],
        ramp: 0.05,
    };
    wrong_state(api.set_reference(step.clone()), "arm");
    api.arm().unwrap();
    assert_eq!(api.status().lifecycle, SupervisorState::Armed);
    api.set_reference(step).unwrap();
    assert!(api.status().reference_kind.starts_with("quasi-step"));
    // A bad reference names its field.
    match api.set_reference(ReferenceConfig::Sine {
        amplitude: 0.05,
        freq_hz: 1.0,
    }) {
        Err(Refusal::BadRequest { field, .. }) => assert_eq!(field, "reference.amplitude"),
        other => panic!("{other:?}"),
    }

    let path = api.record_start(Some("flow")).unwrap();
    assert_eq!(path, dir.path().join("flow.csv"));
    assert!(matches!(
        api.record_start(None),
        Err(Refusal::WrongState { .. })
    ));
    let s = periods(&api, 300);
    assert!((s.reference - 0.005).abs() < 1e-12, "{}", s.reference);
    assert!((s.position - 0.005).abs() < 1e-3, "{}", s.position);

    api.set_controller("pid", None).unwrap();
    assert_eq!(api.status().controller, "pid");
    match api.set_controller("fuzzy", None) {
        Err(Refusal::BadRequest { field, .. }) => assert_eq!(field, "controller"),
        other => panic!("{other:?}"),
    }
    let infos = api.controllers();
    assert!(infos.iter().any(|c| c.name == "pid" && c.active && c.ready));
    assert!(infos.iter().any(|c| c.name == "h2" && !c.ready));
    periods(&api, 50);
    api.stop_reference().unwrap();
    assert!(api.status().reference_kind.starts_with("held at"));

    let summary = api.record_stop().unwrap();
    assert!(summary.records >= 350, "{summary:?}");
    assert_eq!(summary.last_tick - summary.first_tick + 1, summary.records);
    assert_eq!(summary.dropped, 0);
    let csv = std::fs::read_to_string(&summary.path).unwrap();
    assert_eq!(csv.lines().count() as u64, summary.records + 1);

    // E-stop: fault at once, arm refused until reset.
    api.estop().unwrap();
    let s = api.status();
    assert_eq!(s.lifecycle, SupervisorState::Fault);
    assert!(s.estop_latched);
    let trip = s.trip.unwrap();
    assert_eq!(trip.reason, TripReason::EStop);
    assert_eq!(trip.safe_at_tick, trip.tick);
    assert_eq!(s.command_volts, 0.0);
    wrong_state(api.arm(), "reset");
    api.reset().unwrap();
    let s = api.status();
    assert_eq!(s.lifecycle, SupervisorState::Inactive);
    assert!(!s.estop_latched && s.trip.is_none());
    assert_eq!(s.last_trip.unwrap().reason, TripReason::EStop);
    api.arm().unwrap();
    let stats = api.stats();
    assert_eq!(stats.trips, 1);
    assert_eq!(stats.switches, 1);
    assert_eq!(
        stats.lateness_counts.len(),
        stats.lateness_bounds_us.len() + 1
    );

    api.shutdown();
    let report = service.wait().unwrap();
    assert_eq!(report.trips, 1);
    assert!(report.fault.is_none(), "{report}");
    assert!(report.safe_state_error.is_none(), "{report}");
    assert!(matches!(api.arm(), Err(Refusal::LoopGone)));
}

#[test]
fn shutdown_finishes_the_active_recording() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = config();
    config.recording.dir = dir.path().display().to_string();
    config.recording.mcap = true;
    let service = Service::start_on(rig(&config), config, Vec::new()).unwrap();
    let api = service.api();
    let path = api.record_start(None).unwrap();
    assert!(path.starts_with(dir.path()));
    periods(&api, 100);
    let recording = api.status().recording.unwrap();
    assert_eq!(recording.path, path);
    api.shutdown();
    let report = service.wait().unwrap();
    let finished = &report.recordings[0];
    assert_eq!(finished.path, path);
    assert!(finished.records >= 100);
    assert_eq!(
        finished.last_tick - finished.first_tick + 1,
        finished.records
    );
    // The last row is the final safe write, at the tick after the last period.
    assert_eq!(finished.last_tick, report.stats.ticks);
    assert!(finished.mcap.as_ref().unwrap().exists());
    let csv = std::fs::read_to_string(&path).unwrap();
    assert_eq!(csv.lines().count() as u64, finished.records + 1);
}

/// A controller that panics after `after` steps.
struct Panicking {
    after: u32,
}

impl Controller for Panicking {
    fn name(&self) -> &'static str {
        "pid"
    }
    fn step(&mut self, _: &ControlInput) -> f64 {
        self.after = self
            .after
            .checked_sub(1)
            .expect("controller defect injected");
        1.0
    }
    fn reset(&mut self) {}
    fn init_bumpless(&mut self, _: &ControlInput, _: f64) {}
}

#[test]
fn a_panic_in_the_loop_ends_in_the_safe_state_and_fault() {
    let config = config();
    let service = Service::start_on(rig(&config), config, Vec::new()).unwrap();
    let handle = service.handle();
    let api = service.api();
    // A controller that panics on its sixth step, handed in like reloaded gains.
    handle
        .exclusive
        .lock()
        .unwrap()
        .switches
        .install(Box::new(Panicking { after: 5 }))
        .unwrap();
    periods(&api, 2);
    api.arm().unwrap();
    let end = Instant::now() + Duration::from_secs(60);
    while handle.loop_status().running {
        assert!(Instant::now() < end, "the loop did not stop");
        std::thread::sleep(Duration::from_millis(1));
    }
    let s = api.status();
    assert_eq!(s.lifecycle, SupervisorState::Fault);
    let trip = s.trip.unwrap();
    assert_eq!(trip.reason, TripReason::LoopPanic);
    assert_eq!(trip.safe_at_tick, trip.tick);
    assert!(matches!(api.reset(), Err(Refusal::LoopGone)));
    let report = service.wait().unwrap();
    assert!(report.fault.unwrap().contains("panicked"));
    assert!(report.safe_state_error.is_none());
}
