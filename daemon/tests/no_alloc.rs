//! The loop's periods do not allocate: the calling thread's allocation count is the same for
//! a run of 100 periods and a run of 2000 (set-up and tear-down allocate the same in both),
//! and the same for a run without switches and one that switches controllers many times
//! (scheduled switches through all five, a request to a bank entry and a freshly built
//! controller handed in from outside). The same holds in service mode, with the supervisor,
//! the status board and the heartbeat: a quiet run allocates as much as one with operator
//! requests (arm, references in and out, e-stop, reset, disarm) and sensor faults that trip
//! the supervisor.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64};

use eha_config::{Config, ControllerKind, OverrunPolicy};
use eha_daemon::control_loop::schedule::{self, SwitchAt};
use eha_daemon::control_loop::{
    Command, LoopSettings, Request, StatusBoard, run_on_current_thread,
};
use eha_daemon::service::TripReason;
use eha_daemon::{assemble, telemetry};
use eha_hal::Lifecycle;
use eha_sim::{InProcessRig, SimRigConfig};
use eha_test_support::{CountingAllocator, TestConfig, count_allocations};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Every controller buildable: the shipped rig with a hand-made H2 pair.
fn config_with_h2() -> Config {
    TestConfig::shipped().with_hand_made_h2().build()
}

/// Allocations made by this thread while the loop ran `periods` periods; with `switching`, two
/// requests from outside (taken at ticks 0 and 1: rsmc, then a fresh pid) and a scheduled
/// switch every 50 ticks through every controller, starting with h2.
fn loop_allocations(periods: u64, switching: bool) -> u64 {
    let config = config_with_h2();
    let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let mut parts = assemble::parts(&config).unwrap();
    let mut handle = parts.switch_channel(4);
    let mut expected_switches = 0;
    if switching {
        let names = ControllerKind::ALL.map(|k| k.name());
        let plan: Vec<SwitchAt> = (1..periods / 50)
            .map(|i| SwitchAt {
                t: i as f64 * 0.05,
                controller: names[(i as usize + 1) % names.len()].to_string(),
            })
            .collect();
        parts.schedule = schedule::resolve(&plan, &parts.bank, config.period(), periods).unwrap();
        handle.switch_to("rsmc").unwrap();
        handle
            .install(assemble::controller(&config, ControllerKind::Pid).unwrap())
            .unwrap();
        expected_switches = plan.len() as u64 + 2;
    }
    let (producer, consumer) = telemetry::ring(4096);
    let settings = LoopSettings {
        period_ns: 1_000_000,
        overrun_policy: OverrunPolicy::Skip,
        cpu: None,
        ..LoopSettings::for_run(&config, periods)
    };
    let stop = AtomicBool::new(false);
    let (outcome, allocations) =
        count_allocations(|| run_on_current_thread(rig, parts, settings, producer, &stop));
    assert!(outcome.fault.is_none(), "{:?}", outcome.fault);
    assert_eq!(outcome.stats.ticks, periods);
    assert_eq!(outcome.stats.switches, expected_switches);
    assert_eq!(outcome.stats.ignored_switches, 0);
    // The pid the fresh one replaced came back out, to be dropped here.
    assert_eq!(handle.collect(), usize::from(switching));
    drop((outcome, consumer));
    allocations
}

#[test]
fn the_loop_does_not_allocate_per_period() {
    let short = loop_allocations(100, false);
    let long = loop_allocations(2000, false);
    assert_eq!(
        short,
        long,
        "{} allocations in 1900 extra periods",
        long.saturating_sub(short)
    );
}

#[test]
fn switching_controllers_does_not_allocate() {
    let plain = loop_allocations(2000, false);
    let switching = loop_allocations(2000, true);
    assert_eq!(
        plain,
        switching,
        "{} allocations in a run with 41 switches",
        switching.saturating_sub(plain)
    );
}

/// Allocations of a service-mode run of `periods` periods; `busy`: eight operator requests
/// queued before it (taken four per period, the e-stop among them) and sensor faults from the
/// simulator (NaN for 5 periods at 300, which trips; a 2 mm jump at 1200, seen in fault).
fn service_allocations(periods: u64, busy: bool) -> (u64, u64) {
    let config = config_with_h2();
    let mut sim_cfg = SimRigConfig::from_config(&config);
    if busy {
        sim_cfg.faults = vec![
            "nan@300+5".parse().unwrap(),
            "jump=0.002@1200".parse().unwrap(),
        ];
    }
    let mut rig = InProcessRig::new(sim_cfg).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let mut parts = assemble::parts(&config).unwrap();
    parts.reference = None;
    let board = Arc::new(StatusBoard::new());
    let heartbeat = Arc::new(AtomicU64::new(0));
    parts.board = Some(board.clone());
    parts.heartbeat = Some(heartbeat.clone());
    let mut commands = parts.command_channel(8);
    if busy {
        let sine = assemble::reference_from(&eha_config::ReferenceConfig::Sine {
            amplitude: 0.002,
            freq_hz: 2.0,
        })
        .unwrap();
        let step = assemble::reference_from(&eha_config::ReferenceConfig::QuasiStep {
            steps: vec![[0.05, 0.003], [0.2, 0.0]],
            ramp: 0.05,
        })
        .unwrap();
        let requests = [
            Request::Arm,
            Request::SetReference(sine),
            Request::EStop,
            Request::Reset,
            Request::Arm,
            Request::SetReference(step),
            Request::StopReference,
            Request::Disarm,
        ];
        for (i, request) in requests.into_iter().enumerate() {
            commands
                .send(Command {
                    id: i as u64 + 1,
                    request,
                })
                .unwrap();
        }
    }
    let (producer, consumer) = telemetry::ring(4096);
    let settings = LoopSettings {
        period_ns: 1_000_000,
        periods,
        overrun_policy: OverrunPolicy::Skip,
        cpu: None,
        ..LoopSettings::for_service(&config)
    };
    let stop = AtomicBool::new(false);
    let (outcome, allocations) =
        count_allocations(|| run_on_current_thread(rig, parts, settings, producer, &stop));
    assert!(outcome.fault.is_none(), "{:?}", outcome.fault);
    assert_eq!(outcome.stats.ticks, periods);
    assert_eq!(
        heartbeat.load(std::sync::atomic::Ordering::Acquire),
        periods
    );
    let status = board.read();
    assert_eq!(status.ack.id, if busy { 8 } else { 0 });
    let trips = outcome.supervisor.trips();
    if busy {
        // The e-stop, then the NaN at 300 (the jump finds the rig in fault already).
        assert_eq!(trips, 2);
        let trip = outcome.supervisor.trip().unwrap();
        assert_eq!(
            (trip.reason(), trip.tick),
            (TripReason::SensorNotFinite, 300)
        );
        // Both references came back out to be dropped here.
        assert_eq!(commands.collect(), 2);
    }
    drop((outcome, consumer));
    (allocations, trips)
}

#[test]
fn the_service_loop_with_requests_and_trips_does_not_allocate() {
    let (short, _) = service_allocations(100, false);
    let (quiet, _) = service_allocations(2000, false);
    let (busy, trips) = service_allocations(2000, true);
    assert_eq!(
        short,
        quiet,
        "{} allocations in 1900 extra periods",
        quiet.saturating_sub(short)
    );
    assert_eq!(
        quiet,
        busy,
        "{} allocations in a run with 8 requests and {trips} trips",
        busy.saturating_sub(quiet)
    );
}
