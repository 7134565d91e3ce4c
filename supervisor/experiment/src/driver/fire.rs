//! What each action does when its event fires (and when a lasting one
//! ends): one function per action that needs more than a line, and the
//! account of the firing in events.csv and the summary's stats.

use super::host::{host_ends, host_fires};
use super::{Driver, EventStats, Processes, Stage, fresh_heading};
use crate::config::Experiment;
use crate::recovery::{Effect, Membership};
use crate::scenario::{Action, Ending, Firing, GridError, Place, Selection, ShapeChange};
use std::sync::Arc;
use swarm_shape::gray::GrayShape;

/// Why a drawn shape did not become the target (events.csv's outcome).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DrawError {
    #[error("ignored: {0}")]
    Grid(#[from] GridError),
    #[error("ignored: this executor cannot tell its robots a drawn shape")]
    Untold,
}

/// A drawn shape (checked when parsed) becomes the next target index,
/// told to every robot first.
fn drawn<P: Processes + ?Sized>(
    known: &mut Arc<Vec<GrayShape>>,
    rows: &[String],
    exp: &Experiment,
    procs: &mut P,
) -> Result<u32, DrawError> {
    let grid = crate::scenario::grid_of(rows)?.upscale(exp.formation.cell_scale.max(1));
    let mut shapes = known.as_ref().clone();
    shapes.push(GrayShape::new(&grid, exp.formation.gray_levels));
    let shapes = Arc::new(shapes);
    if !procs.shapes(&shapes, &grid) {
        return Err(DrawError::Untold);
    }
    *known = shapes;
    Ok(known.len() as u32 - 1)
}

/// A `link`, `noise` or `partition` fault (firing `tag`, on `slots`), into
/// the world's faults until its end clears it.
fn world_fault<P: Processes + ?Sized>(stage: &mut Stage<P>, action: &Action, slots: &[usize], tag: usize) {
    use swarm_core::faults::{LinkFault, Noise};
    let len = stage.world().len();
    let marked = || {
        let mut mark = vec![false; len];
        for &s in slots {
            mark[s] = true;
        }
        mark
    };
    let faults = &mut stage.swarm.faults;
    match *action {
        Action::Link { drop, delay, jitter, duplicate, .. } => {
            faults.links.push(LinkFault { drop, delay, jitter, duplicate, targets: marked(), tag });
        }
        Action::Noise { std, .. } => faults.noise.push(Noise { std, targets: marked(), tag }),
        Action::Partition { split, .. } => faults.partitions.push((tag, split.partition())),
        _ => {}
    }
}

/// How a firing is shown in events.csv.
struct Shown {
    targets: usize,
    selection: String,
    outcome: String,
}

impl Driver {
    /// A lasting action's end: thaw, clear its faults, heal or speed up its host.
    pub(super) fn end<P: Processes + ?Sized>(&mut self, stage: &mut Stage<P>, end: &Ending) {
        match end.action {
            Action::Freeze { .. } => {
                for &s in &end.slots {
                    stage.thaw(s);
                }
            }
            Action::Link { .. } | Action::Noise { .. } | Action::Partition { .. } => {
                stage.swarm.faults.clear(end.tag);
            }
            Action::Host { host, fault } => host_ends(&mut self.hosts, stage, (host, fault), end.tag),
            _ => {}
        }
    }

    /// Applies firing `f` before tick `tick`; `positions` are the robots that
    /// acted when it was selected.
    pub(super) fn fire<P: Processes + ?Sized>(
        &mut self,
        stage: &mut Stage<P>,
        f: Firing,
        tick: u64,
        exp: &Experiment,
        positions: &[(usize, [f64; 2])],
    ) {
        let stat = self.stats.len();
        let selection = match f.action.targets() {
            Some(t) => format!("{} {} of {}", t.select.name(), f.slots.len(), positions.len()),
            None => String::new(),
        };
        let mut shown = Shown { targets: f.slots.len(), selection, outcome: "ok".into() };
        match &f.action {
            Action::Add { place, .. } => self.add(stage, exp, &f, *place, positions, &mut shown),
            Action::Kill { inert, .. } => {
                for &s in &f.slots {
                    stage.kill(s, *inert, stat);
                }
                self.killed += f.slots.len() as u64;
            }
            Action::Remove { .. } => {
                for &s in &f.slots {
                    stage.remove(s, stat);
                }
                self.killed += f.slots.len() as u64;
            }
            Action::Restart { .. } => {
                for &s in &f.slots {
                    let heading = fresh_heading(exp, &mut self.rng);
                    stage.restart(s, heading, stat);
                }
            }
            Action::Freeze { .. } => {
                for &s in &f.slots {
                    stage.freeze(s, stat);
                }
            }
            Action::Link { .. } | Action::Noise { .. } | Action::Partition { .. } => {
                world_fault(stage, &f.action, &f.slots, f.tag);
            }
            Action::Shape(change) => self.shape(stage, change, tick, exp, &mut shown.outcome),
            Action::Reference(path) => stage.swarm.setup.reference = Some(path.clone()),
            Action::Stop => self.stopped = true,
            Action::Host { host, fault } => {
                let fired = host_fires(&mut self.hosts, stage, (*host, *fault), f.tag, stat);
                shown = Shown { targets: fired.targets, selection: fired.selection, outcome: fired.outcome };
                self.killed += fired.killed as u64;
            }
        }
        self.account(stage, f, tick as f64 * exp.run.dt, positions.len(), shown);
    }

