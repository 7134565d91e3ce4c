//! Watching a run tick by tick: the metrics, the summary, and the recording.

use crate::config::Experiment;
use crate::driver::{EventRecord, EventStats};
use crate::scenario::Live;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use swarm_core::metrics::{Contacts, Groups, SwarmStats, swarm_stats};
use swarm_core::tick::checksum;
use swarm_core::world::World;
use swarm_core::{Broadcast, Reference};
use swarm_shape::Interpretation;
use swarm_shape::gray::GrayShape;
use swarm_shape::interpretation::read;
use swarm_shape::metrics::{FormationMetrics, measure};

/// Negotiation error below which the interpretations count as settled, m.
pub const SETTLED_ERROR_M: f64 = 0.1;

/// The state after a tick, as the observer hands it to a [`Recorder`].
pub struct Observed<'a> {
    /// Ticks done.
    pub tick: u64,
    pub time: f64,
    pub world: &'a World,
    pub broadcasts: &'a [Option<Broadcast>],
    /// The target shape in force.
    pub target: u32,
    pub reference: Option<&'a Reference>,
    /// The run's last observation.
    pub last: bool,
}

/// Where an observed run is recorded. The run directory's writer
/// (`swarm-output`) is one; the observer never blocks on anything else.
pub trait Recorder: Send {
    /// The state after a tick (the recorder keeps what it wants of it).
    fn observe(&mut self, at: &Observed) -> Result<(), RecordError>;
    /// A row of the metric time series.
    fn sample(&mut self, row: &Sample) -> Result<(), RecordError>;
    /// The scenario's event history, when the run ends.
    fn events(&mut self, rows: &[EventRecord]) -> Result<(), RecordError>;
    /// The run has ended: flush; keep the latency histograms if given.
    fn finish(&mut self, latency: Option<&str>) -> Result<(), RecordError>;
    /// Where the executor keeps the freezes in force, for a recorder that
    /// marks frozen robots (read when it records a frame).
    fn freezes(&mut self, _in_force: crate::freezes::Freezes) {}
}

/// Why a [`Recorder`] could not record: its own error, kept whole (the
/// recorder is another crate's, the run directory's writer).
#[derive(Debug)]
pub struct RecordError(Box<dyn std::error::Error + Send + Sync>);

impl RecordError {
    pub fn new(e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> RecordError {
        RecordError(e.into())
    }
}

impl std::fmt::Display for RecordError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "writing the run directory: {}", self.0)
    }
}

impl std::error::Error for RecordError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(self.0.as_ref())
    }
}

/// What the observer looks at after a tick: the world, the broadcasts, and
/// of the neighbourhoods the tick was sensed with only the contacts and the
/// nearest distances. Borrowed from the tick's own state, or from a
/// frame on the observer's own thread (the `watch` module).
#[derive(Clone, Copy)]
pub struct Seen<'a> {
    /// Ticks done.
    pub tick: u64,
    pub time: f64,
    pub world: &'a World,
    pub broadcasts: &'a [Option<Broadcast>],
    /// Pairs closer than 2·r_body.
    pub contacts: &'a [(u32, u32)],
    /// Distance to the nearest sensed robot, per slot.
    pub nearest: &'a [Option<f64>],
    /// The sensing graph's connected groups.
    pub groups: Groups,
    /// The target shape in force.
    pub target: u32,
    pub reference: Option<&'a Reference>,
    /// The shapes `target` indexes: the config's, and any a scenario drew.
    pub shapes: &'a Arc<Vec<GrayShape>>,
    /// The run's last observation.
    pub last: bool,
}

pub use crate::sample::Sample;

