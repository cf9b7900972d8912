//! The HAL hot path (`await_period`, `read`, `write`, `truth`) of `ShmRig` must not allocate: counted by a
//! global allocator, per thread, over thousands of periods against a real `eha-sim`.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use common::{shm_config, spawn_sim, unique_instance};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::{ShmMode, ShmRig};
use eha_hal::{Actuator, Lifecycle, PositionSensor, TruthTap};

struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn periods(rig: &mut ShmRig, n: usize, pause: Option<Duration>) -> u64 {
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
    allocations()
}

#[test]
fn lockstep_read_write_truth_do_not_allocate() {
    let instance = unique_instance("alloc");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let before = periods(&mut rig, 200, None); // warm-up: connections, lazy statics
    let after = periods(&mut rig, 3000, None);
    assert_eq!(after - before, 0, "allocations in 3000 lockstep periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit().success());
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
    let before = periods(&mut rig, 200, None);
    let after = periods(&mut rig, 3000, None);
    assert_eq!(after - before, 0, "allocations in 3000 lockstep periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit().success());
}

#[test]
fn realtime_read_write_truth_do_not_allocate() {
    let instance = unique_instance("alloc_rt");
    let mut sim = spawn_sim(&instance, "realtime", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Realtime)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let pause = Some(Duration::from_micros(500));
    let before = periods(&mut rig, 200, pause);
    let after = periods(&mut rig, 1000, pause);
    assert_eq!(after - before, 0, "allocations in 1000 real-time periods");
    rig.shutdown().unwrap();
    assert!(sim.wait_exit().success());
}
