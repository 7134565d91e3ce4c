//! The start of a run from its seed: what both executors begin with.

use crate::config::{Experiment, InitialHeading, InitialInterpretation, Missing};
use std::sync::Arc;
use swarm_core::SimSetup;
use swarm_core::rng::Rng;
use swarm_core::tick::Swarm;
use swarm_core::world::{World, cluster};
use swarm_shape::gray::GrayShape;
use swarm_shape::{Params, Robot};

/// The executor-independent start of a run, from its seed: tick rules, the
/// initial world, each robot's initial heading interpretation and the common
/// initial position interpretation, if any. Both executors start from exactly
/// this.
pub struct Start {
    pub setup: SimSetup,
    pub world: World,
    pub headings: Vec<f64>,
    /// Where every robot's interpretation of the shape's position starts
    /// (`[init] interpretation = "common"`), or `None`: at its own position.
    /// Robots that join later are told the same.
    pub shape_at: Option<[f64; 2]>,
}

pub fn start(exp: &Experiment) -> Start {
    let n = exp.run.robots;
    let mut layout = Rng::stream(exp.run.seed, 1);
    let mut positions = cluster(n, exp.init.pitch, exp.init.jitter, &mut layout);
    for p in &mut positions {
        p[0] += exp.init.centre[0];
        p[1] += exp.init.centre[1];
    }
    let mut informed = vec![false; n];
    if exp.reference.informed_fraction > 0.0 {
        let k = ((exp.reference.informed_fraction * n as f64).round() as usize).clamp(1, n);
        let mut pick = Rng::stream(exp.run.seed, 2);
        let mut slots: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = i + pick.below(n - i);
            slots.swap(i, j);
            informed[slots[i]] = true;
        }
    }
    let headings = match exp.init.heading {
        InitialHeading::Fixed(a) => vec![a; n],
        InitialHeading::Random => {
            let mut r = Rng::stream(exp.run.seed, 3);
            let h: Vec<f64> = (0..n).map(|_| r.range(0.0, std::f64::consts::TAU)).collect();
            let mean = h.iter().sum::<f64>() / n as f64;
            h.into_iter().map(|a| a - mean).collect()
        }
    };
    let shape_at = match exp.init.interpretation {
        InitialInterpretation::Own => None,
        InitialInterpretation::Common(Some(at)) => Some(at),
        InitialInterpretation::Common(None) => Some(centroid(&positions)),
    };
    let setup = SimSetup {
        dt: exp.run.dt,
        limits: exp.robot.limits,
        dynamics: exp.world.dynamics,
        sensing: exp.world.sensing,
        radio: exp.world.radio,
        r_sense: exp.formation.params.r_sense,
        r_body: exp.robot.r_body,
        max_neighbours: exp.robot.max_neighbours,
        max_command_accel: 1e4,
        informed,
        reference: exp.reference.path.clone(),
        targets: exp.formation.targets.clone(),
    };
    Start { setup, world: World::new(positions), headings, shape_at }
}

/// The mean of the initial positions, summed in slot order.
fn centroid(positions: &[swarm_core::Vec2]) -> [f64; 2] {
    let n = positions.len().max(1) as f64;
    let sum = positions.iter().fold([0.0; 2], |s, p| [s[0] + p[0], s[1] + p[1]]);
    [sum[0] / n, sum[1] / n]
}

/// The parameters every robot is told: the experiment's, with the common
/// start (`Start::shape_at`) resolved.
pub fn robot_params(exp: &Experiment, shape_at: Option<[f64; 2]>) -> Params {
    Params { initial_position: shape_at, ..exp.formation.params }
}

/// A fresh robot of the run's law, as every robot starts, with its initial
/// heading and the run's common start, if any.
pub fn robot<R: Robot>(exp: &Experiment, shape_at: Option<[f64; 2]>, heading: f64) -> R {
    robot_knowing(exp, &exp.formation.shapes, shape_at, heading)
}

/// [`robot`], knowing `shapes` (the config's and any drawn since).
pub fn robot_knowing<R: Robot>(
    exp: &Experiment,
    shapes: &Arc<Vec<GrayShape>>,
    shape_at: Option<[f64; 2]>,
    heading: f64,
) -> R {
    R::new(&exp.formation.law, Params { initial_heading: heading, ..robot_params(exp, shape_at) }, shapes.clone())
}

/// What both executors start from: the swarm at tick 0 of `exp`, its initial
/// heading interpretations and the common start, if any.
pub struct Initial {
    pub swarm: Swarm,
    pub headings: Vec<f64>,
    pub shape_at: Option<[f64; 2]>,
}

/// The swarm at tick 0 of `exp`, with what its brains start from.
pub fn initial_swarm(exp: &Experiment) -> Initial {
    let Start { setup, world, headings, shape_at } = start(exp);
    let mut swarm = Swarm::new(setup, world, exp.run.seed);
    swarm.hold = exp.runtime.missing == Missing::Hold;
    Initial { swarm, headings, shape_at }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, parse};
    use std::path::Path;

    fn experiment(init: &str) -> Experiment {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = format!(
            "[run]\nrobots = 20\nduration = 1.0\nseed = 3\n[formation]\nshape = \"../shapes/triangle.txt\"\n[init]\ncentre = [4.0, -1.0]\n{init}"
        );
        parse(&cfg, &src, &Overrides::default()).unwrap()
    }

    #[test]
    fn the_common_start_is_the_clusters_centroid_or_the_given_place() {
        assert_eq!(start(&experiment("")).shape_at, None);
        let st = start(&experiment("interpretation = \"common\"\n"));
        let n = st.world.len() as f64;
        let mean = |k: usize| st.world.position.iter().map(|p| p[k]).sum::<f64>() / n;
        let at = st.shape_at.unwrap();
        assert!((at[0] - mean(0)).abs() < 1e-12 && (at[1] - mean(1)).abs() < 1e-12, "{at:?}");
        assert!((at[0] - 4.0).abs() < 3.0 && (at[1] + 1.0).abs() < 3.0, "near the cluster's centre: {at:?}");
        let given = start(&experiment("interpretation = \"common\"\nshape_at = [7.0, 8.5]\n"));
        assert_eq!(given.shape_at, Some([7.0, 8.5]));
        // Same seed, same start, to the bit; and the brains are told it.
        assert_eq!(start(&experiment("interpretation = \"common\"\n")).shape_at, st.shape_at);
        let exp = experiment("interpretation = \"common\"\n");
        assert_eq!(robot_params(&exp, st.shape_at).initial_position, st.shape_at);
    }
}
