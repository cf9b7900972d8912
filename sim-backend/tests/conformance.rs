//! The HAL conformance suite (`eha_hal::conformance`) on both simulated backends: the
//! in-process `InProcessRig` and `ShmRig` talking to an `eha-sim` process, in lockstep (the
//! rig paces) and in real time (the loop keeps time). Then the simulator's own period
//! semantics, which are facts of this simulator rather than of every backend.

mod common;

use common::{EXIT_TIMEOUT, Proc, shm_config, spawn_sim, unique_instance};
use eha_hal::conformance::{self, Harness, Outcome};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::{ShmMode, ShmRig};
use eha_hal::{ErrorKind, LifecycleState, Rig};
use eha_sim::dac::Dac;
use eha_sim::{InProcessRig, SimRigConfig};

/// What a simulator shows from outside the HAL: the command its plant applied in the period
/// of the last sample (the truth), while the rig is open.
fn applied<R: Rig>(rig: &mut R) -> Option<f64> {
    if rig.state() == LifecycleState::Finalized {
        return None;
    }
    rig.read().ok()?;
    rig.truth_state().map(|t| t.u_applied)
}

struct InProcess;

impl Harness for InProcess {
    type Rig = InProcessRig;
    fn rig(&mut self) -> InProcessRig {
        InProcessRig::new(SimRigConfig::default()).unwrap()
    }
    fn applied_volts(&mut self, rig: &mut InProcessRig) -> Option<f64> {
        applied(rig)
    }
}

/// A new `eha-sim` per rig; the rig shuts it down (or the guard kills it).
struct Shm {
    mode: ShmMode,
    sims: Vec<Proc>,
}

impl Harness for Shm {
    type Rig = ShmRig;
    fn rig(&mut self) -> ShmRig {
        let instance = unique_instance("conf");
        let name = match self.mode {
            ShmMode::Lockstep => "lockstep",
            ShmMode::Realtime => "realtime",
        };
        self.sims.push(spawn_sim(&instance, name, &[]));
        ShmRig::connect(shm_config(&instance, self.mode)).unwrap()
    }
    /// Lockstep only: in real time the simulator applies a command at its own next period,
    /// which this harness would have to wait for.
    fn applied_volts(&mut self, rig: &mut ShmRig) -> Option<f64> {
        match self.mode {
            ShmMode::Lockstep => applied(rig),
            ShmMode::Realtime => None,
        }
    }
}

fn expect_ran(report: &conformance::Report, skipped: &[&str]) {
    for (name, outcome) in &report.cases {
        let should_skip = skipped.contains(name);
        assert_eq!(
            matches!(outcome, Outcome::Skipped(_)),
            should_skip,
            "{name}: {outcome:?}"
        );
    }
}

#[test]
fn in_process_rig_conforms() {
    let report = conformance::run(&mut InProcess);
    // A simulator has no enable output or e-stop input; after shutdown it cannot be seen.
    expect_ran(
        &report,
        &["safe_state_on_shutdown", "enable_output", "estop_input"],
    );
}

#[test]
fn shm_rig_in_lockstep_conforms() {
    let mut h = Shm {
        mode: ShmMode::Lockstep,
        sims: Vec::new(),
    };
    let report = conformance::run(&mut h);
    expect_ran(
        &report,
        &["safe_state_on_shutdown", "enable_output", "estop_input"],
    );
    for mut sim in h.sims {
        assert!(sim.wait_exit(EXIT_TIMEOUT).success());
    }
}

#[test]
fn shm_rig_in_real_time_conforms() {
    let mut h = Shm {
        mode: ShmMode::Realtime,
        sims: Vec::new(),
    };
    let report = conformance::run(&mut h);
    expect_ran(
        &report,
        &[
            "safe_state_on_deactivate",
            "safe_state_on_shutdown",
            "rig_pacing",
            "enable_output",
            "estop_input",
        ],
    );
    for mut sim in h.sims {
        assert!(sim.wait_exit(EXIT_TIMEOUT).success());
    }
}

fn kind<T: std::fmt::Debug, E: eha_hal::Error>(r: Result<T, E>) -> ErrorKind {
    r.expect_err("expected an error").kind()
}

/// One period on in lockstep.
fn step<R: Rig>(rig: &mut R) -> eha_hal::Sample {
    rig.rig_pacing().unwrap().await_period().unwrap();
    rig.read().unwrap()
}

/// The simulator's lockstep period: the command of a period reaches its plant through the
/// simulated 16-bit DAC, whose full scale clamps it.
fn simulator_lockstep_semantics<R: Rig>(rig: &mut R) {
    let dac = Dac::new(16, 10.0).unwrap();
    rig.configure().unwrap();
    let s0 = rig.read().unwrap();
    assert_eq!((s0.seq, s0.t, s0.position), (0, 0.0, 0.0));
    assert_eq!(rig.truth_state().unwrap().seq, 0);

    // Inactive: no moving, but the safe command ends the period.
    assert_eq!(kind(rig.write(1.0)), ErrorKind::NotActive);
    rig.write_safe().unwrap();
    assert_eq!(step(rig).seq, 1);
    assert_eq!(rig.truth_state().unwrap().u_applied, 0.0);

    rig.activate().unwrap();
    rig.write(2.0).unwrap();
    // One command per period; the safe command after it changes nothing.
    assert_eq!(kind(rig.write(3.0)), ErrorKind::InvalidData);
    rig.write_safe().unwrap();
    let s2 = step(rig);
    assert_eq!(s2.seq, 2);
    let t2 = rig.truth_state().unwrap();
    assert_eq!(t2.seq, 2);
    assert_eq!(t2.u_applied, dac.output(2.0));

    // Commands beyond the range are clamped, then saturate at the DAC's full scale.
    rig.write(1e6).unwrap();
    step(rig);
    assert_eq!(rig.truth_state().unwrap().u_applied, 10.0 - dac.lsb());
    rig.write(-1e6).unwrap();
    step(rig);
    assert_eq!(rig.truth_state().unwrap().u_applied, -10.0);

    // Configuring again starts a new run at seq 0, at rest.
    rig.deactivate().unwrap();
    rig.configure().unwrap();
    let again = rig.read().unwrap();
    assert_eq!((again.seq, again.position), (0, 0.0));
    assert_eq!(rig.truth_state().unwrap().x, 0.0);
    rig.shutdown().unwrap();
}

#[test]
fn in_process_rig_has_the_simulators_period_semantics() {
    let mut rig = InProcessRig::new(SimRigConfig::default()).unwrap();
    simulator_lockstep_semantics(&mut rig);
}

#[test]
fn shm_rig_has_the_simulators_period_semantics() {
    let instance = unique_instance("sem");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap();
    simulator_lockstep_semantics(&mut rig);
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}
