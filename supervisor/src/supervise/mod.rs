//! `swarm run`: the supervisor side of the multi-process runtime. It gives the
//! run a fresh iceoryx2 namespace, starts the physics process and one agent
//! process per robot, reaps whoever dies (telling physics), and tears
//! everything down: no process left, no shared-memory object left.

mod hosts;
pub mod programs;
mod robots;
mod threads;

pub use hosts::HostFigures;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use robots::{Launcher, POOL, Proc, Robots};
use serde::{Deserialize, Serialize};
use signal_hook::consts::{SIGCONT, SIGKILL, SIGSTOP};
use signal_hook::iterator::Signals;
use std::collections::HashMap;
use std::io::Write;
use std::net::SocketAddr;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The supervisor tops its standby pool up after this long without an
/// event (see `Serving::serve`).
const REFILL_AFTER: Duration = Duration::from_millis(20);
use swarm_core::latency::{Durations, HopStats};
use swarm_experiment::config::{Experiment, MAX_ROBOTS, Mode, Priority};
use swarm_experiment::error::InputError;
use swarm_experiment::observer::Summary;
use swarm_experiment::scenario::Action;
use swarm_experiment::start::{robot_params, start};
use swarm_formation::spec::RobotSpec;
use swarm_physics::PhysicsReport;
use swarm_transport::{
    self as transport, ControlKind, ControlMsg, HostFaultKind, Namespace, ProcRequest, RequestKind, Secret, sys,
};
use threads::{Dead, Event, Leftover};

type Svc = ipc::Service;

/// Realtime: the request thread and the loop that hands a joining robot its
/// activation run at this nice value where permitted (reset on fork: the
/// processes they start run at the default). A join's request otherwise
/// waits behind the robots the tick has just woken (4.7 ms median at 200
/// robots, 100 Hz) and its READY risks missing the tick.
const SERVE_NICE: i32 = -10;

/// Whether the supervisor raises its serving threads: realtime, where
/// physics itself may be raised (`physics_priority` not `normal`).
fn raises(exp: &Experiment) -> bool {
    exp.runtime.mode == Mode::Realtime && exp.runtime.physics_priority != Priority::Normal
}

/// Raises the calling thread (the supervisor's loop) when `raise`, and says
/// what both raised threads got: the request thread's result arrives on
/// `request_thread` (it asked as it started, before it subscribed).
fn raise_loop(raise: bool, mode: Mode, request_thread: &mpsc::Receiver<std::io::Result<()>>) -> String {
    if !raise {
        return if mode == Mode::Lockstep { "normal (lockstep)".into() } else { "normal".into() };
    }
    let this = sys::raise_thread(SERVE_NICE);
    let other = request_thread.recv_timeout(Duration::from_secs(1)).unwrap_or(Ok(()));
    match this.and(other) {
        Ok(()) => format!("nice {SERVE_NICE}"),
        Err(e) => format!("normal (nice {SERVE_NICE} refused: {e})"),
    }
}

/// What `swarm run --json` prints: the `swarm sim` summary plus the runtime's
/// own figures (read back by `swarm bench`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSummary {
    #[serde(flatten)]
    pub summary: Summary,
    /// What physics measured of its tick loop.
    #[serde(flatten)]
    pub figures: swarm_physics::LoopFigures,
    /// Every process started: physics, robots and standby processes.
    pub processes_spawned: usize,
    /// Processes that served a robot (started for it or a standby given it).
    pub robot_processes: usize,
    /// The robot programs: each one's robots at the start and the
    /// processes that served a robot.
    #[serde(default)]
    pub programs: Vec<ProgramCount>,
    pub processes_alive_at_end: usize,
    pub shm_objects_left: usize,
    /// From spawning the first robot to physics starting the first tick, s.
    pub startup_s: f64,
    /// Ticks per second of wall time in the tick loop.
    pub ticks_per_s: f64,
    /// The supervisor's request thread and loop: raised in realtime where
    /// permitted (`nice -10`), else why not.
    #[serde(default)]
    pub supervisor_sched: String,
    pub stopped_by_signal: Option<i32>,
    /// A scenario's membership changes, timed.
    pub membership: Membership,
    /// With a scenario: loop latency inside event windows (see
    /// `events[].loop_us`) and outside them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub event_windows: Option<swarm_physics::EventWindows>,
    /// `--hosts`: each host's robots, processes and network time.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostFigures>,
}

