//! `ehad serve` as a real process for the operator, security and notify tests: a private
//! socket, recording directory and shared-memory instance per daemon; lockstep so runs are
//! fast and deterministic.
#![allow(dead_code)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use eha_config::{Config, SimMode};
use eha_daemon::control_plane::{Client, OperatorCommand};
use eha_tests::{ChildGuard, bin, unique_instance};

/// Upper bound on waits for a process to come up or go down: a hang guard, not a measurement.
pub const PATIENCE: Duration = Duration::from_secs(60);

/// How a daemon is started.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// `[control]` groups (numeric gids or names); None: the shipped ones.
    pub operator_group: Option<String>,
    pub viewer_group: Option<String>,
    pub max_request_bytes: Option<usize>,
    /// `backend.sim.sample_timeout_ms`.
    pub sample_timeout_ms: Option<u64>,
    /// Start eha-sim here and pass --no-spawn-sim (so the test knows its pid).
    pub own_sim: bool,
    /// `eha-sim --inject` faults (with `own_sim`), e.g. `nan@3000+500`.
    pub sim_faults: Vec<String>,
    /// Extra environment for ehad (NOTIFY_SOCKET, WATCHDOG_USEC, ...).
    pub env: Vec<(String, String)>,
    /// `[control] reference_dirs`, `gains_dirs`, `idle_timeout_s`.
    pub reference_dirs: Option<Vec<String>>,
    pub gains_dirs: Option<Vec<String>>,
    pub idle_timeout_s: Option<u64>,
    /// `backend.sim.on_peer_loss`; None: the shipped default (exit).
    pub on_peer_loss: Option<eha_config::PeerLossPolicy>,
    /// Real time instead of lockstep (not with `own_sim`).
    pub realtime: bool,
    /// `supervisor.stale_periods`.
    pub stale_periods: Option<u32>,
}

/// A running `ehad serve`; on drop it and its simulator are killed and reaped (before the
/// directory goes: the fields drop in this order).
#[derive(Debug)]
pub struct Daemon {
    pub child: ChildGuard,
    pub sim: Option<ChildGuard>,
    pub dir: tempfile::TempDir,
    pub socket: PathBuf,
    pub config: PathBuf,
    pub recordings: PathBuf,
    pub instance: String,
    pub log: PathBuf,
}

