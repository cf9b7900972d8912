//! Switch requests from outside the loop thread (the operator control plane), through
//! lock-free SPSC rings: requests go in, replaced controllers come back out to be dropped on
//! the sender's side, so that the loop never frees a controller.
//!
//! The sender, [`SwitchHandle`], is `Send`: it can live on any one thread (a tokio task, say).
//! It checks a request against the bank's slots before sending, so the loop only sees
//! requests it can carry out.

use eha_control::controller::Controller;

use super::bank::{ControllerBank, ControllerId};

/// What the loop is asked to do at its next tick boundary.
pub enum SwitchRequest {
    /// Make bank slot `ControllerId` active.
    To(ControllerId),
    /// Put a controller built outside (new gains, say) into `slot` and make it active; the one
    /// it replaces comes back through the return ring.
    Install {
        slot: ControllerId,
        controller: Box<dyn Controller>,
    },
    /// Put a controller built outside into `slot` without making it active (reloaded gains);
    /// if the slot is the active one it runs from the next tick, started bumplessly.
    Replace {
        slot: ControllerId,
        controller: Box<dyn Controller>,
    },
}

impl std::fmt::Debug for SwitchRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SwitchRequest::To(id) => f.debug_tuple("To").field(id).finish(),
            SwitchRequest::Install { slot, controller } => f
                .debug_struct("Install")
                .field("slot", slot)
                .field("controller", &controller.name())
                .finish(),
            SwitchRequest::Replace { slot, controller } => f
                .debug_struct("Replace")
                .field("slot", slot)
                .field("controller", &controller.name())
                .finish(),
        }
    }
}

/// Why a request was not sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SwitchError {
    #[error("unknown controller `{name}`: expected one of {known}")]
    Unknown { name: String, known: String },
    #[error(
        "controller `{name}` is not built in this configuration ({why}): expected one of {built}"
    )]
    NotBuilt {
        name: String,
        why: &'static str,
        built: String,
    },
    #[error("{pending} switch requests are already pending: try again after the next tick")]
    Full { pending: usize },
    #[error("the control loop has ended")]
    LoopGone,
}

/// The loop's end of the rings.
pub struct SwitchPort {
    requests: rtrb::Consumer<SwitchRequest>,
    returned: rtrb::Producer<Box<dyn Controller>>,
}

impl std::fmt::Debug for SwitchPort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SwitchPort")
            .field("pending", &self.requests.slots())
            .finish_non_exhaustive()
    }
}

/// The sending end, for one thread outside the loop.
pub struct SwitchHandle {
    requests: rtrb::Producer<SwitchRequest>,
    returned: rtrb::Consumer<Box<dyn Controller>>,
    /// Slot names by id, and whether the slot holds a controller (as far as this sender's
    /// requests go: only it fills slots).
    slots: Vec<(&'static str, bool, &'static str)>,
}

impl std::fmt::Debug for SwitchHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SwitchHandle")
            .field("slots", &self.slots)
            .finish_non_exhaustive()
    }
}

/// The two ends for `bank`, room for `capacity` pending requests (at least one).
pub fn channel(bank: &ControllerBank, capacity: usize) -> (SwitchHandle, SwitchPort) {
    let capacity = capacity.max(1);
    let (req_tx, req_rx) = rtrb::RingBuffer::new(capacity);
    // Each request returns at most one controller, and the loop takes an `Install` only while
    // this ring has room: it never has to keep or drop one.
    let (ret_tx, ret_rx) = rtrb::RingBuffer::new(capacity);
    let slots = (0..bank.len())
        .map(|i| {
            let id = i as ControllerId;
            (
                bank.name(id).unwrap_or(""),
                bank.is_built(id),
                bank.missing_reason(id),
            )
        })
        .collect();
    (
        SwitchHandle {
            requests: req_tx,
            returned: ret_rx,
            slots,
        },
        SwitchPort {
            requests: req_rx,
            returned: ret_tx,
        },
    )
}

