//! `ehactl`: the operator's command line for `ehad serve`, over its control socket.
//!
//! Exit status: 0 done; 1 the daemon refused or failed the request (its reason is printed);
//! 2 bad usage or parameters; 3 the daemon could not be reached or answered nonsense.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use eha_config::{Config, ReferenceConfig};
use eha_daemon::control_plane::{Client, ClientError, OperatorCommand};

#[path = "ehactl/plot_file.rs"]
mod plot_file;
#[path = "ehactl/show.rs"]
mod show;

/// Operate the eha control daemon (`ehad serve`) through its control socket.
#[derive(Debug, Parser)]
#[command(name = "ehactl", version)]
struct Cli {
    /// The daemon's socket. Default: $EHA_SOCKET, else `[control] socket` of --config, else
    /// of the shipped configuration (/run/eha/ehad.sock).
    #[arg(long, global = true, value_name = "PATH")]
    socket: Option<PathBuf>,
    /// Configuration whose `[control] socket` to use.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print the daemon's answer as JSON.
    #[arg(long, global = true)]
    json: bool,
    /// The user the daemon runs as: answers are trusted only from a server running as root,
    /// as this user or as yourself. Default: $EHA_SERVER_USER, else `[control] service_user`
    /// of --config or the shipped configuration (eha). A name or a numeric uid.
    #[arg(long, global = true, value_name = "USER")]
    server_user: Option<String>,
    /// How long to wait for an answer [s].
    #[arg(long, global = true, value_name = "SECONDS", default_value_t = 10.0)]
    timeout: f64,
    #[command(subcommand)]
    verb: Verb,
}

#[derive(Debug, Subcommand)]
enum Verb {
    /// The rig's state, position, controller, reference, scheduling and recording.
    Status,
    /// Live values, one line per sample, until interrupted (or --count samples).
    Watch {
        /// Samples per second (at most 1000).
        #[arg(long, default_value_t = 10.0)]
        hz: f64,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
    },
    /// Apply the controller's output (from inactive).
    Arm,
    /// Back to zero pump speed, controller output no longer applied.
    Disarm,
    /// Latch the emergency stop: the rig goes to the safe state at once.
    Estop,
    /// Clear a fault and unlatch the e-stop (refused while the cause persists).
    Reset,
    /// The controller bank.
    #[command(subcommand)]
    Controller(ControllerVerb),
    /// The reference the rig follows.
    #[command(subcommand)]
    Reference(ReferenceVerb),
    /// Gains files.
    #[command(subcommand)]
    Gains(GainsVerb),
    /// Recording of every loop period to CSV (and MCAP).
    #[command(subcommand)]
    Record(RecordVerb),
    /// Loop statistics: lateness histogram, overruns, per-tick compute, trips.
    Stats,
    /// The last trips, oldest first, with tick, reason and measured values.
    Trips,
    /// Safe state, finish recordings and stop the daemon.
    Shutdown,
    /// Draw a recording (CSV) as the thesis-style figure (SVG).
    Plot {
        /// The recording's CSV file.
        file: PathBuf,
        /// The SVG to write. Default: FILE with the extension .svg.
        #[arg(long, value_name = "SVG")]
        out: Option<PathBuf>,
        /// Heading of the figure. Default: the file name.
        #[arg(long)]
        title: Option<String>,
    },
}

