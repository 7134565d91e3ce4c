//! `swarm run`: the supervisor side of the multi-process runtime. It gives the
//! run a fresh iceoryx2 namespace, starts the physics process and one agent
//! process per robot, reaps whoever dies (telling physics), and tears
//! everything down: no process left, no shared-memory object left.

pub mod physics;

use crate::config::{self, Experiment, MAX_ROBOTS, Mode, Overrides};
use crate::error::InputError;
use crate::experiment::{Start, Summary, start};
use iceoryx2::prelude::*;
use physics::PhysicsReport;
use serde::Serialize;
use signal_hook::iterator::Signals;
use std::collections::HashMap;
use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_core::latency::{Durations, HopStats};
use swarm_formation::spec::RobotSpec;
use swarm_transport::{self as transport, ControlKind, ControlMsg, Namespace, ProcRequest, RequestKind, sys};

type Svc = ipc::Service;

/// What `swarm run --json` prints: the `swarm sim` summary plus the runtime's
/// own figures.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    #[serde(flatten)]
    pub summary: Summary,
    /// What physics measured of its tick loop.
    #[serde(flatten)]
    pub figures: physics::LoopFigures,
    /// Every process started: physics, robots and standby processes.
    pub processes_spawned: usize,
    /// Processes that served a robot (started for it or a standby given it).
    pub robot_processes: usize,
    pub processes_alive_at_end: usize,
    pub shm_objects_left: usize,
    /// From spawning the first robot to physics starting the first tick, s.
    pub startup_s: f64,
    /// Ticks per second of wall time in the tick loop.
    pub ticks_per_s: f64,
    pub stopped_by_signal: Option<i32>,
    /// A scenario's membership changes, timed.
    pub membership: Membership,
    /// With a scenario: loop latency inside event windows (see
    /// `events[].loop_us`) and outside them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub event_windows: Option<physics::EventWindows>,
}

/// How long a scenario's membership changes take, µs.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Membership {
    /// `add`: physics asking for the new process -> its first command.
    pub join_us: HopStats,
    /// `kill`: SIGKILL -> the supervisor has removed the robot's iceoryx2
    /// resources.
    pub kill_cleanup_us: HopStats,
    /// Of that: one scan for dead nodes and their removal.
    pub cleanup_scan_us: HopStats,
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

/// Descriptors the physics process needs for `max` robots, with room.
fn fds_needed(max: usize) -> u64 {
    256 + 24 * max as u64
}