/// One robot program of a run.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ProgramCount {
    /// As the user wrote it (`swarm-agent` for the default).
    pub program: String,
    pub robots_at_start: usize,
    pub robot_processes: usize,
}

/// How long a scenario's membership changes take, µs.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Membership {
    /// `add`: physics asking for the new process -> its first command.
    pub join_us: HopStats,
    /// Of that: physics asking -> physics reading its READY (the process
    /// given its slot, its topics open).
    #[serde(default)]
    pub join_ready_us: HopStats,
    /// `kill`: SIGKILL -> the supervisor has removed the robot's iceoryx2
    /// resources.
    pub kill_cleanup_us: HopStats,
    /// Of that: one clean-up (by node id, or a scan of every node) and
    /// its removals.
    pub cleanup_scan_us: HopStats,
    /// Dead robots' nodes removed by their id alone.
    #[serde(default)]
    pub nodes_cleaned_by_id: usize,
    /// Clean-ups that scanned every node (a robot that died before it was
    /// admitted, or an id that could not be used).
    #[serde(default)]
    pub node_scans: usize,
}

/// Why `swarm run` failed.
#[derive(Debug)]
pub enum RunError {
    /// Exit 2.
    Input(InputError),
    /// Exit 1.
    Failed(String),
}

impl From<InputError> for RunError {
    fn from(e: InputError) -> Self {
        RunError::Input(e)
    }
}

/// Test-only: make the agent in `slot` misbehave (`crash@T`, `nan@T`, `hang@T`).
#[derive(Clone, Debug)]
pub struct Misbehaviour {
    pub slot: usize,
    pub what: String,
}

fn fail(what: impl std::fmt::Display) -> RunError {
    RunError::Failed(what.to_string())
}

/// The binary `name` next to the running `swarm` (`cargo build --release`
/// puts them side by side); `what` names it in the error.
pub fn sibling_binary(name: &str, what: &str) -> Result<PathBuf, InputError> {
    let exe = std::env::current_exe().map_err(|e| InputError::new(None, format!("cannot locate swarm itself: {e}")))?;
    let path = exe.parent().unwrap_or(Path::new(".")).join(name);
    if path.is_file() {
        Ok(path)
    } else {
        Err(InputError::new(
            None,
            format!(
                "{what} not found: looked for {} (build it with `cargo build --release`, which puts it next to swarm)",
                path.display()
            ),
        ))
    }
}

/// Where the agent binary is: next to the running `swarm`.
pub fn agent_binary() -> Result<PathBuf, InputError> {
    sibling_binary("swarm-agent", "agent binary")
}

/// Descriptors the physics process needs for `max` robots, with room:
/// 9 a robot measured (26 + 9·max open at 100 and at 400 robots: every
/// robot wakes physics on one event, and the patched iceoryx2-cal keeps no
/// file of a service or port open, vendor/README.md).
fn fds_needed(max: usize) -> u64 {
    256 + 10 * max as u64
}

