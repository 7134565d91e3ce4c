//! The assignment baseline's central planner in the loop
//! (`run.behaviour = "assignment"`): it knows every robot by its slot, gives
//! each a goal in the shape ([`swarm_shape::plan::plan`]) through
//! the core's goal channel (`Swarm::goal`, read into each robot's
//! `Sense::goal`), and, with `[assignment] reassign = "on-detect"`, plans
//! again when it notices that a robot has gone or joined.
//!
//! It is held by `drive_with`, the loop both executors run
//! (under `swarm run`, in the physics process), and reads only the world at
//! tick boundaries, so lockstep stays bit-identical to `swarm sim`. Its
//! delays are modelled, not measured: a change of membership is known
//! `detect_s` simulated seconds after it (a heartbeat timeout), and a plan
//! made at one boundary reaches the robots at the next (its compute time).
//! The wall time it takes is measured and reported ([`PlannerStats`]), and
//! changes nothing.

use crate::config::{Experiment, InitialHeading};
use std::time::{Duration, Instant};
use swarm_core::Vec2;
use swarm_core::tick::Swarm;
use swarm_shape::GrayShape;
use swarm_shape::Law;
use swarm_shape::params::assignment::{self, MAX_PLANNED, Reassign};
use swarm_shape::plan::{Target, plan};

/// What the planner did in a run (`summary.json`'s `planner`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlannerStats {
    /// Plans after the first (membership changes detected, target switches).
    pub replans: u64,
    /// Wall time of every plan, the first included, ms.
    pub compute_ms: f64,
    /// Of the slowest plan, ms.
    pub max_compute_ms: f64,
}

/// The planner of one run. Built only for the assignment law: other laws
/// have none and pay nothing.
pub struct Planner {
    law: assignment::Params,
    centre: [f64; 2],
    heading: f64,
    r_avoid: f64,
    /// The ticks from a change of membership to its detection.
    detect_ticks: u64,
    /// The slots it plans for: whom it believes to be in the swarm.
    members: Vec<usize>,
    /// Per slot: acting when it last looked (on-detect only).
    seen: Vec<bool>,
    /// The tick of the first change not yet detected.
    changed_at: Option<u64>,
    /// The target index its goals are for.
    target: u32,
    /// A plan made at the last boundary, applied at this one: per slot.
    pending: Option<Vec<Option<Vec2>>>,
    stats: PlannerStats,
}

impl Planner {
    /// The planner of `exp`, if its robots run the assignment law. It places
    /// the shape where they are told it is: the run's common start (as
    /// `start` resolves it) and heading.
    pub fn new(exp: &Experiment) -> Option<Planner> {
        let Law::Assignment(law) = exp.formation.law else {
            return None;
        };
        // A checked config has a common start and a fixed heading.
        let centre = crate::start::start(exp).shape_at.unwrap_or(exp.init.centre);
        let heading = match exp.init.heading {
            InitialHeading::Fixed(a) => a,
            InitialHeading::Random => 0.0,
        };
        let ticks = law.detect_s / exp.run.dt;
        let detect_ticks = if ticks.is_finite() && ticks > 0.0 { (ticks - 1e-9).ceil() as u64 } else { 0 };
        Some(Planner {
            law,
            centre,
            heading,
            r_avoid: exp.formation.params.r_avoid,
            detect_ticks,
            members: Vec::new(),
            seen: Vec::new(),
            changed_at: None,
            target: 0,
            pending: None,
            stats: PlannerStats::default(),
        })
    }

    /// Before tick 0: the first plan, over every robot acting, applied at once.
    pub fn start(&mut self, swarm: &mut Swarm, shapes: &[GrayShape]) {
        self.seen = (0..swarm.world.len()).map(|s| swarm.world.acts(s)).collect();
        self.members = (0..swarm.world.len()).filter(|&s| self.seen[s]).collect();
        self.target = swarm.setup.target_at(swarm.tick);
        let goals = self.plan(swarm, shapes);
        apply(swarm, &goals);
    }

    /// At a tick boundary, after the scenario has acted: the last boundary's
    /// plan reaches the robots, then the planner looks at the swarm and
    /// plans again if it must (applied at the next boundary).
    pub fn boundary(&mut self, swarm: &mut Swarm, shapes: &[GrayShape]) {
        if let Some(goals) = self.pending.take() {
            apply(swarm, &goals);
        }
        let now = swarm.tick;
        let mut replan = false;
        if self.law.reassign == Reassign::OnDetect {
            self.seen.resize(swarm.world.len(), false);
            for slot in 0..swarm.world.len() {
                let acts = swarm.world.acts(slot);
                if acts != self.seen[slot] {
                    self.seen[slot] = acts;
                    self.changed_at.get_or_insert(now);
                }
            }
            if self.changed_at.is_some_and(|at| now >= at.saturating_add(self.detect_ticks)) {
                self.changed_at = None;
                self.members = (0..self.seen.len()).filter(|&s| self.seen[s]).collect();
                replan = true;
            }
        }
        // A switch of target is the planner's own schedule: it plans for it
        // at once, over the robots it believes in.
        let target = swarm.setup.target_at(now);
        if target != self.target {
            self.target = target;
            replan = true;
        }
        if replan {
            self.stats.replans += 1;
            self.pending = Some(self.plan(swarm, shapes));
        }
    }

