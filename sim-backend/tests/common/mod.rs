//! Helpers of the process tests: spawning `eha-sim`, waiting for its ready line and exit.
#![allow(dead_code)]

use std::process::{Command, Stdio};
use std::time::Duration;

use eha_hal::shm::{ShmConfig, ShmMode};
use eha_test_support::ChildGuard;

/// Generous bounds for liveness on a loaded 2-core machine; never asserted as timings.
pub const READY_TIMEOUT: Duration = Duration::from_secs(30);
pub const EXIT_TIMEOUT: Duration = Duration::from_secs(30);

pub use eha_test_support::unique_instance;

pub fn shm_config(instance: &str, mode: ShmMode) -> ShmConfig {
    ShmConfig {
        instance: instance.to_string(),
        mode,
        resolution_m: 1e-7,
        connect_timeout: Duration::from_secs(20),
        sample_timeout: Duration::from_secs(10),
        max_volts: 10.0,
        spin: ShmConfig::DEFAULT_SPIN,
    }
}

/// A child process whose stdout lines can be waited for; killed and reaped on drop if still
/// running.
pub type Proc = ChildGuard;

/// Starts `cmd` with its stdout as lines (stderr inherited).
pub fn spawn(mut cmd: Command) -> Proc {
    ChildGuard::spawn_with_lines(cmd.stderr(Stdio::inherit()))
}

/// Starts `eha-sim` with these arguments and waits until it is ready.
pub fn spawn_sim(instance: &str, mode: &str, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_eha-sim"));
    cmd.args(["--instance", instance, "--mode", mode])
        .args(extra);
    if std::env::var_os("RUST_LOG").is_none() {
        cmd.env("RUST_LOG", "warn");
    }
    let mut p = spawn(cmd);
    let line = p.wait_line("eha-sim ready", READY_TIMEOUT);
    assert_eq!(
        line,
        format!("eha-sim ready instance={instance} mode={mode}")
    );
    p
}