/// Runs an experiment with one process per robot, recording into the run
/// directory `out` (made ready by the caller).
/// `serve`: the live page's address (`--serve`), checked by the caller.
pub fn run(
    exp: &Experiment,
    out: Option<&Path>,
    misbehave: &[Misbehaviour],
    serve: Option<SocketAddr>,
) -> Result<RunSummary, RunError> {
    for w in &exp.warnings {
        eprintln!("{w}");
    }
    if exp.robots > MAX_ROBOTS {
        return Err(InputError::new(
            Some(&exp.config_path),
            format!(
                "{} robots is more than `swarm run` sizes its services for: `runtime.max_robots` is at most {MAX_ROBOTS}",
                exp.robots
            ),
        )
        .into());
    }
    let binaries = Binaries {
        agents: programs::resolve(exp, agent_binary)?,
        physics: sibling_binary("swarm-physics", "physics binary")?,
    };
    // The live page's connections are physics' too: room for a browser's
    // tabs and more (a local process can open connections before it shows
    // the token; past the limit it would take descriptors from joins).
    let need = fds_needed(exp.runtime.max_robots) + if serve.is_some() { 1024 } else { 0 };
    let (soft, hard) = sys::raise_nofile(need);
    if soft < need {
        return Err(InputError::new(
            None,
            format!(
                "the file-descriptor limit is too low: {} robots need about {need}, the hard limit is {hard}; raise it (as root: `ulimit -Hn {need}; ulimit -n {need}`, or in /etc/security/limits.conf)",
                exp.runtime.max_robots
            ),
        )
        .into());
    }
    // Every run of this user lives in its private runtime root; what dead
    // runs left there goes first.
    let runs = transport::runs_root();
    transport::private_dir(&runs).map_err(|e| InputError::new(None, e.to_string()))?;
    for (prefix, n) in Namespace::sweep(&runs) {
        if n > 0 {
            eprintln!("removed {n} shared-memory objects of a dead run ({prefix})");
        }
    }
    // SIGINT and SIGTERM ask for an orderly stop: caught from here on.
    let signals = Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .map_err(|e| fail(format!("signal handler: {e}")))?;
    let (ns, lease) = Namespace::create(&runs, std::process::id()).map_err(fail)?;
    let secret = Secret::fresh().map_err(fail)?;
    let files = ns.files();
    let handle = signals.handle();
    let run = Run { exp, out, ns: &ns, files: &files, binaries: &binaries, misbehave, secret, serve };
    let result = run.supervise(signals);
    handle.close();
    ns.remove();
    lease.release();
    let mut summary = result?;
    summary.shm_objects_left = ns.leftovers().len();
    Ok(summary)
}

/// The programs a run starts.
struct Binaries {
    /// The robot programs, as `exp.agents` names them.
    agents: Vec<programs::Resolved>,
    physics: PathBuf,
}

/// One run being supervised.
struct Run<'a> {
    exp: &'a Experiment,
    out: Option<&'a Path>,
    ns: &'a Namespace,
    /// The run's private files (the robot spec, physics' report).
    files: &'a Path,
    binaries: &'a Binaries,
    misbehave: &'a [Misbehaviour],
    /// Handed to physics and (as each slot's token) to the robots.
    secret: Secret,
    serve: Option<SocketAddr>,
}

