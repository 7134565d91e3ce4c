//! The physics process of `swarm run`: owns the world, runs the medium, and
//! exchanges sense and command messages with the agent processes over
//! iceoryx2. The tick is the in-process executor's, function for function, so
//! a lockstep run without deadline misses is bit-identical to `swarm sim`.

use crate::config::{self, Experiment, Missing, Mode, Overrides};
use crate::experiment::{Observer, Start, Summary, start};
use crate::scenario::{Driver, Stage};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_runtime::SimSetup;
use swarm_runtime::executor::{Neighbourhoods, apply_commands};
use swarm_runtime::faults::Faults;
use swarm_runtime::latency::{Durations, HOPS, Hop, HopStats, Latency};
use swarm_runtime::medium::{self, Medium};
use swarm_runtime::transport::{
    self, CONTROL_FROZEN, CONTROL_GONE, CONTROL_STOP, CmdMsg, ControlMsg, KIND_READY, KIND_STOP, KIND_TICK, Namespace,
    ProcRequest, REQUEST_FREEZE, REQUEST_KILL, REQUEST_RESTART, REQUEST_SPAWN, REQUEST_THAW, SenseHeader, sys,
};
use swarm_runtime::world::World;
use swarm_runtime::{Command, Neighbour, Payload};

type Svc = ipc::Service;

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e:?}")
}

/// How the supervisor started the physics process.
#[derive(Clone, Debug)]
pub struct PhysicsArgs {
    pub config: PathBuf,
    pub over: Overrides,
    pub namespace: Namespace,
    pub parent: u32,
    pub report: PathBuf,
}

/// Percentiles of a latency, µs.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl From<HopStats> for Percentiles {
    fn from(h: HopStats) -> Percentiles {
        Percentiles { p50: h.p50, p99: h.p99, p999: h.p999, max: h.max }
    }
}

/// The robot whose control loop was slowest (p99), by slot: for the
/// operator, never shown to a behaviour.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct WorstRobot {
    pub slot: usize,
    pub loop_us: HopStats,
}

/// The control loop's latency while scenario events act and while none do, µs.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct EventWindows {
    pub during_us: HopStats,
    pub outside_us: HopStats,
}

/// The tick loop's own figures, as `swarm run --json` prints them.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LoopFigures {
    pub mode: Mode,
    pub deadline_misses: u64,
    pub late_commands: u64,
    pub robots_lost: u64,
    /// Realtime only: ticks that physics itself started more than
    /// [`MAX_LAG`] behind the wall-clock schedule, and how far the schedule
    /// slipped in all (s).
    pub overruns: u64,
    pub slip_s: f64,
    /// Physics publishing a tick to having all its commands, µs.
    pub tick_latency_us: Percentiles,
    /// Every hop of the control loop (`sense_to_wake`, `compute`,
    /// `command_to_physics`, `loop`, `tick`, `jitter`), µs.
    pub latency_us: BTreeMap<String, HopStats>,
    pub worst_robot: Option<WorstRobot>,
}

/// What physics reports when it ends.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PhysicsReport {
    pub summary: Summary,
    #[serde(flatten)]
    pub figures: LoopFigures,
    /// The hops' HDR histograms (V2, base64, `name data` per line).
    pub histograms: String,
    /// A scenario's `add`: physics asking for the process -> its first
    /// command, µs.
    pub join_us: HopStats,
    /// With a scenario: loop latency inside any event's window and outside.
    pub event_windows: Option<EventWindows>,
    /// CLOCK_MONOTONIC of the first tick, ns.
    pub first_tick_ns: u64,
    /// Whether the run was stopped early.
    pub stopped: bool,
    /// Wall time of the tick loop alone, s.
    pub tick_loop_s: f64,
}

/// How far behind its slot on the wall clock a realtime tick may start before
/// the schedule slips. Physics waking a little late (timer granularity) keeps
/// the schedule and shortens the robots' window; physics stalled for longer
/// (descheduled, its vCPU stolen) starts the schedule anew from now, instead
/// of running the missed ticks back to back with no time left for any robot
/// to answer (each stall would otherwise cost every robot stall/dt ticks).
const MAX_LAG: Duration = Duration::from_millis(2);

