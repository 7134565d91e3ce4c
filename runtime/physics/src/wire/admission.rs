//! Who may act for a slot: each slot's token, drawn once from the run's
//! secret, and the one publisher whose READY carried it. A slot's commands
//! are taken from that publisher alone.

use iceoryx2::identifiers::UniquePublisherId;
use std::collections::HashSet;
use swarm_core::world::World;
use swarm_transport::Secret;

/// What a command for a slot is, by who sent it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Sender {
    /// The slot's admitted publisher, with the slot's token.
    Robot,
    /// A publisher admitted before, for this slot or another (a dead
    /// robot's last commands after its slot has a new process): stale.
    Stale,
    /// Anybody else, or a wrong token: forged.
    Forged,
}

/// A slot's process, as admission knows it.
#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    /// Its current process has said it is ready (one that is not is
    /// starting: spawned, or restarted).
    ready: bool,
    publisher: Option<UniquePublisherId>,
}

pub(super) struct Admission {
    /// Each slot's token (see `swarm_transport::admission`).
    tokens: Vec<u64>,
    /// Every publisher ever admitted.
    admitted: HashSet<UniquePublisherId>,
    slots: Vec<Slot>,
}

impl Admission {
    /// Tokens for `slots` slots, `robots` of them in the world.
    pub(super) fn new(secret: &Secret, slots: usize, robots: usize) -> Admission {
        Admission {
            tokens: (0..slots).map(|slot| secret.token(slot)).collect(),
            admitted: HashSet::new(),
            slots: vec![Slot::default(); robots],
        }
    }

    /// Slot `slot` is in the world (an added robot's).
    pub(super) fn grow(&mut self, slot: usize) {
        if self.slots.len() <= slot {
            self.slots.resize(slot + 1, Slot::default());
        }
    }

    /// Whether `slot`'s process has said it is ready.
    pub(super) fn ready(&self, slot: usize) -> bool {
        self.slots.get(slot).is_some_and(|s| s.ready)
    }

    /// `slot`'s process is starting again (a restart) or gone: it is not
    /// ready until a new READY.
    pub(super) fn unready(&mut self, slot: usize) {
        if let Some(s) = self.slots.get_mut(slot) {
            s.ready = false;
        }
    }

    /// A READY for `slot` from `from` carrying `token`. True if admitted:
    /// the slot's commands come from this publisher now (a restarted
    /// robot's new process replaces the old one).
    pub(super) fn admit(&mut self, slot: usize, token: u64, from: UniquePublisherId) -> bool {
        let Some(s) = self.slots.get_mut(slot).filter(|_| self.tokens.get(slot) == Some(&token)) else {
            return false;
        };
        s.ready = true;
        s.publisher = Some(from);
        self.admitted.insert(from);
        true
    }

    /// `slot`'s robot on a host said READY there (its host's frame, sealed
    /// for the run and that host, says so): its commands come in that
    /// host's frames now.
    pub(super) fn admit_host(&mut self, slot: usize) {
        if let Some(s) = self.slots.get_mut(slot) {
            s.ready = true;
            s.publisher = None;
        }
    }

    /// Who sent a command for `slot` from `from` carrying `token`.
    pub(super) fn sender(&self, slot: usize, token: u64, from: UniquePublisherId) -> Sender {
        let token = self.tokens.get(slot) == Some(&token);
        let admitted = self.slots.get(slot).is_some_and(|s| s.publisher == Some(from));
        match (token, admitted) {
            (true, true) => Sender::Robot,
            (true, false) if self.admitted.contains(&from) => Sender::Stale,
            _ => Sender::Forged,
        }
    }

    /// Robots whose process is starting and has not said ready.
    pub(super) fn starting(&self, world: &World) -> Vec<usize> {
        (0..world.len()).filter(|&i| world.acts(i) && !self.ready(i)).collect()
    }
}
