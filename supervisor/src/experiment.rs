//! Turning an [`Experiment`] into a running swarm, and measuring it.

use crate::config::{Experiment, InitialHeading};
use crate::output::rundir::RunWriter;
use crate::scenario::{Driver, Processes, Stage};
use serde::{Deserialize, Serialize};
use swarm_core::latency::HopStats;
use swarm_core::metrics::{Contacts, SwarmStats, swarm_stats};
use swarm_core::rng::Rng;
use swarm_core::tick::{Exchange, InProcess, Neighbourhoods, Outgoing, Reply, Swarm, Tick, checksum};
use swarm_core::world::{World, cluster};
use swarm_core::{Payload, Reference, SimSetup};
use swarm_formation::brain::decode;
use swarm_formation::metrics::{FormationMetrics, measure};
use swarm_formation::negotiation::Interpretation;
use swarm_formation::{FormationBrain, Params};

/// Negotiation error below which the interpretations count as settled, m.
pub const SETTLED_ERROR_M: f64 = 0.1;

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

/// One row of the metric time series.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Sample {
    pub time: f64,
    pub robots: usize,
    pub entering: f64,
    pub coverage: f64,
    pub uniformity: f64,
    pub min_distance: Option<f64>,
    /// Pairs in contact now.
    pub contacts: usize,
    /// Contact onsets so far.
    pub collisions: u64,
    pub negotiation_error: f64,
    pub mean_speed: f64,
}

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
    pub neighbour_overflow: u64,
    pub invalid_commands: u64,
    pub checksum: String,
    pub wall_s: f64,
    /// Where the run directory is (absent for trials, which write none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<String>,
    /// Per scenario event: detection, recovery, worst entering and error.
    #[serde(default)]
    pub events: Vec<crate::scenario::EventStats>,
    #[serde(default)]
    pub robots_added: u64,
    #[serde(default)]
    pub robots_killed: u64,
}

/// What a finished run hands back.
pub struct Outcome {
    pub summary: Summary,
    pub samples: Vec<Sample>,
    /// The final world and broadcasts.
    pub world: World,
    pub broadcasts: Vec<Option<Payload>>,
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
    positions: Vec<[f64; 2]>,
    interps: Vec<Interpretation>,
    /// Streams the recording and metrics into a run directory, if given.
    writer: Option<RunWriter>,
    /// The first error writing it (recording stops there; `finish_run` says).
    write_error: Option<String>,
}

impl Observer {
    pub fn new(exp: &Experiment) -> Observer {
        Observer {
            contacts: Contacts::default(),
            min_distance: None,
            convergence: None,
            last_unsettled: Some(0.0),
            late_max: 0.0,
            late_from: exp.duration / 2.0,
            sample_every: exp.sample_every,
            r_avoid: exp.params.r_avoid,
            r_sense: exp.params.r_sense,
            samples: Vec::new(),
            observed: 0,
            last: Default::default(),
            positions: Vec::new(),
            interps: Vec::new(),
            writer: None,
            write_error: None,
        }
    }

    /// Also records the run into the run directory `dir` (made ready by
    /// [`crate::output::rundir::prepare`]): `recording.bin` from the initial
    /// state on, and `metrics.csv`. Nothing with `None`.
    pub fn recording_into(mut self, exp: &Experiment, dir: Option<&std::path::Path>) -> Result<Observer, String> {
        if let Some(d) = dir {
            self.writer = Some(RunWriter::open(d, exp)?);
        }
        Ok(self)
    }

    /// Ends the recording: writes `summary.json` (and the latency histograms,
    /// `swarm run` only). Reports the first error met while recording.
    pub fn finish_run<S: Serialize>(&mut self, summary: &S, latency: Option<&str>) -> Result<(), String> {
        if let Some(e) = self.write_error.take() {
            return Err(format!("writing the run directory: {e}"));
        }
        match &mut self.writer {
            Some(w) => w.finish(summary, latency).map_err(|e| format!("writing the run directory: {e}")),
            None => Ok(()),
        }
    }

