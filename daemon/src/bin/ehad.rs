//! `ehad`: runs the control loop against the configured rig and reports the run.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use eha_config::{Config, ControllerKind, SimMode};
use eha_daemon::control_loop::{ControllerBank, SwitchAt, schedule};
use eha_daemon::run::{RunOptions, run};

#[path = "ehad/serve.rs"]
mod serve;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Mode {
    Lockstep,
    Realtime,
}

/// The eha control daemon: runs the fixed-rate loop against the rig, records the run to
/// CSV, prints the metrics and writes a plot. `ehad serve` runs it as a service instead.
#[derive(Debug, Parser)]
#[command(version, about, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Sub>,
    #[command(flatten)]
    rig: RigArgs,
    /// Length of the run [s].
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Directory for the run's CSV, plot, summary and config. Default: runs/<time>-<controller>.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Switch to controller NAME at time T [s] (tick round(T / Ts)), bumplessly; repeatable.
    /// Every controller the configuration can build is ready before the run starts.
    #[arg(long = "switch", value_name = "T:NAME")]
    switches: Vec<String>,
    /// Print the summary as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Run as a service: the loop runs until shutdown under the safety supervisor, operated
    /// with `ehactl` over the control socket; readiness and watchdog for systemd.
    Serve(serve::ServeArgs),
}

/// What both the run and the service take: the rig and the controller to start with.
#[derive(Debug, Clone, clap::Args)]
struct RigArgs {
    /// Rig configuration (TOML). Default: the built-in simulated rig.
    #[arg(short, long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// lockstep: the simulator advances one period per command (fast, deterministic);
    /// realtime: the loop runs on the clock.
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Controller to start with (hinf_pi_ff, pid, h2, rsmc, wang_smc).
    #[arg(long, value_name = "NAME")]
    controller: Option<String>,
    /// Gains file written by eha-synth; selects its controller. Refused when it was designed
    /// for another plant.
    #[arg(long, value_name = "FILE")]
    gains: Option<PathBuf>,
    /// Shared-memory instance name of the simulator.
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Connect to an already running eha-sim instead of starting one.
    #[arg(long)]
    no_spawn_sim: bool,
    /// The eha-sim binary to start. Default: next to ehad.
    #[arg(long, value_name = "PATH")]
    sim_bin: Option<PathBuf>,
    /// How long to wait for the simulator [ms].
    #[arg(long, value_name = "MS")]
    connect_timeout_ms: Option<u64>,
}

/// The configuration with the command line's overrides, checked.
fn load_rig(rig: &RigArgs) -> Result<Config, String> {
    let mut config = match &rig.config {
        Some(path) => Config::load(path).map_err(|e| e.to_string())?,
        None => Config::embedded_default(),
    };
    if let Some(mode) = rig.mode {
        config.backend.sim.mode = match mode {
            Mode::Lockstep => SimMode::Lockstep,
            Mode::Realtime => SimMode::Realtime,
        };
    }
    if let Some(name) = &rig.controller {
        config.controller.kind = ControllerKind::from_name(name).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &rig.gains {
        let file = eha_config::GainsFile::load(path).map_err(|e| e.to_string())?;
        config
            .apply_gains(&file, &path.display().to_string())
            .map_err(|e| e.to_string())?;
    }
    if let Some(instance) = &rig.instance {
        config.backend.sim.instance = instance.clone();
    }
    if rig.no_spawn_sim {
        config.backend.sim.spawn = false;
    }
    if let Some(ms) = rig.connect_timeout_ms {
        config.backend.sim.connect_timeout_ms = ms;
    }
    Ok(config)
}

fn load(cli: &Cli) -> Result<Config, String> {
    let mut config = load_rig(&cli.rig)?;
    if let Some(d) = cli.duration {
        config.run.duration = d;
    }
    config.check("command line").map_err(|e| e.to_string())?;
    Ok(config)
}

/// The --switch values, checked against the controllers this configuration builds and the
/// length of the run before anything starts.
fn switches(cli: &Cli, config: &Config) -> Result<Vec<SwitchAt>, String> {
    let parsed = cli
        .switches
        .iter()
        .map(|s| s.parse::<SwitchAt>().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    if !parsed.is_empty() {
        let bank = ControllerBank::from_config(config).map_err(|e| e.to_string())?;
        let periods = (config.run.duration * config.control_loop.rate_hz).round() as u64;
        schedule::resolve(&parsed, &bank, config.period(), periods).map_err(|e| e.to_string())?;
    }
    Ok(parsed)
}

fn default_out_dir(config: &Config) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from(&config.run.out_dir).join(format!("{secs}-{}", config.controller.kind.name()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(Sub::Serve(args)) = &cli.command {
        return serve::main(args);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let loaded = load(&cli).and_then(|c| switches(&cli, &c).map(|s| (c, s)));
    let (config, switches) = match loaded {
        Ok(c) => c,
        Err(e) => {
            eprintln!("ehad: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, stop.clone()) {
            eprintln!("ehad: cannot install the handler for signal {signal}: {e}");
            return ExitCode::FAILURE;
        }
    }
    let out_dir = cli.out.clone().unwrap_or_else(|| default_out_dir(&config));
    let opts = RunOptions {
        config,
        out_dir,
        sim_bin: cli.rig.sim_bin.clone(),
        switches,
    };
    match run(&opts, stop) {
        Ok(summary) => {
            if cli.json {
                match serde_json::to_string_pretty(&summary) {
                    Ok(s) => println!("{s}"),
                    Err(e) => eprintln!("ehad: {e}"),
                }
            } else {
                println!("{summary}");
            }
            if let Some(fault) = &summary.fault {
                // The table on stdout says it too; stderr is where a script or journal looks.
                eprintln!("ehad: the run ended in a fault: {fault}");
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("ehad: {e}");
            ExitCode::FAILURE
        }
    }
}
