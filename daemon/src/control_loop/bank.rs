//! The controller bank: every controller the configuration can build, built before the loop
//! starts (nothing is built in the loop thread). The loop owns the bank and steps its active
//! entry; a switch changes the active slot, or puts a controller built outside into a slot, at
//! a tick boundary.
//!
//! Slots are fixed when the bank is made: the loop only swaps their contents, so it never
//! grows or shrinks a collection. A slot's index is the small id the telemetry records per
//! tick; the run summary lists the names by id.

use eha_config::{Config, ControllerKind};
use eha_control::controller::Controller;

use crate::assemble::{self, AssembleError};

/// Index of a bank slot, as recorded per tick.
pub type ControllerId = u8;

/// A slot as given to [`ControllerBank::new`]: its name, and its controller or why there is
/// none.
pub type SlotEntry = (&'static str, Result<Box<dyn Controller>, &'static str>);

struct Slot {
    name: &'static str,
    controller: Option<Box<dyn Controller>>,
    /// Why the slot is empty, for error messages.
    missing: &'static str,
}

/// The bank of controllers the loop can switch between.
pub struct ControllerBank {
    slots: Vec<Slot>,
    active: usize,
}

impl std::fmt::Debug for ControllerBank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerBank")
            .field("names", &self.names().collect::<Vec<_>>())
            .field("built", &self.built().collect::<Vec<_>>())
            .field("active", &self.active_name())
            .finish()
    }
}

/// A bank that cannot be made as asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BankError {
    #[error("controller bank: slot `{0}` appears twice")]
    DuplicateName(&'static str),
    #[error("controller bank: slot `{slot}` holds a controller named `{got}`")]
    WrongName {
        slot: &'static str,
        got: &'static str,
    },
    #[error("controller bank: {0} slots, at most 255")]
    TooMany(usize),
    #[error("controller bank: the active controller `{active}` is not built (built: {built})")]
    ActiveNotBuilt { active: String, built: String },
}

/// Whether the configuration has what `kind` needs. H2 has no hand-written default: without
/// `[controller.h2]` its slot stays empty.
pub fn buildable(config: &Config, kind: ControllerKind) -> Result<(), &'static str> {
    match kind {
        ControllerKind::H2 if config.controller.h2.is_none() => {
            Err("it needs [controller.h2] matrices (eha-synth --method h2, then ehad --gains)")
        }
        _ => Ok(()),
    }
}

impl ControllerBank {
    /// A bank of named slots, each with its controller or the reason it is empty; `active`
    /// names the slot that runs first.
    pub fn new(slots: Vec<SlotEntry>, active: &str) -> Result<Self, BankError> {
        if slots.len() > usize::from(ControllerId::MAX) {
            return Err(BankError::TooMany(slots.len()));
        }
        let mut out: Vec<Slot> = Vec::with_capacity(slots.len());
        for (name, built) in slots {
            if out.iter().any(|s| s.name == name) {
                return Err(BankError::DuplicateName(name));
            }
            let (controller, missing) = match built {
                Ok(c) if c.name() != name => {
                    return Err(BankError::WrongName {
                        slot: name,
                        got: c.name(),
                    });
                }
                Ok(c) => (Some(c), ""),
                Err(why) => (None, why),
            };
            out.push(Slot {
                name,
                controller,
                missing,
            });
        }
        let mut bank = ControllerBank {
            slots: out,
            active: 0,
        };
        match bank.id_of(active).filter(|&id| bank.is_built(id)) {
            Some(id) => bank.active = usize::from(id),
            None => {
                return Err(BankError::ActiveNotBuilt {
                    active: active.to_string(),
                    built: bank.built_list(),
                });
            }
        }
        Ok(bank)
    }

    /// A bank of one controller (tests, single-controller callers).
    pub fn single(controller: Box<dyn Controller>) -> Self {
        let name = controller.name();
        ControllerBank {
            slots: vec![Slot {
                name,
                controller: Some(controller),
                missing: "",
            }],
            active: 0,
        }
    }

