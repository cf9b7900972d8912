//! Operator requests to the loop (arm, disarm, e-stop, reset, references) through a lock-free
//! SPSC ring, and references the loop no longer needs back out through another, to be dropped
//! on the sender's side (a reference may own heap memory: the loop never frees one).
//!
//! The loop answers each request on the status board ([`super::board::Ack`]), by its id: the
//! sender waits for the answer there, boundedly; the loop never waits for anyone.

use eha_control::reference::{RefSample, Reference};

/// What the operator asks for.
#[derive(Debug)]
pub enum Request {
    Arm,
    Disarm,
    EStop,
    Reset,
    /// Run this reference from the next tick (only while armed), its time origin that tick and
    /// offset so that it starts from the current reference value.
    SetReference(Reference),
    /// Hold the current reference value.
    StopReference,
}

/// A request and its id (ids increase; 0 is never used).
#[derive(Debug)]
pub struct Command {
    pub id: u64,
    pub request: Request,
}

/// Why a command was not sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    #[error("{0} requests are already waiting for the loop: try again after its next tick")]
    Full(usize),
    #[error("the control loop has ended")]
    LoopGone,
}

/// The sending end (one thread outside the loop).
#[derive(Debug)]
pub struct CommandHandle {
    requests: rtrb::Producer<Command>,
    returned: rtrb::Consumer<Reference>,
}

/// The loop's end.
#[derive(Debug)]
pub struct CommandPort {
    requests: rtrb::Consumer<Command>,
    returned: rtrb::Producer<Reference>,
}

/// The two ends: room for `capacity` pending requests; the return ring has room for every
/// reference that can be in flight (each request carries at most one, and the loop gives
/// back at most the one it replaces and the one it refuses).
pub fn channel(capacity: usize) -> (CommandHandle, CommandPort) {
    let capacity = capacity.max(1);
    let (req_tx, req_rx) = rtrb::RingBuffer::new(capacity);
    let (ret_tx, ret_rx) = rtrb::RingBuffer::new(2 * capacity + 2);
    (
        CommandHandle {
            requests: req_tx,
            returned: ret_rx,
        },
        CommandPort {
            requests: req_rx,
            returned: ret_tx,
        },
    )
}

impl CommandHandle {
    pub fn send(&mut self, command: Command) -> Result<(), SendError> {
        self.collect();
        if self.requests.is_abandoned() {
            return Err(SendError::LoopGone);
        }
        self.requests
            .push(command)
            .map_err(|_| SendError::Full(self.requests.buffer().capacity()))
    }

    /// Drops, on this thread, the references the loop gave back; returns how many.
    pub fn collect(&mut self) -> usize {
        let mut n = 0;
        while let Ok(r) = self.returned.pop() {
            drop(r);
            n += 1;
        }
        n
    }

    pub fn is_loop_gone(&self) -> bool {
        self.requests.is_abandoned()
    }
}

impl CommandPort {
    /// The next request, if any. A `SetReference` waits while the return ring cannot take two
    /// more references (the sender has not collected).
    #[inline]
    pub(crate) fn take(&mut self) -> Option<Command> {
        match self.requests.peek() {
            Ok(Command {
                request: Request::SetReference(_),
                ..
            }) if self.returned.slots() < 2 => None,
            Ok(_) => self.requests.pop().ok(),
            Err(_) => None,
        }
    }

    /// Sends a reference out to be dropped. Should the ring be full anyway the reference is
    /// leaked rather than freed in the loop thread.
    #[inline]
    pub(crate) fn give_back(&mut self, r: Reference) {
        if let Err(rtrb::PushError::Full(r)) = self.returned.push(r) {
            std::mem::forget(r);
        }
    }
}

/// The reference the loop follows: a running [`Reference`] from its origin tick, offset by
/// `base`, or a held value.
#[derive(Debug)]
pub struct ReferenceSlot {
    current: Option<Reference>,
    id: u64,
    origin: u64,
    base: f64,
    hold: f64,
    ts: f64,
}

impl ReferenceSlot {
    /// `reference` runs from tick 0 as given (no offset), as a run of `ehad` does; `None`
    /// holds `hold`.
    pub fn new(reference: Option<Reference>, hold: f64, ts: f64) -> Self {
        ReferenceSlot {
            id: u64::from(reference.is_some()),
            current: reference,
            origin: 0,
            base: 0.0,
            hold,
            ts,
        }
    }

    /// Id of the running reference (0: holding).
    pub fn id(&self) -> u64 {
        self.id
    }

    pub fn is_holding(&self) -> bool {
        self.current.is_none()
    }

    /// r, dr, d2r at tick k.
    #[inline]
    pub fn at(&self, k: u64) -> RefSample {
        match &self.current {
            Some(r) => {
                let s = r.at(k.saturating_sub(self.origin) as f64 * self.ts);
                RefSample {
                    r: self.base + s.r,
                    ..s
                }
            }
            None => RefSample {
                r: self.hold,
                dr: 0.0,
                d2r: 0.0,
            },
        }
    }

    /// Starts `reference` at tick k from the value `r_now`; returns the one it replaces.
    #[inline]
    pub fn start(
        &mut self,
        reference: Reference,
        id: u64,
        k: u64,
        r_now: f64,
    ) -> Option<Reference> {
        self.base = r_now - reference.at(0.0).r;
        self.origin = k;
        self.id = id;
        self.current.replace(reference)
    }

    /// Holds `value` from now on; returns the reference that was running.
    #[inline]
    pub fn hold(&mut self, value: f64) -> Option<Reference> {
        self.hold = value;
        self.id = 0;
        self.current.take()
    }
}