/// The summary `--json` prints.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub config: String,
    pub robots: usize,
    pub seed: u64,
    pub duration_s: f64,
    pub ticks: u64,
    pub convergence_time_s: Option<f64>,
    pub entering_rate: f64,
    pub coverage_rate: f64,
    pub uniformity: f64,
    pub uniformity_per_robot: f64,
    /// Smallest distance between two robots over the whole run.
    pub min_distance_m: Option<f64>,
    /// Contact onsets (pairs closer than 2·r_body) over the whole run.
    pub collisions: u64,
    /// Mean distance of the interpretations from the reference (with a
    /// reference), else from their own mean, at the end.
    pub negotiation_error_m: f64,
    pub negotiation_spread_m: f64,
    pub heading_error_rad: Option<f64>,
    /// Time from which the negotiation error stayed below 0.1 m.
    pub negotiation_settled_s: Option<f64>,
    /// Largest negotiation error over the second half of the run, m.
    pub negotiation_error_late_max_m: f64,
    pub polarisation: f64,
    pub mean_speed_mps: f64,
    /// Robots the shape metrics (entering, coverage, negotiation) judged at
    /// the end: those whose law broadcasts interpretations, or nothing yet.
    /// 0 in a swarm of other laws alone: the shape's figures do not apply.
    /// `None` in a summary written before it was counted.
    #[serde(default)]
    pub shape_robots: Option<usize>,
    /// The sensing graph's connected groups at the end, and the largest
    /// one's share of the robots (`swarm_core::metrics::Groups`).
    #[serde(default)]
    pub groups: u32,
    #[serde(default = "one")]
    pub largest_group_share: f64,
    /// The most groups at any tick, and the smallest share the largest
    /// group had: a partition or a drift that split the swarm for a while.
    #[serde(default)]
    pub groups_max: u32,
    #[serde(default = "one")]
    pub largest_group_share_min: f64,
    pub neighbour_overflow: u64,
    pub invalid_commands: u64,
    pub checksum: String,
    pub wall_s: f64,
    /// Where the run directory is (absent for trials, which write none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<String>,
    /// Per scenario event: detection, recovery, worst entering and error.
    #[serde(default)]
    pub events: Vec<EventStats>,
    #[serde(default)]
    pub robots_added: u64,
    #[serde(default)]
    pub robots_killed: u64,
    /// The assignment baseline's planner (that law only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planner: Option<crate::planner::PlannerStats>,
}

/// A summary read from a file older than the groups: nothing was split.
fn one() -> f64 {
    1.0
}

/// What a finished run hands back.
pub struct Outcome {
    pub summary: Summary,
    pub samples: Vec<Sample>,
    /// The final world and broadcasts.
    pub world: World,
    pub broadcasts: Vec<Option<Broadcast>>,
}

/// The last observation's shape and reference, for [`Observer::close`].
struct Unsampled {
    time: f64,
    shapes: Arc<Vec<GrayShape>>,
    target: u32,
    reference: Option<Reference>,
}

/// Watches a run tick by tick and accumulates the summary's figures. Both
/// executors feed it the same world and broadcasts, so they report the same.
pub struct Observer {
    contacts: Contacts,
    min_distance: Option<f64>,
    convergence: Option<f64>,
    last_unsettled: Option<f64>,
    late_max: f64,
    late_from: f64,
    sample_every: u64,
    r_avoid: f64,
    r_sense: f64,
    pub samples: Vec<Sample>,
    /// Observations so far.
    observed: u64,
    pub last: (FormationMetrics, SwarmStats),
    positions: Vec<swarm_core::Vec2>,
    interps: Vec<Interpretation>,
    /// The last sampled coverage: what conditions and the live page see
    /// between samples.
    coverage: f64,
    /// What the last observation was measured against, kept while it was
    /// not a sample so that [`Observer::close`] can measure the final state.
    unsampled: Option<Unsampled>,
    /// Robots that act, and of them those the shape metrics judge (not of
    /// another law), at the last observation.
    acting: usize,
    shape_robots: usize,
    /// The last observation's groups, the most seen at once, and the
    /// smallest share the largest group has had.
    groups: Groups,
    groups_max: u32,
    largest_share_min: f64,
    /// Streams the recording and metrics into a run directory, if given.
    writer: Option<Box<dyn Recorder>>,
    /// The first error writing it (recording stops there; `finish_run` says).
    write_error: Option<RecordError>,
}

