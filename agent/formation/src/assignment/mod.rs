//! The identity-based baseline (`[run] behaviour = "assignment"`): a central
//! planner that knows who every robot is gives each one a goal in the shape
//! ([`plan`]), and each robot goes to its own. This is the kind of method
//! the paper contrasts with: it works while the swarm is the one planned
//! for, and a robot killed leaves its goal empty until the planner notices
//! and plans again (`[assignment] reassign`).
//!
//! **The law.** a = k_p (g − p) − k_d v + f_avoid, g the robot's goal
//! (`Sense::goal`), f_avoid the identity-less law's collision avoidance
//! ([`forces::avoiding`], r_avoid and κ3). Speed-limited as the mean-shift
//! baseline limits its command: written a = k_d (u − v) + f_avoid with the
//! velocity command u = (k_p / k_d)(g − p) clamped to `max_speed`, which is
//! the PD law itself wherever the clamp does not bite. Without a goal: u = 0,
//! damping to rest, still avoiding.
//!
//! **Where the shape is.** Like the mean-shift baseline the robot is told the
//! shape's pose (`[init] interpretation = "common"`, its heading) and
//! broadcasts it in the identity-less layout ([`crate::brain::encode`]), so
//! the runtime measures all behaviours alike; the planner places its goals
//! with that same pose.

pub use swarm_shape::plan;

use crate::brain::broadcast;
use crate::forces;
use crate::mean_shift::law::clamp_speed;
use crate::negotiation::Interpretation;
use swarm_core::{Behaviour, Command, Sense, Vec2};

pub use swarm_shape::params::assignment::{DAMPING_GAIN, DETECT_S, MAX_PLANNED, POSITION_GAIN, Params, Reassign};

/// One robot of the assignment baseline: it goes to the goal it is told,
/// avoiding its neighbours. It keeps no state between ticks.
#[derive(Clone, Debug)]
pub struct AssignmentBrain {
    law: Params,
    r_avoid: f64,
    kappa3: f64,
    /// The shape's known pose, broadcast (the robot's own first position if
    /// none is told, which a checked config never leaves).
    at: Option<Vec2>,
    heading: f64,
}

impl AssignmentBrain {
    /// `robot` gives r_avoid, κ3 and the known pose of the shape; its other
    /// identity-less gains are not read.
    pub fn new(law: Params, robot: &crate::Params) -> AssignmentBrain {
        AssignmentBrain {
            law,
            r_avoid: robot.r_avoid,
            kappa3: robot.kappa3,
            at: robot.initial_position.map(Vec2::from),
            heading: robot.initial_heading,
        }
    }

    /// The acceleration: towards the goal (speed-limited), damped, avoiding.
    pub fn accel(&self, s: &Sense) -> Vec2 {
        let (kp, kd) = (self.law.position_gain, self.law.damping_gain);
        let p = s.position;
        let u = match s.goal {
            Some(g) if kd > 0.0 => clamp_speed(kp / kd * (g - p), self.law.max_speed),
            _ => Vec2::zeros(),
        };
        let avoid = forces::avoiding(p, s.neighbours.iter().map(|n| Vec2::from(n.position)), self.r_avoid, self.kappa3);
        kd * (u - s.velocity) + avoid
    }
}

impl Behaviour for AssignmentBrain {
    fn act(&mut self, s: &Sense) -> Command {
        let at = *self.at.get_or_insert(s.position);
        let known = Interpretation { p: at, phi: self.heading, ..Default::default() };
        Command::new(self.accel(s).into(), Some(broadcast(&known)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brain::decode;
    use swarm_core::Neighbour;

    fn sense<'a>(position: Vec2, velocity: Vec2, goal: Option<Vec2>, nb: &'a [Neighbour]) -> Sense<'a> {
        Sense {
            tick: 0,
            time: 0.0,
            dt: 0.01,
            robots: 1,
            target: 0,
            reference: None,
            goal,
            position,
            velocity,
            neighbours: nb,
        }
    }

    fn brain() -> AssignmentBrain {
        let robot = crate::Params { initial_position: Some([1.0, 2.0]), initial_heading: 0.5, ..Default::default() };
        AssignmentBrain::new(Params::default(), &robot)
    }

    /// A double integrator under the law, alone: it settles on its goal, and
    /// never faster than max_speed asks (the clamp on the command).
    #[test]
    fn a_robot_reaches_its_goal() {
        let mut b = brain();
        let (mut p, mut v, goal) = (Vec2::zeros(), Vec2::zeros(), Vec2::new(12.0, -5.0));
        let mut fastest: f64 = 0.0;
        for _ in 0..1500 {
            let a = Vec2::from(b.act(&sense(p, v, Some(goal), &[])).accel);
            v += a * 0.01;
            p += v * 0.01;
            fastest = fastest.max(v.norm());
        }
        assert!((p - goal).norm() < 1e-3, "{p:?}");
        assert!(v.norm() < 1e-3, "{v:?}");
        assert!(fastest <= 3.0 + 1e-9, "{fastest}");
        // It broadcasts the shape's known pose, not its goal nor itself.
        let known = decode(&b.act(&sense(p, v, Some(goal), &[])).payload);
        assert_eq!((known.p, known.phi), (Vec2::new(1.0, 2.0), 0.5));
    }

    /// Without a goal it damps to rest; a neighbour inside r_avoid pushes it
    /// away, goal or not.
    #[test]
    fn a_robot_avoids_a_neighbour() {
        let b = brain();
        let zero = Vec2::zeros();
        assert_eq!(b.accel(&sense(zero, Vec2::new(1.0, -2.0), None, &[])), Vec2::new(-4.0, 8.0));
        assert_eq!(b.accel(&sense(zero, zero, None, &[])), zero);
        let nb = [Neighbour { position: [0.5, 0.0], ..Default::default() }];
        let a = b.accel(&sense(zero, zero, None, &nb));
        assert!(a.x < -1.0 && a.y == 0.0, "{a:?}");
        // At its goal, the neighbour still pushes it off.
        let a = b.accel(&sense(zero, zero, Some(zero), &nb));
        assert!(a.x < -1.0, "{a:?}");
        // Two robots sent to goals 0.2 m apart (inside r_avoid) end farther
        // apart than their goals: avoidance wins over the pull.
        let (mut p, mut v) = ([Vec2::new(-3.0, 0.0), Vec2::new(3.0, 0.0)], [zero; 2]);
        let goals = [Vec2::new(-0.1, 0.0), Vec2::new(0.1, 0.0)];
        for _ in 0..2000 {
            let mut a = [zero; 2];
            for i in 0..2 {
                let nb = [Neighbour { position: p[1 - i].into(), ..Default::default() }];
                a[i] = b.accel(&sense(p[i], v[i], Some(goals[i]), &nb));
            }
            for i in 0..2 {
                v[i] += a[i] * 0.01;
                p[i] += v[i] * 0.01;
            }
        }
        let gap = (p[0] - p[1]).norm();
        assert!(gap > 0.6, "{p:?}");
    }
}
