//! Every trip injected into a real simulated rig (`eha-sim` as a process, lockstep, over
//! shared memory) while the service drives it: the supervisor reaches the safe state (0 V
//! written) within 2 periods of the condition, reports the reason in the status, and refuses
//! `arm` until `reset` (and `reset` while the cause persists, where it can).
//!
//! Periods are counted: in lockstep the loop's tick k reads the simulator's sample k, so a
//! fault injected at simulator period T appears at tick T. The expected trip ticks are
//! computed here from the recording and the configuration's limits.

mod service_common;

use eha_config::{Config, ReferenceConfig};
use eha_daemon::service::{Status, SupervisorState, Trip, TripReason};
use service_common::*;

/// 5 mm sine at 1 Hz: the pump works all the time (|u| about 2 V).
fn sine() -> ReferenceConfig {
    ReferenceConfig::Sine {
        amplitude: 0.005,
        freq_hz: 1.0,
    }
}

/// The trip, the recording's rows around it, and what the status said.
struct Tripped {
    trip: Trip,
    rows: Vec<Row>,
    status: Status,
}

impl Tripped {
    fn row(&self, k: u64) -> &Row {
        self.rows
            .iter()
            .find(|r| r.k == k)
            .unwrap_or_else(|| panic!("tick {k} is not in the recording"))
    }

    /// 0 V went out at `safe_at_tick`, at most one period after the condition at `cause`,
    /// and every period from there on is at 0 V.
    fn assert_safe_within_2_periods(&self, cause: u64) {
        let t = &self.trip;
        assert!(
            t.tick >= cause && t.safe_at_tick <= cause + 1,
            "{t:?} for a condition at {cause}"
        );
        for r in self.rows.iter().filter(|r| r.k >= t.safe_at_tick) {
            assert_eq!(r.u, 0.0, "tick {}: {} V after the trip", r.k, r.u);
        }
        println!(
            "{:?} at tick {} (condition at {cause}), 0 V from tick {}: {}",
            t.reason, t.tick, t.safe_at_tick, t.detail
        );
    }
}

/// Starts a simulator with `inject`, the service on it, arms, records, and sets `reference`
/// once the loop is at tick `ready_at` or later; then waits for the trip and stops the
/// recording. Returns None when the set-up was too slow for an injection at `must_arm_before`.
fn drive_until_trip(
    tag: &str,
    inject: &[String],
    reference: ReferenceConfig,
    must_arm_before: Option<u64>,
    kill_at: Option<u64>,
) -> Option<(Tripped, Config, Sim, eha_daemon::service::Service)> {
    let dir = tempfile::tempdir().unwrap().keep();
    let instance = unique_instance(tag);
    let config = lockstep_config(&dir, &instance);
    let mut sim = start_sim(&dir, &config, inject);
    let (service, api) = serve(&config);
    let path = api.record_start(Some(&format!("{tag}.csv"))).unwrap();
    api.arm().unwrap();
    api.set_reference(reference).unwrap();
    // `arm` succeeded above; a reference the pump cannot follow may trip within a few lockstep
    // periods, i.e. before this status is read, so the lifecycle here is armed or already fault.
    let started = api.status();
    assert!(
        matches!(
            started.lifecycle,
            SupervisorState::Armed | SupervisorState::Fault
        ),
        "{:?}",
        started.lifecycle
    );
    if let Some(t) = must_arm_before
        && started.tick + 50 >= t
    {
        api.shutdown();
        service.wait().unwrap();
        return None;
    }
    if let Some(at) = kill_at {
        until(&api, "the kill tick", |s| s.tick >= at);
        sim.kill();
    }
    let status = until(&api, "a trip", |s| s.lifecycle == SupervisorState::Fault);
    let trip = status.trip.clone().expect("the status names the trip");
    assert!(!trip.detail.is_empty());
    until(&api, "a few periods after the trip", |s| {
        s.tick >= trip.tick + 5 || kill_at.is_some()
    });
    let summary = api.record_stop().unwrap();
    assert_eq!(summary.path, path);
    let rows = read_csv(&path);
    Some((Tripped { trip, rows, status }, config, sim, service))
}

/// As [`drive_until_trip`] for a fault at simulator period T: T grows until the set-up (a few
/// requests) is done well before it, however slow the machine.
fn with_fault_at(tag: &str, fault: &str) -> (Tripped, u64, Sim, eha_daemon::service::Service) {
    for t in [3_000u64, 12_000, 48_000] {
        let inject = vec![fault.replace("{T}", &t.to_string())];
        if let Some((tripped, _, sim, service)) =
            drive_until_trip(tag, &inject, sine(), Some(t), None)
        {
            return (tripped, t, sim, service);
        }
    }
    panic!("the service could not be set up within 48000 periods");
}

