//! One behaviour suite run against every backend of the simulated rig: the in-process
//! `InProcessRig` and `ShmRig` talking to an `eha-sim` process. Both must agree on the
//! lifecycle rules, the lockstep period semantics and the error kinds.

mod common;

use common::{EXIT_TIMEOUT, shm_config, spawn_sim, unique_instance};
use eha_hal::shm::{ShmMode, ShmRig};
use eha_hal::{ErrorKind, LifecycleState, Rig};
use eha_sim::dac::Dac;
use eha_sim::{InProcessRig, SimRigConfig};

fn kind<T: std::fmt::Debug, E: eha_hal::Error>(r: Result<T, E>) -> ErrorKind {
    r.expect_err("expected an error").kind()
}

fn lockstep_conformance<R: Rig>(rig: &mut R) {
    let lsb = Dac::new(16, 10.0).unwrap().lsb();
    assert_eq!(rig.state(), LifecycleState::Unconfigured);
    assert_eq!(kind(rig.read()), ErrorKind::NotActive);
    assert_eq!(kind(rig.write(1.0)), ErrorKind::NotActive);
    assert_eq!(kind(rig.activate()), ErrorKind::NotActive);
    rig.write_safe().unwrap();

    // Configured: sample 0 exists, reading twice is the same period.
    rig.configure().unwrap();
    assert_eq!(rig.state(), LifecycleState::Inactive);
    let s0 = rig.read().unwrap();
    assert_eq!((s0.seq, s0.t, s0.position), (0, 0.0, 0.0));
    assert_eq!(rig.read().unwrap().seq, 0);
    assert_eq!(rig.truth().unwrap().seq, 0);

    // Inactive: no moving, but the safe command ends the period.
    assert_eq!(kind(rig.write(1.0)), ErrorKind::NotActive);
    rig.write_safe().unwrap();
    assert_eq!(rig.read().unwrap().seq, 1);
    assert_eq!(rig.truth().unwrap().u_applied, 0.0);

    rig.activate().unwrap();
    assert_eq!(rig.state(), LifecycleState::Active);
    // Truth never runs ahead of the last sample read.
    rig.write(1.0).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert_eq!(rig.truth().unwrap().seq, 1);
    assert_eq!(rig.read().unwrap().seq, 2);
    assert_eq!(rig.truth().unwrap().seq, 2);
    assert_eq!(kind(rig.write(f64::NAN)), ErrorKind::InvalidData);
    rig.write(2.0).unwrap();
    // One command per period; the safe command after it changes nothing.
    assert_eq!(kind(rig.write(3.0)), ErrorKind::InvalidData);
    rig.write_safe().unwrap();
    let s3 = rig.read().unwrap();
    assert_eq!(s3.seq, 3);
    let t3 = rig.truth().unwrap();
    assert_eq!(t3.seq, 3);
    assert_eq!(t3.u_applied, Dac::new(16, 10.0).unwrap().output(2.0));

    // Commands beyond the range are clamped, then saturate at the DAC's full scale.
    rig.write(1e6).unwrap();
    rig.read().unwrap();
    assert_eq!(rig.truth().unwrap().u_applied, 10.0 - lsb);
    rig.write(-1e6).unwrap();
    rig.read().unwrap();
    assert_eq!(rig.truth().unwrap().u_applied, -10.0);

    rig.deactivate().unwrap();
    assert_eq!(rig.state(), LifecycleState::Inactive);
    assert_eq!(kind(rig.write(1.0)), ErrorKind::NotActive);

    // Configuring again starts a new run at seq 0, at rest.
    rig.configure().unwrap();
    let again = rig.read().unwrap();
    assert_eq!((again.seq, again.position), (0, 0.0));
    assert_eq!(rig.truth().unwrap().x, 0.0);

    rig.shutdown().unwrap();
    assert_eq!(rig.state(), LifecycleState::Finalized);
    assert_eq!(kind(rig.read()), ErrorKind::NotActive);
    assert_eq!(kind(rig.write_safe()), ErrorKind::NotActive);
    assert_eq!(kind(rig.configure()), ErrorKind::NotActive);
    rig.shutdown().unwrap();
}

#[test]
fn in_process_rig_conforms() {
    let mut rig = InProcessRig::new(SimRigConfig::default()).unwrap();
    lockstep_conformance(&mut rig);
}

#[test]
fn shm_rig_conforms() {
    let instance = unique_instance("conf");
    let mut sim = spawn_sim(&instance, "lockstep", &[]);
    let mut rig = ShmRig::connect(shm_config(&instance, ShmMode::Lockstep)).unwrap();
    lockstep_conformance(&mut rig);
    assert!(sim.wait_exit(EXIT_TIMEOUT).success());
}