/// A directory every uid may enter (tests run clients as other users).
fn open_dir(path: &Path) {
    std::fs::create_dir_all(path).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

pub fn start(opts: &Options) -> Daemon {
    let dir = tempfile::tempdir().unwrap();
    open_dir(dir.path());
    let socket = dir.path().join("run/ehad.sock");
    let recordings = dir.path().join("rec");
    open_dir(&recordings);
    let instance = unique_instance("srv");

    let mut config = Config::embedded_default();
    config.backend.sim.mode = if opts.realtime {
        SimMode::Realtime
    } else {
        SimMode::Lockstep
    };
    assert!(!(opts.realtime && opts.own_sim), "own_sim runs lockstep");
    config.backend.sim.instance = instance.clone();
    if let Some(p) = opts.on_peer_loss {
        config.backend.sim.on_peer_loss = p;
    }
    if let Some(n) = opts.stale_periods {
        config.supervisor.stale_periods = n;
    }
    if let Some(g) = &opts.operator_group {
        config.control.operator_group = g.clone();
    }
    if let Some(g) = &opts.viewer_group {
        config.control.viewer_group = g.clone();
    }
    if let Some(n) = opts.max_request_bytes {
        config.control.max_request_bytes = n;
    }
    if let Some(ms) = opts.sample_timeout_ms {
        config.backend.sim.sample_timeout_ms = ms;
        config.backend.sim.peer_timeout_ms = config.backend.sim.peer_timeout_ms.max(ms * 2);
    }
    if let Some(d) = &opts.reference_dirs {
        config.control.reference_dirs = d.clone();
    }
    if let Some(d) = &opts.gains_dirs {
        config.control.gains_dirs = d.clone();
    }
    if let Some(s) = opts.idle_timeout_s {
        config.control.idle_timeout_s = s;
    }
    config.control.socket = socket.display().to_string();
    config.recording.dir = recordings.display().to_string();
    let config_path = dir.path().join("rig.toml");
    std::fs::write(&config_path, config.to_toml_string()).unwrap();

    assert!(
        opts.own_sim || opts.sim_faults.is_empty(),
        "sim_faults need own_sim"
    );
    let sim = opts
        .own_sim
        .then(|| start_sim(&config_path, &instance, &opts.sim_faults));
    let log = dir.path().join("ehad.log");
    let log_file = std::fs::File::create(&log).unwrap();
    let mut cmd = Command::new(bin("ehad"));
    cmd.args(["serve", "--config"])
        .arg(&config_path)
        .args(["--mode", config.backend.sim.mode.name()])
        .arg("--sim-bin")
        .arg(bin("eha-sim"))
        .env("RUST_LOG", "info")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("WATCHDOG_PID")
        .env_remove("INVOCATION_ID")
        .env_remove("JOURNAL_STREAM")
        .stdin(Stdio::null())
        .stdout(log_file.try_clone().unwrap())
        .stderr(log_file);
    if opts.own_sim {
        cmd.arg("--no-spawn-sim");
    }
    for (k, v) in &opts.env {
        cmd.env(k, v);
    }
    let child = ChildGuard::spawn(&mut cmd);
    let mut d = Daemon {
        dir,
        socket,
        config: config_path,
        recordings,
        instance,
        child,
        sim,
        log,
    };
    d.wait_serving();
    d
}

/// eha-sim started by the test, returned once it printed its ready line.
fn start_sim(config: &Path, instance: &str, faults: &[String]) -> ChildGuard {
    let mut sim = ChildGuard::spawn_with_lines(
        Command::new(bin("eha-sim"))
            .arg("--config")
            .arg(config)
            .args(["--instance", instance, "--mode", "lockstep"])
            .args(faults.iter().flat_map(|f| ["--inject", f.as_str()]))
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    sim.wait_line("eha-sim ready", PATIENCE);
    sim
}

impl Daemon {
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until the socket answers a status whose heartbeat has moved.
    fn wait_serving(&mut self) {
        let end = Instant::now() + PATIENCE;
        while Instant::now() < end {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("ehad serve exited early ({status}):\n{}", self.log_text());
            }
            if let Ok(mut c) = Client::connect(&self.socket, Some(Duration::from_secs(5)))
                && let Ok(s) = c.call(&OperatorCommand::Status)
                && s["heartbeat"].as_u64().is_some_and(|h| h > 0)
            {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "ehad serve never answered on {}:\n{}",
            self.socket.display(),
            self.log_text()
        );
    }

    pub fn client(&self) -> Client {
        Client::connect(&self.socket, Some(Duration::from_secs(20))).unwrap()
    }

    pub fn status(&self) -> serde_json::Value {
        self.client().call(&OperatorCommand::Status).unwrap()
    }

    /// `ehactl --socket S ARGS...` as this process's user.
    pub fn ehactl(&self, args: &[&str]) -> Output {
        ehactl_cmd(&self.socket, args)
            .output()
            .expect("ehactl runs")
    }

    /// Waits for the heartbeat to pass `beat`. Fails only when the loop stops: a lockstep
    /// loop's pace is the machine's (a loaded 2-core CI machine ran one at about 1 period
    /// per ms, 100 times slower than an idle one), so the patience is for progress, not for
    /// reaching `beat`.
    pub fn wait_heartbeat_past(&self, beat: u64) -> u64 {
        let mut last = self.status()["heartbeat"].as_u64().unwrap();
        let mut progress = Instant::now();
        loop {
            let h = self.status()["heartbeat"].as_u64().unwrap();
            if h > beat {
                return h;
            }
            if h != last {
                last = h;
                progress = Instant::now();
            }
            assert!(
                progress.elapsed() < PATIENCE,
                "heartbeat stuck at {h} for {PATIENCE:?}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// SIGTERM and wait: the exit status.
    pub fn terminate(&mut self) -> ExitStatus {
        signal(self.child.id(), libc::SIGTERM);
        self.wait_exit()
    }

    pub fn wait_exit(&mut self) -> ExitStatus {
        let end = Instant::now() + PATIENCE;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                if let Some(sim) = &mut self.sim {
                    let _ = sim.wait();
                }
                return s;
            }
            if Instant::now() > end {
                let _ = std::process::Child::kill(&mut self.child);
                panic!("ehad serve did not exit:\n{}", self.log_text());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

pub fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) with a pid we started.
    let rc = unsafe { libc::kill(pid as libc::pid_t, sig) };
    assert_eq!(rc, 0, "kill({pid}, {sig})");
}

pub fn ehactl_cmd(socket: &Path, args: &[&str]) -> Command {
    let mut cmd = Command::new(bin("ehactl"));
    cmd.arg("--socket")
        .arg(socket)
        .args(args)
        .env_remove("EHA_SOCKET");
    cmd
}

pub fn is_root() -> bool {
    // SAFETY: getuid has no preconditions.
    unsafe { libc::getuid() == 0 }
}

/// Runs `cmd` as uid/gid with exactly these supplementary groups (the caller must be root).
pub fn as_user(cmd: &mut Command, uid: u32, gid: u32, groups: &[u32]) {
    use std::os::unix::process::CommandExt;
    let groups: Vec<libc::gid_t> = groups.to_vec();
    // SAFETY: only async-signal-safe calls (setgroups, setgid, setuid) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::setgroups(groups.len(), groups.as_ptr()) != 0
                || libc::setgid(gid) != 0
                || libc::setuid(uid) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// `ehactl ARGS` against `d`, which must succeed; its standard output.
pub fn ok(d: &Daemon, args: &[&str]) -> String {
    let o = d.ehactl(args);
    assert!(
        o.status.success(),
        "ehactl {args:?} failed ({}): {}\n--- daemon log ---\n{}",
        o.status,
        stderr(&o),
        d.log_text()
    );
    stdout(&o)
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