    fn write(&mut self, what: impl FnOnce(&mut RunWriter) -> Result<(), String>) {
        if let Some(w) = &mut self.writer
            && let Err(e) = what(w)
        {
            self.write_error = Some(e);
            self.writer = None;
        }
    }

    /// Observes the state after a tick: `tick` ticks done, the world at
    /// `time`, the hoods the tick was sensed with. Samples (with coverage)
    /// every `sample_every` ticks and when `last` is set.
    #[allow(clippy::too_many_arguments)]
    pub fn observe(
        &mut self,
        exp: &Experiment,
        tick: u64,
        time: f64,
        world: &World,
        broadcasts: &[Option<Payload>],
        hoods: &Neighbourhoods,
        target: u32,
        reference: Option<&Reference>,
        last: bool,
    ) {
        let sample = last || tick.is_multiple_of(self.sample_every);
        self.observed += 1;
        self.contacts.update(hoods.contacts.iter().copied());
        self.positions.clear();
        self.interps.clear();
        for i in 0..world.len() {
            if world.acts(i) {
                self.positions.push(world.position[i]);
                if let Some(b) = &broadcasts[i] {
                    self.interps.push(decode(b));
                }
            }
        }
        let shape = &exp.shapes[(target as usize).min(exp.shapes.len() - 1)];
        let fm = measure(shape, &self.positions, &self.interps, self.r_avoid, reference, sample);
        let st = swarm_stats(world, &hoods.nearest, self.r_sense);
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
            self.samples.push(Sample {
                time,
                robots: self.positions.len(),
                entering: fm.entering,
                coverage: fm.coverage,
                uniformity: st.uniformity,
                min_distance: st.min_distance,
                contacts: self.contacts.current(),
                collisions: self.contacts.onsets,
                negotiation_error: err,
                mean_speed: st.mean_speed,
            });
            let row = self.samples[self.samples.len() - 1];
            self.write(|w| w.sample(&row));
        }
        self.write(|w| w.observe(tick, time, world, broadcasts, target, reference, last));
        self.last = (fm, st);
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
            config: exp.config_path.display().to_string(),
            robots: world.live_count(),
            seed: exp.seed,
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
            neighbour_overflow: counters.1,
            invalid_commands: counters.0,
            checksum: format!("{:016x}", checksum(world)),
            wall_s,
            run_dir: None,
            events: Vec::new(),
            robots_added: 0,
            robots_killed: 0,
        }
    }

    /// Writes the scenario's event history into the run directory, if any.
    pub fn write_events(&mut self, rows: &[crate::scenario::EventRecord]) {
        self.write(|w| crate::output::rundir::write_events(w.dir(), rows));
    }

    /// The figures scenario conditions look at.
    /// `None` before the first observation.
    pub fn live(&self) -> Option<crate::scenario::Live> {
        if self.observed == 0 {
            return None;
        }
        let (fm, _) = self.last;
        Some(crate::scenario::Live {
            entering: fm.entering,
            coverage: fm.coverage,
            negotiation_error: fm.error.unwrap_or(fm.spread),
        })
    }
}

/// An executor: how one tick's senses and commands travel (the core's
/// [`Exchange`]) and how a scenario's process side is carried out
/// ([`Processes`]), plus the few moments of a run where the physics process
/// has work of its own. [`drive`] is the one loop both executors run.
pub trait Executor: Exchange + Processes {
    /// The scenario has acted at this tick boundary (`stopping`: it asked
    /// for the run to end). Physics sends its requests and, in lockstep,
    /// waits for robots that are starting. True ends the run here.
    fn prepare(&mut self, _swarm: &mut Swarm, _stopping: bool) -> Result<bool, Self::Error> {
        Ok(false)
    }

    /// Asked to stop already (a signal while the robots started): the run
    /// ends before its first tick.
    fn stopped(&self) -> bool {
        false
    }