#[test]
fn a_nan_sample_trips_at_its_tick_and_reset_waits_for_a_valid_one() {
    let (x, t, _sim, service) = with_fault_at("nan", "nan@{T}");
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::SensorNotFinite);
    assert_eq!((x.trip.tick, x.trip.safe_at_tick), (t, t));
    assert!(x.row(t).y.is_nan());
    assert!(
        x.row(t - 1).u != 0.0,
        "the pump was driven before the fault"
    );
    x.assert_safe_within_2_periods(t);
    refused(api.arm(), "reset");
    // The fault lasts: the sensor is still invalid.
    refused(api.reset(), "persists (sensor not finite)");
    assert_eq!(api.status().lifecycle, SupervisorState::Fault);
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn a_position_jump_trips_at_its_tick_then_reset_and_arm_work() {
    let (x, t, _sim, service) = with_fault_at("jump", "jump=0.002@{T}");
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::PositionJump);
    assert_eq!((x.trip.tick, x.trip.safe_at_tick), (t, t));
    let step = x.row(t).y - x.row(t - 1).y;
    assert!((step - 0.002).abs() < 2e-4, "step {step}");
    x.assert_safe_within_2_periods(t);
    assert!(x.status.trip.as_ref().unwrap().detail.contains("stepped"));
    refused(api.arm(), "reset");
    // The offset reading is the new baseline: nothing persists.
    api.reset().unwrap();
    api.arm().unwrap();
    assert_eq!(api.status().lifecycle, SupervisorState::Armed);
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn a_frozen_reading_while_the_pump_drives_trips_as_stale() {
    let limits = Config::embedded_default().supervisor;
    // Frozen from period 0: harmless at rest, found as soon as the pump is driven. The step
    // saturates the pump, so the reading should change every period.
    let step = ReferenceConfig::QuasiStep {
        steps: vec![[0.005, 0.01]],
        ramp: 0.02,
    };
    let (x, _, _sim, service) =
        drive_until_trip("freeze", &["freeze@0".into()], step, None, None).unwrap();
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::SensorStale);
    // Where the recording says the condition was met: frozen_periods new samples in a row
    // with the reading unchanged while the previous period's command was >= frozen_min_volts.
    let mut run = 0;
    let mut cause = None;
    for w in x.rows.windows(2) {
        let (prev, cur) = (w[0], w[1]);
        if cur.y == prev.y && prev.u.abs() >= limits.frozen_min_volts {
            run += 1;
        } else {
            run = 0;
        }
        if run == limits.frozen_periods {
            cause = Some(cur.k);
            break;
        }
    }
    let cause = cause.expect("the recording shows the frozen reading");
    assert_eq!(x.trip.tick, cause);
    assert_eq!(x.trip.safe_at_tick, cause);
    x.assert_safe_within_2_periods(cause);
    assert!(x.trip.detail.contains("frozen"), "{}", x.trip.detail);
    refused(api.arm(), "reset");
    api.reset().unwrap();
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn a_reference_past_the_soft_limit_trips_where_it_leaves_the_band() {
    let limits = Config::embedded_default().supervisor;
    // A slow ramp to 58 mm, inside the 60 mm half stroke but past the 55 mm soft limit.
    let ramp = ReferenceConfig::QuasiStep {
        steps: vec![[0.0, 0.058]],
        ramp: 2.0,
    };
    let (x, _, _sim, service) = drive_until_trip("soft", &[], ramp, None, None).unwrap();
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::SoftLimit);
    let cause = x
        .rows
        .iter()
        .find(|r| r.r > limits.soft_max || r.y > limits.soft_max)
        .expect("the recording leaves the band")
        .k;
    assert_eq!((x.trip.tick, x.trip.safe_at_tick), (cause, cause));
    x.assert_safe_within_2_periods(cause);
    refused(api.arm(), "reset");
    let s = api.status();
    if s.position <= limits.soft_max {
        api.reset().unwrap();
    } else {
        refused(api.reset(), "persists (soft limit)");
    }
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn a_step_the_pump_cannot_follow_trips_on_the_following_error() {
    let limits = Config::embedded_default().supervisor;
    // 50 mm in 10 ms: 9.4 m/s peak against the pump's 0.137 m/s.
    let step = ReferenceConfig::QuasiStep {
        steps: vec![[0.0, 0.05]],
        ramp: 0.01,
    };
    let (x, _, _sim, service) = drive_until_trip("ferror", &[], step, None, None).unwrap();
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::FollowingError);
    let cause = x
        .rows
        .iter()
        .find(|r| (r.r - r.y).abs() > limits.min_ferror + limits.ferror_per_speed * r.dr.abs())
        .expect("the recording shows the following error")
        .k;
    assert_eq!((x.trip.tick, x.trip.safe_at_tick), (cause, cause));
    x.assert_safe_within_2_periods(cause);
    refused(api.arm(), "reset");
    api.reset().unwrap();
    api.arm().unwrap();
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn the_estop_trips_at_the_tick_it_is_taken_and_latches_until_reset() {
    let dir = tempfile::tempdir().unwrap().keep();
    let instance = unique_instance("estop");
    let config = lockstep_config(&dir, &instance);
    let _sim = start_sim(&dir, &config, &[]);
    let (service, api) = serve(&config);
    let path = api.record_start(Some("estop.csv")).unwrap();
    api.arm().unwrap();
    api.set_reference(sine()).unwrap();
    let s = api.status();
    until(&api, "the pump at work", |st| st.tick > s.tick + 200);
    api.estop().unwrap();
    let s = api.status();
    assert_eq!(s.lifecycle, SupervisorState::Fault);
    assert!(s.estop_latched);
    let trip = s.trip.clone().unwrap();
    assert_eq!(trip.reason, TripReason::EStop);
    assert_eq!(trip.safe_at_tick, trip.tick);
    refused(api.arm(), "reset");
    until(&api, "a few periods", |st| st.tick > trip.tick + 5);
    let summary = api.record_stop().unwrap();
    let rows = read_csv(&summary.path);
    let x = Tripped {
        trip: trip.clone(),
        rows,
        status: s,
    };
    assert!(x.row(trip.tick - 1).u != 0.0);
    x.assert_safe_within_2_periods(trip.tick);
    assert_eq!(summary.path, path);
    api.reset().unwrap();
    assert!(!api.status().estop_latched);
    api.arm().unwrap();
    api.shutdown();
    service.wait().unwrap();
}

