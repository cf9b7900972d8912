//! The loop's periods do not allocate: the calling thread's allocation count is the same for
//! a run of 100 periods and a run of 2000 (set-up and tear-down allocate the same in both).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::AtomicBool;

use eha_config::{Config, OverrunPolicy};
use eha_daemon::control_loop::{LoopSettings, run_on_current_thread};
use eha_daemon::{assemble, telemetry};
use eha_hal::Lifecycle;
use eha_sim::{InProcessRig, SimRigConfig};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by this thread while the loop ran `periods` periods.
fn loop_allocations(periods: u64) -> u64 {
    let config = Config::embedded_default();
    let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let parts = assemble::parts(&config).unwrap();
    let (producer, consumer) = telemetry::ring(4096);
    let settings = LoopSettings {
        period_ns: 1_000_000,
        periods,
        lockstep: true,
        max_volts: config.actuator.max_volts,
        overrun_policy: OverrunPolicy::Skip,
        priority: 80,
        cpu: None,
    };
    let stop = AtomicBool::new(false);
    let before = ALLOCATIONS.with(Cell::get);
    let outcome = run_on_current_thread(rig, parts, settings, producer, &stop);
    let after = ALLOCATIONS.with(Cell::get);
    assert!(outcome.fault.is_none(), "{:?}", outcome.fault);
    assert_eq!(outcome.stats.ticks, periods);
    drop((outcome, consumer));
    after - before
}

#[test]
fn the_loop_does_not_allocate_per_period() {
    let short = loop_allocations(100);
    let long = loop_allocations(2000);
    assert_eq!(
        short,
        long,
        "{} allocations in 1900 extra periods",
        long.saturating_sub(short)
    );
}
