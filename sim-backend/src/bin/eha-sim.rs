//! `eha-sim`: the simulated EHA rig as a process, served over iceoryx2 shared memory.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use eha_config::Config;
use eha_hal::shm::{ShmMode, protocol};
use eha_sim::{FaultSpec, ServeConfig, SimRig, SimRigConfig, SimServer, signal};
use tracing::info;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// One plant period per command (deterministic, faster than real time).
    Lockstep,
    /// Free-running on its own clock at the plant rate, holding the last command.
    Realtime,
}

/// The simulated EHA rig, served over iceoryx2 shared memory to ehad.
#[derive(Debug, Parser)]
#[command(name = "eha-sim", version)]
struct Cli {
    /// Rig configuration (the daemon's TOML file); default: the embedded sim.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Names the shared-memory services (overrides backend.sim.instance).
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Overrides backend.sim.mode.
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Sensor fault KIND@START[+LENGTH]: KIND nan, freeze or jump=METRES; START and LENGTH a
    /// period index (500) or seconds (0.5s). Repeatable.
    #[arg(long, value_name = "FAULT")]
    inject: Vec<FaultSpec>,
    /// Lockstep: exit when the connected client sends nothing for this long; 0: never
    /// (overrides backend.sim.peer_timeout_ms).
    #[arg(long, value_name = "MS")]
    peer_timeout_ms: Option<u64>,
    /// How often to look for a departed client [ms].
    #[arg(long, value_name = "MS", default_value_t = 100,
          value_parser = clap::value_parser!(u64).range(1..=60_000))]
    liveness_ms: u64,
    /// Lockstep: how long to poll for the next command before blocking on the wake-up event
    /// [us]; 0 blocks at once (overrides backend.sim.spin_us). Spinning shortens a period
    /// several times but burns CPU for up to this long per wait: use 0 when the daemon runs
    /// at SCHED_FIFO on this core.
    #[arg(long, value_name = "US",
          value_parser = clap::value_parser!(u64).range(0..=protocol::MAX_SPIN.as_micros() as u64))]
    spin_us: Option<u64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("eha-sim: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<(), String> {
    let config = match &cli.config {
        Some(path) => Config::load(path).map_err(|e| e.to_string())?,
        None => Config::embedded_default(),
    };
    let sim = &config.backend.sim;
    let instance = cli.instance.clone().unwrap_or_else(|| sim.instance.clone());
    if !protocol::is_valid_instance(&instance) {
        return Err(format!(
            "--instance {instance:?}: expected 1 to 64 characters from A-Z a-z 0-9 _ -"
        ));
    }
    let mode = match cli.mode {
        Some(Mode::Lockstep) => ShmMode::Lockstep,
        Some(Mode::Realtime) => ShmMode::Realtime,
        None => match sim.mode {
            eha_config::SimMode::Lockstep => ShmMode::Lockstep,
            eha_config::SimMode::Realtime => ShmMode::Realtime,
        },
    };
    let peer_timeout_ms = cli.peer_timeout_ms.unwrap_or(sim.peer_timeout_ms);
    let spin_us = cli.spin_us.unwrap_or(sim.spin_us);

    let mut rig_cfg = SimRigConfig::from_config(&config);
    rig_cfg.faults = cli.inject.clone();
    let rig = SimRig::new(rig_cfg).map_err(|e| format!("rig: {e}"))?;

    signal::install_stop_handler().map_err(|e| format!("installing signal handlers: {e}"))?;
    let mut server = SimServer::new(
        rig,
        ServeConfig {
            instance: instance.clone(),
            mode,
            peer_timeout: (peer_timeout_ms > 0).then(|| Duration::from_millis(peer_timeout_ms)),
            liveness_interval: Duration::from_millis(cli.liveness_ms),
            spin: Duration::from_micros(spin_us),
        },
    )
    .map_err(|e| e.to_string())?;

    let mode_name = mode.name();
    info!(%instance, mode = mode_name, faults = cli.inject.len(), spin_us, "serving");
    {
        // The line a parent process waits for; a closed stdout is not our problem.
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "eha-sim ready instance={instance} mode={mode_name}");
        let _ = out.flush();
    }
    server.run().map_err(|e| e.to_string())?;
    Ok(())
}
