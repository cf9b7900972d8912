//! systemd integration: readiness and status notifications (`sd_notify(3)`) and the service
//! watchdog, petted only while the control loop's heartbeat advances.
//!
//! The datagrams are the sd-notify crate's [`NotifyState`]s; the socket is ours, because the
//! crate (0.4) neither keeps a connected socket nor understands abstract addresses
//! (`NOTIFY_SOCKET=@name`, used by systemd in containers and by `systemd-run --user`).
//! Nothing here runs in the loop thread; the loop only increments the heartbeat.
//! [`rt_budget`] explains a SCHED_FIFO refusal caused by the cgroup's RT budget.

pub mod rt_budget;

use std::ffi::OsStr;
use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use sd_notify::NotifyState;

/// A bad `NOTIFY_SOCKET`, `WATCHDOG_USEC` or `WATCHDOG_PID`, or a socket that does not answer.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// An environment variable set by the service manager has a value that cannot be used.
    #[error("`{var}` = {value:?}: expected {expected}")]
    BadVar {
        /// The variable, e.g. `WATCHDOG_USEC`.
        var: &'static str,
        /// Its value (lossily converted to UTF-8).
        value: String,
        /// What the value must look like.
        expected: &'static str,
    },
    /// The notification socket named by `NOTIFY_SOCKET` could not be connected.
    #[error("cannot connect to the notification socket {addr}: {source}")]
    Connect {
        /// The socket address (`@name` for an abstract one).
        addr: String,
        /// The error of `connect`.
        #[source]
        source: io::Error,
    },
}

#[derive(Debug)]
struct Inner {
    socket: UnixDatagram,
    addr: String,
    watchdog: Option<Duration>,
    /// A failed send is logged once, not every watchdog period.
    warned: AtomicBool,
}

/// A connection to the service manager's notification socket. Cheap to clone; usable from
/// any thread.
#[derive(Debug, Clone)]
pub struct Notifier {
    inner: Arc<Inner>,
}

fn bad(var: &'static str, value: &OsStr, expected: &'static str) -> NotifyError {
    NotifyError::BadVar {
        var,
        value: value.to_string_lossy().into_owned(),
        expected,
    }
}

/// `WATCHDOG_USEC` and `WATCHDOG_PID` as `sd_watchdog_enabled(3)` reads them: the interval
/// applies to this process unless `WATCHDOG_PID` names another one.
pub fn parse_watchdog(
    usec: Option<&OsStr>,
    pid: Option<&OsStr>,
    own_pid: u32,
) -> Result<Option<Duration>, NotifyError> {
    let Some(usec) = usec else {
        return Ok(None);
    };
    let us: u64 = usec
        .to_str()
        .and_then(|s| s.parse().ok())
        .filter(|&us| us > 0)
        .ok_or_else(|| bad("WATCHDOG_USEC", usec, "a whole number of microseconds > 0"))?;
    if let Some(pid) = pid {
        let p: u32 = pid
            .to_str()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("WATCHDOG_PID", pid, "a process id"))?;
        if p != own_pid {
            return Ok(None);
        }
    }
    Ok(Some(Duration::from_micros(us)))
}

/// `NOTIFY_SOCKET` as a socket address: `/path` or `@abstract-name`.
fn socket_addr(value: &OsStr) -> Result<SocketAddr, NotifyError> {
    let bytes = value.as_bytes();
    let expected = "an absolute socket path or @abstract-name";
    match bytes.first() {
        Some(b'@') if bytes.len() > 1 => SocketAddr::from_abstract_name(&bytes[1..])
            .map_err(|_| bad("NOTIFY_SOCKET", value, expected)),
        Some(b'/') => SocketAddr::from_pathname(std::path::Path::new(value))
            .map_err(|_| bad("NOTIFY_SOCKET", value, expected)),
        _ => Err(bad("NOTIFY_SOCKET", value, expected)),
    }
}

impl Notifier {
    /// The notifier systemd asked for, or None when not run with `Type=notify` (no
    /// `NOTIFY_SOCKET`). A variable that is set but unusable is logged and gives None.
    /// The variables stay set; with `NotifyAccess=main` systemd ignores messages from
    /// children, and a child's `WATCHDOG_PID` check fails.
    pub fn from_env() -> Option<Notifier> {
        let socket = std::env::var_os("NOTIFY_SOCKET").filter(|s| !s.is_empty())?;
        let usec = std::env::var_os("WATCHDOG_USEC");
        let pid = std::env::var_os("WATCHDOG_PID");
        match Notifier::from_vars(&socket, usec.as_deref(), pid.as_deref()) {
            Ok(n) => Some(n),
            Err(e) => {
                tracing::error!("no readiness notification or watchdog: {e}");
                None
            }
        }
    }

    /// As [`from_env`](Self::from_env), from given values (tests, or a supervisor that passes
    /// them on).
    pub fn from_vars(
        notify_socket: &OsStr,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
    ) -> Result<Notifier, NotifyError> {
        let addr = socket_addr(notify_socket)?;
        let watchdog = parse_watchdog(watchdog_usec, watchdog_pid, std::process::id())?;
        let shown = notify_socket.to_string_lossy().into_owned();
        let connect = |source| NotifyError::Connect {
            addr: shown.clone(),
            source,
        };
        let socket = UnixDatagram::unbound().map_err(connect)?;
        socket.connect_addr(&addr).map_err(connect)?;
        Ok(Notifier {
            inner: Arc::new(Inner {
                socket,
                addr: shown,
                watchdog,
                warned: AtomicBool::new(false),
            }),
        })
    }

