//! Drives a scenario on a swarm: fires its events at tick boundaries and
//! applies them, the world's side at once and the process side through the
//! executor's [`Processes`].

use crate::config::{Experiment, InitialHeading};
use crate::recovery::{Effect, Judged, Membership, judge};
use crate::sample::Sample;
use crate::scenario::{ActionKind, Engine, Event, Live, Scenario, Study};
use host::HostState;
use std::sync::Arc;
use swarm_core::rng::Rng;
use swarm_core::tick::Swarm;
use swarm_core::world::World;
/// The shapes [`Processes::shapes`] hands an executor, named here so that an
/// executor needs no formation crate of its own to implement it.
pub use swarm_shape::{BinaryGrid, gray::GrayShape};

mod fire;
mod host;
mod placement;

pub use fire::DrawError;
pub use placement::placements;

/// One line of the event history (`events.csv`).
#[derive(Clone, Debug, serde::Serialize, PartialEq)]
pub struct EventRecord {
    pub time: f64,
    /// `start` or `end`.
    pub phase: &'static str,
    pub action: &'static str,
    pub targets: usize,
    pub selection: String,
    pub outcome: String,
}

/// What an event did to the swarm, for the summary.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct EventStats {
    pub event: usize,
    pub name: Option<String>,
    pub action: String,
    pub start_s: f64,
    pub end_s: Option<f64>,
    /// How many robots it asked for (selecting actions and `add`).
    #[serde(default)]
    pub asked: usize,
    /// How many it acted on.
    pub targets: usize,
    /// It acted on fewer than it asked for (more than were alive, or no
    /// free slot for a joiner).
    #[serde(default)]
    pub short: bool,
    /// From the fault to the supervisor knowing (process faults), s.
    pub detection_s: Option<f64>,
    /// What it did to the formation (the recovery module): the level before,
    /// when it took effect, the dip, whether and when it recovered.
    #[serde(flatten)]
    pub effect: Effect,
    /// `swarm run`: the control loop's latency (sense published -> command
    /// received) within the event's window, µs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_us: Option<swarm_core::latency::HopStats>,
    /// Which sample first reflects it.
    #[serde(skip, default = "same")]
    membership: Membership,
}

fn same() -> Membership {
    Membership::Same
}

/// How long after an instantaneous event (add, kill, remove, restart) its
/// latency window lasts, s; a lasting one's window is its duration.
pub const EVENT_WINDOW_S: f64 = 1.0;

impl EventStats {
    /// Is `t` inside this event's latency window?
    pub fn in_window(&self, t: f64) -> bool {
        self.action != "stop" && t >= self.start_s && t < self.end_s.unwrap_or(self.start_s + EVENT_WINDOW_S)
    }

    /// Judges what the event did from the run's metric `samples`
    /// (the recovery module's `judge`); a `stop` has nothing to judge.
    pub fn judge(&mut self, samples: &[Sample], study: &Study) {
        if self.action == ActionKind::Stop.name() {
            return;
        }
        let ev = Judged { start_s: self.start_s, end_s: self.end_s, membership: self.membership };
        self.effect = judge(samples, ev, study);
    }
}

/// The initial heading interpretation of a robot that joins or restarts.
fn fresh_heading(exp: &Experiment, rng: &mut Rng) -> f64 {
    match exp.init.heading {
        InitialHeading::Fixed(a) => a,
        InitialHeading::Random => rng.range(-std::f64::consts::PI, std::f64::consts::PI),
    }
}

/// What a scenario's `host` event changes on one of the run's hosts.
#[derive(Clone, Debug, PartialEq)]
pub enum HostChange {
    /// The host is killed with the robots it ran (these slots, out of the
    /// world already).
    Kill(Vec<usize>),
    /// Its link drops: senses and commands are lost both ways.
    Cut,
    /// Its link is back.
    Heal,
    /// Its robots' commands leave it this many ms late (0: on time again).
    Delay(u32),
}

