//! The HAL hot path (`await_period`, `read`, `write`, `truth`) of `ShmRig` must not allocate:
//! counted by a global allocator, per thread, over thousands of periods against a real `eha-sim`.

mod common;

use std::time::Duration;

use common::{EXIT_TIMEOUT, shm_config, spawn_sim, unique_instance};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::{ShmMode, ShmRig};
use eha_hal::{Actuator, Lifecycle, PositionSensor, TruthTap};
use eha_test_support::{CountingAllocator, count_allocations};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn periods(rig: &mut ShmRig, n: usize, pause: Option<Duration>) {
    let mut x = 0.0;
    for _ in 0..n {
        rig.await_period().unwrap();
        let s = rig.read().unwrap();
        if s.position.is_finite() {
            x = s.position;
        }
        rig.write(500.0 * (0.002 - x)).unwrap();
        std::hint::black_box(rig.truth());
        if let Some(p) = pause {
            std::thread::sleep(p);
        }
    }
}

#[test]
fn lockstep_read_write_truth_do_not_allocate() {
    let instance = unique_instance("alloc");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    periods(&mut rig, 200, None); // warm-up: connections, lazy statics
    let ((), allocations) = count_allocations(|| periods(&mut rig, 3000, None));
    assert_eq!(allocations, 0, "allocations in 3000 lockstep periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

/// A client window far shorter than the simulator's answer, against a simulator that blocks:
/// most waits spin out, drain the stale wake-up and block, and that path must not allocate
/// either.
#[test]
fn lockstep_waits_that_spin_out_and_block_do_not_allocate() {
    let instance = unique_instance("alloc_block");
    let mut sim = spawn_sim(&instance, "lockstep", &["--spin-us", "0"]);
    let mut cfg = shm_config(&instance, ShmMode::Lockstep);
    cfg.spin = Duration::from_micros(1);
    let mut rig = ShmRig::connect(cfg).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    periods(&mut rig, 200, None);
    let ((), allocations) = count_allocations(|| periods(&mut rig, 3000, None));
    assert_eq!(allocations, 0, "allocations in 3000 lockstep periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn realtime_read_write_truth_do_not_allocate() {
    let instance = unique_instance("alloc_rt");
    let mut sim = spawn_sim(&instance, "realtime", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Realtime)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let pause = Some(Duration::from_micros(500));
    periods(&mut rig, 200, pause);
    let ((), allocations) = count_allocations(|| periods(&mut rig, 1000, pause));
    assert_eq!(allocations, 0, "allocations in 1000 real-time periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}