struct Ports {
    // Owns every port above.
    _node: Node<Svc>,
    sense: Vec<Publisher<Svc, [Neighbour], SenseHeader>>,
    wake: Vec<Notifier<Svc>>,
    cmd: Subscriber<Svc, CmdMsg, ()>,
    cmd_wake: Listener<Svc>,
    control: Subscriber<Svc, ControlMsg, ()>,
    control_wake: Listener<Svc>,
    request: Publisher<Svc, ProcRequest, ()>,
    request_wake: Notifier<Svc>,
}

/// Creates every service of the run, sized for `max` robots.
fn create_ports(ns: &Namespace, max: usize, max_neighbours: usize) -> Result<Ports, String> {
    let config = ns.config_for(2 * max + 8)?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("physics node"))?;
    let mut sense = Vec::with_capacity(max);
    let mut wake = Vec::with_capacity(max);
    for slot in 0..max {
        let svc = node
            .service_builder(&transport::service(&transport::sense_topic(slot))?)
            .publish_subscribe::<[Neighbour]>()
            .user_header::<SenseHeader>()
            .max_publishers(1)
            // A restarted robot's new process subscribes before the old
            // one's node is cleaned up.
            .max_subscribers(2)
            .max_nodes(3)
            .subscriber_max_buffer_size(2)
            // The agent holds the newest sample while it looks for a newer one.
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(err("create sense topic"))?;
        sense.push(
            svc.publisher_builder()
                .max_loaned_samples(1)
                .initial_max_slice_len(max_neighbours.max(1))
                .create()
                .map_err(err("sense publisher"))?,
        );
        let ev = node
            .service_builder(&transport::service(&transport::sense_wake(slot))?)
            .event()
            .max_notifiers(1)
            .max_listeners(2)
            .max_nodes(3)
            .create()
            .map_err(err("create sense event"))?;
        wake.push(ev.notifier_builder().create().map_err(err("sense notifier"))?);
    }
    // Room beyond `max` robots: standby processes, and restarted robots'
    // dead predecessors until they are cleaned up.
    let ports = 2 * max + 8;
    let cmd_svc = node
        .service_builder(&transport::service(transport::CMD_TOPIC)?)
        .publish_subscribe::<CmdMsg>()
        .max_publishers(ports)
        .max_subscribers(1)
        .max_nodes(ports + 8)
        .subscriber_max_buffer_size(2 * max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(err("create command topic"))?;
    let cmd_ev = node
        .service_builder(&transport::service(transport::CMD_WAKE)?)
        .event()
        .max_notifiers(ports)
        .max_listeners(1)
        .max_nodes(ports + 8)
        .create()
        .map_err(err("create command event"))?;
    let control_svc = node
        .service_builder(&transport::service(transport::CONTROL_TOPIC)?)
        .publish_subscribe::<ControlMsg>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(err("create control topic"))?;
    let control_ev = node
        .service_builder(&transport::service(transport::CONTROL_WAKE)?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .create()
        .map_err(err("create control event"))?;
    let request_svc = node
        .service_builder(&transport::service(transport::REQUEST_TOPIC)?)
        .publish_subscribe::<ProcRequest>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        // Never drop a request: a scenario's event asks for at most
        // max_robots processes at once.
        .subscriber_max_buffer_size(2 * max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(false)
        .create()
        .map_err(err("create request topic"))?;
    let request_ev = node
        .service_builder(&transport::service(transport::REQUEST_WAKE)?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .create()
        .map_err(err("create request event"))?;
    Ok(Ports {
        request: request_svc.publisher_builder().max_loaned_samples(4).create().map_err(err("request publisher"))?,
        request_wake: request_ev.notifier_builder().create().map_err(err("request notifier"))?,
        cmd: cmd_svc.subscriber_builder().create().map_err(err("command subscriber"))?,
        cmd_wake: cmd_ev.listener_builder().create().map_err(err("command listener"))?,
        control: control_svc.subscriber_builder().create().map_err(err("control subscriber"))?,
        control_wake: control_ev.listener_builder().create().map_err(err("control listener"))?,
        _node: node,
        sense,
        wake,
    })
}

/// What arrived while physics slept.
#[derive(Default)]
struct Inbox {
    commands: Vec<CmdMsg>,
    gone: Vec<ControlMsg>,
    stop: bool,
}

impl Ports {
    /// Sleeps until a command or control message arrives or `timeout` passes
    /// (at most 20 ms), then drains everything that arrived. iceoryx2 0.10 can
    /// lose a wake-up for good (a race in its event code); draining after
    /// every bounded wait re-arms the listener and loses nothing.
    fn pump(&self, waitset: &WaitSet<Svc>, timeout: Duration, inbox: &mut Inbox) -> Result<(), String> {
        let timeout = timeout.min(Duration::from_millis(20));
        waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout).map_err(err("wait"))?;
        self.cmd_wake.try_wait(|_| {}).map_err(err("command listener"))?;
        self.control_wake.try_wait(|_| {}).map_err(err("control listener"))?;
        while let Some(s) = self.cmd.receive().map_err(err("receive command"))? {
            inbox.commands.push(*s.payload());
        }
        while let Some(s) = self.control.receive().map_err(err("receive control"))? {
            match s.payload().kind {
                CONTROL_GONE | CONTROL_FROZEN => inbox.gone.push(*s.payload()),
                CONTROL_STOP => inbox.stop = true,
                _ => {}
            }
        }
        Ok(())
    }

    /// Asks the supervisor for a process action.
    fn ask(&self, r: ProcRequest) -> Result<(), String> {
        let sample = self.request.loan_uninit().map_err(err("loan request"))?;
        sample.write_payload(r).send().map_err(err("send request"))?;
        self.request_wake.notify().map_err(err("notify request"))?;
        Ok(())
    }

    /// Sends robot `slot` its sense: the header, and the `count` neighbour
    /// messages `neighbour(k)` writes straight into the shared-memory sample.
    fn send(
        &self,
        slot: usize,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), String> {
        let mut sample = self.sense[slot].loan_slice_uninit(count).map_err(err("loan sense"))?;
        *sample.user_header_mut() = header;
        sample.write_from_fn(neighbour).send().map_err(err("send sense"))?;
        self.wake[slot].notify().map_err(err("notify"))?;
        Ok(())
    }
}

/// Runs the physics process to the end of the experiment (or a stop).
pub fn run(args: &PhysicsArgs) -> Result<(), String> {
    sys::close_inherited_fds()?;
    sys::die_with_parent(args.parent)?;
    let exp = config::load(&args.config, &args.over).map_err(|e| e.to_string())?;
    let report = simulate(&exp, &args.namespace, args.over.out.as_deref())?;
    let text = serde_json::to_string(&report).map_err(|e| e.to_string())?;
    std::fs::write(&args.report, text).map_err(|e| format!("{}: {e}", args.report.display()))
}

/// The world as physics holds it, and what each slot's process is doing:
/// the scenario's [`Stage`] under `swarm run`. The world's side of an action
/// happens here at once, exactly as in `swarm sim`; the process's side is a
/// request to the supervisor.
struct Bodies {
    world: World,
    setup: SimSetup,
    faults: Faults,
    broadcasts: Vec<Option<Payload>>,
    /// Freezes in force (they nest): a frozen robot gets no sense and its
    /// last command is held, as `swarm sim` emulates it.
    frozen: Vec<u32>,
    /// Its current process has said it is ready (a robot that is not is
    /// starting: spawned, or restarted).
    ready: Vec<bool>,
    /// When physics asked for an added robot's process (0 once it answered).
    join_ns: Vec<u64>,
    /// The scenario ended or replaced this process: its exit is no loss.
    expected_exit: Vec<bool>,
    /// Process faults the supervisor has not confirmed yet: the event (its
    /// index in the driver's stats), when physics asked, and whether it is a
    /// freeze (confirmed by FROZEN) or not (by GONE). For detection times.
    fault: Vec<Vec<(usize, u64, bool)>>,
    /// Requests for the supervisor and robots to tell to stop, not yet sent.
    requests: Vec<ProcRequest>,
    stops: Vec<usize>,
}

impl Bodies {
    fn new(world: World, setup: SimSetup) -> Bodies {
        let n = world.len();
        Bodies {
            world,
            setup,
            faults: Faults::new(0),
            broadcasts: vec![None; n],
            frozen: vec![0; n],
            ready: vec![false; n],
            join_ns: vec![0; n],
            expected_exit: vec![false; n],
            fault: vec![Vec::new(); n],
            requests: Vec::new(),
            stops: Vec::new(),
        }
    }

    fn ask(&mut self, kind: u32, slot: usize, heading: f64) {
        self.requests.push(ProcRequest { kind, slot: slot as u32, heading, sent_ns: sys::monotonic_ns() });
    }

    /// The scenario takes `slot`'s process down.
    fn down(&mut self, slot: usize, stat: usize) {
        self.expected_exit[slot] = true;
        self.fault[slot].push((stat, sys::monotonic_ns(), false));
    }

    /// Robots whose process is starting and has not said ready.
    fn waiting(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.world.len()).filter(|&i| self.world.acts(i) && !self.ready[i])
    }

    fn ready(&mut self, slot: usize) {
        if slot < self.world.len() {
            self.ready[slot] = true;
        }
    }

    /// The supervisor says `msg.slot`'s process ended. True if that was a
    /// loss (not the scenario's doing).
    fn gone(&mut self, msg: &ControlMsg, driver: Option<&mut Driver>) -> bool {
        let slot = msg.slot as usize;
        if slot >= self.world.len() {
            return false;
        }
        if let Some(d) = driver {
            for &(stat, asked, _) in self.fault[slot].iter().filter(|f| !f.2) {
                let from = if msg.killed_ns != 0 { msg.killed_ns } else { asked };
                d.detected(stat, msg.seen_ns.saturating_sub(from) as f64 / 1e9);
            }
        }
        self.fault[slot].retain(|f| f.2);
        if std::mem::take(&mut self.expected_exit[slot]) {
            return false;
        }
        self.ready[slot] = false;
        let lost = self.world.acts(slot);
        self.world.alive[slot] = false;
        lost
    }
}

impl Stage for Bodies {
    fn world(&self) -> &World {
        &self.world
    }
    fn setup_mut(&mut self) -> &mut SimSetup {
        &mut self.setup
    }
    fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }
    fn add(&mut self, position: [f64; 2], heading: f64, informed: bool) -> usize {
        let slot = self.world.add(position);
        self.setup.informed.push(informed);
        self.broadcasts.push(None);
        self.frozen.push(0);
        self.ready.push(false);
        self.join_ns.push(sys::monotonic_ns());
        self.expected_exit.push(false);
        self.fault.push(Vec::new());
        self.ask(REQUEST_SPAWN, slot, heading);
        slot
    }
    fn kill(&mut self, slot: usize, inert: bool, stat: usize) {
        if inert {
            self.world.make_inert(slot);
            self.broadcasts[slot] = None;
        } else {
            self.world.alive[slot] = false;
        }
        self.down(slot, stat);
        self.ask(REQUEST_KILL, slot, 0.0);
    }
    fn remove(&mut self, slot: usize, stat: usize) {
        self.world.alive[slot] = false;
        self.down(slot, stat);
        self.stops.push(slot);
    }
    fn restart(&mut self, slot: usize, heading: f64, stat: usize) {
        self.down(slot, stat);
        self.ready[slot] = false;
        self.ask(REQUEST_RESTART, slot, heading);
    }
    fn freeze(&mut self, slot: usize, stat: usize) {
        // Every freeze asks (a nested one finds the process stopped already),
        // so each gets its detection; the last thaw continues it.
        self.frozen[slot] += 1;
        self.fault[slot].push((stat, sys::monotonic_ns(), true));
        self.ask(REQUEST_FREEZE, slot, 0.0);
    }
    fn thaw(&mut self, slot: usize) {
        if let Some(f) = self.frozen.get_mut(slot) {
            *f = f.saturating_sub(1);
            if *f == 0 {
                self.ask(REQUEST_THAW, slot, 0.0);
            }
        }
    }
    fn emulated(&self) -> bool {
        false
    }
}

