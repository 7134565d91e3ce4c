//! The in-process executor: every robot in one process (`swarm sim`), of
//! any [`Robot`] type the caller names (the supervisor: `swarm-formation`'s
//! `Brain`).

use crate::config::Experiment;
use crate::config::place;
use crate::drive::{Driven, Executor, Hook, drive_with};
use crate::driver::{HostChange, Processes};
use crate::freezes::Freezes;
use crate::observer::{Observer, Outcome, Recorder};
use crate::start::{Initial, initial_swarm, robot, robot_knowing};
use crate::watch::Watch;
use std::sync::Arc;
use swarm_core::tick::{Exchange, InProcess, Outgoing, Reply};
use swarm_core::world::World;
use swarm_shape::BinaryGrid;
use swarm_shape::Robot;
use swarm_shape::gray::GrayShape;

/// The in-process executor: [`InProcess`] brains (of the run's law), process faults emulated
/// (a frozen robot is not asked, a killed one leaves the world, a restarted
/// one gets a fresh brain), and host faults by the robots' placement: a
/// killed host's robots leave the world, a cut one's are not asked (they
/// hold their last command) until its link is back, a delay changes nothing
/// (lockstep waits for a late command; see docs/guide.md).
pub struct Emulated<'a, R: Robot> {
    pub exchange: InProcess<R>,
    pub exp: &'a Experiment,
    /// The run's common start, told to every brain (also a joining one).
    pub shape_at: Option<[f64; 2]>,
    /// The shapes every brain knows (the config's, and any drawn since).
    shapes: Arc<Vec<GrayShape>>,
    /// Per host of the run (`[runtime] hosts`): whether a scenario has cut
    /// its link.
    cut: Vec<bool>,
    /// The freezes in force (the run directory's writer marks them).
    pub freezes: Freezes,
}

impl<'a, R: Robot> Emulated<'a, R> {
    pub fn new(exchange: InProcess<R>, exp: &'a Experiment, shape_at: Option<[f64; 2]>) -> Emulated<'a, R> {
        Emulated {
            exchange,
            exp,
            shape_at,
            shapes: exp.formation.shapes.clone(),
            cut: vec![false; exp.hosts.endpoints.len()],
            freezes: Freezes::default(),
        }
    }

    fn fresh(&self, heading: f64) -> R {
        robot_knowing(self.exp, &self.shapes, self.shape_at, heading)
    }
}

impl<R: Robot> Exchange for Emulated<'_, R> {
    type Error = std::convert::Infallible;
    fn reachable(&self, slot: usize) -> bool {
        self.exchange.reachable(slot) && !place(slot, self.cut.len()).is_some_and(|k| self.cut[k])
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

impl<R: Robot> Processes for Emulated<'_, R> {
    fn added(&mut self, slot: usize, heading: f64) {
        self.exchange.put(slot, self.fresh(heading));
    }
    fn killed(&mut self, slot: usize, _: usize) {
        self.exchange.drop_brain(slot);
    }
    fn removed(&mut self, slot: usize, _: usize) {
        self.exchange.drop_brain(slot);
    }
    fn restarted(&mut self, slot: usize, heading: f64, _: usize) {
        self.exchange.put(slot, self.fresh(heading));
    }
    fn frozen(&mut self, slot: usize, _: usize) {
        self.freezes.freeze(slot);
    }
    fn thawed(&mut self, slot: usize) {
        self.freezes.thaw(slot);
    }
    fn emulated(&self) -> bool {
        true
    }
    fn host(&mut self, k: usize, change: HostChange, _: Option<usize>) {
        match change {
            HostChange::Kill(slots) => slots.into_iter().for_each(|s| self.exchange.drop_brain(s)),
            HostChange::Cut => self.cut[k] = true,
            HostChange::Heal => self.cut[k] = false,
            HostChange::Delay(_) => {}
        }
    }
    fn shapes(&mut self, shapes: &Arc<Vec<GrayShape>>, _: &BinaryGrid) -> bool {
        self.shapes = shapes.clone();
        for b in self.exchange.brains.iter_mut().flatten() {
            b.learn_shapes(shapes.clone());
        }
        true
    }
}

impl<R: Robot> Executor for Emulated<'_, R> {}

/// Runs an experiment with the in-process executor. `progress` is called
/// with the share done, now and then.
pub fn simulate<R: Robot>(exp: &Experiment, progress: impl FnMut(f64)) -> Outcome {
    run_in_process::<R>(exp, Observer::new(exp), progress).0
}

/// Runs an experiment with the in-process executor and records it into
/// `recorder` (the run directory's writer). The caller ends the recording
/// ([`Observer::finish_run`]) and writes the summary.
pub fn simulate_recorded<R: Robot>(
    exp: &Experiment,
    recorder: Box<dyn Recorder>,
    progress: impl FnMut(f64),
) -> (Outcome, Observer) {
    let (obs, freezes) = recording(exp, recorder);
    run_hooked::<R>(exp, obs, None, freezes, progress)
}

/// An observer recording into `recorder`, which is told where the freezes
/// in force are kept.
fn recording(exp: &Experiment, mut recorder: Box<dyn Recorder>) -> (Observer, Freezes) {
    let freezes = Freezes::default();
    recorder.freezes(freezes.clone());
    (Observer::new(exp).recording(recorder), freezes)
}

/// [`simulate_recorded`] with a person at the tick boundary (`--serve`).
pub fn simulate_live<R: Robot>(
    exp: &Experiment,
    recorder: Box<dyn Recorder>,
    hook: &mut dyn Hook,
    progress: impl FnMut(f64),
) -> (Outcome, Observer) {
    let (obs, freezes) = recording(exp, recorder);
    run_hooked::<R>(exp, obs, Some(hook), freezes, progress)
}

fn run_in_process<R: Robot>(exp: &Experiment, obs: Observer, progress: impl FnMut(f64)) -> (Outcome, Observer) {
    run_hooked::<R>(exp, obs, None, Freezes::default(), progress)
}

fn run_hooked<R: Robot>(
    exp: &Experiment,
    obs: Observer,
    hook: Option<&mut dyn Hook>,
    freezes: Freezes,
    progress: impl FnMut(f64),
) -> (Outcome, Observer) {
    let started = std::time::Instant::now();
    let Initial { mut swarm, headings, shape_at } = initial_swarm(exp);
    let robots = headings.iter().map(|&h| robot::<R>(exp, shape_at, h)).collect();
    let mut exec = Emulated::new(InProcess::new(robots), exp, shape_at);
    exec.freezes = freezes;
    let mut watch = Watch::inline(obs);
    let Ok(Driven { summary, .. }) = drive_with(exp, &mut swarm, &mut exec, &mut watch, hook, started, progress);
    let mut obs = watch.into_observer();
    let samples = std::mem::take(&mut obs.samples);
    (Outcome { summary, samples, world: swarm.world, broadcasts: swarm.broadcasts }, obs)
}
