//! Drives a scenario on a swarm: fires its events at tick boundaries and
//! applies them, the world's side at once and the process side through the
//! executor's [`Processes`].

use crate::config::{Experiment, InitialHeading, place};
use crate::recovery::{Effect, Judged, Membership, judge};
use crate::sample::Sample;
use crate::scenario::{Action, Engine, Event, HostFault, Live, Place, Scenario, Study};
use crate::trajectory::parse_trajectory;
use std::sync::Arc;
use swarm_core::rng::Rng;
use swarm_core::tick::Swarm;
use swarm_core::world::World;
/// The shapes [`Processes::shapes`] hands an executor, named here so that an
/// executor needs no formation crate of its own to implement it.
pub use swarm_formation::{BinaryGrid, gray::GrayShape};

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
        if self.action == Action::Stop.name() {
            return;
        }
        let ev = Judged { start_s: self.start_s, end_s: self.end_s, membership: self.membership };
        self.effect = judge(samples, ev, study);
    }
}

/// Live robots a newcomer at the swarm's edge should sense: with fewer, its
/// own interpretation can win over theirs and pull it away with others.
const EDGE_CONTACTS: usize = 10;

/// Where to put `n` new robots: around `place`, or at the swarm's edge,
/// each within sensing range of robots already there and clear of all.
pub fn placements(
    place: Option<&Place>,
    n: usize,
    live: &[(usize, [f64; 2])],
    r_sense: f64,
    r_body: f64,
    rng: &mut Rng,
) -> Vec<[f64; 2]> {
    let mut taken: Vec<[f64; 2]> = live.iter().map(|l| l.1).collect();
    let k = taken.len().max(1) as f64;
    let c = taken.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / k, a[1] + p[1] / k]);
    let dist = |p: &[f64; 2], q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let clear = |q: &[f64; 2], taken: &[[f64; 2]]| taken.iter().all(|p| dist(p, q) > 4.0 * r_body);
    // The outer quarter of the live robots (by distance from the centroid):
    // always the very outermost would pile newcomers onto a few stragglers.
    let mut far: Vec<[f64; 2]> = taken.clone();
    far.sort_by(|a, b| dist(b, &c).total_cmp(&dist(a, &c)));
    far.truncate((far.len() / 4).max(1));
    let contacts = |q: &[f64; 2]| live.iter().filter(|l| dist(&l.1, q) < r_sense).count();
    let mut out = Vec::new();
    for _ in 0..n {
        // The first clear spot with enough contacts, else the best clear one.
        let mut best: Option<([f64; 2], usize)> = None;
        for attempt in 0..200 {
            let q = match place {
                Some(Place::Point(p)) => {
                    let r = 0.3 * r_sense * (attempt as f64).sqrt();
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    [p[0] + r * a.cos(), p[1] + r * a.sin()]
                }
                _ => {
                    let Some(base) = far.get(rng.below(far.len())).copied() else { break };
                    // Beside it, facing away from the centroid.
                    let out_dir = (base[1] - c[1]).atan2(base[0] - c[0]);
                    let a = out_dir + rng.range(-1.2, 1.2);
                    let r = rng.range(0.4, 0.7) * r_sense;
                    [base[0] + r * a.cos(), base[1] + r * a.sin()]
                }
            };
            if !clear(&q, &taken) {
                continue;
            }
            if matches!(place, Some(Place::Point(_))) {
                best = Some((q, 0));
                break;
            }
            let m = contacts(&q);
            if best.is_none_or(|b| m > b.1) {
                best = Some((q, m));
            }
            if m >= EDGE_CONTACTS {
                break;
            }
        }
        let q = best.map_or_else(|| [c[0] + rng.range(-1.0, 1.0), c[1] + rng.range(-1.0, 1.0)], |b| b.0);
        taken.push(q);
        out.push(q);
    }
    out
}

/// A drawn shape (checked when parsed) becomes the next target index,
/// told to every robot first.
fn drawn<P: Processes + ?Sized>(
    known: &mut Arc<Vec<GrayShape>>,
    rows: &[String],
    exp: &Experiment,
    procs: &mut P,
) -> Result<u32, String> {
    let grid = crate::scenario::grid_of(rows).map_err(|m| format!("ignored: {m}"))?.upscale(exp.cell_scale.max(1));
    let mut shapes = known.as_ref().clone();
    shapes.push(GrayShape::new(&grid, exp.gray_levels));
    let shapes = Arc::new(shapes);
    if !procs.shapes(&shapes, &grid) {
        return Err("ignored: this executor cannot tell its robots a drawn shape".into());
    }
    *known = shapes;
    Ok(known.len() as u32 - 1)
}

