//! The formation behaviour: negotiation plus control law, one robot's brain.

use super::forces;
use super::gray::{GrayShape, Placement};
use super::negotiation::{self, Interpretation, Protocol, RefState};
use std::sync::Arc;
use swarm_core::{Behaviour, Command, Sense, Vec2};

pub use swarm_shape::interpretation::{KIND, broadcast, decode, encode};
pub use swarm_shape::params::{EXPLORE_GAIN, Params};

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
        // Only interpretations: another program's payload (another kind) is
        // not one, whatever its words.
        self.scratch.extend(s.neighbours.iter().filter_map(|n| n.told(KIND)).map(decode));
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
        Command::new(accel.into(), Some(broadcast(&me)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;
    use swarm_core::Neighbour;

    /// Tick 0's sense of a robot at (5, 5), at rest, one of two.
    fn at_five(neighbours: &[Neighbour]) -> Sense<'_> {
        Sense {
            tick: 0,
            time: 0.0,
            dt: 0.01,
            robots: 2,
            target: 0,
            reference: None,
            goal: None,
            position: Vec2::new(5.0, 5.0),
            velocity: Vec2::zeros(),
            neighbours,
        }
    }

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
        let s = at_five(&nb);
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

    /// A neighbour's payload of another kind (another program's, here a
    /// walker's count of what it senses) is not read as an interpretation:
    /// the brain acts to the bit as if that neighbour had sent nothing, and
    /// differently when the same words come as an interpretation.
    #[test]
    fn a_payload_of_another_kind_is_ignored() {
        let g = GrayShape::new(&BinaryGrid::parse_ascii("###\n###\n").unwrap(), 3);
        let shapes = Arc::new(vec![g]);
        let mut words = swarm_core::Payload::default();
        words.0[0] = 3.0;
        let from = |kind: Option<swarm_core::Kind>| {
            let told = kind.map(|kind| swarm_core::Broadcast { kind, payload: words });
            [Neighbour::new([5.5, 5.0], [0.1, 0.0], told)]
        };
        let act = |nb: &[Neighbour]| {
            let mut b = FormationBrain::new(Params::default(), shapes.clone());
            let s = at_five(nb);
            let c = b.act(&s);
            (c.accel.map(f64::to_bits), c.payload.0.map(f64::to_bits), c.kind)
        };
        let silent = act(&from(None));
        assert_eq!(act(&from(Some(swarm_core::Kind::named("swarm_robot/walker")))), silent);
        assert_ne!(act(&from(Some(KIND))), silent, "the same words as an interpretation are negotiated with");
        assert_eq!(silent.2, KIND.get());
    }
}