impl Observer {
    pub fn new(exp: &Experiment) -> Observer {
        Observer {
            contacts: Contacts::default(),
            min_distance: None,
            convergence: None,
            last_unsettled: Some(0.0),
            late_max: 0.0,
            late_from: exp.run.duration / 2.0,
            sample_every: exp.run.sample_every,
            r_avoid: exp.formation.params.r_avoid,
            r_sense: exp.formation.params.r_sense,
            samples: Vec::new(),
            observed: 0,
            last: Default::default(),
            positions: Vec::new(),
            interps: Vec::new(),
            coverage: 0.0,
            unsampled: None,
            acting: 0,
            shape_robots: 0,
            groups: Groups::default(),
            groups_max: 0,
            largest_share_min: 1.0,
            writer: None,
            write_error: None,
        }
    }

    /// Also records the run (its frames, samples and events) into
    /// `recorder`: the run directory's writer, for one.
    pub fn recording(mut self, recorder: Box<dyn Recorder>) -> Observer {
        self.writer = Some(recorder);
        self
    }

    /// Ends the recording (with the latency histograms, `swarm run` only).
    /// Reports the first error met while recording.
    pub fn finish_run(&mut self, latency: Option<&str>) -> Result<(), RecordError> {
        if let Some(e) = self.write_error.take() {
            return Err(e);
        }
        match &mut self.writer {
            Some(w) => w.finish(latency),
            None => Ok(()),
        }
    }

    fn write(&mut self, what: impl FnOnce(&mut dyn Recorder) -> Result<(), RecordError>) {
        if let Some(w) = &mut self.writer
            && let Err(e) = what(w.as_mut())
        {
            self.write_error = Some(e);
            self.writer = None;
        }
    }

    /// Observes the state after a tick (`seen.tick` ticks done). Samples
    /// (with coverage) every `sample_every` ticks and at the last.
    pub fn observe(&mut self, _exp: &Experiment, seen: &Seen) {
        let Seen { tick, time, world, broadcasts, contacts, nearest, groups, target, reference, shapes, last } = *seen;
        let sample = last || tick.is_multiple_of(self.sample_every);
        self.observed += 1;
        self.contacts.update(contacts.iter().copied());
        self.positions.clear();
        self.interps.clear();
        self.acting = 0;
        for i in 0..world.len() {
            if !world.acts(i) {
                continue;
            }
            self.acting += 1;
            // A law declares the shape metrics apply to it by broadcasting
            // interpretations: a robot of another law (another kind) is no
            // part of the shape, and neither is its payload a view of it. A
            // robot that has not broadcast yet is judged with the shape's.
            match broadcasts[i].as_ref().map(|b| (b, read(b))) {
                Some((_, None)) => {}
                Some((_, Some(it))) => {
                    self.positions.push(world.position[i]);
                    self.interps.push(it);
                }
                None => self.positions.push(world.position[i]),
            }
        }
        self.shape_robots = self.positions.len();
        let shape = &shapes[(target as usize).min(shapes.len() - 1)];
        let fm = measure(shape, self.acting, &self.positions, &self.interps, self.r_avoid, reference, sample);
        let st = swarm_stats(world, nearest, self.r_sense);
        self.groups_max = self.groups_max.max(groups.count);
        self.largest_share_min = self.largest_share_min.min(groups.largest_share());
        self.groups = groups;
        if let Some(d) = st.min_distance {
            self.min_distance = Some(self.min_distance.map_or(d, |m: f64| m.min(d)));
        }
        if self.convergence.is_none() && fm.entering >= 1.0 {
            self.convergence = Some(time);
        }
        let err = fm.error.unwrap_or(fm.spread);
        if err >= SETTLED_ERROR_M {
            self.last_unsettled = Some(time);
        }
        if time >= self.late_from {
            self.late_max = self.late_max.max(err);
        }
        if sample {
            self.coverage = fm.coverage;
            self.unsampled = None;
            self.push_sample(time, &fm, &st);
        } else {
            self.unsampled = Some(Unsampled { time, shapes: shapes.clone(), target, reference: reference.copied() });
        }
        self.write(|w| w.observe(&Observed { tick, time, world, broadcasts, target, reference, last }));
        self.last = (fm, st);
    }