/// Runs an experiment with one process per robot.
pub fn run(config_path: &Path, over: &Overrides, misbehave: &[Misbehaviour]) -> Result<RunSummary, RunError> {
    let exp = config::load(config_path, over)?;
    for w in &exp.warnings {
        eprintln!("{w}");
    }
    if exp.robots > MAX_ROBOTS {
        return Err(InputError::new(
            Some(config_path),
            format!(
                "{} robots is more than `swarm run` sizes its services for: `runtime.max_robots` is at most {MAX_ROBOTS}",
                exp.robots
            ),
        )
        .into());
    }
    let agent = agent_binary()?;
    let need = fds_needed(exp.runtime.max_robots);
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
    for ns in Namespace::stale() {
        let n = ns.remove();
        if n > 0 {
            eprintln!("removed {n} shared-memory objects of a dead run ({})", ns.prefix);
        }
    }
    // SIGINT and SIGTERM ask for an orderly stop: caught from here on.
    let signals = Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .map_err(|e| fail(format!("signal handler: {e}")))?;
    let nonce = (sys::monotonic_ns() as u32) ^ std::process::id().rotate_left(13);
    let ns = Namespace::fresh(std::process::id(), nonce);
    let files = PathBuf::from(format!("{}.files", ns.root.display()));
    std::fs::create_dir_all(&files).map_err(|e| fail(format!("{}: {e}", files.display())))?;
    let handle = signals.handle();
    let result = supervise(&exp, config_path, over, &ns, &files, &agent, misbehave, signals);
    handle.close();
    ns.remove();
    let _ = std::fs::remove_dir_all(&files);
    let mut summary = result?;
    summary.shm_objects_left = ns.leftovers().len();
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    exp: &Experiment,
    config_path: &Path,
    over: &Overrides,
    ns: &Namespace,
    files: &Path,
    agent: &Path,
    misbehave: &[Misbehaviour],
    mut signals: Signals,
) -> Result<RunSummary, RunError> {
    let Start { headings, .. } = start(exp);
    let spec = RobotSpec::new(&exp.params, exp.gray_levels, &exp.grids);
    let spec_path = files.join("robot.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).map_err(fail)?).map_err(fail)?;
    let report_path = files.join("physics.json");
    let me = std::process::id().to_string();
    let root = format!("{}", ns.root.display());

    // Physics first: it creates every service, sized for the maximum.
    let exe = std::env::current_exe().map_err(fail)?;
    let mut cmd = Command::new(&exe);
    cmd.arg("physics")
        .arg(config_path)
        .args(["--prefix", &ns.prefix, "--root", &root, "--parent", &me])
        .arg("--report")
        .arg(&report_path)
        .args([
            "--mode",
            match exp.runtime.mode {
                Mode::Lockstep => "lockstep",
                Mode::Realtime => "realtime",
            },
        ]);
    if let Some(s) = over.seed {
        cmd.args(["--seed", &s.to_string()]);
    }
    if let Some(r) = over.robots {
        cmd.args(["--robots", &r.to_string()]);
    }
    if let Some(d) = over.duration {
        cmd.args(["--duration", &d.to_string()]);
    }
    if let Some(s) = &over.shape {
        cmd.arg("--shape").arg(s);
    }
    if let Some(o) = &over.out {
        cmd.arg("--out").arg(o);
    }
    if let Some(sc) = &over.scenario {
        cmd.arg("--scenario").arg(sc);
    }
    // A process group of its own, so a terminal's Ctrl-C reaches only the
    // supervisor, which then stops the run in order.
    let mut physics = cmd.process_group(0).stdin(Stdio::null()).stdout(Stdio::piped()).spawn().map_err(fail)?;
    let physics_pid = physics.id();
    let pgid = physics_pid;
    // Whatever way this function ends, nothing of the run outlives it.
    let _group = GroupGuard(pgid);
    let (tx, rx) = mpsc::channel::<Event>();
    let stdout = physics.stdout.take().expect("piped");
    {
        let tx = tx.clone();
        std::thread::spawn(move || {
            let mut line = String::new();
            let ok = std::io::BufReader::new(stdout).read_line(&mut line).is_ok() && line.trim() == "ready";
            let _ = tx.send(Event::PhysicsReady(ok));
        });
    }
    {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for sig in signals.forever() {
                if tx.send(Event::Signal(sig)).is_err() {
                    break;
                }
            }
        });
    }
    // The reaper: every child that exits comes through here.
    {
        let tx = tx.clone();
        std::thread::spawn(move || {
            while let Some((pid, status)) = sys::wait_any(true) {
                if tx.send(Event::Exited(pid, status, sys::monotonic_ns())).is_err() {
                    break;
                }
            }
        });
    }
    let mut physics_status = None;
    let mut signal = None;
    let ready_by = Instant::now() + Duration::from_secs_f64(exp.runtime.ready_timeout);
    loop {
        match rx.recv_timeout(ready_by.saturating_duration_since(Instant::now())) {
            Ok(Event::PhysicsReady(true)) => break,
            Ok(Event::Exited(_, status, _)) => {
                physics_status = Some(status);
                break;
            }
            Ok(Event::PhysicsReady(false)) => return Err(fail("the physics process did not report ready")),
            // Stopped as soon as the run has started.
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
    if let Some(status) = physics_status {
        return Err(fail(format!("the physics process {} before the run started", sys::describe_status(status))));
    }

    // The scenario's process actions arrive on the request topic; a thread
    // of its own sleeps on it and hands them over.
    let requests_done = Arc::new(AtomicBool::new(false));
    let (subscribed_tx, subscribed) = mpsc::channel::<()>();
    let requests_thread = {
        let tx = tx.clone();
        let ns = ns.clone();
        let done = requests_done.clone();
        std::thread::spawn(move || {
            if let Err(e) = forward_requests(&ns, &tx, &done, &subscribed_tx) {
                let _ = tx.send(Event::RequestsFailed(e));
            }
        })
    };
    // Requests are not kept for late subscribers: be subscribed before any
    // robot (and so any scenario tick) starts.
    let _ = subscribed.recv_timeout(Duration::from_secs(10));
    let node = NodeBuilder::new()
        .config(&ns.config().map_err(fail)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| fail(format!("supervisor node: {e:?}")))?;
    let control = node
        .service_builder(&transport::service(transport::CONTROL_TOPIC).map_err(fail)?)
        .publish_subscribe::<ControlMsg>()
        .open()
        .map_err(|e| fail(format!("control topic: {e:?}")))?
        .publisher_builder()
        .create()
        .map_err(|e| fail(format!("control publisher: {e:?}")))?;
    let control_wake = node
        .service_builder(&transport::service(transport::CONTROL_WAKE).map_err(fail)?)
        .event()
        .open()
        .map_err(|e| fail(format!("control event: {e:?}")))?
        .notifier_builder()
        .create()
        .map_err(|e| fail(format!("control notifier: {e:?}")))?;
    let tell = |msg: ControlMsg| {
        if let Ok(s) = control.loan_uninit() {
            let _ = s.write_payload(msg).send();
            let _ = control_wake.notify();
        }
    };
    let gone = |slot: usize, seen_ns: u64, killed_ns: Option<u64>| {
        ControlMsg::new(ControlKind::Gone, slot, seen_ns, killed_ns)
    };

    let launcher = Launcher { agent, spec: &spec_path, prefix: &ns.prefix, root: &root, parent: &me, pgid, misbehave };
    let mut robots = Robots::new(physics_pid);
    let spawn_ns = sys::monotonic_ns();
    for (slot, heading) in headings.iter().enumerate() {
        if let Err(e) = robots.start(&launcher, slot, *heading) {
            eprintln!("robot {slot} could not start: {e}");
            tell(gone(slot, sys::monotonic_ns(), None));
        }
    }
    // Robots that join later come from a pool of started standby processes,
    // so a join is not a process start.
    let joins = exp.scenario.as_ref().is_some_and(|sc| {
        sc.events.iter().any(|e| matches!(e.action, crate::scenario::Action::Add | crate::scenario::Action::Restart))
    });
    robots.pool_target = if joins { POOL } else { 0 };
    robots.refill(&launcher);

    let mut stop_sent = false;
    if signal.is_some() {
        tell(ControlMsg::new(ControlKind::Stop, 0, 0, None));
        stop_sent = true;
    }
    // Per slot: when the scenario's SIGKILL went out, and the heading of the
    // process that replaces it (restart).
    // By pid: a slot's next process may be killed before the last is cleaned.
    let mut killed_at: HashMap<u32, u64> = HashMap::new();
    let mut respawn: HashMap<usize, f64> = HashMap::new();
    let (mut cleanup, mut scans) = (Durations::default(), Durations::default());
    let (clean_tx, cleaner_thread) = {
        let (clean_tx, clean_rx) = mpsc::channel::<Vec<Option<u64>>>();
        let (tx, ns) = (tx.clone(), ns.clone());
        let thread = std::thread::spawn(move || {
            if let Err(e) = clean_dead(&ns, &clean_rx, &tx) {
                let _ = tx.send(Event::RequestsFailed(e));
            }
        });
        (clean_tx, thread)
    };
    let mut ended: Vec<Ended> = Vec::new();
    while let Ok(first) = rx.recv() {
        // Take everything already there: the robots of one kill end together,
        // and one dead-node clean-up serves them all.
        let mut batch = vec![first];
        while let Ok(e) = rx.try_recv() {
            batch.push(e);
        }
        for event in batch {
            match event {
                Event::Exited(pid, status, seen) => match robots.exited(pid) {
                    // Physics has ended: the run is over (but the rest of
                    // the batch is still read: robots that exited with it).
                    Some(Proc::Physics) => physics_status = Some(status),
                    Some(Proc::Robot(slot)) => {
                        ended.push(Ended { slot, seen_ns: seen, killed_ns: killed_at.remove(&pid) })
                    }
                    Some(Proc::Standby) | None => {}
                },
                Event::Request(r) => {
                    let slot = r.slot as usize;
                    let Ok(kind) = RequestKind::try_from(r.kind) else {
                        eprintln!("physics sent a request of unknown kind {}: ignored", r.kind);
                        continue;
                    };
                    match kind {
                        // Physics has ended: nobody to start.
                        RequestKind::Spawn | RequestKind::Restart if physics_status.is_some() => {}
                        RequestKind::Spawn => {
                            if let Err(e) = robots.start(&launcher, slot, r.heading) {
                                eprintln!("robot {slot} could not start: {e}");
                                tell(gone(slot, sys::monotonic_ns(), None));
                            }
                        }
                        RequestKind::Kill | RequestKind::Restart => {
                            if kind == RequestKind::Restart {
                                respawn.insert(slot, r.heading);
                            }
                            match robots.pid_of.get(&slot) {
                                Some(&pid) => {
                                    killed_at.insert(pid, sys::monotonic_ns());
                                    sys::signal(pid, signal_hook::consts::SIGKILL);
                                }
                                // Already dead (its exit is on its way or
                                // came): recorded by physics, nothing to do.
                                None => {
                                    if let Some(h) = respawn.remove(&slot)
                                        && !robots.restart(&launcher, slot, h)
                                    {
                                        tell(gone(slot, sys::monotonic_ns(), None));
                                    }
                                }
                            }
                        }
                        RequestKind::Freeze | RequestKind::Thaw => {
                            if let Some(&pid) = robots.pid_of.get(&slot) {
                                let freeze = kind == RequestKind::Freeze;
                                let sig =
                                    if freeze { signal_hook::consts::SIGSTOP } else { signal_hook::consts::SIGCONT };
                                sys::signal(pid, sig);
                                if freeze {
                                    let seen_ns = sys::monotonic_ns();
                                    tell(ControlMsg::new(ControlKind::Frozen, slot, seen_ns, None));
                                }
                            }
                        }
                    }
                }
                Event::Signal(sig) => {
                    signal.get_or_insert(sig);
                    if !stop_sent {
                        tell(ControlMsg::new(ControlKind::Stop, 0, 0, None));
                        stop_sent = true;
                    }
                }
                Event::Cleaned(kills, at, scan) => {
                    scans.record(scan);
                    for killed in kills.into_iter().flatten() {
                        cleanup.record(at.saturating_sub(killed));
                    }
                }
                Event::RequestsFailed(e) => eprintln!("the scenario's request topic failed: {e}"),
                Event::PhysicsReady(_) => {}
            }
        }
        if physics_status.is_some() {
            break;
        }
        robots.refill(&launcher);
        if ended.is_empty() {
            continue;
        }
        // Tell physics at once; free the dead robots' iceoryx2 resources on
        // the cleaner thread (it takes a scan of every node).
        let mut kills = Vec::new();
        for Ended { slot, seen_ns, killed_ns } in ended.drain(..) {
            tell(gone(slot, seen_ns, killed_ns));
            // A restarted robot's new process need not wait for the clean-up:
            // its topics have room for it beside the dead one.
            // (If it cannot start, physics hears it is gone, not waits.)
            if let Some(h) = respawn.remove(&slot)
                && !robots.restart(&launcher, slot, h)
            {
                tell(gone(slot, sys::monotonic_ns(), None));
            }
            kills.push(killed_ns);
        }
        let _ = clean_tx.send(kills);
    }
    // The helper threads end before the namespace goes: a scan must not
    // race the removal of the services.
    drop(clean_tx);
    requests_done.store(true, Ordering::SeqCst);
    let _ = cleaner_thread.join();
    let _ = requests_thread.join();
    // Frozen robots must run to hear the stop; standby ones hear the hang-up.
    sys::signal_group(pgid, signal_hook::consts::SIGCONT);
    robots.pool.clear();
    let children = &mut robots.children;

    // Physics has ended and told the robots to stop; give them a moment, then
    // make sure.
    let grace = Instant::now() + Duration::from_secs(3);
    while !children.is_empty() && Instant::now() < grace {
        if let Ok(Event::Exited(pid, ..)) = rx.recv_timeout(Duration::from_millis(20)) {
            children.remove(&pid);
        }
    }
    if !children.is_empty() {
        sys::signal_group(pgid, signal_hook::consts::SIGKILL);
        let until = Instant::now() + Duration::from_secs(5);
        while !children.is_empty() && Instant::now() < until {
            if let Ok(Event::Exited(pid, ..)) = rx.recv_timeout(Duration::from_millis(20)) {
                children.remove(&pid);
            }
        }
    }
    drop((control, control_wake, node));
    let alive = children.keys().filter(|pid| sys::process_exists(**pid)).count();

    let status = physics_status.unwrap_or(-1);
    let report: PhysicsReport = match std::fs::read_to_string(files.join("physics.json")) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| fail(format!("physics report: {e}")))?,
        Err(_) => return Err(fail(format!("the physics process {} without a report", sys::describe_status(status)))),
    };
    let ticks_per_s = report.summary.ticks as f64 / report.tick_loop_s.max(1e-9);
    Ok(RunSummary {
        summary: report.summary,
        figures: report.figures,
        processes_spawned: robots.spawned,
        robot_processes: robots.robot_processes,
        processes_alive_at_end: alive,
        shm_objects_left: 0,
        startup_s: report.first_tick_ns.saturating_sub(spawn_ns) as f64 / 1e9,
        ticks_per_s,
        stopped_by_signal: signal,
        membership: Membership {
            join_us: report.join_us,
            kill_cleanup_us: cleanup.stats(),
            cleanup_scan_us: scans.stats(),
        },
        event_windows: report.event_windows,
    })
}