    /// An `add`: as many of the robots asked for as there are free slots.
    fn add<P: Processes + ?Sized>(
        &mut self,
        stage: &mut Stage<P>,
        exp: &Experiment,
        f: &Firing,
        place: Place,
        positions: &[(usize, [f64; 2])],
        shown: &mut Shown,
    ) {
        let room = exp.runtime.max_robots.saturating_sub(stage.world().len());
        let want = f.asked.min(room);
        let where_ =
            super::placements(place, want, positions, exp.formation.params.r_sense, exp.robot.r_body, &mut self.rng);
        shown.targets = where_.len();
        for q in where_ {
            let heading = fresh_heading(exp, &mut self.rng);
            let informed = exp.reference.informed_fraction > 0.0 && self.rng.unit() < exp.reference.informed_fraction;
            stage.add(q, heading, informed);
        }
        self.added += shown.targets as u64;
        if shown.targets < f.asked {
            shown.outcome = format!("added {} of {}: no more slots (runtime.max_robots)", shown.targets, f.asked);
        }
    }

    /// A `shape`: the target from this tick until the next scheduled switch.
    fn shape<P: Processes + ?Sized>(
        &mut self,
        stage: &mut Stage<P>,
        change: &ShapeChange,
        tick: u64,
        exp: &Experiment,
        outcome: &mut String,
    ) {
        let shape = match change {
            ShapeChange::Index(k) => Some(*k),
            ShapeChange::Drawn(rows) => {
                drawn(&mut self.shapes, rows, exp, stage.procs).map_err(|e| *outcome = e.to_string()).ok()
            }
        };
        if let Some(shape) = shape {
            let targets = &mut stage.swarm.setup.targets;
            let at = targets.partition_point(|(k, _)| *k <= tick);
            targets.insert(at, (tick, shape));
        }
    }

    /// Firing `f`'s line in events.csv and its entry in the stats, at `t` s;
    /// `live` robots acted when it was selected.
    fn account<P: Processes + ?Sized>(&mut self, stage: &mut Stage<P>, f: Firing, t: f64, live: usize, shown: Shown) {
        let Shown { targets, selection, mut outcome } = shown;
        let is_add = matches!(f.action, Action::Add { .. });
        // Fewer robots than asked for: said in events.csv and on stderr,
        // except a region's "every robot in it" (a count above the robots in
        // the region, not above those alive).
        let short = f
            .action
            .targets()
            .is_some_and(|t| f.slots.len() < f.asked && (!matches!(t.select, Selection::Region(_)) || f.asked > live));
        if f.slots.is_empty() && f.action.targets().is_some() {
            outcome = "selected nothing".into();
        } else if short {
            outcome = format!("hit {} of {} asked: only {} could be selected", f.slots.len(), f.asked, f.slots.len());
        }
        let asked = if f.action.targets().is_some() || is_add { f.asked } else { 0 };
        self.record(t, "start", f.action.kind(), targets, selection, outcome);
        let process = matches!(
            f.action,
            Action::Kill { .. }
                | Action::Remove { .. }
                | Action::Freeze { .. }
                | Action::Restart { .. }
                | Action::Host { .. }
        );
        let membership = if is_add {
            Membership::Grows
        } else if f.action.shrinks() {
            Membership::Shrinks
        } else {
            Membership::Same
        };
        self.stats.push(EventStats {
            event: f.event,
            name: self.engine.scenario.events[f.event].name.clone(),
            action: f.action.name().to_string(),
            start_s: t,
            end_s: f.until,
            asked,
            short: short || (is_add && targets < f.asked),
            targets,
            detection_s: (process && stage.procs.emulated()).then_some(0.0),
            effect: Effect::default(),
            loop_us: None,
            membership,
        });
    }
}
