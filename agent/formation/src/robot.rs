//! Which law a robot runs (`[run] behaviour`), and the brain that runs it:
//! what both executors hold for every robot, so the tick loop is the same
//! whatever the law.

use crate::assignment::AssignmentBrain;
use crate::brain::{FormationBrain, Params};
use crate::gray::GrayShape;
use crate::mean_shift::MeanShiftBrain;
use crate::spec::RobotSpec;
use std::sync::Arc;
use swarm_core::{Behaviour, Command, Sense};

pub use swarm_shape::params::Law;

/// One robot's brain, of either law. An enum rather than a generic so that
/// one executor type holds robots of any law the config names.
#[derive(Clone, Debug)]
pub enum Brain {
    IdentityLess(FormationBrain),
    MeanShift(MeanShiftBrain),
    Assignment(AssignmentBrain),
}

impl Brain {
    /// A fresh brain of `law`; `params` holds the shared settings (r_sense,
    /// r_avoid, the initial or known pose of the shape) and the
    /// identity-less gains.
    pub fn new(law: &Law, params: Params, shapes: Arc<Vec<GrayShape>>) -> Brain {
        match law {
            Law::IdentityLess => Brain::IdentityLess(FormationBrain::new(params, shapes)),
            Law::MeanShift(ms) => Brain::MeanShift(MeanShiftBrain::new(*ms, &params, shapes)),
            Law::Assignment(a) => Brain::Assignment(AssignmentBrain::new(*a, &params)),
        }
    }

    /// A fresh brain of the law `spec` names, with the robot's own initial
    /// heading.
    pub fn from_spec(spec: &RobotSpec, initial_heading: f64, shapes: Arc<Vec<GrayShape>>) -> Brain {
        Brain::new(&spec.law, spec.params(initial_heading), shapes)
    }

    /// The shapes a target index names, now: told to every robot when a
    /// person draws a new one (a superset of what the brain knew, so the
    /// targets in force keep their shapes).
    pub fn learn_shapes(&mut self, shapes: Arc<Vec<GrayShape>>) {
        assert!(!shapes.is_empty(), "a brain needs at least one shape");
        match self {
            Brain::IdentityLess(b) => b.shapes = shapes,
            Brain::MeanShift(b) => b.shapes = shapes,
            // Its goals come placed in the world: the planner knows the shapes.
            Brain::Assignment(_) => {}
        }
    }
}

impl swarm_shape::Robot for Brain {
    fn new(law: &Law, params: Params, shapes: Arc<Vec<GrayShape>>) -> Brain {
        Brain::new(law, params, shapes)
    }
    fn learn_shapes(&mut self, shapes: Arc<Vec<GrayShape>>) {
        Brain::learn_shapes(self, shapes);
    }
}

impl Behaviour for Brain {
    #[inline]
    fn act(&mut self, sense: &Sense) -> Command {
        match self {
            Brain::IdentityLess(b) => b.act(sense),
            Brain::MeanShift(b) => b.act(sense),
            Brain::Assignment(b) => b.act(sense),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BinaryGrid;

    /// The robot builds the brain its spec's law names (a spec without a
    /// law means the identity-less one).
    #[test]
    fn a_spec_builds_the_brain_of_its_law() {
        let g = BinaryGrid::parse_ascii("###\n").unwrap();
        let ms = crate::mean_shift::Params { max_speed: 2.5, ..Default::default() };
        let spec = RobotSpec::new(&Params::default(), &Law::MeanShift(ms), 4, std::slice::from_ref(&g));
        let shapes = Arc::new(spec.gray_shapes().unwrap());
        assert!(matches!(Brain::from_spec(&spec, 0.0, shapes.clone()), Brain::MeanShift(_)));
        let mut v = serde_json::to_value(RobotSpec::new(&Params::default(), &Law::IdentityLess, 4, &[g])).unwrap();
        v.as_object_mut().unwrap().remove("law");
        let old: RobotSpec = serde_json::from_value(v).unwrap();
        assert!(matches!(Brain::from_spec(&old, 0.0, shapes), Brain::IdentityLess(_)));
    }
}