/// Sends the scenario's requests to the supervisor and its stops to robots.
fn flush(ports: &Ports, bodies: &mut Bodies) -> Result<(), String> {
    for r in bodies.requests.drain(..) {
        ports.ask(r)?;
    }
    for slot in bodies.stops.drain(..) {
        ports.send(slot, SenseHeader { kind: KIND_STOP, ..Default::default() }, 0, |_| Neighbour::default())?;
    }
    Ok(())
}

/// Counters of the tick loop.
#[derive(Default)]
struct Tally {
    invalid: u64,
    overflow: u64,
    misses: u64,
    late: u64,
    lost: u64,
}

/// Handles what the inbox holds besides this tick's commands: robots that
/// said ready, processes that ended, freezes applied.
fn admin(inbox: &mut Inbox, bodies: &mut Bodies, mut driver: Option<&mut Driver>, tally: &mut Tally) -> Vec<usize> {
    for c in &inbox.commands {
        if c.kind == KIND_READY {
            bodies.ready(c.slot as usize);
        }
    }
    let mut ended = Vec::new();
    for g in inbox.gone.drain(..) {
        match g.kind {
            CONTROL_GONE => {
                tally.lost += bodies.gone(&g, driver.as_deref_mut()) as u64;
                ended.push(g.slot as usize);
            }
            CONTROL_FROZEN => {
                let pending = bodies.fault.get_mut(g.slot as usize);
                if let Some(k) = pending.as_ref().and_then(|f| f.iter().position(|f| f.2))
                    && let Some(f) = pending
                {
                    let (stat, asked, _) = f.remove(k);
                    if let Some(d) = driver.as_deref_mut() {
                        d.detected(stat, g.seen_ns.saturating_sub(asked) as f64 / 1e9);
                    }
                }
            }
            _ => {}
        }
    }
    ended
}