#[derive(Debug, Subcommand)]
enum ControllerVerb {
    /// The controllers the daemon can switch to.
    List,
    /// Switch bumplessly to NAME at the next tick.
    Set {
        name: String,
        /// Build it from this gains file (written by eha-synth) first.
        #[arg(long, value_name = "FILE")]
        gains: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum ReferenceVerb {
    /// Start a new reference from the current position at the next tick.
    #[command(subcommand)]
    Set(ReferenceKind),
    /// Hold the reference at its current value.
    Stop,
}

// Levels and positions may be negative (0 is mid-stroke): `--amplitude -1` is a value, so
// every kind allows negative numbers.
#[derive(Debug, Subcommand)]
enum ReferenceKind {
    /// (D.4) scaled: --scale 0.2 is the 0.02 m version.
    #[command(allow_negative_numbers = true)]
    D4 {
        #[arg(long)]
        scale: f64,
    },
    /// Steps with quintic ramps: --steps T:LEVEL,T:LEVEL,... [s:m].
    #[command(allow_negative_numbers = true)]
    Steps {
        #[arg(long, value_name = "T:LEVEL,...", allow_hyphen_values = true)]
        steps: String,
        /// Ramp length [s].
        #[arg(long, default_value_t = 0.2)]
        ramp: f64,
    },
    /// r = A (1 - cos 2 pi f t).
    #[command(allow_negative_numbers = true)]
    Sine {
        /// A [m].
        #[arg(long)]
        amplitude: f64,
        /// f [Hz].
        #[arg(long)]
        freq: f64,
    },
    /// Stepped sines for a frequency response (Fig. 4.7).
    #[command(allow_negative_numbers = true)]
    SteppedSine {
        /// A [m].
        #[arg(long)]
        amplitude: f64,
        /// Frequencies [rad/s], comma separated.
        #[arg(long, value_name = "W,W,...")]
        freqs: String,
        /// Periods measured per frequency.
        #[arg(long, default_value_t = 5)]
        cycles: u32,
        /// Periods to settle before measuring.
        #[arg(long, default_value_t = 3)]
        settle_cycles: u32,
        /// At least this long to settle [s].
        #[arg(long, default_value_t = 0.0)]
        settle_s: f64,
    },
    /// A trajectory from a CSV file with columns t,r (and optional dr, d2r).
    Csv { file: PathBuf },
    /// A linear chirp r = A (1 - cos phi(t)): the frequency sweeps from F0 to F1 over
    /// DURATION, then runs on to the next whole turn and rests at 0.
    #[command(allow_negative_numbers = true)]
    Chirp {
        /// A [m].
        #[arg(long)]
        amplitude: f64,
        /// Start frequency [Hz].
        #[arg(long)]
        f0: f64,
        /// End frequency [Hz].
        #[arg(long)]
        f1: f64,
        /// Sweep length [s].
        #[arg(long)]
        duration: f64,
    },
}

#[derive(Debug, Subcommand)]
enum GainsVerb {
    /// Re-read the gains files the bank was built from and switch bumplessly.
    Reload,
}

#[derive(Debug, Subcommand)]
enum RecordVerb {
    /// Start recording.
    Start {
        /// The recording's name: NAME.csv (.mcap, .meta.json) in the daemon's `[recording]
        /// dir`; letters, digits, `-`, `_`, `.`, no `/`. Default: a time stamp.
        #[arg(long, visible_alias = "path", value_name = "NAME")]
        name: Option<String>,
    },
    /// Stop recording and print what was written.
    Stop,
}

/// What went wrong, and the exit status it gives.
enum Failure {
    Usage(String),
    Refused(String),
    Unreachable(String),
}

impl Failure {
    fn report(self) -> ExitCode {
        let (text, code) = match self {
            Failure::Usage(t) => (t, 2),
            Failure::Refused(t) => (t, 1),
            Failure::Unreachable(t) => (t, 3),
        };
        eprintln!("ehactl: {text}");
        ExitCode::from(code)
    }
}

fn from_client(verb: &str, e: ClientError) -> Failure {
    match e {
        ClientError::Refused(body) => Failure::Refused(format!("{verb}: {body}")),
        other => Failure::Unreachable(other.to_string()),
    }
}

fn socket_path(cli: &Cli) -> Result<PathBuf, Failure> {
    if let Some(p) = &cli.socket {
        return Ok(p.clone());
    }
    if let Some(p) = std::env::var_os("EHA_SOCKET").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let config = match &cli.config {
        Some(path) => Config::load(path).map_err(|e| Failure::Usage(e.to_string()))?,
        None => Config::embedded_default(),
    };
    Ok(PathBuf::from(config.control.socket))
}

/// The daemon resolves paths in its own working directory: send absolute ones.
fn absolute(what: &str, path: &Path, must_exist: bool) -> Result<PathBuf, Failure> {
    let abs = std::path::absolute(path)
        .map_err(|e| Failure::Usage(format!("{what} {}: {e}", path.display())))?;
    if must_exist && !abs.is_file() {
        return Err(Failure::Usage(format!(
            "{what} {}: no such file",
            abs.display()
        )));
    }
    Ok(abs)
}

fn parse_list(field: &str, text: &str) -> Result<Vec<f64>, Failure> {
    text.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>().map_err(|_| {
                Failure::Usage(format!(
                    "{field}: `{s}` is not a number (expected e.g. 1,2.5,10)"
                ))
            })
        })
        .collect()
}