impl Run<'_> {
    fn supervise(&self, signals: Signals) -> Result<RunSummary, RunError> {
        let Run { exp, ns, files, .. } = *self;
        // Every robot is told the same spec: the parameters, the shapes and
        // the common start, if any (so a joining robot is told it too).
        let begin = start(exp);
        let headings = begin.headings;
        let spec = RobotSpec::new(&robot_params(exp, begin.shape_at), &exp.law, exp.gray_levels, &exp.grids);
        let spec_path = files.join("robot.json");
        transport::create_private(&spec_path)
            .map_err(|e| e.to_string())
            .and_then(|mut f| {
                f.write_all(serde_json::to_string(&spec).map_err(|e| e.to_string())?.as_bytes())
                    .map_err(|e| format!("{}: {e}", spec_path.display()))
            })
            .map_err(fail)?;
        // Every host takes the run before physics or any robot starts.
        let spec_text = std::fs::read_to_string(&spec_path).map_err(fail)?;
        let remote = hosts::offer(exp, &self.secret, &spec_text)?;
        let me = std::process::id().to_string();
        let root = format!("{}", ns.root.display());
        // Physics first: it creates every service, sized for the maximum.
        let mut physics = self.start_physics(&me, &root)?;
        let pgid = physics.id();
        // Whatever way this function ends, nothing of the run outlives it.
        let _group = GroupGuard(pgid);
        let (tx, rx) = mpsc::channel::<Event>();
        threads::watch(&tx, physics.stdout.take().expect("piped"), signals);
        let mut signal = wait_ready(&rx, exp)?;
        // Physics' node made iceoryx2's global segment world-writable.
        ns.tighten();

        // The scenario's process actions arrive on the request topic; a thread
        // of its own sleeps on it and hands them over.
        let requests_done = Arc::new(AtomicBool::new(false));
        let (subscribed_tx, subscribed) = mpsc::channel::<()>();
        let raise = raises(exp);
        let (raised_tx, raised_rx) = mpsc::channel::<std::io::Result<()>>();
        let requests_thread = {
            let (tx, ns, done) = (tx.clone(), ns.clone(), requests_done.clone());
            std::thread::spawn(move || {
                if raise {
                    let _ = raised_tx.send(sys::raise_thread(SERVE_NICE));
                }
                if let Err(e) = threads::forward_requests(&ns, &tx, &done, &subscribed_tx) {
                    let _ = tx.send(Event::RequestsFailed(e));
                }
            })
        };
        // Requests are not kept for late subscribers: be subscribed before any
        // robot (and so any scenario tick) starts.
        let _ = subscribed.recv_timeout(Duration::from_secs(10));
        let control = Control::open(ns)?;
        let slot_program = exp.agents.assign(exp.runtime.max_robots.max(exp.robots));
        let launcher = Launcher {
            programs: &self.binaries.agents,
            slot_program: &slot_program,
            spec: &spec_path,
            prefix: &ns.prefix,
            root: &root,
            parent: &me,
            pgid,
            misbehave: self.misbehave,
            secret: self.secret,
            hosts: remote.as_ref(),
            files,
            ready_timeout_ms: (exp.runtime.ready_timeout * 1000.0) as u64,
        };
        let mut robots = Robots::new(pgid, self.binaries.agents.len());
        let spawn_ns = sys::monotonic_ns();
        for (slot, heading) in headings.iter().enumerate() {
            if let Err(e) = robots.start(&launcher, slot, *heading) {
                eprintln!("robot {slot} could not start: {e}");
                control.gone(slot, sys::monotonic_ns(), None);
            }
        }
        // Robots that join later come from a pool of started standby
        // processes, so a join is not a process start (a person at the page
        // may add some at any time).
        let joins = self.serve.is_some()
            || exp
                .scenario
                .as_ref()
                .is_some_and(|sc| sc.events.iter().any(|e| matches!(e.action, Action::Add | Action::Restart)));
        robots.set_pool(if joins { POOL } else { 0 }, &exp.agents.quotas);
        robots.refill(&launcher, POOL);
        if signal.is_some() {
            control.stop();
        }
        let (clean_tx, cleaner_thread) = {
            let (clean_tx, clean_rx) = mpsc::channel::<Vec<Dead>>();
            let (tx, ns) = (tx.clone(), ns.clone());
            let thread = std::thread::Builder::new()
                .name("cleaner".into())
                .spawn(move || {
                    if let Err(e) = threads::clean_dead(&ns, &clean_rx, &tx) {
                        let _ = tx.send(Event::RequestsFailed(e));
                    }
                })
                .map_err(|e| fail(format!("cleaner thread: {e}")))?;
            (clean_tx, thread)
        };
        let faults = remote.as_ref().map(|h| hosts::FaultWorkers::start(h, &tx));
        let mut serving = Serving::new(&control, &launcher, robots, signal.is_some(), clean_tx, faults);
        let supervisor_sched = raise_loop(raise, exp.runtime.mode, &raised_rx);
        serving.serve(&rx);
        signal = signal.or(serving.signal);
        // The helper threads end before the namespace goes: a scan must not
        // race the removal of the services.
        let Serving { mut robots, physics_status, cleanup, scans, clean_tx, by_id, node_scans, .. } = serving;
        drop(clean_tx);
        requests_done.store(true, Ordering::SeqCst);
        let _ = cleaner_thread.join();
        let _ = requests_thread.join();
        // Standby processes hear the hang-up.
        robots.pool.iter_mut().for_each(Vec::clear);
        let alive = teardown(pgid, robots.children.clone(), &rx);
        drop(control);
        let host_figures = remote.as_ref().map(|h| hosts::finish(h, exp, files)).unwrap_or_default();

        let status = physics_status.unwrap_or(-1);
        let report: PhysicsReport = match std::fs::read_to_string(files.join("physics.json")) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| fail(format!("physics report: {e}")))?,
            Err(_) => {
                return Err(fail(format!("the physics process {} without a report", sys::describe_status(status))));
            }
        };
        let ticks_per_s = report.summary.ticks as f64 / report.tick_loop_s.max(1e-9);
        Ok(RunSummary {
            summary: report.summary,
            figures: report.figures,
            processes_spawned: robots.spawned,
            robot_processes: robots.robot_processes,
            programs: self.program_counts(&robots.by_program),
            processes_alive_at_end: alive,
            shm_objects_left: 0,
            startup_s: report.first_tick_ns.saturating_sub(spawn_ns) as f64 / 1e9,
            ticks_per_s,
            supervisor_sched,
            stopped_by_signal: signal,
            membership: Membership {
                join_us: report.join_us,
                join_ready_us: report.join_ready_us,
                kill_cleanup_us: cleanup.stats(),
                cleanup_scan_us: scans.stats(),
                nodes_cleaned_by_id: by_id,
                node_scans,
            },
            event_windows: report.event_windows,
            hosts: host_figures,
        })
    }

    /// Each robot program's robots at the start and processes.
    fn program_counts(&self, processes: &[usize]) -> Vec<ProgramCount> {
        let a = &self.exp.agents;
        (0..a.programs.len())
            .map(|i| ProgramCount {
                program: self.binaries.agents[i].shown.clone(),
                robots_at_start: a.quotas[i],
                robot_processes: processes[i],
            })
            .collect()
    }

    /// Starts the physics process in a process group of its own (so a
    /// terminal's Ctrl-C reaches only the supervisor, which then stops the
    /// run in order) and hands it the resolved experiment on stdin.
    fn start_physics(&self, me: &str, root: &str) -> Result<std::process::Child, RunError> {
        let mut cmd = Command::new(&self.binaries.physics);
        cmd.args(["--prefix", &self.ns.prefix, "--root", root, "--parent", me])
            .arg("--report")
            .arg(self.files.join("physics.json"));
        if let Some(o) = self.out {
            cmd.arg("--out").arg(o);
        }
        if let Some(addr) = self.serve {
            cmd.arg("--serve").arg(addr.to_string());
        }
        let wire = self.exp.to_wire().map_err(|e| RunError::Input(InputError::new(Some(&self.exp.config_path), e)))?;
        let wire = format!("{}\n{wire}", self.secret.to_hex());
        let mut physics = cmd.process_group(0).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().map_err(fail)?;
        let mut stdin = physics.stdin.take().expect("piped");
        // Physics reads to the end: the pipe closes when `stdin` drops.
        if let Err(e) = stdin.write_all(wire.as_bytes()) {
            let _ = physics.kill();
            let _ = physics.wait();
            return Err(fail(format!("handing the experiment to physics: {e}")));
        }
        Ok(physics)
    }
}