/// The process side of a scenario's actions: emulated by the in-process
/// executor, real under `swarm run` (physics asks the supervisor to spawn,
/// SIGKILL, SIGSTOP, SIGCONT). The world's side is the [`Stage`]'s, the same
/// for both, so both stay identical. `stat` is the event's entry in the
/// driver's stats (for detection times).
pub trait Processes {
    /// A new robot in `slot` with a fresh brain.
    fn added(&mut self, slot: usize, heading: f64);
    /// SIGKILL (the body has left the world, or stays inert).
    fn killed(&mut self, slot: usize, stat: usize);
    /// A graceful leave: the robot is told to stop.
    fn removed(&mut self, slot: usize, stat: usize);
    /// SIGKILL and respawn in place with a fresh brain.
    fn restarted(&mut self, slot: usize, heading: f64, stat: usize);
    /// SIGSTOP.
    fn frozen(&mut self, slot: usize, stat: usize);
    /// The last freeze in force ended: SIGCONT.
    fn thawed(&mut self, slot: usize);
    /// Whether process faults are emulated (their detection is immediate).
    fn emulated(&self) -> bool;
    /// Every robot is told `shapes` (a person drew a new one, the last,
    /// from `drawn`; the switch to it follows). False if this executor
    /// cannot tell its robots.
    fn shapes(&mut self, shapes: &Arc<Vec<GrayShape>>, drawn: &BinaryGrid) -> bool;
    /// A `host` event changes host `k` of the run (0 = the first given;
    /// robots are placed by [`place`]). `stat` is the event's entry when it
    /// starts, `None` when it ends.
    fn host(&mut self, k: usize, change: HostChange, stat: Option<usize>);
}

/// What a scenario acts on: the swarm (the world's side of every action,
/// done here at once) and the executor's processes. The driver passes only
/// slots that act (alive, not inert) to kill, remove, restart and freeze.
pub struct Stage<'a, P: ?Sized> {
    pub swarm: &'a mut Swarm,
    pub procs: &'a mut P,
}

impl<P: Processes + ?Sized> Stage<'_, P> {
    fn world(&self) -> &World {
        &self.swarm.world
    }
    fn add(&mut self, position: [f64; 2], heading: f64, informed: bool) -> usize {
        let slot = self.swarm.add(position.into(), informed);
        self.procs.added(slot, heading);
        slot
    }
    fn kill(&mut self, slot: usize, inert: bool, stat: usize) {
        if inert {
            self.swarm.make_inert(slot);
        } else {
            self.swarm.remove(slot);
        }
        self.procs.killed(slot, stat);
    }
    fn remove(&mut self, slot: usize, stat: usize) {
        self.swarm.remove(slot);
        self.procs.removed(slot, stat);
    }
    fn restart(&mut self, slot: usize, heading: f64, stat: usize) {
        self.procs.restarted(slot, heading, stat);
    }
    /// Freezes nest: `thaw` once per `freeze`, SIGCONT on the last.
    fn freeze(&mut self, slot: usize, stat: usize) {
        self.swarm.frozen[slot] += 1;
        self.procs.frozen(slot, stat);
    }
    fn thaw(&mut self, slot: usize) {
        if let Some(f) = self.swarm.frozen.get_mut(slot) {
            *f = f.saturating_sub(1);
            if *f == 0 {
                self.procs.thawed(slot);
            }
        }
    }
}

/// Drives a scenario on a [`Stage`]: fires events at tick boundaries and
/// applies them. Under `swarm sim` process faults are emulated (a frozen robot
/// does not act, a killed one leaves the world, a restarted one gets a fresh
/// brain); under `swarm run` they are real.
pub struct Driver {
    pub engine: Engine,
    /// The shapes target indices name: the config's, then those drawn.
    pub shapes: Arc<Vec<GrayShape>>,
    pub records: Vec<EventRecord>,
    pub stats: Vec<EventStats>,
    rng: Rng,
    pub added: u64,
    pub killed: u64,
    stopped: bool,
    /// The run's hosts (`swarm run --hosts`, or `[runtime] hosts`, which
    /// `swarm sim` places robots by to emulate their faults).
    hosts: Vec<HostState>,
}

impl Driver {
    pub fn new(scenario: Scenario, exp: &Experiment) -> Driver {
        let seed = scenario.seed.unwrap_or(exp.run.seed);
        Driver {
            engine: Engine::new(scenario, exp.run.seed),
            shapes: exp.formation.shapes.clone(),
            records: Vec::new(),
            stats: Vec::new(),
            rng: Rng::stream(seed, 23),
            added: 0,
            killed: 0,
            stopped: false,
            hosts: vec![HostState::default(); exp.hosts.endpoints.len()],
        }
    }

