//! `[backend] kind = "sim"`: starts `eha-sim` when `backend.sim.spawn` says so and connects
//! to it over iceoryx2 shared memory ([`ShmRig`]).

use std::path::Path;
use std::time::Duration;

use eha_config::{Config, SimMode};
use eha_hal::Lifecycle;
use eha_hal::shm::{ShmConfig, ShmMode, ShmRig};

use crate::rt;
use crate::run::RunError;
use crate::sim_process::{self, SimProcess};

/// Starts the simulator when `backend.sim.spawn` says so (`sim_bin`, default: next to this
/// executable; it reads `config_path`), connects to it over shared memory, and configures and
/// activates the rig: I/O open, zero pump speed. Shared by a run and the service.
pub fn connect(
    config: &Config,
    config_path: &Path,
    sim_bin: Option<&Path>,
) -> Result<(Option<SimProcess>, ShmRig), RunError> {
    let sim_cfg = &config.backend.sim;
    let connect_timeout = Duration::from_millis(sim_cfg.connect_timeout_ms);
    let sim = if sim_cfg.spawn {
        let bin = sim_bin
            .map(Path::to_path_buf)
            .unwrap_or_else(sim_process::default_sim_binary);
        tracing::info!(
            "starting {} (instance {}, {})",
            bin.display(),
            sim_cfg.instance,
            sim_cfg.mode.name()
        );
        // The CPU next to the loop's, when there is one.
        let sim_cpu = config
            .control_loop
            .cpu
            .filter(|_| rt::available_cpus() > 1)
            .map(|c| if c == 0 { 1 } else { c - 1 });
        Some(SimProcess::start(
            &bin,
            config_path,
            &sim_cfg.instance,
            sim_cfg.mode.name(),
            sim_cpu,
            connect_timeout,
        )?)
    } else {
        None
    };

    let lockstep = sim_cfg.mode == SimMode::Lockstep;
    let mut rig = ShmRig::connect(ShmConfig {
        instance: sim_cfg.instance.clone(),
        mode: if lockstep {
            ShmMode::Lockstep
        } else {
            ShmMode::Realtime
        },
        resolution_m: config.sensor.resolution,
        connect_timeout,
        sample_timeout: Duration::from_millis(sim_cfg.sample_timeout_ms),
        max_volts: config.actuator.max_volts,
        spin: Duration::from_micros(sim_cfg.spin_us),
    })
    .map_err(|e| RunError::Rig(e.to_string()))?;
    rig.configure()
        .map_err(|e| RunError::Rig(format!("configure: {e}")))?;
    rig.activate()
        .map_err(|e| RunError::Rig(format!("activate: {e}")))?;
    Ok((sim, rig))
}