/// Waits for physics to say its services exist. Returns the signal that came
/// meanwhile, if any (the run is then stopped as soon as it has started).
fn wait_ready(rx: &mpsc::Receiver<Event>, exp: &Experiment) -> Result<Option<i32>, RunError> {
    let ready_by = Instant::now() + Duration::from_secs_f64(exp.runtime.ready_timeout);
    let mut signal = None;
    loop {
        match rx.recv_timeout(ready_by.saturating_duration_since(Instant::now())) {
            Ok(Event::PhysicsReady(true)) => return Ok(signal),
            Ok(Event::Exited(_, status, _)) => {
                return Err(fail(format!(
                    "the physics process {} before the run started",
                    sys::describe_status(status)
                )));
            }
            Ok(Event::PhysicsReady(false)) => return Err(fail("the physics process did not report ready")),
            Ok(Event::Signal(sig)) => signal = Some(sig),
            Ok(_) => {}
            Err(_) => {
                return Err(fail(format!(
                    "the physics process did not start within {} s (runtime.ready_timeout_s)",
                    exp.runtime.ready_timeout
                )));
            }
        }
    }
}

/// The supervisor's side of the control topic: what it tells physics.
struct Control {
    publisher: Publisher<Svc, ControlMsg, ()>,
    notifier: Notifier<Svc>,
    // Owns the ports above.
    _node: Node<Svc>,
}

