//! An operator's session through the service API against a real simulated rig (`eha-sim` as a
//! process, lockstep, shared memory): arm, run a reference, switch controllers twice (to a
//! bank entry, then to one built from a gains file), record, stop. The recording holds every
//! period between its start and stop (no gaps in the tick numbers) and agrees with the loop's
//! own counters.

mod service_common;

use std::path::Path;

use eha_config::ReferenceConfig;
use eha_daemon::service::{Refusal, SupervisorState};
use service_common::*;

#[test]
fn arm_reference_two_switches_and_a_recording_without_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let instance = unique_instance("operator");
    let mut config = lockstep_config(dir.path(), &instance);
    config.recording.mcap = true;
    // Gains files come only from the configured directories.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/shipped/gains")
        .canonicalize()
        .unwrap();
    config.control.gains_dirs = vec![shipped.display().to_string()];
    let _sim = start_sim(dir.path(), &config, &[]);
    let (service, api) = serve(&config);
    let heartbeat = service.heartbeat();

    let s = until(&api, "the first periods", |s| s.heartbeat >= 10);
    assert_eq!(s.lifecycle, SupervisorState::Inactive);
    assert_eq!(s.command_volts, 0.0);
    let names: Vec<String> = api.controllers().into_iter().map(|c| c.name).collect();
    assert_eq!(names, ["hinf_pi_ff", "pid", "h2", "rsmc", "wang_smc"]);

    api.arm().unwrap();
    api.set_reference(ReferenceConfig::Sine {
        amplitude: 0.005,
        freq_hz: 1.0,
    })
    .unwrap();
    let path = api.record_start(None).unwrap();
    assert!(path.starts_with(dir.path()), "{}", path.display());
    let start = api.status().tick;

    until(&api, "300 periods of tracking", |s| s.tick >= start + 300);
    api.set_controller("pid", None).unwrap();
    let first_switch = api.status().tick;
    until(&api, "300 more", |s| s.tick >= first_switch + 300);
    // H2 has no gains in the configuration: build it from the shipped gains file.
    let gains = shipped.join("eha-h2.toml");
    api.set_controller("h2", Some(&gains)).unwrap();
    let h2 = api
        .controllers()
        .into_iter()
        .find(|c| c.name == "h2")
        .unwrap();
    assert!(h2.active && h2.ready, "{h2:?}");
    assert!(h2.gains.ends_with("eha-h2.toml"), "{}", h2.gains);
    let second_switch = api.status().tick;
    until(&api, "300 more", |s| s.tick >= second_switch + 300);
    // Gains for another controller than the one named are refused, naming the file.
    match api.set_controller("pid", Some(&gains)) {
        Err(Refusal::BadRequest {
            field, expected, ..
        }) => {
            assert_eq!(field, "gains");
            assert!(expected.contains("h2"), "{expected}");
        }
        other => panic!("{other:?}"),
    }
    api.reload_gains().unwrap();

    let summary = api.record_stop().unwrap();
    let status = api.status();
    let stats = api.stats();
    assert_eq!(status.lifecycle, SupervisorState::Armed);
    assert!(
        status.trip.is_none() && status.last_trip.is_none(),
        "{status:?}"
    );
    assert_eq!(stats.trips, 0);
    // Two switches and the reload of the active h2 (a bumpless restart of the new gains).
    assert_eq!(stats.switches, 3);

    let rows = read_csv(&summary.path);
    println!(
        "recording {}: {} records, ticks {}..{}, {} dropped; loop: {} ticks, {} dropped",
        summary.path.display(),
        summary.records,
        summary.first_tick,
        summary.last_tick,
        summary.dropped,
        stats.ticks,
        stats.dropped_records
    );
    assert_eq!(rows.len() as u64, summary.records);
    assert!(summary.records >= 900);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.k, summary.first_tick + i as u64, "gap before row {i}");
    }
    assert_eq!(rows.last().unwrap().k, summary.last_tick);
    assert_eq!(summary.dropped, 0);
    assert_eq!(stats.dropped_records, 0);
    assert!(summary.first_tick <= start + 1 && summary.last_tick < stats.ticks);
    assert!(summary.mcap.as_ref().is_some_and(|m| m.exists()));

    // The controller column shows the two switches at the ticks the loop made them.
    let ids: Vec<u8> = rows.iter().map(|r| r.controller).collect();
    let switched: Vec<(u64, u8)> = rows
        .iter()
        .filter(|r| r.switched)
        .map(|r| (r.k, r.controller))
        .collect();
    assert_eq!(switched.len(), 3, "{switched:?}");
    assert_eq!(switched[0].1, 1, "to pid");
    assert_eq!(switched[1].1, 2, "to h2");
    assert_eq!(switched[2].1, 2, "h2 reloaded");
    assert!(switched[0].0 <= first_switch && switched[1].0 <= second_switch);
    assert_eq!(ids[0], 0);
    // Bumpless: the linear controllers' switches move the command by little.
    for &(k, _) in &switched[..2] {
        let i = (k - summary.first_tick) as usize;
        let jump = (rows[i].u - rows[i - 1].u).abs();
        println!("switch at tick {k}: command jump {jump:.4} V");
        assert!(jump < 0.5, "jump {jump} V at tick {k}");
    }
    // The piston followed the 10 mm sine all along.
    let worst = rows.iter().map(|r| (r.r - r.y).abs()).fold(0.0, f64::max);
    assert!(worst < 0.005, "worst |r - y| {worst}");

    let beats = heartbeat.load(std::sync::atomic::Ordering::Acquire);
    assert!(beats > summary.last_tick);
    api.disarm().unwrap();
    assert_eq!(api.status().lifecycle, SupervisorState::Inactive);
    api.shutdown();
    let report = service.wait().unwrap();
    assert!(report.recordings.is_empty());
    assert_eq!(report.trips, 0);
    assert!(report.safe_state_error.is_none(), "{report}");
    println!("service: {report}");
}
