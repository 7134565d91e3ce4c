//! Which law a robot runs (`[run] behaviour`), and the brain that runs it:
//! what both executors hold for every robot, so the tick loop is the same
//! whatever the law.

use crate::assignment::{self, AssignmentBrain};
use crate::brain::{FormationBrain, Params};
use crate::gray::GrayShape;
use crate::mean_shift::{self, MeanShiftBrain};
use std::sync::Arc;
use swarm_core::{Behaviour, Command, Sense};

/// The control law, with the parameters only it reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Law {
    /// Sun, Xu, Liu and Lü: negotiation plus eqs. (7)–(10) ([`FormationBrain`]).
    #[default]
    IdentityLess,
    /// The mean-shift baseline of Sun et al. 2023 ([`MeanShiftBrain`]).
    MeanShift(mean_shift::Params),
    /// The identity-based baseline: a central planner's goals
    /// ([`AssignmentBrain`], [`assignment::plan`]).
    Assignment(assignment::Params),
}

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
