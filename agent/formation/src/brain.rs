//! The formation behaviour: negotiation plus control law, one robot's brain.

use super::forces;
use super::gray::{GrayShape, Placement};
use super::negotiation::{self, Gains, Interpretation, Protocol, RefState};
use std::sync::Arc;
use swarm_core::{Behaviour, Command, PAYLOAD_WORDS, Payload, Sense, Vec2};

/// Every parameter of the algorithm; `Default` gives the paper's simulation
/// values.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Params {
    pub r_sense: f64,
    pub r_avoid: f64,
    pub gains: Gains,
    pub kappa1: f64,
    pub kappa2: f64,
    pub kappa3: f64,
    pub kappa4: f64,
    pub protocol: Protocol,
    /// Initial heading interpretation φ_c(t0).
    pub initial_heading: f64,
    /// Initial position interpretation p_c(t0) when every robot starts from
    /// the same one (`[init] interpretation = "common"`); `None`: each robot
    /// starts from its own position, as the paper's eq. (2) case does.
    pub initial_position: Option<[f64; 2]>,
    /// Adds the mean-shift exploration term (`[formation] explore`, beyond
    /// the paper; off by default: the paper's law).
    pub explore: bool,
    /// Its gain (`[formation] explore_gain`).
    pub explore_gain: f64,
}

/// The default `explore_gain`.
pub const EXPLORE_GAIN: f64 = 25.0;

impl Default for Params {
    fn default() -> Params {
        Params {
            r_sense: 2.5,
            r_avoid: 1.5,
            gains: Gains { c1: 1.5, mu1: 3.0, c3: 0.8, mu2: 1.5 },
            kappa1: 30.0,
            kappa2: 100.0,
            kappa3: 80.0,
            kappa4: 1.0,
            protocol: Protocol::Stationary,
            initial_heading: 0.0,
            initial_position: None,
            explore: false,
            explore_gain: EXPLORE_GAIN,
        }
    }
}

