//! The loop's periods do not allocate: the calling thread's allocation count is the same for
//! a run of 100 periods and a run of 2000 (set-up and tear-down allocate the same in both),
//! and the same for a run without switches and one that switches controllers many times
//! (scheduled switches through all five, a request to a bank entry and a freshly built
//! controller handed in from outside).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::AtomicBool;

use eha_config::{Config, ControllerKind, H2Config, OverrunPolicy, StateSpaceConfig};
use eha_daemon::control_loop::schedule::{self, SwitchAt};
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

/// Every controller buildable: a hand-made H2 pair (first-order reference model, PI on e2).
fn config_with_h2() -> Config {
    let mut config = Config::embedded_default();
    let one = |v: f64| vec![vec![v]];
    config.controller.h2 = Some(H2Config {
        reference_model: StateSpaceConfig {
            a: one(0.9),
            b: one(0.1),
            c: one(1.0),
            d: one(0.0),
        },
        feedback: StateSpaceConfig {
            a: one(1.0),
            b: one(1.0),
            c: one(20.0),
            d: one(2000.0),
        },
    });
    config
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
    assert_eq!(outcome.stats.switches, expected_switches);
    assert_eq!(outcome.stats.ignored_switches, 0);
    // The pid the fresh one replaced came back out, to be dropped here.
    assert_eq!(handle.collect(), usize::from(switching));
    drop((outcome, consumer));
    after - before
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
