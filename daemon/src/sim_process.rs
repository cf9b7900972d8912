//! Starting and stopping the simulated rig, `eha-sim`, as a separate process.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A running `eha-sim` child. Dropping it makes sure the process is gone.
#[derive(Debug)]
pub struct SimProcess {
    child: Option<Child>,
    program: PathBuf,
}

/// Why the simulator process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SimProcessError {
    /// The binary could not be executed (missing, not executable).
    #[error(
        "cannot start the simulator {program}: {source} (build it with `cargo build --bin eha-sim`, or pass --sim-bin)"
    )]
    Spawn {
        /// The simulator binary.
        program: String,
        /// The error of spawning it.
        #[source]
        source: std::io::Error,
    },
    /// The simulator exited before printing its `eha-sim ready` line.
    #[error("the simulator {program} exited before it was ready ({status})")]
    ExitedEarly {
        /// The simulator binary.
        program: String,
        /// Its exit status, as text.
        status: String,
    },
    /// The simulator kept running but printed no `eha-sim ready` line in time.
    #[error("the simulator {program} did not report ready within {timeout_ms} ms")]
    NotReady {
        /// The simulator binary.
        program: String,
        /// How long the daemon waited [ms].
        timeout_ms: u64,
    },
}

/// Where `eha-sim` is expected: next to the running executable (cargo puts all workspace
/// binaries in one directory; so does an install).
pub fn default_sim_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("ehad"));
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    // Test executables live one level down, in deps/.
    let candidates = [dir.join("eha-sim"), dir.join("..").join("eha-sim")];
    candidates
        .iter()
        .find(|p| p.exists())
        .cloned()
        .unwrap_or_else(|| candidates[0].clone())
}

impl SimProcess {
    /// Starts `program --config config --instance instance --mode mode` and waits for its
    /// ready line on stdout.
    pub fn start(
        program: &Path,
        config: &Path,
        instance: &str,
        mode: &str,
        cpu: Option<usize>,
        timeout: Duration,
    ) -> Result<SimProcess, SimProcessError> {
        let shown = program.display().to_string();
        let mut child = Command::new(program)
            .arg("--config")
            .arg(config)
            .args(["--instance", instance, "--mode", mode])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| SimProcessError::Spawn {
                program: shown.clone(),
                source,
            })?;
        // Keep the simulator off the loop's CPU: a lockstep wait spins before it blocks.
        if let Some(cpu) = cpu
            && let Err(e) = crate::rt::pin_to_cpu(child.id() as libc::pid_t, cpu)
        {
            tracing::warn!("cannot pin eha-sim to cpu {cpu}: {e}");
        }
        let stdout = child.stdout.take();
        let (tx, rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("eha-sim-stdout".into())
            .spawn(move || {
                let Some(out) = stdout else { return };
                let mut ready_sent = false;
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if !ready_sent && line.starts_with("eha-sim ready") {
                        let _ = tx.send(());
                        ready_sent = true;
                    } else {
                        tracing::info!(target: "eha-sim", "{line}");
                    }
                }
            })
            .map_err(|source| SimProcessError::Spawn {
                program: shown.clone(),
                source,
            })?;
        let mut sim = SimProcess {
            child: Some(child),
            program: program.to_path_buf(),
        };
        let deadline = Instant::now() + timeout;
        loop {
            if rx.recv_timeout(Duration::from_millis(20)).is_ok() {
                return Ok(sim);
            }
            if let Some(status) = sim.try_status() {
                return Err(SimProcessError::ExitedEarly {
                    program: shown,
                    status,
                });
            }
            if Instant::now() >= deadline {
                return Err(SimProcessError::NotReady {
                    program: shown,
                    timeout_ms: timeout.as_millis() as u64,
                });
            }
        }
    }

    fn try_status(&mut self) -> Option<String> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(status)) => Some(status.to_string()),
            _ => None,
        }
    }

    /// Waits for the simulator to exit by itself (after a shutdown command), then kills it.
    pub fn finish(&mut self, grace: Duration) -> Option<String> {
        let mut child = self.child.take()?;
        let deadline = Instant::now() + grace;
        loop {
            match child.try_wait() {
                Ok(Some(status)) => return Some(status.to_string()),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                _ => {
                    tracing::warn!(
                        "{} did not exit within {grace:?}; killing it",
                        self.program.display()
                    );
                    let _ = child.kill();
                    return child.wait().ok().map(|s| s.to_string());
                }
            }
        }
    }
}

impl SimProcess {
    /// The child's pid while it has not been reaped.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }
}

/// Whether the child `pid` has exited, without reaping it (`waitid` with `WNOWAIT`, so that
/// [`SimProcess::finish`] still gets its status): how it ended, if it did. One system call;
/// for a watcher thread, not the loop.
pub fn peek_exit(pid: u32) -> Option<String> {
    // SAFETY: a zeroed siginfo_t is a valid out-parameter for waitid.
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    // SAFETY: waitid on our own child with a valid siginfo pointer; WNOWAIT leaves it waitable.
    let rc = unsafe {
        libc::waitid(
            libc::P_PID,
            pid as libc::id_t,
            &mut info,
            libc::WEXITED | libc::WNOHANG | libc::WNOWAIT,
        )
    };
    // SAFETY: after a successful waitid the pid and status fields are set (pid 0: no change).
    let (who, status) = unsafe { (info.si_pid(), info.si_status()) };
    if rc != 0 || who == 0 {
        return None;
    }
    Some(match info.si_code {
        libc::CLD_EXITED => format!("exited with status {status}"),
        libc::CLD_KILLED | libc::CLD_DUMPED => format!("killed by signal {status}"),
        _ => "ended".to_string(),
    })
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
