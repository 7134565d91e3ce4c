//! The mean-shift shape assembly of Sun, Zhou, Ma et al., "Mean-shift
//! exploration in shape assembly of robot swarms" (Nat. Commun. 14, 3476,
//! 2023), as a second [`Behaviour`]: the baseline the identity-less law is
//! run against (`[run] behaviour = "mean-shift"`).
//!
//! Read from the authors' Matlab code (WindyLab/Shape-assembly-code), and
//! written anew. Each robot sums three velocity commands:
//! - shape-entering (`Fcn_CalEnteringCmd.m`): κ_enter ξ_i towards the nearest
//!   darker cell ([`law::entering`]);
//! - exploration (`Fcn_CalExplorationCmd.m`): κ_fill towards the weighted mean
//!   of the black cells it senses, plus κ_explore towards the weighted mean of
//!   those no neighbour occupies: the mean shift into free space
//!   ([`law::mean_points`]);
//! - interaction (`Fcn_CalInteractionCmd.m`): κ_avoid repulsion within
//!   r_avoid and κ_consensus velocity consensus ([`law::repelling`],
//!   [`law::consensus`]).
//!
//! **Velocity commands on a double integrator.** The authors' robots follow
//! their command with a first-order lag (`UpdateRobotMotion`: each 0.01 s
//! step v ← v + 0.1 (u − v), u clamped to v_max), i.e. v̇ = k_v (u − v) with
//! k_v = 0.1 / 0.01 s = 10 s⁻¹. Our robots take accelerations, so the brain
//! commands exactly that, a = k_v (u − v) with u clamped to the robot's
//! `max_speed`: semi-implicit Euler at Δt = 0.01 s then reproduces their
//! update, and their velocity-level gains hold unscaled. (The identity-less
//! law is force-level, which is why its `[formation] explore` option adds
//! the exploration term as a force, with its own gain.)
//!
//! **Where the shape is.** The authors' code negotiates the shape's position
//! and heading by finite-time consensus (`Fcn_NegotPositState.m`,
//! `Fcn_NegotOrientState.m`). This baseline does not: as in the paper's
//! Fig. 3(c) comparison ("all the robots know the location of the target
//! shape"), every robot is told the common start (`[init] interpretation =
//! "common"`, `shape_at`) and the heading, and keeps them. It broadcasts
//! them in the identity-less layout ([`crate::brain::encode`]) so that the
//! runtime measures both behaviours alike, but reads no neighbour's payload.
//!
//! **Grid.** The shape's cells, gray field and cell size are the ones the
//! identity-less law and the metrics use (eq. 1, l = √(√3/2 · n/n_cell) ·
//! r_avoid; the authors' mean-shift code takes √(π/4 · n/n_cell) · r_avoid,
//! 5 % smaller), so both behaviours fill the very shape that is measured.

pub mod law;

use crate::brain::broadcast;
use crate::gray::{GrayShape, Placement, ceil_i, floor_i};
use crate::negotiation::Interpretation;
use std::sync::Arc;
use swarm_core::{Behaviour, Command, Sense, Vec2};

pub use swarm_shape::params::mean_shift::Params;

/// One robot running the mean-shift law. It knows the shapes, where the
/// shape is and its heading; it keeps no other state between ticks.
#[derive(Clone, Debug)]
pub struct MeanShiftBrain {
    law: Params,
    r_sense: f64,
    r_avoid: f64,
    /// Where ρ_cen is: the common start, or (never with a checked config)
    /// the robot's own first position.
    at: Option<Vec2>,
    heading: f64,
    pub(crate) shapes: Arc<Vec<GrayShape>>,
    occupied: Vec<bool>,
}

impl MeanShiftBrain {
    /// `robot` gives what both behaviours share: r_sense, r_avoid and the
    /// known pose of the shape (`initial_position`, `initial_heading`); its
    /// identity-less gains are not read.
    pub fn new(law: Params, robot: &crate::Params, shapes: Arc<Vec<GrayShape>>) -> MeanShiftBrain {
        assert!(!shapes.is_empty(), "a mean-shift brain needs at least one shape");
        MeanShiftBrain {
            law,
            r_sense: robot.r_sense,
            r_avoid: robot.r_avoid,
            at: robot.initial_position.map(Vec2::from),
            heading: robot.initial_heading,
            shapes,
            occupied: Vec::new(),
        }
    }