    /// The socket's address as given.
    pub fn address(&self) -> &str {
        &self.inner.addr
    }

    /// Sends one datagram with these assignments.
    pub fn send(&self, states: &[NotifyState<'_>]) -> io::Result<()> {
        let mut msg = String::new();
        for s in states {
            msg.push_str(&s.to_string());
            msg.push('\n');
        }
        let n = self.inner.socket.send(msg.as_bytes())?;
        if n == msg.len() {
            Ok(())
        } else {
            Err(io::Error::new(io::ErrorKind::WriteZero, "short datagram"))
        }
    }

    /// Sends, logging the first failure (later ones are the same failure).
    fn send_logged(&self, states: &[NotifyState<'_>]) {
        match self.send(states) {
            Ok(()) => {
                if self.inner.warned.swap(false, Ordering::Relaxed) {
                    tracing::info!("notifications reach {} again", self.inner.addr);
                }
            }
            Err(e) => {
                if !self.inner.warned.swap(true, Ordering::Relaxed) {
                    tracing::warn!(
                        "cannot notify the service manager at {}: {e}",
                        self.inner.addr
                    );
                }
            }
        }
    }

    /// READY=1 with a status line: call once the loop runs.
    pub fn ready(&self, status: &str) {
        let status = one_line(status);
        self.send_logged(&[NotifyState::Ready, NotifyState::Status(&status)]);
    }

    /// STATUS=: the line `systemctl status` shows.
    pub fn status(&self, text: &str) {
        let text = one_line(text);
        self.send_logged(&[NotifyState::Status(&text)]);
    }

    /// WATCHDOG=1.
    pub fn watchdog(&self) {
        self.send_logged(&[NotifyState::Watchdog]);
    }

    /// STOPPING=1: shutdown has begun (the watchdog no longer applies).
    pub fn stopping(&self) {
        self.send_logged(&[NotifyState::Stopping]);
    }

    /// The watchdog interval systemd set (WatchdogSec=), if it applies to this process.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.inner.watchdog
    }
}

/// A newline would end the assignment: keep status text on one line.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

/// Sleeps `d` in short slices; true when `stop` was set meanwhile.
fn sleep_or_stop(d: Duration, stop: &AtomicBool) -> bool {
    let end = Instant::now() + d;
    loop {
        if stop.load(Ordering::Acquire) {
            return true;
        }
        let now = Instant::now();
        if now >= end {
            return false;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

/// Pets the watchdog every half interval, but only when `heartbeat` (ticks completed by the
/// loop) advanced since the last look: a stalled loop stops the pings and systemd restarts
/// the service after `WatchdogSec=`. Without a watchdog interval the thread ends at once.
/// Ends when `stop` is set.
pub fn spawn_watchdog(
    notifier: Notifier,
    heartbeat: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<()> {
    spawn_watchdog_probed(notifier, heartbeat, stop, || Ok(()))
}

/// [`spawn_watchdog`], petting only while `probe` also succeeds (the control plane answers
/// a `status` through its socket): a daemon whose loop runs but whose operators cannot reach
/// it, not even for an e-stop, is as good as hung.
pub fn spawn_watchdog_probed(
    notifier: Notifier,
    heartbeat: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    mut probe: impl FnMut() -> Result<(), String> + Send + 'static,
) -> JoinHandle<()> {
    let body = move || {
        let Some(interval) = notifier.watchdog_interval() else {
            return;
        };
        let half = interval / 2;
        let mut last = heartbeat.load(Ordering::Acquire);
        let mut stalled = false;
        let mut deaf = false;
        while !sleep_or_stop(half, &stop) {
            let now = heartbeat.load(Ordering::Acquire);
            let answered = probe();
            if let Err(why) = &answered {
                if !deaf {
                    tracing::error!(
                        "the control plane does not answer ({why}): not petting the watchdog \
                         (systemd restarts the service after {interval:?})"
                    );
                    notifier.status("control plane not answering");
                }
                deaf = true;
                last = now;
                continue;
            }
            if deaf {
                tracing::warn!("the control plane answers again");
                deaf = false;
            }
            if now != last {
                notifier.watchdog();
                if stalled {
                    tracing::warn!("loop heartbeat advances again ({last} -> {now})");
                    notifier.status("loop running again");
                    stalled = false;
                }
                last = now;
            } else if !stalled {
                stalled = true;
                tracing::error!(
                    "loop heartbeat stuck at {now} for {half:?}: not petting the watchdog \
                     (systemd restarts the service after {interval:?})"
                );
                notifier.status(&format!("loop stalled at heartbeat {now}"));
            }
        }
    };
    std::thread::Builder::new()
        .name("eha-watchdog".into())
        .spawn(body)
        .expect("the OS refused a thread for the watchdog")
}

#[cfg(test)]
mod tests;