    /// The scenario events whose latency window is open this tick (indices
    /// into the driver's stats), of `events` so far.
    fn windows(&mut self, _active: &[usize], _events: usize) {}

    /// Process faults confirmed since the last call: (event stat, seconds
    /// from the fault to the supervisor knowing).
    fn detections(&mut self) -> Vec<(usize, f64)> {
        Vec::new()
    }

    /// The tick loop has ended: last confirmations, robots told to stop.
    fn finish(&mut self, _swarm: &mut Swarm) -> Result<(), Self::Error> {
        Ok(())
    }

    /// The control loop's latency inside scenario event `stat`'s window.
    fn event_loop_us(&self, _stat: usize) -> Option<HopStats> {
        None
    }
}

/// How a driven run ended.
pub struct Driven {
    pub summary: Summary,
    /// Whether it was stopped before its duration (a scenario's stop, a
    /// signal, nobody left).
    pub stopped: bool,
    /// The scenario's event history (also in the run directory's events.csv).
    pub records: Vec<crate::scenario::EventRecord>,
}

/// Runs `exp` from `swarm` (at tick 0) to its end: the scenario at each tick
/// boundary, the tick through `exec`, then the observer (metrics and the
/// recording) and the scenario's conditions. The one loop of both executors.
/// `started` is when the run began (for `wall_s`); `progress` gets the share
/// done now and then.
pub fn drive<X: Executor>(
    exp: &Experiment,
    swarm: &mut Swarm,
    exec: &mut X,
    obs: &mut Observer,
    started: std::time::Instant,
    mut progress: impl FnMut(f64),
) -> Result<Driven, X::Error> {
    let mut tick = Tick::new(&swarm.setup);
    let mut driver = exp.scenario.clone().map(|sc| Driver::new(sc, exp));
    let ticks = exp.ticks();
    let every = (ticks / 100).max(1);
    let mut active = Vec::new();
    let mut stopped = exec.stopped();
    while swarm.tick < ticks && !stopped {
        if let Some(d) = &mut driver {
            let now = swarm.tick;
            d.before_tick(&mut Stage { swarm, procs: exec }, now, exp, obs.live().as_ref());
            let end = exec.prepare(swarm, d.stopped())?;
            for (stat, s) in exec.detections() {
                d.detected(stat, s);
            }
            if d.stopped() || end {
                stopped = true;
                break;
            }
            let t = swarm.time();
            active.clear();
            active.extend((0..d.stats.len()).filter(|&i| d.stats[i].in_window(t)));
            exec.windows(&active, d.stats.len());
        }
        let target = swarm.setup.target_at(swarm.tick);
        stopped |= tick.run(swarm, exec)?;
        // Nobody left to run (and no scenario to bring anyone): end here
        // rather than tick an empty world.
        stopped |= driver.is_none() && swarm.world.live_count() == 0;
        let time = swarm.time();
        let reference = swarm.setup.reference.as_ref().map(|r| r.sample(time));
        let last = swarm.tick == ticks || stopped;
        obs.observe(
            exp,
            swarm.tick,
            time,
            &swarm.world,
            &swarm.broadcasts,
            tick.hoods(),
            target,
            reference.as_ref(),
            last,
        );
        if let Some(d) = &mut driver {
            for (stat, s) in exec.detections() {
                d.detected(stat, s);
            }
            if let Some(live) = obs.live() {
                d.after_tick(time, &live);
            }
        }
        if swarm.tick.is_multiple_of(every) {
            progress(swarm.tick as f64 / ticks as f64);
        }
    }
    exec.finish(swarm)?;
    let c = &swarm.counters;
    let counters = (c.invalid_commands, c.neighbour_overflow);
    let wall = started.elapsed().as_secs_f64();
    let mut summary = obs.summary(exp, swarm.tick, swarm.time(), &swarm.world, counters, wall);
    let mut records = Vec::new();
    if let Some(mut d) = driver {
        for (stat, s) in exec.detections() {
            d.detected(stat, s);
        }
        obs.write_events(&d.records);
        summary.events = d.stats;
        for (i, e) in summary.events.iter_mut().enumerate() {
            e.loop_us = exec.event_loop_us(i);
        }
        summary.robots_added = d.added;
        summary.robots_killed = d.killed;
        records = d.records;
    }
    Ok(Driven { summary, stopped, records })
}

