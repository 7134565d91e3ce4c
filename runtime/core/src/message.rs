//! The messages that cross the boundary between a robot and the world.
//!
//! All of them are `#[repr(C)]`, `Copy` and hold only numbers, so the
//! multi-process runtime writes them straight into shared-memory samples
//! (`ZeroCopySend`).

use crate::Vec2;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use std::num::NonZeroU32;

/// Upper bound of `robot.max_neighbours`, the capacity of a sense message.
pub const MAX_NEIGHBOURS: usize = 1024;

/// Number of `f64` words in a broadcast payload (96 bytes).
pub const PAYLOAD_WORDS: usize = 12;

/// What a robot broadcasts to whoever senses it at the next tick. Opaque to the
/// runtime: the behaviour decides what the words mean, and says so by the
/// [`Kind`] it sends them under.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Payload")]
pub struct Payload(pub [f64; PAYLOAD_WORDS]);

impl Payload {
    /// Every word is +0.0: there is nothing to broadcast.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|w| w.to_bits() == 0)
    }
}

/// What a payload's words mean: the law (or layout) that wrote them. A law
/// reads only the payloads of its own kind, so robots of different programs
/// in one swarm do not read each other's words as their own. On the wire a
/// kind is a nonzero `u32`; 0 means "no broadcast".
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Kind(NonZeroU32);

impl Kind {
    /// The kind a name stands for: FNV-1a (32 bits) of its UTF-8 bytes, 1
    /// where that is 0. The Python package computes the same
    /// (`swarm_robot.kind`), so a law in either language names its kind by a
    /// string and two programs that name the same string read each other.
    pub const fn named(name: &str) -> Kind {
        let bytes = name.as_bytes();
        let mut h: u32 = 0x811c_9dc5;
        let mut i = 0;
        while i < bytes.len() {
            h ^= bytes[i] as u32;
            h = h.wrapping_mul(0x0100_0193);
            i += 1;
        }
        match NonZeroU32::new(h) {
            Some(k) => Kind(k),
            None => Kind(NonZeroU32::MIN),
        }
    }

    /// The kind a wire word says, `None` for 0 (no broadcast).
    pub const fn from_wire(v: u32) -> Option<Kind> {
        match NonZeroU32::new(v) {
            Some(k) => Some(Kind(k)),
            None => None,
        }
    }

    pub const fn get(self) -> u32 {
        self.0.get()
    }
}

/// A broadcast as the runtime keeps it: the words and the kind they were sent
/// under.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Broadcast {
    pub kind: Kind,
    pub payload: Payload,
}

/// One sensed neighbour: where it is, how it moves, what it last broadcast.
/// It carries no identity, and the order of neighbours in a [`Sense`] follows
/// their positions, never who they are.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Neighbour")]
pub struct Neighbour {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub payload: Payload,
    /// The [`Kind`] of `payload`; 0 when the neighbour broadcasts nothing
    /// (it has not answered yet, or sends no payload).
    pub kind: u32,
    pub _pad: u32,
}

impl Neighbour {
    /// The neighbour's message about `b` (or nothing).
    pub fn new(position: [f64; 2], velocity: [f64; 2], b: Option<Broadcast>) -> Neighbour {
        let (payload, kind) = b.map_or((Payload::default(), 0), |b| (b.payload, b.kind.get()));
        Neighbour { position, velocity, payload, kind, _pad: 0 }
    }

    /// Its broadcast, if it sent one.
    pub fn broadcast(&self) -> Option<Broadcast> {
        Kind::from_wire(self.kind).map(|kind| Broadcast { kind, payload: self.payload })
    }

    /// Its payload if it is of `kind`: what a law reads of a neighbour.
    pub fn told(&self, kind: Kind) -> Option<&Payload> {
        (self.kind == kind.get()).then_some(&self.payload)
    }
}

/// The user's reference signal for the formation, given only to informed robots:
/// position, velocity and acceleration; heading, turn rate and its derivative.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Reference")]
pub struct Reference {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub accel: [f64; 2],
    pub heading: f64,
    pub turn_rate: f64,
    pub turn_accel: f64,
}

/// Everything a robot knows at one tick.
#[derive(Clone, Copy, Debug)]
pub struct Sense<'a> {
    pub tick: u64,
    /// Simulated time of this tick, s.
    pub time: f64,
    /// Control period, s.
    pub dt: f64,
    /// Live robot count, as the supervisor announces it.
    pub robots: u32,
    /// Index of the target the run currently asks for (for the formation
    /// behaviour: which shape).
    pub target: u32,
    /// The reference signal, for informed robots only.
    pub reference: Option<Reference>,
    /// What a central planner told this robot: the world point it is to
    /// reach (the assignment baseline). `None` for identity-less laws, which
    /// ignore it, and for a robot the planner gave no goal.
    pub goal: Option<Vec2>,
    /// Own position and velocity, from the positioning system.
    pub position: Vec2,
    pub velocity: Vec2,
    /// Robots within sensing range, in an order given by their positions.
    pub neighbours: &'a [Neighbour],
}