    fn push_sample(&mut self, time: f64, fm: &FormationMetrics, st: &SwarmStats) {
        self.samples.push(Sample {
            time,
            robots: self.positions.len(),
            entering: fm.entering,
            coverage: fm.coverage,
            uniformity: st.uniformity,
            min_distance: st.min_distance,
            contacts: self.contacts.current(),
            collisions: self.contacts.onsets,
            negotiation_error: fm.error.unwrap_or(fm.spread),
            mean_speed: st.mean_speed,
            groups: Some(self.groups),
        });
        let row = self.samples[self.samples.len() - 1];
        self.write(|w| w.sample(&row));
    }

    /// The run has ended. If its last observation was not a metric sample
    /// (a scenario's `stop`, a signal, between two samples), the final
    /// state is measured now (coverage too) and becomes the last row, so
    /// the final figures are the final state's whatever tick the run ended on.
    pub fn close(&mut self) {
        let Some(u) = self.unsampled.take() else { return };
        if self.observed == 0 {
            return;
        }
        let shape = &u.shapes[(u.target as usize).min(u.shapes.len() - 1)];
        let fm = measure(shape, self.acting, &self.positions, &self.interps, self.r_avoid, u.reference.as_ref(), true);
        let st = self.last.1;
        self.coverage = fm.coverage;
        self.push_sample(u.time, &fm, &st);
        self.last.0 = fm;
    }

    pub fn summary(
        &self,
        exp: &Experiment,
        ticks: u64,
        end: f64,
        world: &World,
        counters: (u64, u64),
        wall_s: f64,
    ) -> Summary {
        let (fm, st) = self.last;
        let settled = match self.last_unsettled {
            Some(t) if t >= end => None,
            Some(t) => Some(t),
            None => Some(0.0),
        };
        Summary {
            config: exp.origin.config_path.display().to_string(),
            robots: world.live_count(),
            seed: exp.run.seed,
            duration_s: end,
            ticks,
            convergence_time_s: self.convergence,
            entering_rate: fm.entering,
            coverage_rate: fm.coverage,
            uniformity: st.uniformity,
            uniformity_per_robot: st.uniformity_mean,
            min_distance_m: self.min_distance,
            collisions: self.contacts.onsets,
            negotiation_error_m: fm.error.unwrap_or(fm.spread),
            negotiation_spread_m: fm.spread,
            heading_error_rad: fm.heading_error,
            negotiation_settled_s: settled,
            negotiation_error_late_max_m: self.late_max,
            polarisation: st.polarisation,
            mean_speed_mps: st.mean_speed,
            shape_robots: Some(self.shape_robots),
            groups: self.groups.count,
            largest_group_share: self.groups.largest_share(),
            groups_max: self.groups_max,
            largest_group_share_min: self.largest_share_min,
            neighbour_overflow: counters.1,
            invalid_commands: counters.0,
            checksum: format!("{:016x}", checksum(world)),
            wall_s,
            run_dir: None,
            events: Vec::new(),
            robots_added: 0,
            robots_killed: 0,
            planner: None,
        }
    }

    /// Writes the scenario's event history into the run directory, if any.
    pub fn write_events(&mut self, rows: &[EventRecord]) {
        self.write(|w| w.events(rows));
    }

    /// The figures scenario conditions look at.
    /// `None` before the first observation.
    pub fn live(&self) -> Option<Live> {
        if self.observed == 0 {
            return None;
        }
        let (fm, _) = self.last;
        Some(Live { entering: fm.entering, coverage: self.coverage, negotiation_error: fm.error.unwrap_or(fm.spread) })
    }
}
