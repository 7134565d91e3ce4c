//! What a robot broadcasts of its view of the shape: its interpretation of
//! the shape's pose, in one payload layout every law writes (the mean-shift
//! and assignment baselines their fixed pose), so the observer measures
//! every law alike. It travels under one [`KIND`]: the laws that write it
//! read (and the observer measures) only payloads of that kind, never
//! another program's words.

use swarm_core::{Broadcast, Kind, PAYLOAD_WORDS, Payload, Vec2};

/// The kind of a payload in this layout (`Kind::named("swarm/interpretation")`;
/// the Python package's `swarm_robot.formation.KIND` is the same).
pub const KIND: Kind = Kind::named("swarm/interpretation");

/// One robot's interpretation of the target formation's pose.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Interpretation {
    pub p: Vec2,
    pub v: Vec2,
    /// v̇_c from the last update (broadcast for the 1/γ Σ v̇_c,j term).
    pub dv: Vec2,
    pub phi: f64,
    pub w: f64,
    pub dw: f64,
}

/// Encodes an interpretation into the broadcast payload (words 0–8).
pub fn encode(s: &Interpretation) -> Payload {
    let mut w = [0.0; PAYLOAD_WORDS];
    w[..9].copy_from_slice(&[s.p[0], s.p[1], s.v[0], s.v[1], s.dv[0], s.dv[1], s.phi, s.w, s.dw]);
    Payload(w)
}

/// The broadcast of an interpretation: [`encode`]'s words under [`KIND`].
pub fn broadcast(s: &Interpretation) -> Broadcast {
    Broadcast { kind: KIND, payload: encode(s) }
}

/// The interpretation a broadcast carries, `None` unless it is of [`KIND`].
pub fn read(b: &Broadcast) -> Option<Interpretation> {
    (b.kind == KIND).then(|| decode(&b.payload))
}

/// Decodes a payload written by [`encode`].
pub fn decode(p: &Payload) -> Interpretation {
    let w = &p.0;
    Interpretation {
        p: Vec2::new(w[0], w[1]),
        v: Vec2::new(w[2], w[3]),
        dv: Vec2::new(w[4], w[5]),
        phi: w[6],
        w: w[7],
        dw: w[8],
    }
}