    /// What it did, for the summary.
    pub fn stats(&self) -> PlannerStats {
        self.stats
    }

    /// One plan over `members` (at most [`MAX_PLANNED`], in slot order) for
    /// the target in force: per slot, its goal. Timed.
    fn plan(&mut self, swarm: &Swarm, shapes: &[GrayShape]) -> Vec<Option<Vec2>> {
        let began = Instant::now();
        let mut goals = vec![None; swarm.world.len()];
        if let Some(shape) = shapes.get((self.target as usize).min(shapes.len().saturating_sub(1))) {
            let slots = &self.members[..self.members.len().min(MAX_PLANNED)];
            let at: Vec<Vec2> = slots.iter().map(|&s| swarm.world.position[s]).collect();
            let target = Target { shape, centre: self.centre.into(), heading: self.heading, r_avoid: self.r_avoid };
            for (&slot, goal) in slots.iter().zip(plan(&target, &at)) {
                goals[slot] = goal;
            }
        }
        let took = ms(began.elapsed());
        self.stats.compute_ms += took;
        self.stats.max_compute_ms = self.stats.max_compute_ms.max(took);
        goals
    }
}

/// Every slot's goal from `goals` (a slot past its end, joined since: none).
fn apply(swarm: &mut Swarm, goals: &[Option<Vec2>]) {
    for (slot, g) in swarm.goal.iter_mut().enumerate() {
        *g = goals.get(slot).copied().flatten();
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, parse};
    use crate::start::initial_swarm;
    use std::path::Path;

    fn experiment(extra: &str) -> Experiment {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = format!(
            "[run]\nrobots = 8\nduration = 1.0\nbehaviour = \"assignment\"\n[formation]\nshape = \"../shapes/triangle.txt\"\n[init]\ninterpretation = \"common\"\n{extra}"
        );
        parse(&cfg, &src, &Overrides::default()).unwrap()
    }

    /// Boundaries from the swarm's tick up to `to`, as the loop calls them.
    fn tick_to(p: &mut Planner, swarm: &mut Swarm, shapes: &[GrayShape], to: u64) {
        while swarm.tick < to {
            swarm.tick += 1;
            p.boundary(swarm, shapes);
        }
    }

    /// A kill is noticed detect_s after it (5 ticks), planned for then, and
    /// the goals reach the robots one tick later: the dead slot's is gone.
    #[test]
    fn a_failure_is_replanned_for_once_detected_and_applied_a_tick_later() {
        let exp = experiment("[assignment]\nreassign = \"on-detect\"\ndetect_s = 0.05\n");
        let mut swarm = initial_swarm(&exp).swarm;
        let mut p = Planner::new(&exp).unwrap();
        p.start(&mut swarm, &exp.formation.shapes);
        assert!(swarm.goal.iter().all(|g| g.is_some()), "every robot a goal before tick 0");
        let first = swarm.goal.clone();
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 9);
        // The scenario kills at the boundary of tick 10, before the planner looks.
        swarm.tick = 10;
        swarm.remove(3);
        p.boundary(&mut swarm, &exp.formation.shapes);
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 15);
        assert_eq!((swarm.goal.clone(), p.stats().replans), (first.clone(), 1), "planned at 15, not applied yet");
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 16);
        assert_eq!(swarm.goal[3], None);
        assert_eq!(swarm.goal.iter().filter(|g| g.is_some()).count(), 7);
        assert_ne!(swarm.goal, first, "placed for 7 robots");
        // A robot that joins (seen at 17) is planned for at 22, told at 23.
        let slot = swarm.add(Vec2::zeros(), false);
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 22);
        assert_eq!((swarm.goal[slot], p.stats().replans), (None, 2));
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 23);
        assert!(swarm.goal[slot].is_some());
    }

    /// `never`: the first plan stays; a dead robot keeps its (empty) goal
    /// and a newcomer gets none. Other laws have no planner at all.
    #[test]
    fn never_keeps_the_first_plan() {
        let exp = experiment("");
        let mut swarm = initial_swarm(&exp).swarm;
        let mut p = Planner::new(&exp).unwrap();
        p.start(&mut swarm, &exp.formation.shapes);
        let first = swarm.goal.clone();
        swarm.remove(3);
        let slot = swarm.add(Vec2::zeros(), false);
        tick_to(&mut p, &mut swarm, &exp.formation.shapes, 100);
        assert_eq!(swarm.goal[..8], first[..]);
        assert_eq!((swarm.goal[slot], p.stats().replans), (None, 0));
        let mut il = experiment("");
        il.formation.law = Law::IdentityLess;
        assert!(Planner::new(&il).is_none());
    }
}
