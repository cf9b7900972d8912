//! `ShmRig` in this process against the `eha-sim` binary in another, over real iceoryx2
//! shared memory. Every test uses its own instance name, so they run in parallel.

mod common;

use std::process::Command;
use std::time::Duration;

use common::{EXIT_TIMEOUT, READY_TIMEOUT, shm_config, spawn_sim, unique_instance};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::{ShmError, ShmMode, ShmRig};
use eha_hal::{
    Actuator, Error as _, ErrorKind, Lifecycle, LifecycleState, PositionSensor, Sample, TruthTap,
};
use eha_sim::{InProcessRig, SimRigConfig};

fn connect(instance: &str, mode: ShmMode) -> ShmRig {
    ShmRig::connect(shm_config(instance, mode)).expect("connect to eha-sim")
}

/// The next lockstep period's sample: wait for the simulator, then read.
fn next(rig: &mut ShmRig) -> Result<Sample, ShmError> {
    rig.await_period()?;
    rig.read()
}

/// 500 periods of a proportional law towards 10 mm: the piston gets there, every sample
/// has the next seq, and the truth matches the sample to the resolution.
#[test]
fn lockstep_closed_loop_moves_the_piston_with_contiguous_seqs() {
    let instance = unique_instance("loop");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = connect(&instance, ShmMode::Lockstep);
    assert_eq!(rig.state(), LifecycleState::Unconfigured);
    rig.configure().unwrap();
    rig.activate().unwrap();

    let target = 0.01;
    let mut s = rig.read().unwrap();
    assert_eq!(s.seq, 0);
    assert_eq!(s.position, 0.0);
    for k in 1..=500u64 {
        rig.write(2000.0 * (target - s.position)).unwrap();
        s = next(&mut rig).unwrap();
        assert_eq!(s.seq, k, "seq numbers must be contiguous");
        assert!((s.t - k as f64 * 1e-3).abs() < 1e-12);
        let truth = rig.truth().unwrap();
        assert_eq!(truth.seq, k);
        assert!((truth.x - s.position).abs() <= 0.5e-7 + 1e-15);
    }
    // Saturated at 10 V for the first ~0.08 s (0.137 m/s), then the integrating plant
    // settles on the target under P control.
    assert!((s.position - target).abs() < 2e-4, "x = {}", s.position);
    assert_eq!(rig.stale_samples(), 0);

    rig.shutdown().unwrap();
    assert_eq!(rig.state(), LifecycleState::Finalized);
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

/// The simulator behind shared memory and the in-process rig are the same model: the same
/// commands give the same samples, bit for bit.
#[test]
fn the_process_and_the_in_process_rig_agree_bit_for_bit() {
    let instance = unique_instance("same");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut shm = connect(&instance, ShmMode::Lockstep);
    let cfg = SimRigConfig::from_config(&eha_config::Config::embedded_default());
    let mut local = InProcessRig::new(cfg).unwrap();
    for rig in [&mut shm as &mut dyn RigDyn, &mut local] {
        rig.start();
    }
    for k in 0..300 {
        let u = 6.0 * (k as f64 * 0.02).sin();
        let a = shm.step(u);
        let b = local.step(u);
        assert_eq!(a, b, "period {k}");
    }
    shm.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

/// Object-safe shorthand for the agreement test.
trait RigDyn {
    fn start(&mut self);
    fn step(&mut self, u: f64) -> (u64, u64, f64);
}

impl<R: eha_hal::Rig> RigDyn for R {
    fn start(&mut self) {
        self.configure().map_err(|e| e.to_string()).unwrap();
        self.activate().map_err(|e| e.to_string()).unwrap();
    }
    fn step(&mut self, u: f64) -> (u64, u64, f64) {
        self.write(u).map_err(|e| e.to_string()).unwrap();
        if let Some(mut p) = self.rig_pacing() {
            p.await_period().map_err(|e| e.to_string()).unwrap();
        }
        let s = self.read().map_err(|e| e.to_string()).unwrap();
        (s.seq, s.t.to_bits(), s.position)
    }
}

/// Spin windows from none to longer than a period, on either side, and windows so short
/// that they run out while the peer is working (the waiter then drains and blocks just as
/// the answer comes): no wake-up is lost (the simulator only looks again after a wake-up,
/// the client would time out), and the samples are bit for bit those of the in-process rig.
#[test]
fn no_wake_up_is_lost_whatever_the_spin_windows() {
    let windows_us: [(u64, u64); 6] = [(0, 0), (0, 50), (50, 0), (1, 1), (3, 0), (0, 2)];
    let cfg = SimRigConfig::from_config(&eha_config::Config::embedded_default());
    for (client_us, sim_us) in windows_us {
        let instance = unique_instance("spin");
        let sim_spin = sim_us.to_string();
        // Liveness slices far longer than the sample timeout: a lost wake-up at the simulator
        // is not papered over by its periodic look at the entry.
        let mut sim = spawn_sim(
            &instance,
            "lockstep",
            &["--spin-us", &sim_spin, "--liveness-ms", "60000"],
        );
        let mut shm_cfg = shm_config(&instance, ShmMode::Lockstep);
        shm_cfg.spin = Duration::from_micros(client_us);
        shm_cfg.sample_timeout = Duration::from_secs(5);
        let mut shm = ShmRig::connect(shm_cfg).unwrap();
        let mut local = InProcessRig::new(cfg.clone()).unwrap();
        shm.start();
        local.start();
        for k in 0..2000u64 {
            let u = 8.0 * (k as f64 * 0.01).sin();
            let a = shm.step(u);
            assert_eq!(a.0, k + 1, "windows {client_us}/{sim_us} us: seq");
            assert_eq!(
                a,
                local.step(u),
                "windows {client_us}/{sim_us} us, period {k}"
            );
        }
        assert_eq!(shm.stale_samples(), 0);
        shm.shutdown().unwrap();
        assert!(sim.wait_exit(EXIT_TIMEOUT).success());
    }
}

#[test]
fn configure_again_replays_the_same_run() {
    let instance = unique_instance("replay");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = connect(&instance, ShmMode::Lockstep);
    let mut runs = Vec::new();
    for _ in 0..2 {
        rig.configure().unwrap();
        rig.activate().unwrap();
        let run: Vec<f64> = (0..200)
            .map(|k| {
                rig.write(if k < 100 { 4.0 } else { -3.0 }).unwrap();
                next(&mut rig).unwrap().position
            })
            .collect();
        rig.deactivate().unwrap();
        runs.push(run);
    }
    assert_eq!(runs[0], runs[1]);
    assert!(runs[0][199] != 0.0);
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn connecting_with_no_simulator_is_disconnected() {
    let instance = unique_instance("nobody");
    let mut cfg = shm_config(&instance, ShmMode::Lockstep);
    cfg.connect_timeout = Duration::from_millis(200);
    let e = ShmRig::connect(cfg).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    let msg = e.to_string();
    assert!(
        msg.contains(&format!("no simulator serving instance {instance}")),
        "{msg}"
    );
    assert!(msg.contains("is eha-sim running?"), "{msg}");
}

#[test]
fn bad_client_settings_are_refused_before_connecting() {
    let mut cfg = shm_config("has/slash", ShmMode::Lockstep);
    assert!(matches!(
        ShmRig::connect(cfg.clone()).unwrap_err(),
        ShmError::InvalidInstance { .. }
    ));
    cfg.instance = unique_instance("bad");
    cfg.resolution_m = 0.0;
    let e = ShmRig::connect(cfg.clone()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Other);
    assert!(e.to_string().contains("resolution_m"), "{e}");
    cfg.resolution_m = 1e-7;
    cfg.spin = Duration::from_millis(11);
    let e = ShmRig::connect(cfg).unwrap_err();
    assert!(
        matches!(e, ShmError::InvalidConfig { field: "spin", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("at most 0.01 s"), "{e}");
}

#[test]
fn a_client_of_the_other_mode_is_refused_with_a_clear_error() {
    let instance = unique_instance("mode");
    let mut sim = spawn_sim(&instance, "realtime", &[]);
    let e = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap_err();
    assert!(matches!(e, ShmError::ModeMismatch { .. }), "{e}");
    assert!(e.to_string().contains("backend.sim.mode"), "{e}");
    sim.signal(libc::SIGTERM);
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn a_second_client_is_refused_while_the_first_is_connected() {
    let instance = unique_instance("busy");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut first = connect(&instance, ShmMode::Lockstep);
    let e = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap_err();
    assert!(matches!(e, ShmError::InstanceBusy { .. }), "{e}");
    first.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn a_client_that_goes_away_without_shutdown_makes_the_sim_exit() {
    let instance = unique_instance("drop");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = connect(&instance, ShmMode::Lockstep);
    rig.configure().unwrap();
    drop(rig);
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

/// Run by `a_killed_client_makes_the_sim_exit` in a child process of the test binary.
#[test]
#[ignore = "helper: runs only as the child of a_killed_client_makes_the_sim_exit"]
fn helper_client_that_gets_killed() {
    let Ok(instance) = std::env::var("EHA_TEST_HELPER_INSTANCE") else {
        return;
    };
    let mut rig = connect(&instance, ShmMode::Lockstep);
    rig.configure().unwrap();
    rig.activate().unwrap();
    for _ in 0..10 {
        rig.write(1.0).unwrap();
        next(&mut rig).unwrap();
    }
    println!("helper connected");
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn a_killed_client_makes_the_sim_exit() {
    let instance = unique_instance("kill");
    let mut sim = spawn_sim(&instance, "lockstep", &["--peer-timeout-ms", "0"]);
    let mut helper = Command::new(std::env::current_exe().unwrap());
    helper
        .args([
            "--exact",
            "helper_client_that_gets_killed",
            "--ignored",
            "--nocapture",
        ])
        .env("EHA_TEST_HELPER_INSTANCE", &instance);
    let mut helper = common::spawn(helper);
    helper.wait_line("helper connected", READY_TIMEOUT);
    assert!(sim.is_running());
    helper.kill(); // SIGKILL: no destructor runs, the node is left dead.
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn sigterm_and_sigint_make_the_sim_exit_zero() {
    for (sig, mode) in [(libc::SIGTERM, "lockstep"), (libc::SIGINT, "realtime")] {
        let instance = unique_instance("sig");
        let mut sim = spawn_sim(&instance, mode, &[]);
        sim.signal(sig);
        assert!(sim.wait_exit(EXIT_TIMEOUT).success(), "{mode}");
    }
}

#[test]
fn lockstep_peer_timeout_makes_the_sim_exit() {
    let instance = unique_instance("idle");
    let mut sim = spawn_sim(&instance, "lockstep", &["--peer-timeout-ms", "300"]);
    let mut cfg = shm_config(&instance, ShmMode::Lockstep);
    cfg.sample_timeout = Duration::from_millis(500);
    let mut rig = ShmRig::connect(cfg).unwrap();
    rig.configure().unwrap();
    // Connected, then silent: the simulator gives up on its own.
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
    // The client learns it on its next wait.
    rig.activate().unwrap();
    rig.write(0.0).unwrap();
    let e = next(&mut rig).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
}

#[test]
fn realtime_mode_free_runs_and_read_never_blocks() {
    let instance = unique_instance("rt");
    let mut sim = spawn_sim(&instance, "realtime", &[]);
    let mut rig = connect(&instance, ShmMode::Realtime);
    rig.configure().unwrap();
    let first = rig.read().unwrap();
    rig.activate().unwrap();
    rig.write(5.0).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let later = rig.read().unwrap();
    assert!(later.seq > first.seq, "{first:?} -> {later:?}");
    // Reading again at once gives the same or a newer sample, never an older one.
    let again = rig.read().unwrap();
    assert!(again.seq >= later.seq);
    // The held 5 V moved the piston forward.
    assert!(later.position > 0.0, "{later:?}");
    let truth = rig.truth().unwrap();
    assert!(
        truth.u_applied > 4.99 && truth.u_applied < 5.01,
        "{truth:?}"
    );
    rig.deactivate().unwrap();
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

#[test]
fn injected_nan_reaches_the_client_as_nan() {
    let instance = unique_instance("nan");
    let mut sim = spawn_sim(&instance, "lockstep", &["--inject", "nan@5+2"]);
    let mut rig = connect(&instance, ShmMode::Lockstep);
    rig.configure().unwrap();
    rig.activate().unwrap();
    for k in 1..=10u64 {
        rig.write(0.0).unwrap();
        let s = next(&mut rig).unwrap();
        assert_eq!(s.position.is_nan(), (5..7).contains(&k), "seq {k}: {s:?}");
    }
    rig.shutdown().unwrap();
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}

fn sim_with(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_eha-sim"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_command_lines_fail_with_a_message_and_no_panic() {
    let cases: [(&[&str], &str); 7] = [
        (&["--mode", "bogus"], "bogus"),
        (&["--inject", "smoke@1"], "unknown fault kind"),
        (
            &["--config", "/nonexistent/eha.toml"],
            "cannot read config file",
        ),
        (&["--instance", "a/b"], "--instance"),
        (&["--liveness-ms", "0"], "liveness-ms"),
        (&["--spin-us", "10001"], "spin-us"),
        (&["--spin-us", "fast"], "spin-us"),
    ];
    for (args, needle) in cases {
        let out = sim_with(args);
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?}: no ready line on failure");
    }
}

#[test]
fn a_second_simulator_for_the_same_instance_is_refused() {
    let instance = unique_instance("twice");
    let mut first = spawn_sim(&instance, "lockstep", &[]);
    let out = sim_with(&["--instance", &instance, "--mode", "lockstep"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("already served"), "{stderr}");
    first.signal(libc::SIGTERM);
    assert!(first.wait_exit(EXIT_TIMEOUT).success());
}

/// A simulator killed mid-run: the client learns it on its next wait (not a plain timeout),
/// and a new simulator for the same instance reclaims what the dead one left behind.
#[test]
fn a_killed_simulator_is_reported_and_replaced() {
    let instance = unique_instance("simkill");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut cfg = shm_config(&instance, ShmMode::Lockstep);
    cfg.sample_timeout = Duration::from_millis(500);
    let mut rig = ShmRig::connect(cfg.clone()).unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    rig.write(1.0).unwrap();
    next(&mut rig).unwrap();
    sim.kill();
    rig.write(1.0).unwrap();
    let e = next(&mut rig).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    assert!(matches!(e, ShmError::SimulatorGone { .. }), "{e}");
    drop(rig);

    let mut again = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = ShmRig::connect(cfg).unwrap();
    rig.configure().unwrap();
    assert_eq!(rig.read().unwrap().seq, 0);
    rig.shutdown().unwrap();
    assert!(again.wait_exit(EXIT_TIMEOUT).success());
}