impl Control {
    fn open(ns: &Namespace) -> Result<Control, RunError> {
        let node = NodeBuilder::new()
            .config(&ns.config().map_err(fail)?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| fail(format!("supervisor node: {e:?}")))?;
        let publisher = node
            .service_builder(&transport::service(transport::CONTROL_TOPIC).map_err(fail)?)
            .publish_subscribe::<ControlMsg>()
            .open()
            .map_err(|e| fail(format!("control topic: {e:?}")))?
            .publisher_builder()
            .create()
            .map_err(|e| fail(format!("control publisher: {e:?}")))?;
        let notifier = node
            .service_builder(&transport::service(transport::CONTROL_WAKE).map_err(fail)?)
            .event()
            .open()
            .map_err(|e| fail(format!("control event: {e:?}")))?
            .notifier_builder()
            .create()
            .map_err(|e| fail(format!("control notifier: {e:?}")))?;
        Ok(Control { publisher, notifier, _node: node })
    }

    fn tell(&self, msg: ControlMsg) {
        if let Ok(s) = self.publisher.loan_uninit() {
            let _ = s.write_payload(msg).send();
            let _ = self.notifier.notify();
        }
    }

    /// `slot`'s process ended (seen at `seen_ns`; the scenario's SIGKILL
    /// went out at `killed_ns`).
    fn gone(&self, slot: usize, seen_ns: u64, killed_ns: Option<u64>) {
        self.tell(ControlMsg::new(ControlKind::Gone, slot, seen_ns, killed_ns));
    }

    fn stop(&self) {
        self.tell(ControlMsg::new(ControlKind::Stop, 0, 0, None));
    }
}

/// The supervisor's main loop, from the robots' start until physics ends.
struct Serving<'a> {
    control: &'a Control,
    launcher: &'a Launcher<'a>,
    robots: Robots,
    physics_status: Option<i32>,
    signal: Option<i32>,
    stop_sent: bool,
    /// By pid (a slot's next process may die before the last is cleaned):
    /// when the scenario's SIGKILL went out.
    killed_at: HashMap<u32, u64>,
    /// Restarted slots: the heading of the process that replaces the dead one.
    respawn: HashMap<usize, f64>,
    cleanup: Durations,
    scans: Durations,
    by_id: usize,
    node_scans: usize,
    ended: Vec<Ended>,
    clean_tx: mpsc::Sender<Vec<Dead>>,
    /// `--hosts`: carries out the scenario's `host` events.
    faults: Option<hosts::FaultWorkers>,
}

