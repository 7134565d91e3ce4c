//! The physics process of `swarm run`: owns the world, runs the medium, and
//! exchanges sense and command messages with the agent processes over
//! iceoryx2. It runs the experiment's one loop ([`drive`]) with its own
//! [`Exchange`](swarm_core::tick::Exchange), [`wire::Wire`], so a lockstep
//! run without deadline misses is bit-identical to `swarm sim` by
//! construction.
#![deny(unsafe_code)]

pub mod phases;
pub mod ports;
mod series;
mod wire;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_core::latency::{Durations, HOPS, Hop, HopStats};
use swarm_experiment::config::{Experiment, Mode, Priority};
use swarm_experiment::drive::{Driven, Hook, drive_with};
use swarm_experiment::observer::{Observer, Recorder, Summary};
use swarm_experiment::start::initial_swarm;
use swarm_experiment::watch::{Watch, WhenFull};
use swarm_output::rundir::{RunWriter, write_latency_series};
use swarm_transport::{Namespace, Secret, sys};
use wire::Wire;

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e:?}")
}

/// How the supervisor started the physics process.
#[derive(Clone, Debug)]
pub struct PhysicsArgs {
    /// Where the run directory is (made ready by the supervisor).
    pub out: Option<PathBuf>,
    pub namespace: Namespace,
    pub parent: u32,
    pub report: PathBuf,
    /// `swarm run --serve`: the live page's address.
    pub serve: Option<std::net::SocketAddr>,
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
    /// Commands (and READYs) not taken: from a process that did not carry
    /// its slot's token, or not from the publisher admitted for the slot.
    #[serde(default)]
    pub rejected_commands: u64,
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
    /// Each phase of physics' tick (`1_prelude`: scenario and
    /// neighbourhoods, `2_sense`, `3_wait`, `4_apply`, `5_observe`), µs.
    #[serde(default)]
    pub phases_us: BTreeMap<String, HopStats>,
    /// Where the deadline misses fell.
    #[serde(default)]
    pub misses: phases::Misses,
    /// The scheduling physics asked for and got (`[runtime]
    /// physics_priority`): `fifo 10`, `nice -10` or `normal`, with why not.
    #[serde(default)]
    pub physics_sched: String,
    /// Where the observer ran (`thread`, or `inline` when a scenario's
    /// conditions read its figures) and the frames it never saw: a full
    /// queue drops them in realtime rather than hold the tick.
    #[serde(default)]
    pub observer: String,
    #[serde(default)]
    pub observer_frames_dropped: u64,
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
    /// Of that: asking -> its READY read.
    #[serde(default)]
    pub join_ready_us: HopStats,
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
pub(crate) const MAX_LAG: Duration = Duration::from_millis(2);

/// SCHED_FIFO priority and nice value physics asks for: above every robot
/// (they run at the default), below the kernel's own real-time threads.
const FIFO_PRIORITY: i32 = 10;
const NICE: i32 = -10;

/// Asks for the scheduling `[runtime] physics_priority` names and says what
/// it got (and why not, when refused). Realtime physics sleeps between its
/// reads of a tick's commands, and a tick that starts late slips the
/// schedule instead of running back to back, so raised it holds a core only
/// while it works; only a tick whose own work took longer than dt (far
/// above the capacity: 400 robots send in about 4.5 ms) would keep it busy,
/// and the kernel's real-time throttling still leaves the others 5 %.
fn raise_priority(want: Priority, mode: Mode) -> String {
    let fifo = || sys::set_fifo(FIFO_PRIORITY).map(|()| format!("fifo {FIFO_PRIORITY}"));
    let nice = || sys::set_nice(NICE).map(|()| format!("nice {NICE}"));
    let got = match want {
        Priority::Normal => return "normal".into(),
        Priority::Auto if mode == Mode::Lockstep => return "normal (lockstep)".into(),
        Priority::Fifo => fifo().map_err(|e| format!("SCHED_FIFO refused: {e}")),
        Priority::Nice => nice().map_err(|e| format!("nice {NICE} refused: {e}")),
        Priority::Auto => fifo().or_else(|f| nice().map_err(|n| format!("SCHED_FIFO refused: {f}; nice {NICE}: {n}"))),
    };
    got.unwrap_or_else(|why| format!("normal ({why})"))
}

/// Runs the physics process to the end of `exp` (or a stop). The
/// supervisor resolved the experiment and handed it over on stdin.
pub fn run(args: &PhysicsArgs, exp: &Experiment, secret: Secret) -> Result<(), String> {
    let report = simulate(exp, args, secret)?;
    let text = serde_json::to_string(&report).map_err(|e| e.to_string())?;
    // A new owner-only file in the run's private folder, never through a link.
    let mut file = swarm_transport::create_private(&args.report).map_err(|e| e.to_string())?;
    std::io::Write::write_all(&mut file, text.as_bytes()).map_err(|e| format!("{}: {e}", args.report.display()))
}

fn simulate(exp: &Experiment, args: &PhysicsArgs, secret: Secret) -> Result<PhysicsReport, String> {
    let (ns, out) = (&args.namespace, args.out.as_deref());
    let started = Instant::now();
    let rt = exp.runtime;
    let ports = ports::create_ports(ns, rt.max_robots, exp.max_neighbours)?;
    let timer = sys::Timer::new().map_err(|e| e.to_string())?;
    // The live page listens before any robot starts (lockstep is paced to
    // real time while a person watches; realtime keeps its own clock).
    let mut serving = match (args.serve, out) {
        (Some(addr), Some(dir)) => {
            let opts = swarm_serve::Options { addr, run_dir: dir.to_path_buf(), paced: rt.mode == Mode::Lockstep };
            let (server, live) = swarm_serve::start(exp, &opts)?;
            println!("serve {}", server.url());
            Some((server, live))
        }
        (Some(_), None) => return Err("--serve needs the run directory (--out)".into()),
        (None, _) => None,
    };
    // After the server's thread started: it keeps the normal policy (threads
    // inherit it), so serving a page never outranks a robot.
    let sched = raise_priority(rt.physics_priority, rt.mode);
    // Tell the supervisor the services exist: it may start the robots.
    println!("ready");
    std::io::stdout().flush().map_err(|e| e.to_string())?;

    let mut swarm = initial_swarm(exp).swarm;
    // Lockstep sleeps on the robots' one command event and the control
    // event. Realtime ticks sleep on the control event and the clock alone:
    // a command only counts by its robot's own stamp, so waking for each one
    // (up to once per robot per tick, each wake-up a context switch stolen
    // from the robots on two cores) buys nothing. Realtime robots do not
    // notify their commands at all (`SenseHeader.wake`); physics reads the
    // command topics a quarter tick before the deadline and at it.
    let sleep = ports::Sleep { on: [&ports.cmd_wake, &ports.control_wake], control: 1 };
    let sleep_realtime = ports::Sleep { on: [&ports.control_wake, &timer], control: 0 };
    let mut wire = Wire::new(&ports, sleep, sleep_realtime, &timer, exp, secret);
    let missing = wire.wait_ready(&mut swarm.world)?;
    // A stop while the robots start (SIGINT) ends the run in order; robots
    // that never said ready are lost, unless none did.
    if !missing.is_empty() && !wire.stop && missing.len() < swarm.world.len() {
        wire.give_up(&mut swarm.world, &missing);
    } else if !missing.is_empty() && !wire.stop {
        return Err(format!(
            "{} robots did not start within {} s (runtime.ready_timeout_s)",
            missing.len(),
            rt.ready_timeout
        ));
    }
    let mut obs = Observer::new(exp);
    if let Some(dir) = out {
        let mut writer = RunWriter::open(dir, exp)?;
        writer.freezes(wire.freezes.clone());
        obs = obs.recording(Box::new(writer));
    }
    let first_tick_ns = sys::monotonic_ns();
    let loop_start = Instant::now();
    wire.start_clock();
    // Lockstep waits for a full queue (every frame seen, the summary equals
    // `swarm sim`'s); realtime drops and counts (the tick never waits).
    let when_full = if rt.mode == Mode::Realtime { WhenFull::Drop } else { WhenFull::Wait };
    // A person watching sees this tick's figures: the observer runs inline.
    let mut watch = if serving.is_some() { Watch::inline(obs) } else { Watch::for_run(exp, obs, when_full)? };
    let observer = watch.place();
    if serving.is_some() {
        wire.recent = Some(Durations::default());
    }
    // The robots' spec is beside physics' report, in the run's private folder.
    if exp.hosts.endpoints.is_empty() {
        wire.shapes_dir = args.report.parent().map(std::path::Path::to_path_buf);
    }
    let hook = serving.as_mut().map(|(_, live)| live as &mut dyn Hook);
    let Driven { summary, stopped, .. } = drive_with(exp, &mut swarm, &mut wire, &mut watch, hook, started, |_| {})?;
    if let Some((server, mut live)) = serving {
        live.finish(swarm.time(), stopped || wire.stop);
        server.stop();
        let (accepted, rejected, lost) = live.counters();
        eprintln!(
            "live view: {accepted} actions applied, {rejected} requests refused, {lost} frames a slow client lost"
        );
        if let Some(e) = live.write_error() {
            eprintln!("error: writing the live session: {e}");
        }
    }
    let observer_frames_dropped = watch.dropped();
    let mut obs = watch.into_observer();
    let tick_loop = wire.loop_end.unwrap_or_else(Instant::now) - loop_start;
    if wire.tally.malformed > 0 {
        eprintln!("physics: dropped {} messages of a kind it does not know", wire.tally.malformed);
    }
    if wire.tally.rejected > 0 {
        eprintln!(
            "physics: rejected {} commands from processes that are not the run's robots (a wrong token or publisher)",
            wire.tally.rejected
        );
    }
    let histograms = wire.latency.serialize();
    obs.finish_run(Some(&histograms))?;
    if let Some(dir) = out {
        wire.series.end(swarm.tick);
        write_latency_series(dir, &wire.series.rows).map_err(String::from)?;
    }
    let latency = &wire.latency;
    Ok(PhysicsReport {
        summary,
        figures: LoopFigures {
            mode: rt.mode,
            deadline_misses: swarm.counters.deadline_misses,
            late_commands: wire.tally.late,
            robots_lost: wire.tally.lost,
            rejected_commands: wire.tally.rejected,
            overruns: wire.overruns,
            slip_s: wire.slip_ns as f64 / 1e9,
            tick_latency_us: latency.stats(Hop::Tick).into(),
            latency_us: HOPS.iter().map(|h| (h.name().to_string(), latency.stats(*h))).collect(),
            worst_robot: latency.worst_robot().map(|(slot, loop_us)| WorstRobot { slot, loop_us }),
            phases_us: wire.phases.stats(),
            misses: wire.phases.misses,
            physics_sched: sched,
            observer: observer.to_string(),
            observer_frames_dropped,
        },
        histograms,
        join_us: wire.joins.stats(),
        join_ready_us: wire.joins_ready.stats(),
        event_windows: wire.event_windows(),
        first_tick_ns,
        stopped: stopped || wire.stop,
        tick_loop_s: tick_loop.as_secs_f64(),
    })
}