#[test]
fn a_killed_simulator_is_a_backend_error_that_persists() {
    let (x, _, sim, service) = drive_until_trip("kill", &[], sine(), None, Some(500)).unwrap();
    drop(sim);
    let api = service.api();
    assert_eq!(x.trip.reason, TripReason::BackendError);
    // The read that finds the simulator gone is the condition, and its period writes 0 V.
    assert_eq!(x.trip.safe_at_tick, x.trip.tick);
    assert!(
        x.trip.detail.contains("reading the sensor"),
        "{}",
        x.trip.detail
    );
    let last_good = x
        .rows
        .iter()
        .filter(|r| r.y.is_finite())
        .map(|r| r.k)
        .max()
        .unwrap();
    assert!(x.trip.tick > last_good, "{} vs {last_good}", x.trip.tick);
    assert!(x.trip.tick >= 500);
    x.assert_safe_within_2_periods(x.trip.tick);
    refused(api.arm(), "reset");
    refused(api.reset(), "persists (backend error)");
    api.shutdown();
    let report = service.wait().unwrap();
    assert_eq!(report.trip.unwrap().reason, TripReason::BackendError);
}

#[test]
fn a_dead_simulator_is_noticed_within_a_period_in_lockstep_and_the_service_stops() {
    let dir = tempfile::tempdir().unwrap().keep();
    let instance = unique_instance("dead");
    let mut config = lockstep_config(&dir, &instance);
    // Only the liveness watch can notice it before the hang guard gives up: a sample timeout
    // of 5 min would not.
    config.backend.sim.sample_timeout_ms = 300_000;
    config.backend.sim.peer_timeout_ms = 600_000;
    config.backend.sim.on_peer_loss = eha_config::PeerLossPolicy::Exit;
    let mut sim = start_sim(&dir, &config, &[]);
    let (service, api) = serve(&config);
    api.record_start(Some("dead")).unwrap();
    api.arm().unwrap();
    api.set_reference(sine()).unwrap();
    until(&api, "the pump at work", |s| s.tick >= 500);
    sim.kill();
    // The service stops by itself (exit policy): wait for it off this thread, with a guard.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(service.wait());
    });
    let report = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("the service stopped by itself after the simulator died")
        .unwrap();
    assert!(report.peer_lost, "{report}");
    let trip = report.trip.clone().or(report.last_trip.clone()).unwrap();
    assert_eq!(trip.reason, TripReason::BackendError, "{trip:?}");
    let rows = read_csv(&report.recordings[0].path);
    let last_good = rows
        .iter()
        .filter(|r| r.y.is_finite())
        .map(|r| r.k)
        .max()
        .unwrap();
    // Noticed at the first period the simulator did not serve, made safe in it.
    assert!(
        trip.tick > last_good && trip.tick <= last_good + 2,
        "{trip:?}, last good {last_good}"
    );
    assert!(trip.safe_at_tick <= trip.tick + 1, "{trip:?}");
}