impl<'a> Serving<'a> {
    fn new(
        control: &'a Control,
        launcher: &'a Launcher<'a>,
        robots: Robots,
        stop_sent: bool,
        clean_tx: mpsc::Sender<Vec<Dead>>,
        faults: Option<hosts::FaultWorkers>,
    ) -> Serving<'a> {
        Serving {
            control,
            launcher,
            robots,
            physics_status: None,
            signal: None,
            stop_sent,
            killed_at: HashMap::new(),
            respawn: HashMap::new(),
            cleanup: Durations::default(),
            scans: Durations::default(),
            by_id: 0,
            node_scans: 0,
            ended: Vec::new(),
            clean_tx,
            faults,
        }
    }

    fn serve(&mut self, rx: &mpsc::Receiver<Event>) {
        loop {
            // The standby pool is topped up once nothing has come for
            // REFILL_AFTER: starting a process takes milliseconds, and the
            // other robots of a join (their requests come one by one) wait
            // for none of them.
            let first = if self.robots.short() {
                match rx.recv_timeout(REFILL_AFTER) {
                    Ok(e) => e,
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        // One at a time: a request that comes meanwhile
                        // waits for one process start at most.
                        self.robots.refill(self.launcher, 1);
                        continue;
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                }
            } else {
                match rx.recv() {
                    Ok(e) => e,
                    Err(_) => break,
                }
            };
            // Take everything already there: the robots of one kill end
            // together, and one dead-node clean-up serves them all.
            self.on(first);
            while let Ok(e) = rx.try_recv() {
                self.on(e);
            }
            if self.physics_status.is_some() {
                break;
            }
            self.report_ended();
        }
    }

    fn on(&mut self, event: Event) {
        match event {
            Event::Exited(pid, status, seen_ns) => match self.robots.exited(pid) {
                // Physics has ended: the run is over (but the rest of the
                // batch is still read: robots that exited with it).
                Some((Proc::Physics, _)) => self.physics_status = Some(status),
                Some((Proc::Robot(slot), _)) => {
                    let leftover = match self.robots.node_of.remove(&pid) {
                        Some(raw) => Leftover::Node { pid, raw },
                        None => Leftover::Unknown,
                    };
                    self.ended.push(Ended { slot, seen_ns, killed_ns: self.killed_at.remove(&pid), leftover })
                }
                // A standby that had prepared a slot and died (not one that
                // heard the hang-up and closed its ports) leaves that slot's
                // sense subscriber behind: cleaned, so the slot can be had.
                Some((Proc::Standby, true)) if status != 0 && self.physics_status.is_none() => {
                    let dead = Dead { leftover: Leftover::Unknown, killed_ns: None, respawn: None };
                    let _ = self.clean_tx.send(vec![dead]);
                }
                Some((Proc::Standby, _)) | None => {}
            },
            Event::Request(r) => self.on_request(r),
            Event::Signal(sig) => {
                self.signal.get_or_insert(sig);
                if !self.stop_sent {
                    self.control.stop();
                    self.stop_sent = true;
                }
            }
            Event::Cleaned(c) => {
                self.scans.record(c.took_ns);
                self.by_id += c.by_id;
                self.node_scans += c.scanned as usize;
                for (d, done) in c.dead.into_iter().zip(c.done_ns) {
                    if let Some(killed) = d.killed_ns {
                        self.cleanup.record(done.saturating_sub(killed));
                    }
                    // The old process's node is gone: its sense topic has
                    // room for the new one.
                    if let Some((slot, heading)) = d.respawn
                        && self.physics_status.is_none()
                        && !self.robots.restart(self.launcher, slot, heading)
                    {
                        self.control.gone(slot, sys::monotonic_ns(), None);
                    }
                }
            }
            Event::RequestsFailed(e) => eprintln!("the scenario's request topic failed: {e}"),
            Event::PhysicsReady(_) => {}
            Event::HostFaulted { host, error } => {
                if let Some(e) = error {
                    eprintln!("a scenario's fault of host {} was not carried out: {e}", host + 1);
                }
                self.control.tell(ControlMsg::new(ControlKind::HostFault, host, sys::monotonic_ns(), None));
            }
            Event::HostDown { host } => {
                if let Some(h) = self.launcher.hosts {
                    h.down(host);
                    if self.physics_status.is_none() {
                        eprintln!(
                            "host {} ({}) no longer holds the run: robots placed there run here until it is back",
                            host + 1,
                            h.endpoints[host]
                        );
                    }
                }
            }
            Event::HostBack { host } => {
                if let Some(h) = self.launcher.hosts {
                    h.back(host);
                    eprintln!(
                        "host {} ({}) took the run again: robots placed there run there",
                        host + 1,
                        h.endpoints[host]
                    );
                }
            }
        }
    }

    /// A scenario's process action, asked by physics.
    fn on_request(&mut self, r: ProcRequest) {
        let slot = r.slot as usize;
        let Ok(kind) = RequestKind::try_from(r.kind) else {
            eprintln!("physics sent a request of unknown kind {}: ignored", r.kind);
            return;
        };
        match kind {
            RequestKind::Node => self.robots.admitted(slot, r.pid, r.node),
            // Physics has ended: nobody to start.
            RequestKind::Spawn | RequestKind::Restart if self.physics_status.is_some() => {}
            RequestKind::Spawn => {
                if let Err(e) = self.robots.start(self.launcher, slot, r.heading) {
                    eprintln!("robot {slot} could not start: {e}");
                    self.control.gone(slot, sys::monotonic_ns(), None);
                }
            }
            RequestKind::Kill | RequestKind::Restart => {
                if kind == RequestKind::Restart {
                    self.respawn.insert(slot, r.heading);
                }
                match self.robots.pid_of.get(&slot) {
                    Some(&pid) => {
                        self.killed_at.insert(pid, sys::monotonic_ns());
                        sys::signal(pid, SIGKILL);
                    }
                    // Already dead (its exit is on its way or came):
                    // recorded by physics; a restart waits in line behind
                    // that process's clean-up.
                    None => {
                        if let Some(h) = self.respawn.remove(&slot) {
                            let dead = Dead { leftover: Leftover::Nothing, killed_ns: None, respawn: Some((slot, h)) };
                            let _ = self.clean_tx.send(vec![dead]);
                        }
                    }
                }
            }
            RequestKind::Host => self.host_fault(r),
            RequestKind::Freeze | RequestKind::Thaw => {
                if let Some(&pid) = self.robots.pid_of.get(&slot) {
                    let freeze = kind == RequestKind::Freeze;
                    sys::signal(pid, if freeze { SIGSTOP } else { SIGCONT });
                    if freeze {
                        self.control.tell(ControlMsg::new(ControlKind::Frozen, slot, sys::monotonic_ns(), None));
                    }
                }
            }
        }
    }

    /// A scenario's `host` event (`r.slot` names the host), carried out by
    /// that host's fault thread. A kill first marks the host's relays as
    /// killed now (their ends are its robots' detection), and sends the
    /// robots placed there from now on to this machine.
    fn host_fault(&mut self, r: ProcRequest) {
        let k = r.slot as usize;
        let (Ok(kind), Some(h), Some(faults)) = (HostFaultKind::try_from(r.fault), self.launcher.hosts, &self.faults)
        else {
            let error = Some(format!("physics asked for a fault this run cannot carry out ({})", r.fault));
            self.on(Event::HostFaulted { host: k, error });
            return;
        };
        if kind == HostFaultKind::Kill {
            h.killed(k);
            let now = sys::monotonic_ns();
            for (&slot, &pid) in &self.robots.pid_of {
                if h.placed_on(slot, k) {
                    self.killed_at.insert(pid, now);
                }
            }
        }
        if !faults.send(k, hosts::fault_words(kind, r.ms)) {
            self.on(Event::HostFaulted { host: k, error: Some("its fault thread has ended".into()) });
        }
    }

    /// Tells physics at once of robots that ended; frees their iceoryx2
    /// resources on the cleaner thread, which then starts restarted robots'
    /// new processes.
    fn report_ended(&mut self) {
        if self.ended.is_empty() {
            return;
        }
        let mut dead = Vec::new();
        for Ended { slot, seen_ns, killed_ns, leftover } in std::mem::take(&mut self.ended) {
            self.control.gone(slot, seen_ns, killed_ns);
            dead.push(Dead { leftover, killed_ns, respawn: self.respawn.remove(&slot).map(|h| (slot, h)) });
        }
        let _ = self.clean_tx.send(dead);
    }
}

