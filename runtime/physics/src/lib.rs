//! The physics process of `swarm run`: owns the world, runs the medium, and
//! exchanges sense and command messages with the agent processes over
//! iceoryx2. It runs the experiment's one loop ([`drive_with`]) with its own
//! [`Exchange`](swarm_core::tick::Exchange), [`wire::Wire`], so a lockstep
//! run without deadline misses is bit-identical to `swarm sim` by
//! construction.
//!
//! A library on the runtime and the experiment alone: what lives above them
//! (the run directory's writers, the live page, drawn shapes' files) comes
//! in through the traits of [`ends`], which the `swarm-physics` binary
//! implements.
//!
//! ```no_run
//! # fn main() -> Result<(), swarm_physics::RunError> {
//! # let (exp, secret, ns): (swarm_experiment::config::Experiment, swarm_transport::Secret, swarm_transport::Namespace) = todo!();
//! let report = std::path::Path::new("physics.json");
//! swarm_physics::run(&exp, &secret, &ns, report, swarm_physics::ends::Ends::default())?;
//! # Ok(()) }
//! ```
#![deny(unsafe_code)]

pub mod ends;
pub mod phases;
mod priority;
mod report;
pub mod series;
pub mod wire;

pub use report::{EventWindows, LoopFigures, Percentiles, PhysicsReport, RobotCost, WorstRobot};
pub use wire::figures::ProgramFigures;

use ends::{Ends, Foreign};
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use swarm_core::latency::{HOPS, Hop};
use swarm_core::tick::Swarm;
use swarm_experiment::config::{Experiment, Mode};
use swarm_experiment::drive::{Driven, drive_with};
use swarm_experiment::observer::Observer;
use swarm_experiment::start::initial_swarm;
use swarm_experiment::watch::{Watch, WhenFull};
use swarm_transport::ports::{self, Cause, CreatePortsError, Ports, Sleep};
use swarm_transport::{Namespace, Secret, sys};
use wire::realtime::Realtime;
use wire::{ExchangeError, Gathering, Wire, WireOptions};

/// How far behind its slot on the wall clock a realtime tick may start before
/// the schedule slips. Physics waking a little late (timer granularity) keeps
/// the schedule and shortens the robots' window; physics stalled for longer
/// (descheduled, its vCPU stolen) starts the schedule anew from now, instead
/// of running the missed ticks back to back with no time left for any robot
/// to answer (each stall would otherwise cost every robot stall/dt ticks).
pub(crate) const MAX_LAG: Duration = Duration::from_millis(2);