    pub fn stopped(&self) -> bool {
        self.stopped
    }

    fn record(
        &mut self,
        time: f64,
        phase: &'static str,
        action: ActionKind,
        targets: usize,
        selection: String,
        outcome: String,
    ) {
        self.records.push(EventRecord { time, phase, action: action.name(), targets, selection, outcome });
    }

    /// The supervisor learnt, `seconds` after the fault, that a target of
    /// event `stat` is down: the event's detection time is its slowest.
    pub fn detected(&mut self, stat: usize, seconds: f64) {
        if let Some(s) = self.stats.get_mut(stat) {
            s.detection_s = Some(s.detection_s.map_or(seconds, |d: f64| d.max(seconds)));
        }
    }

    /// Fires and applies what is due before tick `tick` (at `tick · dt`).
    pub fn before_tick<P: Processes + ?Sized>(
        &mut self,
        stage: &mut Stage<P>,
        tick: u64,
        exp: &Experiment,
        live: Option<&Live>,
    ) {
        let t = tick as f64 * exp.run.dt;
        for end in self.engine.endings(t) {
            self.end(stage, &end);
            self.record(t, "end", end.action.kind(), end.slots.len(), String::new(), "ended".into());
        }
        let world = stage.world();
        let positions: Vec<(usize, [f64; 2])> =
            (0..world.len()).filter(|&i| world.acts(i)).map(|i| (i, world.position[i].into())).collect();
        for mut f in self.engine.due(t, exp.run.dt, live, &positions) {
            // An earlier event of this tick may have taken a target already
            // (two kills of the same robot, a kill and a restart).
            f.slots.retain(|&s| stage.world().acts(s));
            self.fire(stage, f, tick, exp, &positions);
        }
    }

    /// A live event (the `--serve` interface), to fire at its `at`.
    pub fn inject(&mut self, event: Event) {
        self.engine.push(event);
    }

    /// How the scenario's events are judged (`[study]`).
    pub fn study(&self) -> &Study {
        &self.engine.scenario.study
    }
}