/// A robot's process that exited.
struct Ended {
    slot: usize,
    /// When the supervisor saw it, CLOCK_MONOTONIC ns.
    seen_ns: u64,
    /// When the scenario's SIGKILL went out, if it was one.
    killed_ns: Option<u64>,
}

/// Kills a run's process group when dropped (a no-op once it is empty).
struct GroupGuard(u32);

impl Drop for GroupGuard {
    fn drop(&mut self) {
        sys::signal_group(self.0, signal_hook::consts::SIGKILL);
    }
}

enum Event {
    PhysicsReady(bool),
    /// A child ended: pid, waitpid status, CLOCK_MONOTONIC when it was seen.
    Exited(u32, i32, u64),
    Request(ProcRequest),
    /// The cleaner removed dead robots' iceoryx2 resources: their SIGKILL
    /// times (`None`: not killed), when it was done, and how long its scan took, ns.
    Cleaned(Vec<Option<u64>>, u64, u64),
    RequestsFailed(String),
    Signal(i32),
}

/// The cleaner: removes the iceoryx2 resources of dead robots' nodes, a
/// batch at a time, until the supervisor hangs up.
fn clean_dead(
    ns: &Namespace,
    batches: &mpsc::Receiver<Vec<Option<u64>>>,
    tx: &mpsc::Sender<Event>,
) -> Result<(), String> {
    let node = NodeBuilder::new()
        .config(&ns.config()?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("cleaner node: {e:?}"))?;
    while let Ok(mut kills) = batches.recv() {
        while let Ok(more) = batches.try_recv() {
            kills.extend(more);
        }
        let t0 = sys::monotonic_ns();
        node.try_cleanup_dead_nodes();
        let t1 = sys::monotonic_ns();
        if tx.send(Event::Cleaned(kills, t1, t1 - t0)).is_err() {
            break;
        }
    }
    Ok(())
}