/// The in-process executor: [`InProcess`] brains, process faults emulated
/// (a frozen robot is not asked, a killed one leaves the world, a restarted
/// one gets a fresh brain).
pub struct Emulated<'a> {
    pub exchange: InProcess<FormationBrain>,
    pub exp: &'a Experiment,
}

impl Exchange for Emulated<'_> {
    type Error = std::convert::Infallible;
    fn reachable(&self, slot: usize) -> bool {
        self.exchange.reachable(slot)
    }
    fn begin(&mut self, tick: u64, slots: usize) -> Result<(), Self::Error> {
        self.exchange.begin(tick, slots)
    }
    fn send(&mut self, slot: usize, sense: &Outgoing) -> Result<(), Self::Error> {
        self.exchange.send(slot, sense)
    }
    fn gather(&mut self, tick: u64, world: &mut World, replies: &mut [Reply]) -> Result<bool, Self::Error> {
        self.exchange.gather(tick, world, replies)
    }
}

impl Processes for Emulated<'_> {
    fn added(&mut self, slot: usize, heading: f64) {
        self.exchange.put(slot, brain(self.exp, heading));
    }
    fn killed(&mut self, slot: usize, _: usize) {
        self.exchange.drop_brain(slot);
    }
    fn removed(&mut self, slot: usize, _: usize) {
        self.exchange.drop_brain(slot);
    }
    fn restarted(&mut self, slot: usize, heading: f64, _: usize) {
        self.exchange.put(slot, brain(self.exp, heading));
    }
    fn frozen(&mut self, _: usize, _: usize) {}
    fn thawed(&mut self, _: usize) {}
    fn emulated(&self) -> bool {
        true
    }
}

impl Executor for Emulated<'_> {}

/// The swarm at tick 0 of `exp`, and its initial heading interpretations:
/// what both executors start from.
pub fn initial_swarm(exp: &Experiment) -> (Swarm, Vec<f64>) {
    let Start { setup, world, headings } = start(exp);
    let mut swarm = Swarm::new(setup, world, exp.seed);
    swarm.hold = exp.runtime.missing == crate::config::Missing::Hold;
    (swarm, headings)
}

/// Runs an experiment with the in-process executor. `progress` is called
/// with the share done, now and then.
pub fn simulate(exp: &Experiment, progress: impl FnMut(f64)) -> Outcome {
    run_in_process(exp, Observer::new(exp), progress).0
}

/// Runs an experiment with the in-process executor and records it into the
/// run directory `dir` (made ready by [`crate::output::rundir::prepare`]).
/// `summary.json` is left to the caller, who knows the final summary.
pub fn simulate_recorded(
    exp: &Experiment,
    dir: &std::path::Path,
    progress: impl FnMut(f64),
) -> Result<(Outcome, Observer), String> {
    let obs = Observer::new(exp).recording_into(exp, Some(dir))?;
    Ok(run_in_process(exp, obs, progress))
}

fn run_in_process(exp: &Experiment, mut obs: Observer, progress: impl FnMut(f64)) -> (Outcome, Observer) {
    let started = std::time::Instant::now();
    let (mut swarm, headings) = initial_swarm(exp);
    let brains = headings.iter().map(|&h| brain(exp, h)).collect();
    let mut exec = Emulated { exchange: InProcess::new(brains), exp };
    let Ok(Driven { summary, .. }) = drive(exp, &mut swarm, &mut exec, &mut obs, started, progress);
    let samples = std::mem::take(&mut obs.samples);
    (Outcome { summary, samples, world: swarm.world, broadcasts: swarm.broadcasts }, obs)
}
