//! E-stop and disarm requests that bypass the mailbox: two request counters a sender bumps
//! (no lock, no queue that can be full, no request to wait behind) and the loop reads every
//! period, after the mailbox, so that a safe request sent last wins. The loop publishes the
//! counts it has carried out on the board ([`SafetyAck`]); a sender waits for its own.

use std::sync::atomic::{AtomicU64, Ordering};

/// The senders' side, shared by every thread outside the loop.
#[derive(Debug, Default)]
pub struct SafetyLane {
    estop: AtomicU64,
    disarm: AtomicU64,
}

/// Requests the loop has carried out, by count.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyAck {
    /// E-stop requests carried out since start-up.
    pub estop: u64,
    /// Disarm requests carried out since start-up.
    pub disarm: u64,
}

impl SafetyLane {
    /// Asks for an e-stop; the loop has carried it out once the board's `estop` >= the result.
    pub fn request_estop(&self) -> u64 {
        self.estop.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// Asks for a disarm, as [`Self::request_estop`].
    pub fn request_disarm(&self) -> u64 {
        self.disarm.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// What has been asked for so far (the loop's read: two atomic loads).
    #[inline]
    pub(crate) fn requested(&self) -> SafetyAck {
        SafetyAck {
            estop: self.estop.load(Ordering::Acquire),
            disarm: self.disarm.load(Ordering::Acquire),
        }
    }
}
