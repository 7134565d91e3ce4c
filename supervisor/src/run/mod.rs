//! `swarm run`: the supervisor side of the multi-process runtime. It gives the
//! run a fresh iceoryx2 namespace, starts the physics process and one agent
//! process per robot, reaps whoever dies (telling physics), and tears
//! everything down: no process left, no shared-memory object left.

pub mod physics;

use crate::config::{self, Experiment, MAX_ROBOTS, Mode, Overrides};
use crate::error::InputError;
use crate::experiment::{Start, Summary, start};
use iceoryx2::prelude::*;
use physics::{Percentiles, PhysicsReport};
use serde::Serialize;
use std::collections::HashMap;
use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_agent::spec::RobotSpec;
use swarm_runtime::transport::{self, CONTROL_GONE, CONTROL_STOP, ControlMsg, Namespace, sys};

type Svc = ipc::Service;

/// What `swarm run --json` prints: the `swarm sim` summary plus the runtime's
/// own figures.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    #[serde(flatten)]
    pub summary: Summary,
    pub mode: Mode,
    pub deadline_misses: u64,
    pub late_commands: u64,
    pub robots_lost: u64,
    /// Realtime only: ticks physics started too far behind the wall clock
    /// (the schedule slipped), and the slip in all, s.
    pub overruns: u64,
    pub slip_s: f64,
    pub processes_spawned: usize,
    pub processes_alive_at_end: usize,
    pub shm_objects_left: usize,
    pub tick_latency_us: Percentiles,
    /// Every hop of the control loop (`sense_to_wake`, `compute`,
    /// `command_to_physics`, `loop`, `tick`, `jitter`), µs.
    pub latency_us: std::collections::BTreeMap<String, swarm_runtime::latency::HopStats>,
    pub worst_robot: Option<physics::WorstRobot>,
    /// From spawning the first robot to physics starting the first tick, s.
    pub startup_s: f64,
    /// Ticks per second of wall time in the tick loop.
    pub ticks_per_s: f64,
    pub stopped_by_signal: Option<i32>,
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

/// Where the agent binary is: next to the running `swarm`.
pub fn agent_binary() -> Result<PathBuf, InputError> {
    let exe = std::env::current_exe().map_err(|e| InputError::new(None, format!("cannot locate swarm itself: {e}")))?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let agent = dir.join("swarm-agent");
    if agent.is_file() {
        Ok(agent)
    } else {
        Err(InputError::new(
            None,
            format!(
                "agent binary not found: looked for {} (build it with `cargo build --release`, which puts it next to swarm)",
                agent.display()
            ),
        ))
    }
}

/// Descriptors the physics process needs for `max` robots, with room.
fn fds_needed(max: usize) -> u64 {
    256 + 24 * max as u64
}

/// Signals that ask for an orderly stop (SIGINT, SIGTERM): the first one seen.
fn watch_signals() -> Result<Arc<AtomicUsize>, RunError> {
    let flag = Arc::new(AtomicUsize::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let f = flag.clone();
        // The handler only stores the signal number, which is async-signal-safe.
        let action = move || {
            let _ = f.compare_exchange(0, sig as usize, Ordering::SeqCst, Ordering::SeqCst);
        };
        #[allow(unsafe_code)]
        // SAFETY: the closure only does an atomic compare-exchange.
        unsafe { signal_hook::low_level::register(sig, action) }.map_err(|e| fail(format!("signal handler: {e}")))?;
    }
    Ok(flag)
}

