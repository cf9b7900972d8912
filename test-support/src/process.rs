//! A child process that cannot outlive its test.

use std::io::{BufRead, BufReader};
use std::ops::{Deref, DerefMut};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A child process that is killed (SIGCONT first, in case a test stopped it, then SIGKILL) and
/// reaped when the guard drops, unless it has exited already: a failing test leaves no
/// simulator or daemon behind. Derefs to the [`Child`].
///
/// Started with [`ChildGuard::spawn_with_lines`], its standard output arrives line by line on
/// a channel read by [`ChildGuard::wait_line`]; a reader thread keeps draining the pipe, so the
/// child never blocks on a full one.
#[derive(Debug)]
pub struct ChildGuard {
    child: Child,
    lines: Option<mpsc::Receiver<String>>,
}

impl ChildGuard {
    /// Guards a child started elsewhere.
    pub fn new(child: Child) -> ChildGuard {
        ChildGuard { child, lines: None }
    }

    /// Starts `cmd` as it is set up (standard streams included).
    pub fn spawn(cmd: &mut Command) -> ChildGuard {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
        ChildGuard::new(child)
    }

    /// Starts `cmd` with its standard output piped into lines for [`ChildGuard::wait_line`]
    /// (standard error and input as `cmd` sets them).
    pub fn spawn_with_lines(cmd: &mut Command) -> ChildGuard {
        let mut guard = ChildGuard::spawn(cmd.stdout(Stdio::piped()));
        let stdout = guard.child.stdout.take().expect("stdout is piped");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                // Nobody listening any more: keep draining regardless.
                let _ = tx.send(line);
            }
        });
        guard.lines = Some(rx);
        guard
    }

    /// Waits up to `timeout` for a standard-output line containing `needle` (earlier lines
    /// are skipped) and returns it. Panics on timeout or when the output ends first.
    pub fn wait_line(&mut self, needle: &str, timeout: Duration) -> String {
        let lines = self
            .lines
            .as_ref()
            .expect("wait_line needs a child started with spawn_with_lines");
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match lines.recv_timeout(left) {
                Ok(l) if l.contains(needle) => return l,
                Ok(_) => {}
                Err(e) => panic!("no line containing {needle:?} from the child: {e}"),
            }
        }
    }

    /// Waits up to `timeout` for the next standard-output line and returns it. Panics on
    /// timeout or when the output ends first.
    pub fn next_line(&mut self, timeout: Duration) -> String {
        self.wait_line("", timeout)
    }

    /// Waits up to `timeout` for the child to exit (a hang guard, not a measurement).
    pub fn wait_exit(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait on our child") {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "the child {} did not exit within {timeout:?}",
                self.child.id()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The child has not exited yet.
    pub fn is_running(&mut self) -> bool {
        self.child
            .try_wait()
            .expect("try_wait on our child")
            .is_none()
    }

    /// Sends signal `sig` (e.g. `libc::SIGTERM`) to the child; panics if that fails.
    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) has no memory-safety preconditions; the pid is our child's (callers
        // signal a child they know has not been reaped).
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        assert_eq!(rc, 0, "kill({}, {sig})", self.child.id());
    }

    /// SIGKILL, then reap: the process vanishes without running any destructor (a crash).
    pub fn kill(&mut self) {
        self.child.kill().expect("SIGKILL our child");
        self.child.wait().expect("reap our child");
    }
}

impl Deref for ChildGuard {
    type Target = Child;

    fn deref(&self) -> &Child {
        &self.child
    }
}

impl DerefMut for ChildGuard {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // A test that failed while the child was stopped leaves it stopped.
            // SAFETY: kill(2) on our own child, running and not yet reaped.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGCONT) };
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dropped_guard_kills_and_reaps() {
        let mut cmd = Command::new("sleep");
        cmd.arg("600");
        let guard = ChildGuard::spawn(&mut cmd);
        let pid = guard.id() as libc::pid_t;
        drop(guard);
        // Reaped: no such process any more (not even a zombie).
        // SAFETY: signal 0 only checks for existence.
        assert_eq!(unsafe { libc::kill(pid, 0) }, -1);
    }

    #[test]
    fn lines_arrive_and_exit_is_seen() {
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "echo one; echo ready two; exit 3"]);
        let mut guard = ChildGuard::spawn_with_lines(&mut cmd);
        let secs = Duration::from_secs(30);
        assert_eq!(guard.wait_line("ready", secs), "ready two");
        assert_eq!(guard.wait_exit(secs).code(), Some(3));
        assert!(!guard.is_running());
    }
}
