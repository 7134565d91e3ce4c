//! `swarm run`: the supervisor side of the multi-process runtime. It gives the
//! run a fresh iceoryx2 namespace, starts the physics process and one agent
//! process per robot, reaps whoever dies (telling physics), and tears
//! everything down: no process left, no shared-memory object left.
//!
//! `start`: the run's start (the robots' spec, physics, the helper threads,
//! the robots); `serving`: the loop from then until physics ends, over the
//! channels of `threads`; `control`: what it tells physics; `teardown`:
//! the end (every process gone, the summary gathered).

mod control;
mod fates;
mod hosts;
pub mod programs;
mod robots;
mod serving;
mod start;
pub mod stderr;
mod teardown;
mod threads;

pub use hosts::HostFigures;

use crate::serve::Viewer;
use serde::{Deserialize, Serialize};
use signal_hook::iterator::Signals;
use std::path::{Path, PathBuf};
use swarm_core::latency::HopStats;
use swarm_experiment::config::{Experiment, MAX_ROBOTS, MAX_RUN_ROBOTS, robots_here};
use swarm_experiment::error::InputError;
use swarm_experiment::observer::Summary;
use swarm_transport::{self as transport, Namespace, Secret, sys};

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
    /// The robot programs, in the config's order: each one's robots at the
    /// start, the processes that served a robot, and its robots' figures.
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
    /// Robot processes of this machine that failed: ended on their own
    /// while the run went on, before their READY, or with an error after
    /// physics ended.
    #[serde(default)]
    pub failed_robots: Vec<FailedRobot>,
    /// The programs none of whose processes said READY: the run failed
    /// (`swarm run` exits 1).
    #[serde(default)]
    pub never_ready: Vec<NeverReady>,
}

impl RunSummary {
    /// Why the run failed although it ended, if it did: the programs that
    /// never started, each with the first lines of its stderr.
    pub fn failure(&self) -> Option<String> {
        if self.never_ready.is_empty() {
            return None;
        }
        let mut out = String::new();
        for (k, n) in self.never_ready.iter().enumerate() {
            if k > 0 {
                out.push('\n');
            }
            out.push_str(&format!(
                "the robot program `{}` never started: none of its {} processes said READY",
                n.program, n.processes
            ));
            match &n.stderr {
                Some(path) => {
                    out.push_str(&format!("; the stderr of one ({path}) begins:"));
                    for line in &n.first_lines {
                        out.push_str("\n    ");
                        out.push_str(line);
                    }
                }
                None => out.push_str("; none of them wrote anything on stderr"),
            }
        }
        Some(out)
    }
}

/// A robot process that failed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FailedRobot {
    /// `None`: a standby process, never given a slot.
    pub slot: Option<usize>,
    pub program: String,
    pub pid: u32,
    /// How it ended: `exited with code 1`, `killed by signal 9`.
    pub ended: String,
    /// Whether its slot said READY while it was its process.
    pub said_ready: bool,
    /// Where its stderr is kept, if it wrote any.
    pub stderr: Option<String>,
}

/// A robot program none of whose processes said READY.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NeverReady {
    pub program: String,
    /// Its processes that served a robot.
    pub processes: usize,
    /// The stderr file of the first of them that wrote any, and its first lines.
    pub stderr: Option<String>,
    pub first_lines: Vec<String>,
}

/// One robot program of a run.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ProgramCount {
    /// As the user wrote it (`swarm-agent` for the default).
    pub program: String,
    pub robots_at_start: usize,
    pub robot_processes: usize,
    /// Its robots' behaviour step (`compute`) and control loop (`loop`),
    /// µs, its robots lost and its invalid commands.
    #[serde(flatten)]
    pub figures: swarm_physics::ProgramFigures,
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
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Exit 2.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Exit 1.
    #[error("{0}")]
    Failed(String),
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
/// `serve`: the live page or the Foxglove server and its address
/// (`--serve`, `--foxglove`), checked by the caller.
pub fn run(
    exp: &Experiment,
    out: Option<&Path>,
    misbehave: &[Misbehaviour],
    serve: Option<Viewer>,
) -> Result<RunSummary, RunError> {
    for w in &exp.origin.warnings {
        eprintln!("{w}");
    }
    // Physics holds the ports of the robots of this machine alone.
    let hosts = exp.hosts.endpoints.len();
    let here = robots_here(exp.run.robots.max(exp.runtime.max_robots), hosts);
    if here > MAX_ROBOTS || exp.run.robots > MAX_RUN_ROBOTS {
        let why = match hosts {
            0 => format!(
                "{} robots is more than `swarm run` sizes its services for on one machine ({MAX_ROBOTS}): \
                 give it hosts (`--hosts`) or fewer robots",
                exp.run.robots
            ),
            _ => format!(
                "{here} of the robots would run on this machine (one in {} of `runtime.max_robots`), more than \
                 physics sizes its services for ({MAX_ROBOTS}, and {MAX_RUN_ROBOTS} in all): give it more hosts",
                hosts + 1
            ),
        };
        return Err(InputError::new(Some(&exp.origin.config_path), why).into());
    }
    let binaries = Binaries {
        agents: programs::resolve(exp, agent_binary)?,
        physics: sibling_binary("swarm-physics", "physics binary")?,
    };
    // The live page's (or the Foxglove server's) connections are physics'
    // too: the server holds at most `swarm_serve::MAX_CONNECTIONS` (more are
    // closed at once), so what
    // it can take is known and a flood of connections cannot take the
    // descriptors robots join with.
    // Robots on hosts cost this machine's processes no descriptor.
    let need = fds_needed(here) + if serve.is_some() { swarm_serve::DESCRIPTORS } else { 0 };
    let (soft, hard) = sys::raise_nofile(need);
    if soft < need {
        return Err(InputError::new(
            None,
            format!(
                "the file-descriptor limit is too low: {here} robots on this machine need about {need}, the hard limit is {hard}; raise it (as root: `ulimit -Hn {need}; ulimit -n {need}`, or in /etc/security/limits.conf)"
            ),
        )
        .into());
    }
    // Every run of this user lives in its private runtime root; what dead
    // runs left there goes first.
    let runs = transport::runs_root();
    transport::private_dir(&runs).map_err(|e| InputError::new(None, e))?;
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
    serve: Option<Viewer>,
}