    /// One slot per kind of `ControllerKind::ALL`, in that order, each built from the
    /// configuration's gains; the configured kind is active. A kind the configuration cannot
    /// have (see [`buildable`]) leaves its slot empty; any other failure is an error, so that a
    /// bad setting is found before the run, not at the switch.
    pub fn from_config(config: &Config) -> Result<Self, AssembleError> {
        let first = config.controller.kind;
        let mut slots = Vec::with_capacity(ControllerKind::ALL.len());
        for kind in ControllerKind::ALL {
            let entry = match buildable(config, kind) {
                Ok(()) => Ok(assemble::controller(config, kind)?),
                // The configured kind must build: let the assembler say why it cannot.
                Err(_) if kind == first => Ok(assemble::controller(config, kind)?),
                Err(why) => Err(why),
            };
            slots.push((kind.name(), entry));
        }
        ControllerBank::new(slots, first.name()).map_err(|e| AssembleError::Controller {
            name: first.name(),
            message: e.to_string(),
        })
    }

    /// Slot names, by id.
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.slots.iter().map(|s| s.name)
    }

    /// Names of the slots that hold a controller.
    pub fn built(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.slots
            .iter()
            .filter(|s| s.controller.is_some())
            .map(|s| s.name)
    }

    fn built_list(&self) -> String {
        self.built().collect::<Vec<_>>().join(", ")
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn id_of(&self, name: &str) -> Option<ControllerId> {
        self.slots
            .iter()
            .position(|s| s.name == name)
            .map(|i| i as ControllerId)
    }

    pub fn name(&self, id: ControllerId) -> Option<&'static str> {
        self.slots.get(usize::from(id)).map(|s| s.name)
    }

    pub fn is_built(&self, id: ControllerId) -> bool {
        self.slots
            .get(usize::from(id))
            .is_some_and(|s| s.controller.is_some())
    }

    /// Why slot `id` is empty ("" when it is not).
    pub fn missing_reason(&self, id: ControllerId) -> &'static str {
        self.slots.get(usize::from(id)).map_or("", |s| s.missing)
    }

    pub fn active(&self) -> ControllerId {
        self.active as ControllerId
    }

    pub fn active_name(&self) -> &'static str {
        self.slots[self.active].name
    }

    /// The controller that runs this tick.
    #[inline]
    pub fn active_mut(&mut self) -> &mut dyn Controller {
        match self.slots[self.active].controller.as_deref_mut() {
            Some(c) => c,
            // The active slot is filled at construction and only ever refilled.
            None => unreachable!("the active bank slot is empty"),
        }
    }

    /// Makes slot `id` active. False (and nothing changes) when it is the active one already,
    /// out of range or empty. Loop thread: no allocation.
    #[inline]
    pub(crate) fn activate(&mut self, id: ControllerId) -> bool {
        let i = usize::from(id);
        if i == self.active || !self.is_built(id) {
            return false;
        }
        self.active = i;
        true
    }

    /// Puts `controller` in slot `id` and makes it active; returns what was there, to be
    /// dropped elsewhere. `Err` gives the controller back when `id` is out of range. Loop
    /// thread: moves boxes only.
    #[inline]
    pub(crate) fn install(
        &mut self,
        id: ControllerId,
        controller: Box<dyn Controller>,
    ) -> Result<Option<Box<dyn Controller>>, Box<dyn Controller>> {
        let Some(slot) = self.slots.get_mut(usize::from(id)) else {
            return Err(controller);
        };
        let old = slot.controller.replace(controller);
        self.active = usize::from(id);
        Ok(old)
    }

    /// Puts `controller` in slot `id` without changing which slot is active; returns what was
    /// there, to be dropped elsewhere. `Err` gives the controller back when `id` is out of
    /// range. Loop thread: moves boxes only.
    #[inline]
    pub(crate) fn replace(
        &mut self,
        id: ControllerId,
        controller: Box<dyn Controller>,
    ) -> Result<Option<Box<dyn Controller>>, Box<dyn Controller>> {
        match self.slots.get_mut(usize::from(id)) {
            Some(slot) => Ok(slot.controller.replace(controller)),
            None => Err(controller),
        }
    }
}