/// Standby processes kept ready while a scenario may add or restart robots.
const POOL: usize = 8;

/// How an agent process is started.
struct Launcher<'a> {
    agent: &'a Path,
    spec: &'a Path,
    prefix: &'a str,
    root: &'a str,
    parent: &'a str,
    pgid: u32,
    misbehave: &'a [Misbehaviour],
}

impl Launcher<'_> {
    /// An agent for `slot` with `heading`, or (`None`) a standby one that
    /// reads its slot and heading on stdin.
    fn spawn(&self, robot: Option<(usize, f64)>) -> std::io::Result<std::process::Child> {
        let mut a = Command::new(self.agent);
        a.arg("--spec").arg(self.spec);
        match robot {
            Some((slot, heading)) => {
                a.args(["--slot", &slot.to_string(), "--heading", &format!("{:x}", heading.to_bits())]);
                if let Some(m) = self.misbehave.iter().find(|m| m.slot == slot) {
                    a.args(["--misbehave", &m.what]);
                }
            }
            None => {
                a.arg("--standby");
            }
        }
        a.args(["--prefix", self.prefix, "--root", self.root, "--parent", self.parent])
            .process_group(self.pgid as i32)
            .stdin(if robot.is_some() { Stdio::null() } else { Stdio::piped() })
            .stdout(Stdio::null())
            .spawn()
    }
}

