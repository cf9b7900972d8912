//! The service in real time against `eha-sim` on its own clock: a manual check, ignored by
//! default because what it shows depends on the machine (run it on a quiet one with
//! `cargo test -p eha-daemon --test service_realtime -- --ignored --nocapture`). It arms, runs
//! a 5 mm sine for a few seconds and prints the loop's figures and any trip; it asserts only
//! what does not depend on timing.

mod service_common;

use std::process::Command;
use std::time::Duration;

use eha_config::{ReferenceConfig, SimMode};
use eha_daemon::service::SupervisorState;
use service_common::*;

#[test]
#[ignore = "real time: run by hand on a quiet machine"]
fn a_few_seconds_in_real_time() {
    let dir = tempfile::tempdir().unwrap();
    let instance = unique_instance("rt");
    let mut config = lockstep_config(dir.path(), &instance);
    config.backend.sim.mode = SimMode::Realtime;
    config.backend.sim.sample_timeout_ms = 1000;
    config.check("test").unwrap();
    let path = dir.path().join("rt.toml");
    std::fs::write(&path, config.to_toml_string()).unwrap();
    let mut sim = ChildGuard::spawn_with_lines(
        Command::new(eha_test_support::bin("eha-sim"))
            .arg("--config")
            .arg(&path)
            .args(["--mode", "realtime"]),
    );
    let line = sim.next_line(Duration::from_secs(30));
    assert!(line.starts_with("eha-sim ready"), "{line}");
    let (service, api) = serve(&config);
    api.arm().unwrap();
    api.set_reference(ReferenceConfig::Sine {
        amplitude: 0.005,
        freq_hz: 1.0,
    })
    .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    let status = api.status();
    let stats = api.stats();
    println!("status: {status:#?}");
    println!(
        "stats: {} ticks, {} overruns (max {} us), {} missed, {} stale samples, {} dropped; \
         lateness {:?} over {:?} us; compute p50/p99/max {:?} ns",
        stats.ticks,
        stats.overruns,
        stats.max_overrun_ns / 1000,
        stats.missed_periods,
        stats.stale_samples,
        stats.dropped_records,
        stats.lateness_counts,
        stats.lateness_bounds_us,
        stats.compute_ns
    );
    assert!(matches!(
        status.lifecycle,
        SupervisorState::Armed | SupervisorState::Fault
    ));
    api.shutdown();
    println!("{}", service.wait().unwrap());
    sim.kill();
}