/// The initial heading interpretation of a robot that joins or restarts.
fn fresh_heading(exp: &Experiment, rng: &mut Rng) -> f64 {
    match exp.init_heading {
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

/// One of the run's hosts as the scenario has left it.
#[derive(Clone, Debug, Default)]
struct HostState {
    killed: bool,
    /// Partitions in force (they nest: the link is back when the last ends).
    cuts: u32,
    /// Delays in force, by firing: (tag, ms). The longest applies.
    delays: Vec<(usize, u32)>,
}

impl HostState {
    fn delay(&self) -> u32 {
        self.delays.iter().map(|d| d.1).max().unwrap_or(0)
    }
}

/// What a `host` event did when it fired: its robots, how it is shown.
struct HostFired {
    targets: usize,
    selection: String,
    outcome: String,
    killed: usize,
}

/// A `link`, `noise` or `partition` event's fault (firing `tag`, on
/// `slots`), into the world's faults until its end clears it.
fn world_fault<P: Processes + ?Sized>(stage: &mut Stage<P>, e: &Event, action: Action, slots: &[usize], tag: usize) {
    use swarm_core::faults::{LinkFault, Noise, Partition};
    let len = stage.world().len();
    let marked = || {
        let mut mark = vec![false; len];
        for &s in slots {
            mark[s] = true;
        }
        mark
    };
    match action {
        Action::Link => stage.swarm.faults.links.push(LinkFault {
            drop: e.drop.unwrap_or(0.0),
            delay: e.delay.unwrap_or(0) as u32,
            jitter: e.jitter.unwrap_or(0) as u32,
            duplicate: e.duplicate.unwrap_or(0.0),
            targets: marked(),
            tag,
        }),
        Action::Noise => stage.swarm.faults.noise.push(Noise { std: e.std.unwrap_or(0.0), targets: marked(), tag }),
        Action::Partition => {
            let p = match (e.line, e.region) {
                (Some(l), _) => Partition::Line { a: [l[0], l[1]], b: [l[2], l[3]] },
                (None, Some(r)) => Partition::Region { min: [r[0], r[1]], max: [r[2], r[3]] },
                _ => unreachable!("checked when parsed"),
            };
            stage.swarm.faults.partitions.push((tag, p));
        }
        _ => {}
    }
}

/// Fires `host` event `e` (firing `tag`, stats entry `stat`) on the hosts
/// as the scenario has left them. A kill takes the host's robots out of the
/// world at once, as `kill` does; a partition or delay is the executor's.
fn host_fires<P: Processes + ?Sized>(
    hosts: &mut [HostState],
    stage: &mut Stage<P>,
    e: &Event,
    tag: usize,
    stat: usize,
) -> HostFired {
    let (h, fault) = (e.host.unwrap_or(0), e.fault.unwrap_or(HostFault::Kill));
    let selection = match fault {
        HostFault::Delay => format!("host {h}: delay {} ms", e.delay_ms.unwrap_or(0)),
        f => format!("host {h}: {}", f.name()),
    };
    let mut fired = HostFired { targets: 0, selection, outcome: "ok".into(), killed: 0 };
    let n = hosts.len();
    let Some(k) = e.host_index().filter(|&k| k < n) else {
        // Only a live event can get here (a file's are checked against the run).
        fired.outcome = format!("ignored: the run has no host {h}");
        return fired;
    };
    let state = &mut hosts[k];
    if state.killed {
        fired.outcome = format!("ignored: host {h} was killed");
        return fired;
    }
    let world = &stage.swarm.world;
    let slots: Vec<usize> = (0..world.len()).filter(|&s| world.acts(s) && place(s, n) == Some(k)).collect();
    fired.targets = slots.len();
    match fault {
        HostFault::Kill => {
            for &s in &slots {
                stage.swarm.remove(s);
            }
            state.killed = true;
            fired.killed = slots.len();
            stage.procs.host(k, HostChange::Kill(slots), Some(stat));
        }
        HostFault::Partition => {
            state.cuts += 1;
            if state.cuts == 1 {
                stage.procs.host(k, HostChange::Cut, Some(stat));
            }
        }
        HostFault::Delay => {
            let before = state.delay();
            state.delays.push((tag, e.delay_ms.unwrap_or(0).clamp(0, u32::MAX as i64) as u32));
            if state.delay() != before {
                stage.procs.host(k, HostChange::Delay(state.delay()), Some(stat));
            }
        }
    }
    fired
}

/// A `host` partition or delay (firing `tag`) ends.
fn host_ends<P: Processes + ?Sized>(hosts: &mut [HostState], stage: &mut Stage<P>, e: &Event, tag: usize) {
    let Some(k) = e.host_index().filter(|&k| k < hosts.len()) else { return };
    let state = &mut hosts[k];
    if state.killed {
        return;
    }
    match e.fault {
        Some(HostFault::Partition) if state.cuts > 0 => {
            state.cuts -= 1;
            if state.cuts == 0 {
                stage.procs.host(k, HostChange::Heal, None);
            }
        }
        Some(HostFault::Delay) => {
            let before = state.delay();
            state.delays.retain(|d| d.0 != tag);
            if state.delay() != before {
                stage.procs.host(k, HostChange::Delay(state.delay()), None);
            }
        }
        _ => {}
    }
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
        let seed = scenario.seed.unwrap_or(exp.seed);
        Driver {
            engine: Engine::new(scenario, exp.seed),
            shapes: exp.shapes.clone(),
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
        action: Action,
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
        let t = tick as f64 * exp.dt;
        for end in self.engine.endings(t) {
            match end.action {
                Action::Freeze => {
                    for &s in &end.slots {
                        stage.thaw(s);
                    }
                }
                Action::Link | Action::Noise | Action::Partition => stage.swarm.faults.clear(end.tag),
                Action::Host => host_ends(&mut self.hosts, stage, &self.engine.scenario.events[end.event], end.tag),
                _ => {}
            }
            self.record(t, "end", end.action, end.slots.len(), String::new(), "ended".into());
        }
        let world = stage.world();
        let positions: Vec<(usize, [f64; 2])> =
            (0..world.len()).filter(|&i| world.acts(i)).map(|i| (i, world.position[i].into())).collect();
        for mut f in self.engine.due(t, exp.dt, live, &positions) {
            // An earlier event of this tick may have taken a target already
            // (two kills of the same robot, a kill and a restart).
            f.slots.retain(|&s| stage.world().acts(s));
            let e = &self.engine.scenario.events[f.event];
            let mut selection = if e.action.selects() {
                format!("{:?} {} of {}", e.select, f.slots.len(), positions.len()).to_lowercase()
            } else {
                String::new()
            };
            let stat = self.stats.len();
            let mut targets = f.slots.len();
            let mut outcome = "ok".to_string();
            match f.action {
                Action::Add => {
                    let room = exp.runtime.max_robots.saturating_sub(stage.world().len());
                    let want = f.asked.min(room);
                    let where_ =
                        placements(e.place.as_ref(), want, &positions, exp.params.r_sense, exp.r_body, &mut self.rng);
                    targets = where_.len();
                    for q in where_ {
                        let heading = fresh_heading(exp, &mut self.rng);
                        let informed = exp.informed_fraction > 0.0 && self.rng.unit() < exp.informed_fraction;
                        stage.add(q, heading, informed);
                    }
                    self.added += targets as u64;
                    if targets < f.asked {
                        outcome = format!("added {targets} of {}: no more slots (runtime.max_robots)", f.asked);
                    }
                }
                Action::Kill => {
                    for &s in &f.slots {
                        stage.kill(s, e.inert, stat);
                    }
                    self.killed += f.slots.len() as u64;
                }
                Action::Remove => {
                    for &s in &f.slots {
                        stage.remove(s, stat);
                    }
                    self.killed += f.slots.len() as u64;
                }
                Action::Restart => {
                    for &s in &f.slots {
                        let heading = fresh_heading(exp, &mut self.rng);
                        stage.restart(s, heading, stat);
                    }
                }
                Action::Freeze => {
                    for &s in &f.slots {
                        stage.freeze(s, stat);
                    }
                }
                Action::Link | Action::Noise | Action::Partition => world_fault(stage, e, f.action, &f.slots, f.tag),
                Action::Shape => {
                    let shape = match &e.grid {
                        None => Some(e.shape.unwrap_or(0) as u32),
                        Some(rows) => drawn(&mut self.shapes, rows, exp, stage.procs).map_err(|m| outcome = m).ok(),
                    };
                    // In force from now until the next scheduled switch.
                    if let Some(shape) = shape {
                        let targets = &mut stage.swarm.setup.targets;
                        let at = targets.partition_point(|(k, _)| *k <= tick);
                        targets.insert(at, (tick, shape));
                    }
                }
                Action::Reference => match e.trajectory.as_ref().map(parse_trajectory) {
                    Some(Ok(path)) => stage.swarm.setup.reference = Some(path),
                    Some(Err(msg)) => outcome = format!("ignored: {msg}"),
                    None => {}
                },
                Action::Stop => self.stopped = true,
                Action::Host => {
                    let fired = host_fires(&mut self.hosts, stage, e, f.tag, stat);
                    (targets, selection, outcome) = (fired.targets, fired.selection, fired.outcome);
                    self.killed += fired.killed as u64;
                }
            }
            // Fewer robots than asked for: said in events.csv and on stderr,
            // except a region's "every robot in it" (a count above the
            // robots in the region, not above those alive).
            let short = e.action.selects()
                && f.slots.len() < f.asked
                && (e.select != crate::scenario::Select::Region || f.asked > positions.len());
            if f.slots.is_empty() && e.action.selects() {
                outcome = "selected nothing".into();
            } else if short {
                outcome =
                    format!("hit {} of {} asked: only {} could be selected", f.slots.len(), f.asked, f.slots.len());
            }
            let name = e.name.clone();
            let host_kill = e.fault == Some(HostFault::Kill);
            let asked = if e.action.selects() || f.action == Action::Add { f.asked } else { 0 };
            self.record(t, "start", f.action, targets, selection, outcome);
            let process =
                matches!(f.action, Action::Kill | Action::Remove | Action::Freeze | Action::Restart | Action::Host);
            let membership = match f.action {
                Action::Add => Membership::Grows,
                Action::Kill | Action::Remove => Membership::Shrinks,
                Action::Host if host_kill => Membership::Shrinks,
                _ => Membership::Same,
            };
            self.stats.push(EventStats {
                event: f.event,
                name,
                action: f.action.name().to_string(),
                start_s: t,
                end_s: f.until,
                asked,
                short: short || (f.action == Action::Add && targets < f.asked),
                targets,
                detection_s: (process && stage.procs.emulated()).then_some(0.0),
                effect: Effect::default(),
                loop_us: None,
                membership,
            });
        }
    }

    /// A live event (the `--serve` interface), to fire at its `at`.
    pub fn inject(&mut self, event: crate::scenario::Event) {
        self.engine.push(event);
    }

    /// How the scenario's events are judged (`[study]`).
    pub fn study(&self) -> &Study {
        &self.engine.scenario.study
    }
}

#[cfg(test)]
mod driver_tests {
    use super::*;
    use crate::config::{Overrides, parse as parse_config};
    use crate::drive::{Driven, drive as run};
    use crate::in_process::Emulated;
    use crate::observer::Observer;
    use crate::scenario::{Bounds, parse};
    use crate::start::{Initial, brain, initial_swarm};
    use crate::watch::Watch;
    use std::path::Path;
    use swarm_core::tick::{InProcess, Swarm};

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
        let brains = headings.iter().map(|&h| brain(exp, shape_at, h)).collect();
        let mut exec = Emulated::new(InProcess::new(brains), exp, shape_at);
        let mut watch = Watch::inline(Observer::new(exp));
        let started = std::time::Instant::now();
        let Ok(driven) = run(exp, &mut swarm, &mut exec, &mut watch, started, |_| {});
        (driven, swarm)
    }

    #[test]
    fn each_action_on_a_small_swarm() {
        let (d, sim) = drive(include_str!("../../../tests/scenarios/each-action.toml"), 8, 6.0);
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

    /// Issue 14: `swarm sim` emulates host faults by the placement (slot s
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