/// What a child process of the run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Proc {
    Physics,
    Robot(usize),
    Standby,
}

/// The run's processes, each robot's current one, and the standby pool.
struct Robots {
    children: HashMap<u32, Proc>,
    pid_of: HashMap<usize, u32>,
    pool: Vec<(u32, std::process::ChildStdin)>,
    pool_target: usize,
    spawned: usize,
    robot_processes: usize,
}

impl Robots {
    fn new(physics: u32) -> Robots {
        Robots {
            children: HashMap::from([(physics, Proc::Physics)]),
            pid_of: HashMap::new(),
            pool: Vec::new(),
            pool_target: 0,
            spawned: 1,
            robot_processes: 0,
        }
    }

    /// Gives `slot` a process: a standby one if there is one (it only opens
    /// its own topics), else a new one.
    fn start(&mut self, launcher: &Launcher, slot: usize, heading: f64) -> std::io::Result<()> {
        use std::io::Write;
        let misbehaves = launcher.misbehave.iter().any(|m| m.slot == slot);
        let mut standby = None;
        while !misbehaves
            && standby.is_none()
            && let Some((pid, mut stdin)) = self.pool.pop()
        {
            // A standby that died meanwhile fails the write: take the next.
            let told = writeln!(stdin, "{slot} {:x}", heading.to_bits()).and_then(|_| stdin.flush());
            standby = told.is_ok().then_some(pid);
        }
        let pid = match standby {
            Some(pid) => pid,
            None => {
                let pid = launcher.spawn(Some((slot, heading)))?.id();
                self.spawned += 1;
                pid
            }
        };
        self.children.insert(pid, Proc::Robot(slot));
        self.pid_of.insert(slot, pid);
        self.robot_processes += 1;
        Ok(())
    }