/// Encodes an interpretation into the broadcast payload (words 0–8).
pub fn encode(s: &Interpretation) -> Payload {
    let mut w = [0.0; PAYLOAD_WORDS];
    w[..9].copy_from_slice(&[s.p[0], s.p[1], s.v[0], s.v[1], s.dv[0], s.dv[1], s.phi, s.w, s.dw]);
    Payload(w)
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

/// One robot's brain. It knows the shapes (shared, read-only), the parameters,
/// and its own interpretation; nothing about who its neighbours are.
#[derive(Clone, Debug)]
pub struct FormationBrain {
    params: Params,
    pub(crate) shapes: Arc<Vec<GrayShape>>,
    state: Option<Interpretation>,
    scratch: Vec<Interpretation>,
    occupied: Vec<bool>,
    stab: forces::DiscMemo,
}

impl FormationBrain {
    pub fn new(params: Params, shapes: Arc<Vec<GrayShape>>) -> FormationBrain {
        assert!(!shapes.is_empty(), "a formation brain needs at least one shape");
        FormationBrain {
            params,
            shapes,
            state: None,
            scratch: Vec::new(),
            occupied: Vec::new(),
            stab: Default::default(),
        }
    }

    pub fn interpretation(&self) -> Option<&Interpretation> {
        self.state.as_ref()
    }
}

/// `x` turned by +90°: J x.
#[inline]
fn rot90(x: Vec2) -> Vec2 {
    Vec2::new(-x.y, x.x)
}

impl Behaviour for FormationBrain {
    fn act(&mut self, s: &Sense) -> Command {
        let prm = &self.params;
        // The interpretation starts at the robot's own position, or at the
        // common one every robot is told (also for a robot that joins
        // mid-run), heading as configured, at rest.
        let p0 = prm.initial_position.map_or(s.position, Vec2::from);
        let me = *self.state.get_or_insert(Interpretation { p: p0, phi: prm.initial_heading, ..Default::default() });

        self.scratch.clear();
        self.scratch.extend(s.neighbours.iter().filter(|n| n.has_payload != 0).map(|n| decode(&n.payload)));
        let reference = match (prm.protocol, s.reference) {
            (Protocol::TimeVarying, Some(r)) => Some(RefState {
                p: r.position.into(),
                v: r.velocity.into(),
                dv: r.accel.into(),
                phi: r.heading,
                w: r.turn_rate,
                dw: r.turn_accel,
            }),
            _ => None,
        };
        let me = negotiation::step(&me, &self.scratch, reference.as_ref(), prm.protocol, &prm.gains, s.dt);
        self.state = Some(me);

        let target = (s.target as usize).min(self.shapes.len() - 1);
        let shape = &self.shapes[target];
        let cell = shape.cell_size(s.robots.max(1) as usize, prm.r_avoid);
        let pl = Placement::new(shape, me.p, me.phi, cell);
        let (p, v) = (s.position, s.velocity);

        let f_form = forces::forming(shape, &pl, p, prm.r_sense, prm.kappa1);
        let f_stab = forces::stabilizing_memo(shape, target, &pl, p, prm.r_avoid, prm.kappa2, &mut self.stab);
        let positions = || s.neighbours.iter().map(|n| Vec2::from(n.position));
        let f_avoid = forces::avoiding(p, positions(), prm.r_avoid, prm.kappa3);
        // The formation's velocity field at the robot, v̂ = v_c + ω_c J r, and
        // its rigid-body derivative v̇_c + ω̇_c J r − ω_c² r.
        let r = p - me.p;
        let jr = rot90(r);
        let v_hat = me.v + me.w * jr;
        let dv_hat = me.dv + me.dw * jr - me.w * me.w * r;
        let f_align =
            forces::aligning(v, s.neighbours.iter().map(|n| Vec2::from(n.velocity)), v_hat, dv_hat, prm.kappa4);

        let mut accel = f_form + f_stab + f_avoid + f_align;
        if prm.explore {
            // Occupied: within r_avoid / 2 of a neighbour, at least one cell
            // (the authors' choice, r_avoid / 2 ≥ 2 r_body here).
            let occupy = ((prm.r_avoid / 2.0 / cell).floor() as i64).max(1);
            let (gain, scratch) = (prm.explore_gain, &mut self.occupied);
            accel += forces::exploring(shape, &pl, p, positions(), prm.r_sense, occupy, gain, scratch);
        }
        Command { accel: accel.into(), payload: encode(&me) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;
    use swarm_core::Neighbour;

    #[test]
    fn payload_round_trips() {
        let s = Interpretation {
            p: Vec2::new(1.0, 2.0),
            v: Vec2::new(3.0, 4.0),
            dv: Vec2::new(5.0, 6.0),
            phi: 7.0,
            w: 8.0,
            dw: 9.0,
        };
        assert_eq!(decode(&encode(&s)), s);
    }

    #[test]
    fn first_interpretation_is_the_robots_own_position() {
        let g = GrayShape::new(&BinaryGrid::parse_ascii("###\n###\n").unwrap(), 3);
        let mut b = FormationBrain::new(Params::default(), Arc::new(vec![g]));
        let nb = [Neighbour { position: [1.0, 0.0], ..Default::default() }];
        let s = Sense {
            tick: 0,
            time: 0.0,
            dt: 0.01,
            robots: 2,
            target: 0,
            reference: None,
            goal: None,
            position: Vec2::new(5.0, 5.0),
            velocity: Vec2::zeros(),
            neighbours: &nb,
        };
        let c = b.act(&s);
        // The neighbour had no payload yet, so no negotiation happened.
        assert_eq!(decode(&c.payload).p, Vec2::new(5.0, 5.0));
        assert!(c.accel.iter().all(|a| a.is_finite()));

        // Told a common start, it starts there instead.
        let prm = Params { initial_position: Some([-1.5, 0.25]), ..Params::default() };
        let mut b = FormationBrain::new(prm, b.shapes.clone());
        assert_eq!(decode(&b.act(&s).payload).p, Vec2::new(-1.5, 0.25));
        assert_eq!(b.interpretation().unwrap().p, Vec2::new(-1.5, 0.25));
    }
}