fn parse_steps(text: &str) -> Result<Vec<[f64; 2]>, Failure> {
    let steps = text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|pair| {
            let bad = || {
                Failure::Usage(format!(
                    "--steps: `{pair}` is not T:LEVEL (expected e.g. 0.5:0.01,2:0)"
                ))
            };
            let (t, l) = pair.split_once(':').ok_or_else(bad)?;
            Ok([
                t.trim().parse().map_err(|_| bad())?,
                l.trim().parse().map_err(|_| bad())?,
            ])
        })
        .collect::<Result<Vec<_>, Failure>>()?;
    if steps.is_empty() {
        return Err(Failure::Usage(
            "--steps: no steps given (expected e.g. 0.5:0.01,2:0)".into(),
        ));
    }
    Ok(steps)
}

fn reference(kind: &ReferenceKind) -> Result<ReferenceConfig, Failure> {
    Ok(match kind {
        ReferenceKind::D4 { scale } => ReferenceConfig::D4 { scale: *scale },
        ReferenceKind::Steps { steps, ramp } => ReferenceConfig::QuasiStep {
            steps: parse_steps(steps)?,
            ramp: *ramp,
        },
        ReferenceKind::Sine { amplitude, freq } => ReferenceConfig::Sine {
            amplitude: *amplitude,
            freq_hz: *freq,
        },
        ReferenceKind::SteppedSine {
            amplitude,
            freqs,
            cycles,
            settle_cycles,
            settle_s,
        } => ReferenceConfig::SteppedSine {
            amplitude: *amplitude,
            freqs_rad_s: parse_list("--freqs", freqs)?,
            cycles: *cycles,
            settle_cycles: *settle_cycles,
            settle_s: *settle_s,
        },
        ReferenceKind::Csv { file } => ReferenceConfig::Csv {
            path: absolute("reference file", file, true)?
                .display()
                .to_string(),
        },
        ReferenceKind::Chirp {
            amplitude,
            f0,
            f1,
            duration,
        } => ReferenceConfig::Chirp {
            amplitude: *amplitude,
            f0_hz: *f0,
            f1_hz: *f1,
            duration: *duration,
        },
    })
}

/// The protocol request of a verb (`None` for verbs handled here: plot, watch).
fn command(verb: &Verb) -> Result<Option<OperatorCommand>, Failure> {
    Ok(Some(match verb {
        // The trips come with the status (`recent_trips`): no request of their own.
        Verb::Status | Verb::Trips => OperatorCommand::Status,
        Verb::Stats => OperatorCommand::Stats,
        Verb::Arm => OperatorCommand::Arm,
        Verb::Disarm => OperatorCommand::Disarm,
        Verb::Estop => OperatorCommand::Estop,
        Verb::Reset => OperatorCommand::Reset,
        Verb::Shutdown => OperatorCommand::Shutdown,
        Verb::Controller(ControllerVerb::List) => OperatorCommand::ControllerList,
        Verb::Controller(ControllerVerb::Set { name, gains }) => OperatorCommand::ControllerSet {
            name: name.clone(),
            gains: gains
                .as_ref()
                .map(|g| absolute("gains file", g, true))
                .transpose()?,
        },
        Verb::Reference(ReferenceVerb::Set(kind)) => OperatorCommand::ReferenceSet {
            reference: reference(kind)?,
        },
        Verb::Reference(ReferenceVerb::Stop) => OperatorCommand::ReferenceStop,
        Verb::Gains(GainsVerb::Reload) => OperatorCommand::GainsReload,
        Verb::Record(RecordVerb::Start { name }) => {
            OperatorCommand::RecordStart { path: name.clone() }
        }
        Verb::Record(RecordVerb::Stop) => OperatorCommand::RecordStop,
        Verb::Watch { .. } | Verb::Plot { .. } => return Ok(None),
    }))
}

fn connect(cli: &Cli) -> Result<Client, Failure> {
    if !(cli.timeout.is_finite() && cli.timeout > 0.0) {
        return Err(Failure::Usage(format!(
            "--timeout {}: expected a positive number of seconds",
            cli.timeout
        )));
    }
    let path = socket_path(cli)?;
    let client = Client::connect(&path, Some(Duration::from_secs_f64(cli.timeout)))
        .map_err(|e| Failure::Unreachable(e.to_string()))?;
    client
        .require_server(&trusted_uids(cli)?)
        .map_err(|e| Failure::Unreachable(e.to_string()))?;
    Ok(client)
}