/// The driver on small swarms, through the run loop.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, parse as parse_config};
    use crate::drive::{Driven, drive as run};
    use crate::in_process::Emulated;
    use crate::observer::Observer;
    use crate::scenario::{Bounds, parse};
    use crate::start::{Initial, initial_swarm, robot};
    use crate::watch::Watch;
    use std::path::Path;
    use swarm_core::tick::{InProcess, Swarm};
    use swarm_formation::Brain;

    fn experiment(robots: usize, seconds: f64, scenario: &str) -> Experiment {
        experiment_on(robots, seconds, scenario, "")
    }

    /// [`experiment`] with `runtime` lines added (hosts).
    fn experiment_on(robots: usize, seconds: f64, scenario: &str, runtime: &str) -> Experiment {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = format!(
            "[run]\nrobots = {robots}\nduration = {seconds}\n[formation]\nshape = \"../shapes/triangle.txt\"\n[runtime]\nmax_robots = {}\n{runtime}\n",
            robots + 4
        );
        let mut exp = parse_config(&dir, &src, &Overrides::default()).unwrap();
        let bounds = Bounds { robots, max_robots: robots + 4, shapes: 1, duration: seconds };
        exp.scenario = Some(parse(Path::new("s.toml"), scenario, &bounds).unwrap());
        exp
    }

    /// Runs `scenario` on the in-process executor through the run loop.
    fn drive(scenario: &str, robots: usize, seconds: f64) -> (Driven, Swarm) {
        drive_exp(&experiment(robots, seconds, scenario))
    }

    fn drive_exp(exp: &Experiment) -> (Driven, Swarm) {
        let Initial { mut swarm, headings, shape_at } = initial_swarm(exp);
        let brains: Vec<Brain> = headings.iter().map(|&h| robot(exp, shape_at, h)).collect();
        let mut exec = Emulated::new(InProcess::new(brains), exp, shape_at);
        let mut watch = Watch::inline(Observer::new(exp));
        let started = std::time::Instant::now();
        let Ok(driven) = run(exp, &mut swarm, &mut exec, &mut watch, started, |_| {});
        (driven, swarm)
    }

    #[test]
    fn each_action_on_a_small_swarm() {
        let (d, sim) = drive(include_str!("../../../../tests/scenarios/each-action.toml"), 8, 6.0);
        assert_eq!(sim.world.len(), 10, "two added");
        assert_eq!(sim.world.live_count(), 7, "one killed, one left inert, one removed");
        assert_eq!(sim.world.inert.iter().filter(|i| **i).count(), 1);
        assert_eq!((d.summary.robots_added, d.summary.robots_killed), (2, 3));
        assert!(d.stopped);
        assert!((sim.time() - 5.0).abs() < 1e-9, "stopped at 5 s, got {}", sim.time());
        let starts: Vec<&str> = d.records.iter().filter(|r| r.phase == "start").map(|r| r.action).collect();
        assert_eq!(
            starts,
            ["add", "kill", "kill", "freeze", "restart", "link", "noise", "partition", "remove", "stop"]
        );
        let ends: Vec<&str> = d.records.iter().filter(|r| r.phase == "end").map(|r| r.action).collect();
        assert_eq!(ends, ["freeze", "link", "noise", "partition"]);
        assert!(sim.faults.is_quiet(), "every fault ended");
        assert!(sim.frozen.iter().all(|f| *f == 0));
        let kill = d.summary.events.iter().find(|s| s.action == "kill").unwrap();
        assert_eq!(kill.detection_s, Some(0.0));
        assert!(kill.effect.dip.is_some_and(|d| d.entering <= 1.0));
    }

    /// `swarm sim` emulates host faults by the placement (slot s
    /// on place s mod 2 with one host: the odd slots are host 1's).
    #[test]
    fn host_faults_act_on_the_robots_placed_there() {
        let hosts = "hosts = [\"tcp/127.0.0.1:7447\"]\nhost_key = \"host.key\"";
        let cut = "[[event]]\nat = 0.2\naction = \"host\"\nhost = 1\nfault = \"partition\"\nduration = 0.3\n";
        let rest = "[[event]]\nat = 1.0\naction = \"host\"\nhost = 1\nfault = \"kill\"\n\
                    [[event]]\nat = 1.2\naction = \"add\"\ncount = 2\n\
                    [[event]]\nat = 1.5\naction = \"host\"\nhost = 1\nfault = \"partition\"\nduration = 0.2\n";
        let (d, sim) = drive_exp(&experiment_on(8, 2.0, &format!("{cut}{rest}"), hosts));
        assert_eq!(sim.world.live_count(), 6, "host 1's 4 robots killed, 2 added");
        assert!((1..8).step_by(2).all(|s| !sim.world.alive[s]) && (0..8).step_by(2).all(|s| sim.world.alive[s]));
        assert_eq!(d.summary.robots_killed, 4);
        assert_eq!(sim.counters.deadline_misses, 0, "a cut robot is not asked");
        let rows: Vec<(&str, usize, &str, &str)> =
            d.records.iter().map(|r| (r.phase, r.targets, r.selection.as_str(), r.outcome.as_str())).collect();
        assert_eq!(
            rows,
            [
                ("start", 4, "host 1: partition", "ok"),
                ("end", 0, "", "ended"),
                ("start", 4, "host 1: kill", "ok"),
                ("start", 2, "", "ok"),
                ("start", 0, "host 1: partition", "ignored: host 1 was killed"),
                ("end", 0, "", "ended"),
            ]
        );
        // The cut held host 1's robots still for 0.3 s: another run.
        let (_, uncut) = drive_exp(&experiment_on(8, 2.0, rest, hosts));
        assert_ne!(swarm_core::tick::checksum(&sim.world), swarm_core::tick::checksum(&uncut.world));
    }

    #[test]
    fn the_same_scenario_replays_identically() {
        let sc = "[[event]]\nat = 0.3\naction = \"kill\"\npercent = 25\n[[event]]\nat = 0.6\naction = \"link\"\npercent = 50\ndrop = 0.2\nduration = 1.0\n";
        let (a, sa) = drive(sc, 8, 2.0);
        let (b, sb) = drive(sc, 8, 2.0);
        assert_eq!(a.records, b.records);
        assert_eq!(swarm_core::tick::checksum(&sa.world), swarm_core::tick::checksum(&sb.world));
    }
}