/// Running the physics process ([`run`]).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Ports(#[from] CreatePortsError),
    /// The realtime timer could not be made.
    #[error(transparent)]
    Timer(Cause),
    /// Telling the supervisor the services exist.
    #[error("{0}")]
    Ready(#[source] std::io::Error),
    #[error(transparent)]
    Exchange(#[from] ExchangeError),
    #[error("{missing} robots did not start within {timeout_s} s (runtime.ready_timeout_s)")]
    NotStarted { missing: usize, timeout_s: f64 },
    /// The observer's thread or its recorder.
    #[error(transparent)]
    Observer(Cause),
    /// The run directory the binary handed in.
    #[error(transparent)]
    RunDir(Foreign),
    #[error(transparent)]
    Report(#[from] WriteReportError),
}

/// Writing physics' report.
#[derive(Debug, thiserror::Error)]
pub enum WriteReportError {
    #[error("{0}")]
    Json(#[source] serde_json::Error),
    #[error(transparent)]
    Create(Cause),
    #[error("{path}: {source}")]
    Write { path: String, source: std::io::Error },
}

/// Runs the physics process to the end of `exp` (or a stop) in namespace
/// `ns`, with the pieces `ends` the binary hands in, and writes its report
/// to `report`. The supervisor resolved the experiment and handed it over
/// on stdin.
pub fn run(exp: &Experiment, secret: &Secret, ns: &Namespace, report: &Path, ends: Ends<'_>) -> Result<(), RunError> {
    let figures = simulate(exp, secret, ns, ends)?;
    write_report(report, &figures)?;
    Ok(())
}

/// The transport's word for how a slot wakes.
pub fn wake_by(wake: swarm_experiment::config::Wake) -> ports::Wake {
    match wake {
        swarm_experiment::config::Wake::Socket => ports::Wake::Socket,
        swarm_experiment::config::Wake::Semaphore => ports::Wake::Semaphore,
    }
}

fn write_report(path: &Path, report: &PhysicsReport) -> Result<(), WriteReportError> {
    let text = serde_json::to_string(report).map_err(WriteReportError::Json)?;
    // A new owner-only file in the run's private folder, never through a link.
    let mut file = swarm_transport::create_private(path).map_err(|e| WriteReportError::Create(e.into()))?;
    file.write_all(text.as_bytes())
        .map_err(|source| WriteReportError::Write { path: path.display().to_string(), source })
}

fn simulate(exp: &Experiment, secret: &Secret, ns: &Namespace, mut ends: Ends<'_>) -> Result<PhysicsReport, RunError> {
    let started = Instant::now();
    let rt = exp.runtime;
    // A robot placed on a host has no ports here (its host's bridge holds them).
    let hosts = exp.hosts.endpoints.len();
    let here = |slot| ends.hosts.is_none() || swarm_experiment::config::place(slot, hosts).is_none();
    let wakes = exp.agents.wakes(rt.max_robots, rt.wake);
    let wake = |slot: usize| wake_by(wakes[slot]);
    let ports = ports::create_ports(ns, rt.max_robots, exp.run.robots, exp.robot.max_neighbours, here, wake)?;
    let (link, bell) = match ends.hosts.take() {
        Some(h) => (Some(h.link), Some(h.bell)),
        None => (None, None),
    };
    let timer = sys::Timer::new().map_err(|e| RunError::Timer(e.into()))?;
    // The live page's server thread started before this (the binary started
    // it): it keeps the normal policy, so serving a page never outranks a
    // robot.
    let sched = priority::raise_priority(rt.physics_priority, rt.mode);
    // Tell the supervisor the services exist: it may start the robots.
    println!("ready");
    std::io::stdout().flush().map_err(RunError::Ready)?;

    let initial = initial_swarm(exp);
    let mut swarm = initial.swarm;
    let options = wire_options(exp, &ports, &timer, link.zip(bell.as_ref()), &mut ends);
    let mut wire = Wire::new(&ports, exp, secret, options);
    wire.start_remote(&initial.headings)?;
    start_robots(exp, &mut wire, &mut swarm)?;
    let mut obs = Observer::new(exp);
    if let Some(dir) = ends.run_dir.as_deref_mut() {
        obs = obs.recording(dir.recorder(exp, wire.freezes()).map_err(RunError::RunDir)?);
    }
    let first_tick_ns = sys::monotonic_ns();
    let loop_start = Instant::now();
    wire.start_clock();
    // Lockstep waits for a full queue (every frame seen, the summary equals
    // `swarm sim`'s); realtime drops and counts (the tick never waits).
    let when_full = if rt.mode == Mode::Realtime { WhenFull::Drop } else { WhenFull::Wait };
    // A person watching sees this tick's figures: the observer runs inline.
    let mut watch = match ends.live {
        Some(_) => Watch::inline(obs),
        None => Watch::for_run(exp, obs, when_full).map_err(|e| RunError::Observer(e.into()))?,
    };
    let observer = watch.place().to_string();
    let hook = ends.live.as_deref_mut().map(|live| live.hook());
    let Driven { summary, stopped, .. } = drive_with(exp, &mut swarm, &mut wire, &mut watch, hook, started, |_| {})?;
    let stopped = stopped || wire.stopping();
    if let Some(live) = ends.live.as_deref_mut() {
        live.finish(swarm.time(), stopped);
    }
    let observer_frames_dropped = watch.dropped();
    // Before the observer's thread ends, so it is counted.
    let threads_cpu_s = sys::threads_cpu_s();
    let mut obs = watch.into_observer();
    let figures = wire.figures();
    let tick_loop = figures.loop_end.unwrap_or_else(Instant::now) - loop_start;
    warn_dropped(figures);
    let histograms = figures.latency.serialize();
    obs.finish_run(Some(&histograms)).map_err(|e| RunError::Observer(e.into()))?;
    if let Some(dir) = ends.run_dir.as_deref_mut() {
        dir.latency_series(&figures.series.rows).map_err(RunError::RunDir)?;
    }
    let ended = Ended {
        summary,
        stopped,
        sched,
        observer,
        observer_frames_dropped,
        threads_cpu_s,
        hosts: wire.host_reports(),
        first_tick_ns,
        tick_loop,
        histograms,
    };
    Ok(report(exp, &swarm, figures, ended))
}

/// How `simulate` hands the exchange its ports: lockstep sleeps on the
/// robots' one command event and the control event. Realtime ticks sleep on
/// the control event and the clock alone: a command only counts by its
/// robot's own stamp, so waking for each one (up to once per robot per
/// tick, each wake-up a context switch stolen from the robots on two cores)
/// buys nothing. Realtime robots do not notify their commands at all
/// (`SenseHeader.wake`); physics reads the command topics a quarter tick
/// before the deadline and at it.
fn wire_options<'a>(
    exp: &Experiment,
    ports: &'a Ports,
    timer: &'a sys::Timer,
    hosts: Option<(Box<dyn ends::HostLink>, &'a sys::Doorbell)>,
    ends: &mut Ends<'_>,
) -> WireOptions<'a> {
    let rt = exp.runtime;
    // With hosts, their frames wake physics too.
    let sleep = match &hosts {
        // The hosts' doorbell last, at `wire::SLEEP_BELL`.
        Some((_, bell)) => Sleep::new(&[&ports.cmd_wake, &ports.control_wake, *bell], 1),
        None => Sleep::new(&[&ports.cmd_wake, &ports.control_wake], 1),
    };
    let gathering = match rt.mode {
        Mode::Lockstep => Gathering::Lockstep { deadline: Duration::from_secs_f64(rt.deadline) },
        Mode::Realtime => {
            let control_only = Sleep::new(&[&ports.control_wake, timer], 0);
            Gathering::Realtime(Realtime::new(control_only, timer, exp.run.dt))
        }
    };
    // The robots' spec is beside physics' report, in the run's private
    // folder; robots on other hosts have no such folder.
    let shapes = ends.shapes.take().filter(|_| exp.hosts.endpoints.is_empty());
    WireOptions { sleep, gathering, watched: ends.live.is_some(), shapes, hosts }
}

/// Waits for the robots to say they are ready. A stop while they start
/// (SIGINT) ends the run in order; robots that never said ready are lost,
/// unless none did.
fn start_robots(exp: &Experiment, wire: &mut Wire<'_>, swarm: &mut Swarm) -> Result<(), RunError> {
    let missing = wire.wait_ready(&mut swarm.world)?;
    if missing.is_empty() || wire.stopping() {
        return Ok(());
    }
    if missing.len() < swarm.world.len() {
        wire.give_up(&mut swarm.world, &missing);
        return Ok(());
    }
    Err(RunError::NotStarted { missing: missing.len(), timeout_s: exp.runtime.ready_timeout })
}

/// Says what the exchange dropped and rejected, if anything.
fn warn_dropped(figures: &wire::figures::Figures) {
    let tally = figures.tally;
    if tally.malformed > 0 {
        eprintln!("physics: dropped {} messages of a kind it does not know", tally.malformed);
    }
    if tally.rejected > 0 {
        eprintln!(
            "physics: rejected {} commands from processes that are not the run's robots (a wrong token or publisher)",
            tally.rejected
        );
    }
}

/// How the loop ended, beside what the exchange measured.
struct Ended {
    summary: swarm_experiment::observer::Summary,
    stopped: bool,
    sched: String,
    observer: String,
    observer_frames_dropped: u64,
    threads_cpu_s: std::collections::BTreeMap<String, f64>,
    hosts: Vec<wire::HostReport>,
    first_tick_ns: u64,
    tick_loop: Duration,
    histograms: String,
}

/// Whether a thread is one of Zenoh's (its runtimes name them `app-0`,
/// `acc-0`, `tx-0`, `rx-1`, `net-0`...).
fn zenoh_thread(name: &str) -> bool {
    name.split_once('-').is_some_and(|(pool, n)| {
        ["app", "acc", "tx", "rx", "net"].contains(&pool) && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())
    })
}

/// What a local and a remote robot-tick cost physics (`threads_end`: each
/// thread's CPU when the loop ended); the remote figures are 0 in a run
/// with no robot on a host.
fn robot_cost(
    figures: &wire::figures::Figures,
    threads_end: &std::collections::BTreeMap<String, f64>,
) -> Option<RobotCost> {
    let c = figures.cost;
    if c.remote.sent == 0 && c.local.sent == 0 {
        return None;
    }
    let zenoh = |t: &std::collections::BTreeMap<String, f64>| -> f64 {
        t.iter().filter(|(name, _)| zenoh_thread(name)).map(|(_, s)| s).sum()
    };
    let zenoh_s = (zenoh(threads_end) - zenoh(&figures.threads_at_start)).max(0.0);
    let local_send = c.send_ns(&c.local);
    let remote_send = c.send_ns(&c.remote);
    let local_ns = local_send + c.gather_cpu_ns.saturating_sub(c.remote_gather_ns) as f64;
    let remote_ns = remote_send + (c.remote_flush_ns + c.remote_gather_ns) as f64 + zenoh_s * 1e9;
    let per_remote = |ns: f64| ns / 1e3 / c.remote.sent.max(1) as f64;
    Some(RobotCost {
        local_us: local_ns / 1e3 / c.local.sent.max(1) as f64,
        remote_us: per_remote(remote_ns),
        remote_send_us: per_remote(remote_send),
        remote_flush_us: per_remote(c.remote_flush_ns as f64),
        remote_gather_us: per_remote(c.remote_gather_ns as f64),
        remote_zenoh_us: per_remote(zenoh_s * 1e9),
        local_robot_ticks: c.local.sent,
        remote_robot_ticks: c.remote.sent,
        zenoh_threads_cpu_s: zenoh_s,
        clock_us: c.clock_ns as f64 / 1e3,
    })
}

fn report(exp: &Experiment, swarm: &Swarm, figures: &wire::figures::Figures, ended: Ended) -> PhysicsReport {
    let latency = &figures.latency;
    PhysicsReport {
        summary: ended.summary,
        figures: LoopFigures {
            mode: exp.runtime.mode,
            deadline_misses: swarm.counters.deadline_misses,
            late_commands: figures.tally.late,
            robots_lost: figures.tally.lost,
            rejected_commands: figures.tally.rejected,
            overruns: figures.overruns,
            slip_s: figures.slip_ns as f64 / 1e9,
            tick_latency_us: latency.stats(Hop::Tick).into(),
            latency_us: HOPS.iter().map(|h| (h.name().to_string(), latency.stats(*h))).collect(),
            worst_robot: latency.worst_robot().map(|(slot, loop_us)| WorstRobot { slot, loop_us }),
            phases_us: figures.phases.stats(),
            misses: figures.phases.misses,
            physics_sched: ended.sched,
            observer: ended.observer,
            observer_frames_dropped: ended.observer_frames_dropped,
            loop_cpu_s: figures.loop_cpu_ns.unwrap_or(0) as f64 / 1e9,
            cpu_us_per_robot_tick: figures.loop_cpu_ns.unwrap_or(0) as f64 / 1e3 / figures.sent.max(1) as f64,
            robot_cost: robot_cost(figures, &ended.threads_cpu_s),
            threads_cpu_s: ended.threads_cpu_s,
        },
        histograms: ended.histograms,
        join_us: figures.joins.stats(),
        join_ready_us: figures.joins_ready.stats(),
        event_windows: figures.event_windows(),
        first_tick_ns: ended.first_tick_ns,
        hosts: ended.hosts,
        stopped: ended.stopped,
        tick_loop_s: ended.tick_loop.as_secs_f64(),
        programs: figures.by_program.report(&swarm.counters.invalid_by_slot, &figures.latency),
    }
}