    /// The velocity command u: the sum of the five terms, speed-limited.
    pub fn velocity_command(&mut self, s: &Sense) -> Vec2 {
        let law = self.law;
        let at = *self.at.get_or_insert(s.position);
        let shape = &self.shapes[(s.target as usize).min(self.shapes.len() - 1)];
        let cell = shape.cell_size(s.robots.max(1) as usize, self.r_avoid);
        let pl = Placement::new(shape, at, self.heading, cell);
        let p = s.position;
        let others = || s.neighbours.iter().map(|n| Vec2::from(n.position));
        // The authors' windows, in cells: a step's travel plus 3 for
        // entering; r_sense for the mean points; a neighbour occupies
        // max(r_avoid/2, 2 r_body) around it, at least one cell. None need
        // be wider than the grid (which also keeps absurd inputs finite).
        let cap = |x: f64| x.min((shape.width + shape.height) as f64);
        let reach = ceil_i(cap(law.max_speed * s.dt / cell)) + 3;
        let sense = ceil_i(cap(self.r_sense / cell)).max(1);
        let occupy = floor_i(cap((self.r_avoid / 2.0).max(2.0 * law.r_body) / cell)).max(1);

        let enter = law::entering(shape, &pl, p, reach, law.enter_gain);
        let m = law::mean_points(shape, &pl, p, others(), sense, occupy, &mut self.occupied);
        let fill = law::towards(m.fill, p, law.fill_gain);
        let explore = law::towards(m.explore, p, law.explore_gain);
        let avoid = law::repelling(p, others(), self.r_avoid, law.avoid_gain);
        let agree = law::consensus(s.velocity, s.neighbours.iter().map(|n| Vec2::from(n.velocity)), law.consensus_gain);
        let mut u = Vec2::zeros();
        for t in [enter, fill, explore, avoid, agree] {
            u += t;
        }
        law::clamp_speed(u, law.max_speed)
    }
}

impl Behaviour for MeanShiftBrain {
    fn act(&mut self, s: &Sense) -> Command {
        let u = self.velocity_command(s);
        let k = self.law.velocity_gain;
        let accel = (k * (u - s.velocity)).into();
        let known = Interpretation { p: self.at.unwrap_or(s.position), phi: self.heading, ..Default::default() };
        Command::new(accel, Some(broadcast(&known)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brain::decode;
    use crate::shape::BinaryGrid;
    use swarm_core::Neighbour;

    fn sense<'a>(position: [f64; 2], velocity: [f64; 2], neighbours: &'a [Neighbour]) -> Sense<'a> {
        let (position, velocity) = (position.into(), velocity.into());
        Sense {
            tick: 0,
            time: 0.0,
            dt: 0.01,
            robots: 1,
            target: 0,
            reference: None,
            goal: None,
            position,
            velocity,
            neighbours,
        }
    }

    /// One robot far outside a shape placed at the origin: entering alone
    /// acts, at 10 m/s clamped to 3 m/s, and the acceleration is k_v (u − v).
    #[test]
    fn the_velocity_command_is_followed_with_the_authors_lag() {
        let g = GrayShape::new(&BinaryGrid::parse_ascii("###\n###\n###\n").unwrap(), 2);
        let robot = crate::Params { initial_position: Some([0.0, 0.0]), ..crate::Params::default() };
        let mut b = MeanShiftBrain::new(Params::default(), &robot, Arc::new(vec![g]));
        let s = sense([0.0, 40.0], [1.0, 0.0], &[]);
        let u = b.velocity_command(&s);
        assert!(u[0].abs() < 1e-12 && (u[1] + 3.0).abs() < 1e-12, "{u:?}");
        let c = b.act(&s);
        assert!((c.accel[0] + 10.0).abs() < 1e-12 && (c.accel[1] + 30.0).abs() < 1e-9, "{:?}", c.accel);
        // It broadcasts the shape's known pose, never its own position.
        let known = decode(&c.payload);
        assert_eq!((known.p, known.phi, known.v), (Vec2::zeros(), 0.0, Vec2::zeros()));
    }

    /// In the middle of a black block, alone and at rest: nothing pulls.
    /// A neighbour close on the right pushes left (25 (1.5 − 0.5)/0.5 = 50,
    /// clamped), and its cells are no longer free, which pulls left too.
    #[test]
    fn inside_the_shape_only_neighbours_move_a_robot() {
        let g = GrayShape::new(&BinaryGrid::parse_ascii(&"#########\n".repeat(9)).unwrap(), 2);
        let robot = crate::Params { initial_position: Some([0.0, 0.0]), ..crate::Params::default() };
        let mut b = MeanShiftBrain::new(Params::default(), &robot, Arc::new(vec![g]));
        let u = b.velocity_command(&sense([0.0, 0.0], [0.0, 0.0], &[]));
        assert!(u[0].abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
        let nb = [Neighbour { position: [0.5, 0.0], ..Default::default() }];
        let u = b.velocity_command(&Sense { robots: 2, ..sense([0.0, 0.0], [0.0, 0.0], &nb) });
        assert!((u[0] + 3.0).abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
    }
}