/// Runs an experiment with one process per robot.
pub fn run(config_path: &Path, over: &Overrides, misbehave: &[Misbehaviour]) -> Result<RunSummary, RunError> {
    let exp = config::load(config_path, over)?;
    for w in &exp.warnings {
        eprintln!("{w}");
    }
    if let Some(p) = &exp.scenario_path {
        return Err(InputError::new(
            Some(p),
            "`swarm run` does not play scenarios yet: run it with `swarm sim`, which emulates the process faults",
        )
        .into());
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
    let signals = watch_signals()?;
    let nonce = (sys::monotonic_ns() as u32) ^ std::process::id().rotate_left(13);
    let ns = Namespace::fresh(std::process::id(), nonce);
    let files = PathBuf::from(format!("{}.files", ns.root.display()));
    std::fs::create_dir_all(&files).map_err(|e| fail(format!("{}: {e}", files.display())))?;
    let result = supervise(&exp, config_path, over, &ns, &files, &agent, misbehave, &signals);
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
    signals: &AtomicUsize,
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
    // A process group of its own, so a terminal's Ctrl-C reaches only the
    // supervisor, which then stops the run in order.
    let mut physics = cmd.process_group(0).stdin(Stdio::null()).stdout(Stdio::piped()).spawn().map_err(fail)?;
    let physics_pid = physics.id();
    let pgid = physics_pid;
    // Whatever way this function ends, nothing of the run outlives it.
    let _group = GroupGuard(pgid);
    let mut spawned = 1usize;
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
    // The reaper: every child that exits comes through here.
    {
        let tx = tx.clone();
        std::thread::spawn(move || {
            while let Some((pid, status)) = sys::wait_any(true) {
                if tx.send(Event::Exited(pid, status)).is_err() {
                    break;
                }
            }
        });
    }
    let mut children: HashMap<u32, Option<usize>> = HashMap::from([(physics_pid, None)]);
    let mut physics_status = None;
    match rx.recv_timeout(Duration::from_secs_f64(exp.runtime.ready_timeout)) {
        Ok(Event::PhysicsReady(true)) => {}
        Ok(Event::Exited(_, status)) => physics_status = Some(status),
        Ok(Event::PhysicsReady(false)) => return Err(fail("the physics process did not report ready")),
        Err(_) => {
            return Err(fail(format!(
                "the physics process did not start within {} s (runtime.ready_timeout_s)",
                exp.runtime.ready_timeout
            )));
        }
    }
    if let Some(status) = physics_status {
        return Err(fail(format!("the physics process {} before the run started", sys::describe_status(status))));
    }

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
    let tell = |kind: u32, slot: usize| {
        if let Ok(s) = control.loan_uninit() {
            let _ = s.write_payload(ControlMsg { kind, slot: slot as u32 }).send();
            let _ = control_wake.notify();
        }
    };

    let spawn_ns = sys::monotonic_ns();
    for (slot, heading) in headings.iter().enumerate() {
        let mut a = Command::new(agent);
        a.arg("--spec")
            .arg(&spec_path)
            .args(["--slot", &slot.to_string(), "--heading", &format!("{:x}", heading.to_bits())])
            .args(["--prefix", &ns.prefix, "--root", &root, "--parent", &me]);
        if let Some(m) = misbehave.iter().find(|m| m.slot == slot) {
            a.args(["--misbehave", &m.what]);
        }
        match a.process_group(pgid as i32).stdin(Stdio::null()).stdout(Stdio::null()).spawn() {
            Ok(child) => {
                children.insert(child.id(), Some(slot));
                spawned += 1;
            }
            Err(e) => {
                eprintln!("robot {slot} could not start: {e}");
                tell(CONTROL_GONE, slot);
            }
        }
    }

    let mut stop_sent = false;
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(Event::Exited(pid, status)) => match children.remove(&pid) {
                Some(None) => {
                    physics_status = Some(status);
                    break;
                }
                Some(Some(slot)) => tell(CONTROL_GONE, slot),
                None => {}
            },
            Ok(Event::PhysicsReady(_)) => {}
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if !stop_sent && signals.load(Ordering::SeqCst) != 0 {
            tell(CONTROL_STOP, 0);
            stop_sent = true;
        }
    }

    // Physics has ended and told the robots to stop; give them a moment, then
    // make sure.
    let grace = Instant::now() + Duration::from_secs(3);
    while children.values().any(|c| c.is_some()) && Instant::now() < grace {
        if let Ok(Event::Exited(pid, _)) = rx.recv_timeout(Duration::from_millis(20)) {
            children.remove(&pid);
        }
    }
    if !children.is_empty() {
        sys::signal_group(pgid, signal_hook::consts::SIGKILL);
        let until = Instant::now() + Duration::from_secs(5);
        while !children.is_empty() && Instant::now() < until {
            if let Ok(Event::Exited(pid, _)) = rx.recv_timeout(Duration::from_millis(20)) {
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
    let sig = signals.load(Ordering::SeqCst);
    let ticks_per_s = report.summary.ticks as f64 / report.tick_loop_s.max(1e-9);
    Ok(RunSummary {
        summary: report.summary,
        mode: report.mode,
        deadline_misses: report.deadline_misses,
        late_commands: report.late_commands,
        robots_lost: report.robots_lost,
        overruns: report.overruns,
        slip_s: report.slip_s,
        processes_spawned: spawned,
        processes_alive_at_end: alive,
        shm_objects_left: 0,
        tick_latency_us: report.tick_latency_us,
        latency_us: report.latency_us,
        worst_robot: report.worst_robot,
        startup_s: report.first_tick_ns.saturating_sub(spawn_ns) as f64 / 1e9,
        ticks_per_s,
        stopped_by_signal: (sig != 0).then_some(sig as i32),
    })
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
    Exited(u32, i32),
}