/// What a robot answers: its acceleration command and its broadcast (the
/// payload and its [`Kind`]; kind 0 and an empty payload: no broadcast).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Command")]
pub struct Command {
    pub accel: [f64; 2],
    pub payload: Payload,
    pub kind: u32,
    pub _pad: u32,
}

impl Command {
    /// `accel`, broadcasting `b` (or nothing).
    pub fn new(accel: [f64; 2], b: Option<Broadcast>) -> Command {
        let (payload, kind) = b.map_or((Payload::default(), 0), |b| (b.payload, b.kind.get()));
        Command { accel, payload, kind, _pad: 0 }
    }

    /// What it broadcasts, if anything.
    pub fn broadcast(&self) -> Option<Broadcast> {
        Kind::from_wire(self.kind).map(|kind| Broadcast { kind, payload: self.payload })
    }

    /// Drops a payload sent without a kind (no reader could tell what its
    /// words mean), replaces anything non-finite by zero and clamps the
    /// acceleration to `max_accel`. Returns the command and whether it had
    /// to be changed, because a misbehaving robot is data to count, not a
    /// crash. A payload without a kind leaves the acceleration standing.
    pub fn sanitized(self, max_accel: f64) -> (Command, bool) {
        if self.kind == 0 && !self.payload.is_empty() {
            let (c, _) = Command { payload: Payload::default(), _pad: 0, ..self }.sanitized(max_accel);
            return (c, true);
        }
        let finite = self.accel.iter().all(|a| a.is_finite()) && self.payload.0.iter().all(|w| w.is_finite());
        if !finite {
            return (Command::default(), true);
        }
        let accel = Vec2::from(self.accel);
        let norm = accel.norm();
        if norm > max_accel {
            let accel = (accel * (max_accel / norm)).into();
            return (Command { accel, _pad: 0, ..self }, true);
        }
        (Command { _pad: 0, ..self }, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_neutralises_nan_and_clamps_huge() {
        let kind = Some(Kind::named("test"));
        let bad = Command::new([f64::NAN, 0.0], None);
        assert_eq!(bad.sanitized(10.0), (Command::default(), true));
        let mut p = Payload::default();
        p.0[3] = f64::INFINITY;
        assert!(Command::new([0.0, 0.0], kind.map(|kind| Broadcast { kind, payload: p })).sanitized(10.0).1);
        let (c, changed) = Command::new([300.0, 400.0], None).sanitized(10.0);
        assert!(changed);
        assert!((c.accel[0] - 6.0).abs() < 1e-12 && (c.accel[1] - 8.0).abs() < 1e-12);
        let ok = Command::new([1.0, 2.0], None);
        assert_eq!(ok.sanitized(10.0), (ok, false));
    }

    /// A payload without a kind is counted and dropped, its acceleration
    /// kept (even a NaN payload: no reader would have read it); an empty
    /// one without a kind is simply no broadcast.
    #[test]
    fn a_payload_without_a_kind_is_counted_and_dropped() {
        let mut p = Payload::default();
        p.0[0] = 7.0;
        let c = Command { accel: [1.0, 2.0], payload: p, kind: 0, _pad: 0 };
        let (s, bad) = c.sanitized(10.0);
        assert!(bad);
        assert_eq!((s.accel, s.broadcast(), s.payload), ([1.0, 2.0], None, Payload::default()));
        p.0[0] = f64::NAN;
        let (s, bad) = Command { payload: p, ..c }.sanitized(10.0);
        assert_eq!((s.accel, s.broadcast(), bad), ([1.0, 2.0], None, true));
        let silent = Command::new([1.0, 2.0], None);
        assert_eq!(silent.sanitized(10.0), (silent, false));
        assert_eq!(silent.broadcast(), None);
        // -0.0 is not nothing: its bits are set.
        p.0[0] = -0.0;
        assert!(Command { payload: p, ..c }.sanitized(10.0).1);
    }

    /// FNV-1a of the name, never 0, as `swarm_robot.kind` computes it
    /// (`python/swarm_robot/messages.py`).
    #[test]
    fn a_kind_is_the_fnv1a_of_its_name() {
        assert_eq!(Kind::named("").get(), 0x811c_9dc5);
        assert_eq!(Kind::named("a").get(), 0xe40c_292c);
        assert_ne!(Kind::named("walker"), Kind::named("walker2"));
        assert_eq!(Kind::from_wire(0), None);
        assert_eq!(Kind::from_wire(Kind::named("a").get()), Some(Kind::named("a")));
        let b = Broadcast { kind: Kind::named("a"), payload: Payload([0.5; PAYLOAD_WORDS]) };
        let n = Neighbour::new([1.0, 2.0], [0.0, 0.0], Some(b));
        assert_eq!(n.broadcast(), Some(b));
        assert_eq!(n.told(Kind::named("a")), Some(&b.payload));
        assert_eq!(n.told(Kind::named("b")), None);
        assert_eq!(Neighbour::new([1.0, 2.0], [0.0, 0.0], None).broadcast(), None);
    }
}