/// Waits until every starting robot has said ready (or is gone), at most
/// `timeout`. Returns the robots that did not make it, and whether a stop came.
fn wait_ready(
    ports: &Ports,
    waitset: &WaitSet<Svc>,
    bodies: &mut Bodies,
    timeout: Duration,
    mut driver: Option<&mut Driver>,
    tally: &mut Tally,
) -> Result<(Vec<usize>, bool), String> {
    let by = Instant::now() + timeout;
    let mut inbox = Inbox::default();
    loop {
        let missing: Vec<usize> = bodies.waiting().collect();
        let now = Instant::now();
        if missing.is_empty() || now >= by || inbox.stop {
            return Ok((missing, inbox.stop));
        }
        ports.pump(waitset, by - now, &mut inbox)?;
        admin(&mut inbox, bodies, driver.as_deref_mut(), tally);
        inbox.commands.clear();
    }
}

fn simulate(exp: &Experiment, ns: &Namespace, out: Option<&std::path::Path>) -> Result<PhysicsReport, String> {
    let started = Instant::now();
    let rt = exp.runtime;
    let ports = create_ports(ns, rt.max_robots, exp.max_neighbours)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("waitset"))?;
    let _g1 = waitset.attach_notification(&ports.cmd_wake).map_err(err("attach"))?;
    let _g2 = waitset.attach_notification(&ports.control_wake).map_err(err("attach"))?;
    // Realtime ticks sleep on the control event and the clock alone: a
    // command only counts at the tick's deadline, so waking for each one
    // (up to once per robot per tick, each wake-up a context switch stolen
    // from the robots on two cores) buys nothing. The command event is still
    // drained once per tick, so each tick costs the robots one datagram in
    // all; every other notify finds the listener already notified and is an
    // atomic operation.
    let control_only = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("waitset"))?;
    let _g3 = control_only.attach_notification(&ports.control_wake).map_err(err("attach"))?;
    let timer = sys::Timer::new()?;
    let _g4 = control_only.attach_notification(&timer).map_err(err("attach"))?;
    let tick_waitset = match rt.mode {
        Mode::Lockstep => &waitset,
        Mode::Realtime => &control_only,
    };
    // Tell the supervisor the services exist: it may start the robots.
    println!("ready");
    std::io::stdout().flush().map_err(|e| e.to_string())?;

    let Start { setup, world, .. } = start(exp);
    let mut bodies = Bodies::new(world, setup);
    // The same seed as `swarm sim`'s faults: the same draws in the same order.
    bodies.faults = Faults::new(exp.seed);
    let mut driver = exp.scenario.clone().map(|sc| Driver::new(sc, exp));
    let mut tally = Tally::default();
    let ready_timeout = Duration::from_secs_f64(rt.ready_timeout);
    let (missing, mut stopped) = wait_ready(&ports, &waitset, &mut bodies, ready_timeout, driver.as_mut(), &mut tally)?;
    // A stop while the robots start (SIGINT) ends the run in order.
    if !missing.is_empty() && !stopped {
        return Err(format!(
            "{} robots did not start within {} s (runtime.ready_timeout_s)",
            missing.len(),
            rt.ready_timeout
        ));
    }

    let mut medium = Medium::new(bodies.setup.r_sense, bodies.setup.max_neighbours);
    let mut hoods = Neighbourhoods::default();
    let mut obs = Observer::new(exp).recording_into(exp, out)?;
    let mut commands: Vec<Option<Command>> = Vec::new();
    let mut last: Vec<Option<Command>> = Vec::new();
    let mut too_late: Vec<Option<Command>> = Vec::new();
    let mut answered = Vec::new();
    let mut quiet = Vec::new();
    let mut sent_at = Vec::new();
    let mut accel = Vec::new();
    let mut msgs = Vec::new();
    let mut inbox = Inbox::default();
    let mut latency = Latency::new(bodies.world.len());
    let mut joins = Durations::default();
    // Loop latency inside each scenario event's window, and outside all.
    let mut windows: Vec<Durations> = Vec::new();
    let (mut during, mut outside) = (Durations::default(), Durations::default());
    let mut active = Vec::new();
    let hold = rt.missing == Missing::Hold;
    let ticks = exp.ticks();
    let first_tick_ns = sys::monotonic_ns();
    let loop_start = Instant::now();
    // Realtime: tick k is due at wall0 + k dt, CLOCK_MONOTONIC ns (wall0
    // moves on an overrun).
    let mut wall0 = sys::monotonic_ns();
    let due = |wall0: u64, tick: u64| wall0 + (tick as f64 * exp.dt * 1e9) as u64;
    let (mut overruns, mut slip) = (0u64, 0u64);
    let mut tick = 0u64;
    while tick < ticks && !stopped {
        if let Some(d) = &mut driver {
            d.before_tick(&mut bodies, tick, exp, obs.live().as_ref());
            if d.stopped() {
                // No process is started for a run that ends now (the bodies
                // were added all the same, as in `swarm sim`).
                bodies.requests.retain(|r| r.kind != REQUEST_SPAWN && r.kind != REQUEST_RESTART);
            }
            flush(&ports, &mut bodies)?;
            if d.stopped() {
                stopped = true;
                break;
            }
            // Lockstep: a new or restarted robot acts from this very tick, as
            // in `swarm sim`. Realtime: it acts once it is up.
            if rt.mode == Mode::Lockstep && bodies.waiting().next().is_some() {
                let (missing, stop) =
                    wait_ready(&ports, &waitset, &mut bodies, ready_timeout, driver.as_mut(), &mut tally)?;
                for slot in missing.into_iter().filter(|_| !stop) {
                    eprintln!("robot {slot} did not start within {} s: counted as lost", rt.ready_timeout);
                    bodies.world.alive[slot] = false;
                    tally.lost += 1;
                }
                if stop {
                    stopped = true;
                    break;
                }
            }
        }
        active.clear();
        if let Some(d) = &driver {
            let t = tick as f64 * exp.dt;
            active.extend((0..d.stats.len()).filter(|&i| d.stats[i].in_window(t)));
            windows.resize_with(d.stats.len(), Durations::default);
        }
        let n = bodies.world.len();
        for v in [&mut commands, &mut last, &mut too_late] {
            v.resize(n, None);
        }
        answered.resize(n, false);
        quiet.resize(n, false);
        sent_at.resize(n, 0u64);
        let world = &bodies.world;
        hoods.build(world, &mut medium, bodies.setup.r_body);
        tally.overflow += hoods.overflow;
        let time = tick as f64 * bodies.setup.dt;
        let robots = world.live_count() as u32;
        let target = bodies.setup.target_at(tick);
        let reference = bodies.setup.reference.as_ref().map(|r| r.sample(time));
        let t0 = sys::monotonic_ns();
        if rt.mode == Mode::Realtime {
            let lag = sys::monotonic_ns().saturating_sub(due(wall0, tick));
            latency.record(Hop::Jitter, lag);
            if lag > MAX_LAG.as_nanos() as u64 {
                overruns += 1;
                slip += lag;
                wall0 += lag;
            }
        }
        // As `Sim::step`: remember every tick, and draw every live robot's
        // faulty messages, asked this tick or not.
        bodies.faults.remember(&bodies.world, &bodies.broadcasts);
        let faulty = !bodies.faults.is_quiet();
        let mut pending = 0usize;
        for slot in 0..n {
            commands[slot] = None;
            quiet[slot] = false;
            answered[slot] = !bodies.world.acts(slot);
            if answered[slot] {
                continue;
            }
            let (position, velocity) = if faulty {
                bodies.faults.messages(&bodies.world, &hoods, &bodies.broadcasts, slot, &mut msgs)
            } else {
                (bodies.world.position[slot], bodies.world.velocity[slot])
            };
            if bodies.frozen[slot] > 0 || !bodies.ready[slot] {
                // Frozen, or (realtime) not up yet: nobody to ask.
                answered[slot] = true;
                quiet[slot] = true;
                continue;
            }
            let informed = bodies.setup.informed[slot] && reference.is_some();
            sent_at[slot] = sys::monotonic_ns();
            let header = SenseHeader {
                tick,
                time,
                dt: bodies.setup.dt,
                sent_ns: sent_at[slot],
                kind: KIND_TICK,
                robots,
                target,
                informed: informed as u32,
                reference: if informed { reference.unwrap_or_default() } else { Default::default() },
                position,
                velocity,
            };
            if faulty {
                ports.send(slot, header, msgs.len(), |k| msgs[k])?;
            } else {
                let near = hoods.of(slot);
                ports
                    .send(slot, header, near.len(), |k| medium::message(&bodies.world, &bodies.broadcasts, near[k]))?;
            }
            pending += 1;
        }
        // Realtime: a command is on time when its robot published it by the
        // deadline (its own CLOCK_MONOTONIC stamp), however late physics
        // itself gets to read it.
        let deadline = match rt.mode {
            Mode::Lockstep => sys::monotonic_ns() + (rt.deadline * 1e9) as u64,
            Mode::Realtime => {
                let d = due(wall0, tick + 1);
                timer.fire_at(d)?;
                d
            }
        };
        let mut last_answer = t0;
        // Always read the inbox at least once per tick (robots gone, a stop),
        // even when nothing is pending or the tick started late.
        let mut drained = false;
        loop {
            let now = sys::monotonic_ns();
            let done = (pending == 0 && rt.mode == Mode::Lockstep) || now >= deadline;
            if done && drained {
                break;
            }
            let timeout = if done { Duration::ZERO } else { Duration::from_nanos(deadline - now) };
            ports.pump(tick_waitset, timeout, &mut inbox)?;
            drained = true;
            let received = sys::monotonic_ns();
            for slot in admin(&mut inbox, &mut bodies, driver.as_mut(), &mut tally) {
                if slot < n && !answered[slot] {
                    answered[slot] = true;
                    pending -= 1;
                }
            }
            for c in inbox.commands.drain(..) {
                let slot = c.slot as usize;
                if slot >= n || c.kind != KIND_TICK || !bodies.world.acts(slot) || quiet[slot] {
                    continue;
                }
                let on_time = rt.mode == Mode::Lockstep || c.sent_ns <= deadline;
                if c.tick == tick && !answered[slot] && on_time {
                    latency.record(Hop::SenseToWake, c.woke_ns.saturating_sub(sent_at[slot]));
                    latency.record(Hop::Compute, c.compute_ns);
                    // Realtime reads commands at the deadline: the loop ends
                    // when the robot published (the sample is in shared
                    // memory from then on), and there is no hop to physics.
                    let arrived = match rt.mode {
                        Mode::Lockstep => {
                            latency.record(Hop::CommandToPhysics, received.saturating_sub(c.sent_ns));
                            received
                        }
                        Mode::Realtime => c.sent_ns,
                    };
                    let looped = arrived.saturating_sub(sent_at[slot]);
                    latency.record_loop(slot, looped);
                    last_answer = last_answer.max(arrived);
                    if driver.is_some() {
                        if active.is_empty() {
                            outside.record(looped);
                        } else {
                            during.record(looped);
                        }
                        for &i in &active {
                            windows[i].record(looped);
                        }
                    }
                    if bodies.join_ns[slot] != 0 {
                        joins.record(arrived.saturating_sub(bodies.join_ns[slot]));
                        bodies.join_ns[slot] = 0;
                    }
                    answered[slot] = true;
                    commands[slot] = Some(c.command);
                    pending -= 1;
                    if pending == 0 {
                        latency.record(Hop::Tick, last_answer - t0);
                    }
                } else if c.tick < tick {
                    // Late: it applies from the next tick on, under `hold`.
                    tally.late += 1;
                    last[slot] = Some(c.command);
                } else if c.tick == tick && !answered[slot] {
                    // Realtime, published after this tick's deadline: the
                    // same, but `hold` applies the previous command now.
                    tally.late += 1;
                    too_late[slot] = Some(c.command);
                }
            }
            stopped |= inbox.stop;
        }
        for slot in 0..n {
            if quiet[slot] {
                commands[slot] = if hold { last[slot] } else { None };
            } else if !answered[slot] {
                tally.misses += 1;
                commands[slot] = if hold { last[slot] } else { None };
            } else if commands[slot].is_some() {
                last[slot] = commands[slot];
            }
            if let Some(c) = too_late[slot].take() {
                last[slot] = Some(c);
            }
        }
        if pending > 0 {
            let waited = sys::monotonic_ns() - t0;
            latency.record(Hop::Tick, waited);
        }
        tally.invalid +=
            apply_commands(&mut bodies.world, &commands, &mut bodies.broadcasts, &mut accel, &bodies.setup);
        // Nobody left to run (and no scenario to bring anyone): end here
        // rather than tick an empty world.
        stopped |= driver.is_none() && bodies.world.live_count() == 0;
        tick += 1;
        let t = tick as f64 * bodies.setup.dt;
        let r = bodies.setup.reference.as_ref().map(|r| r.sample(t));
        let last_tick = tick == ticks || stopped;
        obs.observe(exp, tick, t, &bodies.world, &bodies.broadcasts, &hoods, target, r.as_ref(), last_tick);
        if let (Some(d), Some(live)) = (&mut driver, obs.live()) {
            d.after_tick(t, &live);
        }
    }
    let tick_loop = loop_start.elapsed();
    // Process faults of the last ticks: wait a little for the supervisor to
    // confirm them, so every event gets its detection time.
    let settle = Instant::now() + Duration::from_millis(500);
    while driver.is_some() && bodies.fault.iter().any(|f| !f.is_empty()) && Instant::now() < settle {
        ports.pump(&waitset, settle.saturating_duration_since(Instant::now()), &mut inbox)?;
        admin(&mut inbox, &mut bodies, driver.as_mut(), &mut tally);
        inbox.commands.clear();
    }
    // Tell every robot to stop: also a process the scenario started for a
    // body that is gone by now.
    for slot in 0..bodies.world.len() {
        let header = SenseHeader { kind: KIND_STOP, ..Default::default() };
        let _ = ports.send(slot, header, 0, |_| Neighbour::default());
    }
    let end = tick as f64 * bodies.setup.dt;
    let counters = (tally.invalid, tally.overflow);
    let mut summary = obs.summary(exp, tick, end, &bodies.world, counters, started.elapsed().as_secs_f64());
    let event_windows =
        driver.as_ref().map(|_| EventWindows { during_us: during.stats(), outside_us: outside.stats() });
    if let Some(d) = driver {
        obs.write_events(&d.records);
        summary.events = d.stats;
        for (e, w) in summary.events.iter_mut().zip(&windows) {
            e.loop_us = Some(w.stats());
        }
        summary.robots_added = d.added;
        summary.robots_killed = d.killed;
    }
    obs.finish_run(&summary, Some(&latency.serialize()))?;
    Ok(PhysicsReport {
        summary,
        figures: LoopFigures {
            mode: rt.mode,
            deadline_misses: tally.misses,
            late_commands: tally.late,
            robots_lost: tally.lost,
            overruns,
            slip_s: slip as f64 / 1e9,
            tick_latency_us: latency.stats(Hop::Tick).into(),
            latency_us: HOPS.iter().map(|h| (h.name().to_string(), latency.stats(*h))).collect(),
            worst_robot: latency.worst_robot().map(|(slot, loop_us)| WorstRobot { slot, loop_us }),
        },
        histograms: latency.serialize(),
        join_us: joins.stats(),
        event_windows,
        first_tick_ns,
        stopped,
        tick_loop_s: tick_loop.as_secs_f64(),
    })
}