    /// Starts a restarted robot's new process; false if it could not.
    fn restart(&mut self, launcher: &Launcher, slot: usize, heading: f64) -> bool {
        match self.start(launcher, slot, heading) {
            Ok(()) => true,
            Err(e) => {
                eprintln!("robot {slot} could not restart: {e}");
                false
            }
        }
    }

    /// Tops the standby pool up.
    fn refill(&mut self, launcher: &Launcher) {
        while self.pool.len() < self.pool_target {
            match launcher.spawn(None) {
                Ok(mut child) => {
                    self.spawned += 1;
                    self.children.insert(child.id(), Proc::Standby);
                    let stdin = child.stdin.take().expect("piped");
                    self.pool.push((child.id(), stdin));
                }
                Err(e) => {
                    eprintln!("a standby robot process could not start: {e}");
                    self.pool_target = self.pool.len();
                }
            }
        }
    }

    /// A child ended: what it was.
    fn exited(&mut self, pid: u32) -> Option<Proc> {
        let what = self.children.remove(&pid)?;
        match what {
            Proc::Robot(slot) if self.pid_of.get(&slot) == Some(&pid) => {
                self.pid_of.remove(&slot);
            }
            Proc::Standby => self.pool.retain(|(p, _)| *p != pid),
            _ => {}
        }
        Some(what)
    }
}

/// Hands the physics process's requests to the supervisor's loop until
/// `done`. Sleeps on the request event (bounded, then drains: iceoryx2 0.10
/// can lose a wake-up).
fn forward_requests(
    ns: &Namespace,
    tx: &mpsc::Sender<Event>,
    done: &AtomicBool,
    subscribed: &mpsc::Sender<()>,
) -> Result<(), String> {
    let node = NodeBuilder::new()
        .config(&ns.config()?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("request node: {e:?}"))?;
    let sub = node
        .service_builder(&transport::service(transport::REQUEST_TOPIC)?)
        .publish_subscribe::<ProcRequest>()
        .open()
        .map_err(|e| format!("request topic: {e:?}"))?
        .subscriber_builder()
        .create()
        .map_err(|e| format!("request subscriber: {e:?}"))?;
    let listener = node
        .service_builder(&transport::service(transport::REQUEST_WAKE)?)
        .event()
        .open()
        .map_err(|e| format!("request event: {e:?}"))?
        .listener_builder()
        .create()
        .map_err(|e| format!("request listener: {e:?}"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("request waitset: {e:?}"))?;
    let _guard = waitset.attach_notification(&listener).map_err(|e| format!("request attach: {e:?}"))?;
    let _ = subscribed.send(());
    while !done.load(Ordering::SeqCst) {
        let _ =
            waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::from_millis(50));
        listener.try_wait(|_| {}).map_err(|e| format!("request listener: {e:?}"))?;
        while let Some(s) = sub.receive().map_err(|e| format!("receive request: {e:?}"))? {
            if tx.send(Event::Request(*s.payload())).is_err() {
                return Ok(());
            }
        }
    }
    Ok(())
}
