//! What the service does when the simulator dies: the HAL's watcher raises its flag (so the
//! loop trips as a backend error at its next read) and calls [`PeerLoss::on_gone`] on the
//! watcher thread, which logs it and, with `on_peer_loss = "exit"`, stops the service so
//! that `ehad serve` exits non-zero and systemd restarts it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use eha_config::PeerLossPolicy;

#[derive(Debug)]
pub(crate) struct PeerLoss {
    policy: PeerLossPolicy,
    /// How long the loop gets to see the loss (and trip) before the service is stopped.
    grace: Duration,
    lost: AtomicBool,
    /// The service's stop flag, once the service exists.
    stop: OnceLock<Arc<AtomicBool>>,
}

impl PeerLoss {
    /// `period`: the loop's period; the loop gets 20 of them (5 to 200 ms) to trip on the
    /// loss before `exit` stops the service, or a stop that wins the race would end the loop
    /// between two reads with no trip recorded.
    pub fn new(policy: PeerLossPolicy, period: Duration) -> Arc<PeerLoss> {
        Arc::new(PeerLoss {
            policy,
            grace: (period * 20).clamp(Duration::from_millis(5), Duration::from_millis(200)),
            lost: AtomicBool::new(false),
            stop: OnceLock::new(),
        })
    }

    /// The simulator was found dead (on the watcher thread).
    pub fn on_gone(&self, instance: &str) {
        self.lost.store(true, Ordering::Release);
        match self.policy {
            PeerLossPolicy::Exit => tracing::error!(
                instance,
                "the simulator of instance {instance} is gone: the rig trips (backend error) \
                 and ehad stops, exiting non-zero (on_peer_loss = \"exit\")"
            ),
            PeerLossPolicy::Fault => tracing::error!(
                instance,
                "the simulator of instance {instance} is gone: the rig trips (backend error) \
                 and stays in fault (on_peer_loss = \"fault\")"
            ),
        }
        if self.policy == PeerLossPolicy::Exit {
            // On the watcher thread, which has nothing else to do: the loop reads the flag
            // raised before this call at its next period and trips.
            std::thread::sleep(self.grace);
        }
        self.stop_if_exiting();
    }

    /// Hands over the service's stop flag (a loss before this is acted on now).
    pub fn attach(&self, stop: Arc<AtomicBool>) {
        let _ = self.stop.set(stop);
        self.stop_if_exiting();
    }

    fn stop_if_exiting(&self) {
        if self.policy == PeerLossPolicy::Exit
            && self.lost.load(Ordering::Acquire)
            && let Some(stop) = self.stop.get()
        {
            stop.store(true, Ordering::Release);
        }
    }

    pub fn lost(&self) -> bool {
        self.lost.load(Ordering::Acquire)
    }
}
