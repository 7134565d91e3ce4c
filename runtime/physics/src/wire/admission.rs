//! Who may act for a slot: each slot's token, drawn once from the run's
//! secret, and the one publisher whose READY proved it
//! (`swarm_transport::admission::proof`: a keyed hash of the publisher's id
//! under the token, so one read in shared memory is worth nothing from
//! another publisher). The slot is bound to that publisher until its process
//! ends: another READY meanwhile is refused, and the slot's commands are
//! taken from that publisher alone, each carrying its proof.

use std::collections::HashMap;
use swarm_core::world::World;
use swarm_transport::Secret;
use swarm_transport::admission::proof;

/// What a command for a slot is, by who sent it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Sender {
    /// The slot's admitted publisher, with its proof.
    Robot,
    /// A publisher admitted before, for this slot or another (a dead
    /// robot's last commands after its slot has a new process): stale.
    Stale,
    /// Anybody else, or a wrong proof: forged.
    Forged,
}

/// A slot's process, as admission knows it.
#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    /// Its current process has said it is ready (one that is not is
    /// starting: spawned, or restarted). A READY is taken only then.
    ready: bool,
    /// Its publisher's id (`UniquePublisherId::value`) and the proof that
    /// publisher's messages carry.
    publisher: Option<(u128, u64)>,
}

pub(super) struct Admission {
    /// Each slot's token (see `swarm_transport::admission`).
    tokens: Vec<u64>,
    /// Every publisher ever admitted, with the proof its messages carry.
    admitted: HashMap<u128, u64>,
    slots: Vec<Slot>,
}

impl Admission {
    /// Tokens for `slots` slots, `robots` of them in the world.
    pub(super) fn new(secret: &Secret, slots: usize, robots: usize) -> Admission {
        Admission {
            tokens: (0..slots).map(|slot| secret.token(slot)).collect(),
            admitted: HashMap::new(),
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

    /// A READY for `slot` from the publisher whose id is `from`, carrying
    /// `claimed`. True if admitted:
    /// the proof is `from`'s under the slot's token, and the slot's process
    /// is starting (a bound slot's READY from anybody, its own robot too, is
    /// refused: a restarted robot's new process comes after the old one is
    /// known gone).
    pub(super) fn admit(&mut self, slot: usize, claimed: u64, from: u128) -> bool {
        let Some(&token) = self.tokens.get(slot) else { return false };
        let Some(s) = self.slots.get_mut(slot).filter(|s| !s.ready) else { return false };
        let expected = proof(token, slot, from);
        if claimed != expected {
            return false;
        }
        s.ready = true;
        s.publisher = Some((from, expected));
        self.admitted.insert(from, expected);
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

    /// Who sent a command for `slot` from `from` carrying `claimed`.
    /// (The slot's own publisher is looked for first: every tick's commands
    /// are its.)
    pub(super) fn sender(&self, slot: usize, claimed: u64, from: u128) -> Sender {
        if self.slots.get(slot).is_some_and(|s| s.publisher == Some((from, claimed))) {
            Sender::Robot
        } else if self.admitted.get(&from) == Some(&claimed) {
            Sender::Stale
        } else {
            Sender::Forged
        }
    }

    /// Robots whose process is starting and has not said ready.
    pub(super) fn starting(&self, world: &World) -> Vec<usize> {
        (0..world.len()).filter(|&i| world.acts(i) && !self.ready(i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn admission() -> (Admission, Secret) {
        let secret = Secret::from_hex("00112233445566778899aabbccddeeff").unwrap();
        (Admission::new(&secret, 8, 4), secret)
    }

    /// The audit's take-over: a process that copied a robot's messages out
    /// of shared memory has its proof, not its token, and the proof is
    /// worth nothing from its own publisher; one that has the token itself
    /// (it could ptrace the robot) still cannot rebind a slot whose robot
    /// lives. Both are refused, and the robot's commands still count.
    #[test]
    fn a_bound_slot_cannot_be_taken_by_a_copied_proof_or_by_the_token_itself() {
        let (mut a, secret) = admission();
        let (robot, thief) = ((0x11_u128 << 64) | 7, (0x12_u128 << 64) | 9);
        let token = secret.token(2);
        let copied = proof(token, 2, robot);
        assert!(a.admit(2, copied, robot));
        assert!(!a.admit(2, copied, thief), "a copied proof from another publisher");
        assert!(!a.admit(2, proof(token, 2, thief), thief), "the token itself, while the robot lives");
        assert!(!a.admit(2, copied, robot), "a second READY of the robot itself");
        assert_eq!(a.sender(2, copied, thief), Sender::Forged);
        assert_eq!(a.sender(2, copied, robot), Sender::Robot);
        assert_eq!(a.sender(2, copied ^ 1, robot), Sender::Forged, "its publisher with another proof");
    }

    /// Once the robot's process is gone (or restarting) the slot takes the
    /// next process's READY, and the old publisher's leftovers are stale.
    #[test]
    fn a_slot_whose_process_ended_takes_the_next_ready() {
        let (mut a, secret) = admission();
        let (old, new) = ((0x21_u128 << 64) | 3, (0x22_u128 << 64) | 5);
        let token = secret.token(1);
        assert!(a.admit(1, proof(token, 1, old), old));
        a.unready(1);
        assert!(!a.admit(1, proof(token, 2, new), new), "a proof for another slot");
        assert!(!a.admit(1, proof(token ^ 1, 1, new), new), "a guessed token");
        assert!(a.admit(1, proof(token, 1, new), new));
        assert_eq!(a.sender(1, proof(token, 1, old), old), Sender::Stale);
        assert_eq!(a.sender(1, proof(token, 1, new), new), Sender::Robot);
        assert!(!a.admit(7, proof(secret.token(7), 7, new), new), "a slot not in the world");
    }
}
