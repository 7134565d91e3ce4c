//! The messages that cross the boundary between a robot and the world.
//!
//! All of them are `#[repr(C)]`, `Copy` and hold only numbers, so the
//! multi-process runtime writes them straight into shared-memory samples
//! (`ZeroCopySend`).

use crate::Vec2;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Upper bound of `robot.max_neighbours`, the capacity of a sense message.
pub const MAX_NEIGHBOURS: usize = 1024;

/// Number of `f64` words in a broadcast payload (96 bytes).
pub const PAYLOAD_WORDS: usize = 12;

/// What a robot broadcasts to whoever senses it at the next tick. Opaque to the
/// runtime: the behaviour decides what the words mean.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Payload")]
pub struct Payload(pub [f64; PAYLOAD_WORDS]);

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
    /// 1 when `payload` holds a broadcast, 0 when the neighbour has not sent one
    /// yet (it joined this tick).
    pub has_payload: u32,
    pub _pad: u32,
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

/// What a robot answers: its acceleration command and its broadcast.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("swarm::Command")]
pub struct Command {
    pub accel: [f64; 2],
    pub payload: Payload,
}

impl Command {
    /// Replaces anything non-finite by zero and clamps the acceleration to
    /// `max_accel`. Returns the command and whether it had to be changed,
    /// because a misbehaving robot is data to count, not a crash.
    pub fn sanitized(self, max_accel: f64) -> (Command, bool) {
        let finite = self.accel.iter().all(|a| a.is_finite()) && self.payload.0.iter().all(|w| w.is_finite());
        if !finite {
            return (Command::default(), true);
        }
        let accel = Vec2::from(self.accel);
        let norm = accel.norm();
        if norm > max_accel {
            let accel = (accel * (max_accel / norm)).into();
            return (Command { accel, ..self }, true);
        }
        (self, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_neutralises_nan_and_clamps_huge() {
        let bad = Command { accel: [f64::NAN, 0.0], payload: Payload::default() };
        assert_eq!(bad.sanitized(10.0), (Command::default(), true));
        let mut p = Payload::default();
        p.0[3] = f64::INFINITY;
        assert!(Command { accel: [0.0, 0.0], payload: p }.sanitized(10.0).1);
        let (c, changed) = Command { accel: [300.0, 400.0], payload: Payload::default() }.sanitized(10.0);
        assert!(changed);
        assert!((c.accel[0] - 6.0).abs() < 1e-12 && (c.accel[1] - 8.0).abs() < 1e-12);
        let ok = Command { accel: [1.0, 2.0], payload: Payload::default() };
        assert_eq!(ok.sanitized(10.0), (ok, false));
    }
}