/// Physics has ended and told the robots to stop: frozen robots must run to
/// hear it, standby ones hear the hang-up. Gives them a moment, then makes
/// sure. Returns how many of the run's processes are still alive.
fn teardown(pgid: u32, mut children: HashMap<u32, Proc>, rx: &mpsc::Receiver<Event>) -> usize {
    sys::signal_group(pgid, SIGCONT);
    let reap = |children: &mut HashMap<u32, Proc>, within: Duration| {
        let until = Instant::now() + within;
        while !children.is_empty() && Instant::now() < until {
            if let Ok(Event::Exited(pid, ..)) = rx.recv_timeout(Duration::from_millis(20)) {
                children.remove(&pid);
            }
        }
    };
    reap(&mut children, Duration::from_secs(3));
    if !children.is_empty() {
        sys::signal_group(pgid, SIGKILL);
        reap(&mut children, Duration::from_secs(5));
    }
    children.keys().filter(|pid| sys::process_exists(**pid)).count()
}

/// A robot's process that exited.
struct Ended {
    slot: usize,
    /// When the supervisor saw it, CLOCK_MONOTONIC ns.
    seen_ns: u64,
    /// When the scenario's SIGKILL went out, if it was one.
    killed_ns: Option<u64>,
    leftover: Leftover,
}

/// Kills a run's process group when dropped (a no-op once it is empty).
struct GroupGuard(u32);

impl Drop for GroupGuard {
    fn drop(&mut self) {
        sys::signal_group(self.0, signal_hook::consts::SIGKILL);
    }
}