/// Root, the service user (when it exists here) and the invoking user.
fn trusted_uids(cli: &Cli) -> Result<Vec<u32>, Failure> {
    let user = match (&cli.server_user, std::env::var("EHA_SERVER_USER")) {
        (Some(u), _) => u.clone(),
        (None, Ok(u)) if !u.is_empty() => u,
        _ => match &cli.config {
            Some(path) => {
                Config::load(path)
                    .map_err(|e| Failure::Usage(e.to_string()))?
                    .control
                    .service_user
            }
            None => Config::embedded_default().control.service_user,
        },
    };
    // SAFETY: geteuid has no preconditions.
    let mut uids = vec![0, unsafe { libc::geteuid() }];
    uids.extend(user.parse::<u32>().ok().or_else(|| user_uid(&user)));
    Ok(uids)
}

/// The uid of a user name, from the user database.
fn user_uid(name: &str) -> Option<u32> {
    let cname = std::ffi::CString::new(name).ok()?;
    // SAFETY: zeroed `passwd` is a valid out-parameter; the buffer outlives the call and
    // `result` points into `pwd` only.
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::passwd = std::ptr::null_mut();
    let mut buf = vec![0 as libc::c_char; 16 * 1024];
    let rc = unsafe {
        libc::getpwnam_r(
            cname.as_ptr(),
            &mut pwd,
            buf.as_mut_ptr(),
            buf.len(),
            &mut result,
        )
    };
    (rc == 0 && !result.is_null()).then_some(pwd.pw_uid)
}

fn watch(cli: &Cli, hz: f64, count: Option<u64>) -> Result<(), Failure> {
    let mut client = connect(cli)?;
    let cmd = OperatorCommand::Watch { hz, count };
    client.send(&cmd).map_err(|e| from_client("watch", e))?;
    let mut n = 0u64;
    if !cli.json {
        println!("{}", show::WATCH_HEADER);
    }
    while count.is_none_or(|c| n < c) {
        let (_, value) = client.read_reply().map_err(|e| from_client("watch", e))?;
        if cli.json {
            println!("{value}");
        } else {
            println!("{}", show::watch_line(&value));
        }
        n += 1;
    }
    Ok(())
}

fn run(cli: &Cli) -> Result<(), Failure> {
    match &cli.verb {
        Verb::Plot { file, out, title } => {
            return plot_file::plot(file, out.as_deref(), title.as_deref()).map_err(Failure::Usage);
        }
        Verb::Watch { hz, count } => return watch(cli, *hz, *count),
        _ => {}
    }
    let Some(cmd) = command(&cli.verb)? else {
        return Ok(());
    };
    let mut client = connect(cli)?;
    let value = client.call(&cmd).map_err(|e| from_client(cmd.name(), e))?;
    if let Verb::Trips = cli.verb {
        let trips = &value["recent_trips"];
        if cli.json {
            println!(
                "{}",
                serde_json::to_string_pretty(trips).unwrap_or_default()
            );
        } else {
            println!("{}", show::trips(trips));
        }
        return Ok(());
    }
    if cli.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&value).unwrap_or_else(|_| value.to_string())
        );
        return Ok(());
    }
    let text = match &cmd {
        OperatorCommand::Status => show::status(&value),
        OperatorCommand::Stats => show::stats(&value),
        OperatorCommand::ControllerList => show::controllers(&value),
        OperatorCommand::RecordStart { .. } => format!(
            "recording to {}",
            value["path"].as_str().unwrap_or("(unknown path)")
        ),
        OperatorCommand::RecordStop => show::recording_summary(&value),
        OperatorCommand::Arm => "armed".into(),
        OperatorCommand::Disarm => "disarmed".into(),
        OperatorCommand::Estop => "e-stop latched".into(),
        OperatorCommand::Reset => "reset: inactive".into(),
        OperatorCommand::ControllerSet { name, .. } => format!("switching to {name}"),
        OperatorCommand::ReferenceSet { .. } => "reference set".into(),
        OperatorCommand::ReferenceStop => "reference held".into(),
        OperatorCommand::GainsReload => "gains reloaded".into(),
        OperatorCommand::Shutdown => "shutting down".into(),
        _ => value.to_string(),
    };
    println!("{text}");
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => f.report(),
    }
}
