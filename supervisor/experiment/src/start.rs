//! The start of a run from its seed: what both executors begin with.

use crate::config::{Experiment, InitialHeading, Missing};
use swarm_core::SimSetup;
use swarm_core::rng::Rng;
use swarm_core::tick::Swarm;
use swarm_core::world::{World, cluster};
use swarm_formation::{FormationBrain, Params};

/// The executor-independent start of a run, from its seed: tick rules, the
/// initial world, and each robot's initial heading interpretation. Both
/// executors start from exactly this.
pub struct Start {
    pub setup: SimSetup,
    pub world: World,
    pub headings: Vec<f64>,
}

pub fn start(exp: &Experiment) -> Start {
    let n = exp.robots;
    let mut layout = Rng::stream(exp.seed, 1);
    let mut positions = cluster(n, exp.init_pitch, exp.init_jitter, &mut layout);
    for p in &mut positions {
        p[0] += exp.init_centre[0];
        p[1] += exp.init_centre[1];
    }
    let mut informed = vec![false; n];
    if exp.informed_fraction > 0.0 {
        let k = ((exp.informed_fraction * n as f64).round() as usize).clamp(1, n);
        let mut pick = Rng::stream(exp.seed, 2);
        let mut slots: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = i + pick.below(n - i);
            slots.swap(i, j);
            informed[slots[i]] = true;
        }
    }
    let headings = match exp.init_heading {
        InitialHeading::Fixed(a) => vec![a; n],
        InitialHeading::Random => {
            let mut r = Rng::stream(exp.seed, 3);
            let h: Vec<f64> = (0..n).map(|_| r.range(0.0, std::f64::consts::TAU)).collect();
            let mean = h.iter().sum::<f64>() / n as f64;
            h.into_iter().map(|a| a - mean).collect()
        }
    };
    let setup = SimSetup {
        dt: exp.dt,
        limits: exp.limits,
        r_sense: exp.params.r_sense,
        r_body: exp.r_body,
        max_neighbours: exp.max_neighbours,
        max_command_accel: 1e4,
        informed,
        reference: exp.reference.clone(),
        targets: exp.targets.clone(),
    };
    Start { setup, world: World::new(positions), headings }
}

/// A fresh brain, as every robot starts, with its initial heading.
pub fn brain(exp: &Experiment, heading: f64) -> FormationBrain {
    FormationBrain::new(Params { initial_heading: heading, ..exp.params }, exp.shapes.clone())
}

/// The swarm at tick 0 of `exp`, and its initial heading interpretations:
/// what both executors start from.
pub fn initial_swarm(exp: &Experiment) -> (Swarm, Vec<f64>) {
    let Start { setup, world, headings } = start(exp);
    let mut swarm = Swarm::new(setup, world, exp.seed);
    swarm.hold = exp.runtime.missing == Missing::Hold;
    (swarm, headings)
}
