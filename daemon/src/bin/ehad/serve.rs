//! `ehad serve`: the loop as a service, operated through the control socket, with readiness
//! and watchdog notifications for systemd.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use eha_config::Config;
use eha_daemon::control_plane;
use eha_daemon::notify::{self, Notifier};
use eha_daemon::service::{ServeOptions, Service};

use super::RigArgs;

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    #[command(flatten)]
    rig: RigArgs,
    /// The control socket. Default: `[control] socket` of the configuration.
    #[arg(long, value_name = "PATH")]
    socket: Option<PathBuf>,
    /// Directory for recordings started without a path. Default: `[recording] dir`.
    #[arg(long, value_name = "DIR")]
    recording_dir: Option<PathBuf>,
}

/// Extra time, beyond the simulator's connect timeout, for the loop's first tick.
const FIRST_TICK_SLACK: Duration = Duration::from_secs(10);

/// The configuration with the command line's overrides; gains files are left to the service
/// (which applies them and re-reads them on `gains reload`).
fn load(args: &ServeArgs) -> Result<Config, String> {
    let rig = RigArgs {
        gains: None,
        ..args.rig.clone()
    };
    let mut config = super::load_rig(&rig)?;
    if let Some(socket) = &args.socket {
        config.control.socket = socket.display().to_string();
    }
    if let Some(dir) = &args.recording_dir {
        config.recording.dir = dir.display().to_string();
    }
    config.check("command line").map_err(|e| e.to_string())?;
    Ok(config)
}

/// Waits until the heartbeat moves past `from`: the loop has completed a tick.
fn first_tick(heartbeat: &AtomicU64, from: u64, stop: &AtomicBool, limit: Duration) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if heartbeat.load(Ordering::Acquire) != from {
            return true;
        }
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

pub fn main(args: &ServeArgs) -> ExitCode {
    if let Err(e) = eha_daemon::logging::init("info") {
        eprintln!("ehad serve: {e}");
        return ExitCode::from(2);
    }
    let config = match load(args) {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("ehad serve: {e}");
            eprintln!("ehad serve: {e}");
            return ExitCode::from(2);
        }
    };
    let signalled = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, signalled.clone()) {
            tracing::error!("cannot install the handler for signal {signal}: {e}");
            return ExitCode::FAILURE;
        }
    }
    let notifier = Notifier::from_env();
    let first_tick_limit =
        Duration::from_millis(config.backend.sim.connect_timeout_ms) + FIRST_TICK_SLACK;
    // The socket first: a second daemon on the same socket stops here, before the rig.
    let socket = match control_plane::bind(&config.control) {
        Ok(s) => s,
        Err(e) => {
            tracing::error!("ehad serve: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut options = ServeOptions::new(config, args.rig.sim_bin.clone());
    options.gains.extend(args.rig.gains.clone());
    let service = match Service::start(options) {
        Ok(s) => s,
        Err(e) => {
            tracing::error!("ehad serve: {e}");
            return ExitCode::FAILURE;
        }
    };
    let api = service.api();
    let heartbeat = service.heartbeat();
    // Set by `shutdown` (from ehactl) as well as below on a signal.
    let service_stop = service.stop_flag();
    let plane = match socket.serve(api.clone()) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("ehad serve: {e}");
            api.shutdown();
            let _ = service.wait();
            return ExitCode::FAILURE;
        }
    };

    // The service ends on its own after a `shutdown` request (or a fatal error).
    let (done_tx, done_rx) = mpsc::channel();
    let waiter = std::thread::Builder::new()
        .name("eha-serve-wait".into())
        .spawn(move || {
            let _ = done_tx.send(service.wait());
        });
    if let Err(e) = waiter {
        tracing::error!("ehad serve: cannot start a thread: {e}");
        api.shutdown();
        return ExitCode::FAILURE;
    }

    let watchdog_stop = Arc::new(AtomicBool::new(false));
    let mut watchdog = None;
    let start_beat = api.status().heartbeat;
    if first_tick(&heartbeat, start_beat, &signalled, first_tick_limit) {
        let status = api.status();
        let line = format!(
            "loop running ({}), controller {}, control socket {}",
            status.scheduling.policy,
            status.controller,
            plane.path().display()
        );
        tracing::info!("{line}");
        if let Some(n) = &notifier {
            n.ready(&line);
            watchdog = Some(notify::spawn_watchdog_probed(
                n.clone(),
                heartbeat.clone(),
                watchdog_stop.clone(),
                plane_probe(plane.path().to_path_buf(), n.watchdog_interval()),
            ));
        }
    } else if !signalled.load(Ordering::Relaxed) {
        tracing::error!(
            "ehad serve: the loop did not complete a tick within {first_tick_limit:?}; stopping"
        );
        signalled.store(true, Ordering::Relaxed);
    }

    let mut stopping = false;
    let result = loop {
        if !stopping && (signalled.load(Ordering::Relaxed) || service_stop.load(Ordering::Acquire))
        {
            stopping = true;
            tracing::info!("ehad serve: stopping");
            // Shutdown has begun: systemd no longer expects watchdog pings.
            if let Some(n) = &notifier {
                n.stopping();
            }
            api.shutdown();
        }
        match done_rx.recv_timeout(Duration::from_millis(20)) {
            Ok(r) => break Some(r),
            Err(mpsc::RecvTimeoutError::Disconnected) => break None,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
    };
    if !stopping && let Some(n) = &notifier {
        n.stopping();
    }
    watchdog_stop.store(true, Ordering::Release);
    if let Some(w) = watchdog {
        let _ = w.join();
    }
    plane.shutdown();
    match result {
        // A loop that died (panic) or a failed safe-state write: a failure for systemd's
        // Restart=on-failure. Trips are the supervisor doing its job.
        Some(Ok(report))
            if report.fault.is_some() || report.safe_state_error.is_some() || report.peer_lost =>
        {
            tracing::error!("ehad serve: stopped abnormally: {report}");
            ExitCode::FAILURE
        }
        Some(Ok(report)) => {
            tracing::info!("ehad serve: stopped: {report}");
            ExitCode::SUCCESS
        }
        Some(Err(e)) => {
            tracing::error!("ehad serve: {e}");
            ExitCode::FAILURE
        }
        None => {
            tracing::error!("ehad serve: the service ended without a result");
            ExitCode::FAILURE
        }
    }
}

/// A `status` round trip through the control socket, on a connection kept open between
/// probes (reopened after a failure), answered within half the watchdog interval.
fn plane_probe(
    socket: std::path::PathBuf,
    interval: Option<Duration>,
) -> impl FnMut() -> Result<(), String> + Send + 'static {
    use eha_daemon::control_plane::{Client, OperatorCommand};
    let timeout = interval.map_or(Duration::from_secs(5), |i| i / 2);
    let mut client: Option<Client> = None;
    move || {
        // A kept connection may have been closed as idle: one fresh try then.
        if let Some(mut c) = client.take()
            && c.call(&OperatorCommand::Status).is_ok()
        {
            client = Some(c);
            return Ok(());
        }
        let mut c = Client::connect(&socket, Some(timeout)).map_err(|e| e.to_string())?;
        c.call(&OperatorCommand::Status)
            .map_err(|e| e.to_string())?;
        client = Some(c);
        Ok(())
    }
}