impl SwitchHandle {
    fn id_of(&self, name: &str) -> Result<ControllerId, SwitchError> {
        self.slots
            .iter()
            .position(|s| s.0 == name)
            .map(|i| i as ControllerId)
            .ok_or_else(|| SwitchError::Unknown {
                name: name.to_string(),
                known: self.list(false),
            })
    }

    fn list(&self, built_only: bool) -> String {
        let names: Vec<&str> = self
            .slots
            .iter()
            .filter(|s| s.1 || !built_only)
            .map(|s| s.0)
            .collect();
        names.join(", ")
    }

    fn send(&mut self, request: SwitchRequest) -> Result<(), SwitchError> {
        self.collect();
        if self.requests.is_abandoned() {
            return Err(SwitchError::LoopGone);
        }
        self.requests.push(request).map_err(|_| SwitchError::Full {
            pending: self.requests.buffer().capacity(),
        })
    }

    /// Asks the loop to switch to the bank's controller `name` at its next tick.
    pub fn switch_to(&mut self, name: &str) -> Result<(), SwitchError> {
        let id = self.id_of(name)?;
        let (_, built, why) = self.slots[usize::from(id)];
        if !built {
            return Err(SwitchError::NotBuilt {
                name: name.to_string(),
                why,
                built: self.list(true),
            });
        }
        self.send(SwitchRequest::To(id))
    }

    /// Hands the loop a controller built here (new gains, say): it goes into the slot of its
    /// name and runs from the loop's next tick. The one it replaces comes back here and is
    /// dropped by [`SwitchHandle::collect`]. On an error the controller is dropped here.
    pub fn install(&mut self, controller: Box<dyn Controller>) -> Result<(), SwitchError> {
        let id = self.id_of(controller.name())?;
        self.send(SwitchRequest::Install {
            slot: id,
            controller,
        })?;
        self.slots[usize::from(id)].1 = true;
        Ok(())
    }

    /// Hands the loop a controller built here for the slot of its name, without switching to
    /// it (reloaded gains): the active controller stays active (and, if it is the one
    /// replaced, the new one takes over bumplessly at the next tick).
    pub fn replace(&mut self, controller: Box<dyn Controller>) -> Result<(), SwitchError> {
        let id = self.id_of(controller.name())?;
        self.send(SwitchRequest::Replace {
            slot: id,
            controller,
        })?;
        self.slots[usize::from(id)].1 = true;
        Ok(())
    }

    /// Slot names by id, whether each holds a controller, and why not.
    pub fn slots(&self) -> &[(&'static str, bool, &'static str)] {
        &self.slots
    }

    /// Drops, on this thread, the controllers the loop has sent back; returns how many.
    /// (Every request calls it first.)
    pub fn collect(&mut self) -> usize {
        let mut n = 0;
        while let Ok(old) = self.returned.pop() {
            drop(old);
            n += 1;
        }
        n
    }

    /// Requests the loop has not taken yet.
    pub fn pending(&self) -> usize {
        self.requests.buffer().capacity() - self.requests.slots()
    }
}

impl SwitchPort {
    /// The request to carry out this tick, if any. An `Install` waits while the return ring is
    /// full (the sender has not collected): the loop must not free the controller it replaces.
    #[inline]
    pub(crate) fn take(&mut self) -> Option<SwitchRequest> {
        match self.requests.peek() {
            Ok(SwitchRequest::Install { .. } | SwitchRequest::Replace { .. })
                if self.returned.slots() == 0 =>
            {
                None
            }
            Ok(_) => self.requests.pop().ok(),
            Err(_) => None,
        }
    }

    /// Sends a replaced controller out. The room was checked by `take`; should it be
    /// missing anyway the box is kept (leaked) rather than freed in the loop thread.
    #[inline]
    pub(crate) fn give_back(&mut self, old: Box<dyn Controller>) {
        if let Err(rtrb::PushError::Full(old)) = self.returned.push(old) {
            std::mem::forget(old);
        }
    }
}
