//! How many connections who may hold: a total, with slots only root (and the daemon's own
//! user, whose watchdog probe must get through) may take, slots only operators and root may
//! take, and per-uid limits by role, so that users outside the groups, or viewers, cannot
//! fill the socket and lock an operator out.

use std::collections::HashMap;

use super::access::Role;

/// Connections served at once.
pub const MAX_CONNECTIONS: usize = 64;
/// Of those, kept for root and the daemon's own user.
pub const RESERVED_FOR_ROOT: usize = 4;
/// Of those, kept for operators (and root): viewers and others share the rest.
pub const RESERVED_FOR_OPERATORS: usize = 16;
/// Connections all clients in no group may hold together (they may only say `hello`).
pub const MAX_UNPRIVILEGED: usize = 8;

/// Connections one uid may hold, by its role (root and the daemon's user: no limit).
pub fn per_uid(role: Role) -> usize {
    match role {
        Role::Operator => 16,
        Role::Viewer => 8,
        Role::None => 2,
    }
}

/// The open connections, counted by class.
#[derive(Debug, Default)]
pub struct Slots {
    total: usize,
    /// Not root nor the daemon's user.
    ordinary: usize,
    /// Viewers and clients in no group.
    readers: usize,
    /// Clients in no group.
    unprivileged: usize,
    by_uid: HashMap<u32, usize>,
}

/// Who holds a slot (to give it back).
#[derive(Debug, Clone, Copy)]
pub struct Holder {
    uid: u32,
    role: Role,
    privileged: bool,
}

impl Slots {
    /// Takes a slot for `uid` with `role`; `privileged`: root or the daemon's own user.
    /// Refused: the limit that was reached, in words.
    pub fn take(&mut self, uid: u32, role: Role, privileged: bool) -> Result<Holder, String> {
        let mine = self.by_uid.get(&uid).copied().unwrap_or(0);
        let full = if self.total >= MAX_CONNECTIONS {
            Some(format!("all {MAX_CONNECTIONS} connections are in use"))
        } else if privileged {
            None
        } else if self.ordinary >= MAX_CONNECTIONS - RESERVED_FOR_ROOT {
            Some(format!(
                "the {} connections open to users other than root are in use",
                MAX_CONNECTIONS - RESERVED_FOR_ROOT
            ))
        } else if mine >= per_uid(role) {
            Some(format!(
                "uid {uid} already holds {mine} connections (at most {} for role {role:?})",
                per_uid(role)
            ))
        } else if role < Role::Operator && self.readers >= MAX_CONNECTIONS - RESERVED_FOR_OPERATORS
        {
            Some(format!(
                "the {} connections open to viewers are in use (the rest are kept for operators)",
                MAX_CONNECTIONS - RESERVED_FOR_OPERATORS
            ))
        } else if role == Role::None && self.unprivileged >= MAX_UNPRIVILEGED {
            Some(format!(
                "the {MAX_UNPRIVILEGED} connections open to users in neither group are in use"
            ))
        } else {
            None
        };
        if let Some(why) = full {
            return Err(why);
        }
        let h = Holder {
            uid,
            role,
            privileged,
        };
        self.count(h, true);
        Ok(h)
    }

    /// Frees the slot `h` took (when its connection closes).
    pub fn give_back(&mut self, h: Holder) {
        self.count(h, false);
    }

    fn count(&mut self, h: Holder, up: bool) {
        let step = |n: &mut usize| *n = if up { *n + 1 } else { n.saturating_sub(1) };
        step(&mut self.total);
        if !h.privileged {
            step(&mut self.ordinary);
            step(self.by_uid.entry(h.uid).or_default());
            if h.role < Role::Operator {
                step(&mut self.readers);
            }
            if h.role == Role::None {
                step(&mut self.unprivileged);
            }
        }
        if self.by_uid.get(&h.uid) == Some(&0) {
            self.by_uid.remove(&h.uid);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill(s: &mut Slots, uids: std::ops::Range<u32>, role: Role, each: usize) -> usize {
        let mut n = 0;
        for uid in uids {
            for _ in 0..each {
                if s.take(uid, role, false).is_ok() {
                    n += 1;
                }
            }
        }
        n
    }

    #[test]
    fn outsiders_and_viewers_cannot_lock_operators_or_root_out() {
        let mut s = Slots::default();
        // The attack: 4 users in no group, 16 connections each.
        assert_eq!(fill(&mut s, 1000..1004, Role::None, 16), MAX_UNPRIVILEGED);
        // Many viewers take what is left for readers, no more.
        let readers = MAX_CONNECTIONS - RESERVED_FOR_OPERATORS;
        assert_eq!(
            fill(&mut s, 2000..2100, Role::Viewer, 8),
            readers - MAX_UNPRIVILEGED
        );
        // An operator still gets in: what is left of the slots not kept for root.
        assert_eq!(
            fill(&mut s, 3000..3001, Role::Operator, 20),
            MAX_CONNECTIONS - RESERVED_FOR_ROOT - readers
        );
        // Root gets in even when every ordinary slot is gone.
        assert_eq!(fill(&mut s, 3001..3100, Role::Operator, 16), 0);
        assert!(s.take(0, Role::Operator, true).is_ok());
    }

    #[test]
    fn slots_come_back() {
        let mut s = Slots::default();
        let a = s.take(5, Role::None, false).unwrap();
        let _b = s.take(5, Role::None, false).unwrap();
        let e = s.take(5, Role::None, false).unwrap_err();
        assert!(e.contains("uid 5 already holds 2"), "{e}");
        s.give_back(a);
        assert!(s.take(5, Role::None, false).is_ok());
    }
}
