//! Watching the simulator from outside the loop thread: a thread with its own iceoryx2 node
//! checks every `interval` that the simulator's node is alive and its ports are there
//! (iceoryx2's dead-node detection: a killed process's node is reclaimed and its ports
//! vanish), and raises a flag the loop thread reads with one atomic load per period.
//!
//! The check allocates and makes system calls, which the loop thread must not; an atomic
//! load costs nothing. A lockstep wait wakes at least every `interval` to look at the flag,
//! so a dead simulator is noticed within a period or two in both modes instead of after
//! `sample_timeout`. iceoryx2 may take a while to see a killed node as dead; a caller that
//! knows more (the daemon that spawned the simulator sees its exit at once) passes a `dead`
//! probe that is asked first.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use super::client::Services;
use super::error::{Channel, InstanceName, IpcCause, ShmError};
use super::protocol::{self, ServiceNames, ShmMode};

/// What the caller adds to the watch; every closure runs on the watcher thread.
pub struct PeerHooks {
    /// Runs once, first.
    pub setup: Box<dyn FnOnce() + Send>,
    /// Asked at every look, before iceoryx2: true when the simulator is known dead.
    pub dead: Box<dyn FnMut() -> bool + Send>,
    /// Runs once the simulator is found dead or gone (after the flag is raised).
    pub on_gone: Box<dyn FnOnce() + Send>,
}

impl std::fmt::Debug for PeerHooks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeerHooks").finish_non_exhaustive()
    }
}

/// Node name of the watcher.
pub const WATCH_NODE_NAME: &str = "eha-hal-shm-watch";

/// The running watcher; dropping it stops the thread.
#[derive(Debug)]
pub struct PeerWatch {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for PeerWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts watching the simulator serving `instance`. `gone` is raised when it is found dead
/// or departed, then `hooks.on_gone` runs and the watcher ends.
pub(super) fn spawn(
    instance: InstanceName,
    mode: ShmMode,
    interval: Duration,
    gone: Arc<AtomicBool>,
    hooks: PeerHooks,
) -> Result<PeerWatch, ShmError> {
    let PeerHooks {
        setup,
        mut dead,
        on_gone,
    } = hooks;
    let names =
        ServiceNames::new(instance.as_str()).ok_or(ShmError::InvalidInstance { instance })?;
    // Its own node: nothing the watcher touches is shared with the loop thread.
    let node = protocol::node(WATCH_NODE_NAME).map_err(|e| ShmError::Ipc {
        channel: Channel::Sample,
        op: "creating the watch node",
        cause: IpcCause::Node(e),
    })?;
    let services = match Services::open(&node, &names, instance, mode) {
        Ok(s) => s,
        Err(super::client::OpenOutcome::Failed(e)) => return Err(e),
        Err(super::client::OpenOutcome::Absent) => {
            return Err(ShmError::SimulatorGone { instance });
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    let thread = std::thread::Builder::new()
        .name("eha-peer-watch".into())
        .spawn({
            let stop = stop.clone();
            move || {
                let _node = node;
                setup();
                while !stop.load(Ordering::Acquire) {
                    std::thread::sleep(interval);
                    if dead() || !services.peer_alive() {
                        gone.store(true, Ordering::Release);
                        on_gone();
                        return;
                    }
                }
            }
        })
        .map_err(|_| ShmError::SimulatorGone { instance })?;
    Ok(PeerWatch {
        stop,
        thread: Some(thread),
    })
}
