//! The physics process of `swarm run`: owns the world, runs the medium, and
//! exchanges sense and command messages with the agent processes over
//! iceoryx2. The tick is the in-process executor's, function for function, so
//! a lockstep run without deadline misses is bit-identical to `swarm sim`.

use crate::config::{self, Experiment, Missing, Mode, Overrides};
use crate::experiment::{Observer, Start, Summary, start};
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
use swarm_runtime::executor::{Neighbourhoods, apply_commands};
use swarm_runtime::latency::{HOPS, Hop, HopStats, Latency};
use swarm_runtime::medium::{self, Medium};
use swarm_runtime::transport::{
    self, CONTROL_GONE, CONTROL_STOP, CmdMsg, ControlMsg, KIND_READY, KIND_STOP, KIND_TICK, Namespace, SenseHeader, sys,
};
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

/// What physics reports when it ends.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PhysicsReport {
    pub summary: Summary,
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
    /// Every hop of the control loop, µs.
    pub latency_us: BTreeMap<String, HopStats>,
    pub worst_robot: Option<WorstRobot>,
    /// The hops' HDR histograms (V2, base64, `name data` per line).
    pub histograms: String,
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
    node: Node<Svc>,
    sense: Vec<Publisher<Svc, [Neighbour], SenseHeader>>,
    wake: Vec<Notifier<Svc>>,
    cmd: Subscriber<Svc, CmdMsg, ()>,
    cmd_wake: Listener<Svc>,
    control: Subscriber<Svc, ControlMsg, ()>,
    control_wake: Listener<Svc>,
}

/// Creates every service of the run, sized for `max` robots.
fn create_ports(ns: &Namespace, max: usize, max_neighbours: usize) -> Result<Ports, String> {
    let config = ns.config_for(max)?;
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
            .max_subscribers(1)
            .max_nodes(2)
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
            .max_listeners(1)
            .max_nodes(2)
            .create()
            .map_err(err("create sense event"))?;
        wake.push(ev.notifier_builder().create().map_err(err("sense notifier"))?);
    }
    let cmd_svc = node
        .service_builder(&transport::service(transport::CMD_TOPIC)?)
        .publish_subscribe::<CmdMsg>()
        .max_publishers(max)
        .max_subscribers(1)
        .max_nodes(max + 2)
        .subscriber_max_buffer_size(2 * max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(err("create command topic"))?;
    let cmd_ev = node
        .service_builder(&transport::service(transport::CMD_WAKE)?)
        .event()
        .max_notifiers(max)
        .max_listeners(1)
        .max_nodes(max + 2)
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
    Ok(Ports {
        cmd: cmd_svc.subscriber_builder().create().map_err(err("command subscriber"))?,
        cmd_wake: cmd_ev.listener_builder().create().map_err(err("command listener"))?,
        control: control_svc.subscriber_builder().create().map_err(err("control subscriber"))?,
        control_wake: control_ev.listener_builder().create().map_err(err("control listener"))?,
        node,
        sense,
        wake,
    })
}

/// What arrived while physics slept.
#[derive(Default)]
struct Inbox {
    commands: Vec<CmdMsg>,
    gone: Vec<usize>,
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
                CONTROL_GONE => inbox.gone.push(s.payload().slot as usize),
                CONTROL_STOP => inbox.stop = true,
                _ => {}
            }
        }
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

fn simulate(exp: &Experiment, ns: &Namespace, out: Option<&std::path::Path>) -> Result<PhysicsReport, String> {
    let started = Instant::now();
    let n = exp.robots;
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

    let Start { setup, mut world, .. } = start(exp);
    let mut inbox = Inbox::default();
    let mut gone = vec![false; n];
    let mut ready = vec![false; n];
    let ready_by = Instant::now() + Duration::from_secs_f64(rt.ready_timeout);
    while (0..n).any(|i| !ready[i] && !gone[i]) {
        let now = Instant::now();
        if now >= ready_by {
            let missing = (0..n).filter(|&i| !ready[i] && !gone[i]).count();
            return Err(format!(
                "{missing} robots did not start within {} s (runtime.ready_timeout_s)",
                rt.ready_timeout
            ));
        }
        ports.pump(&waitset, ready_by - now, &mut inbox)?;
        for c in inbox.commands.drain(..) {
            if c.kind == KIND_READY && (c.slot as usize) < n {
                ready[c.slot as usize] = true;
            }
        }
        for s in inbox.gone.drain(..) {
            if s < n {
                gone[s] = true;
            }
        }
        if inbox.stop {
            break;
        }
    }
    for (i, g) in gone.iter().enumerate() {
        if *g {
            world.alive[i] = false;
        }
    }

    let mut medium = Medium::new(setup.r_sense, setup.max_neighbours);
    let mut hoods = Neighbourhoods::default();
    let mut obs = Observer::new(exp).recording_into(exp, out)?;
    let mut broadcasts: Vec<Option<Payload>> = vec![None; n];
    let mut commands: Vec<Option<Command>> = vec![None; n];
    let mut last: Vec<Option<Command>> = vec![None; n];
    let mut answered = vec![false; n];
    let mut too_late: Vec<Option<Command>> = vec![None; n];
    let mut accel = Vec::new();
    let (mut invalid, mut overflow, mut misses, mut late, mut lost) =
        (0u64, 0u64, 0u64, 0u64, gone.iter().filter(|g| **g).count() as u64);
    let mut latency = Latency::new(n);
    let mut sent_at = vec![0u64; n];
    let ticks = exp.ticks();
    let first_tick_ns = sys::monotonic_ns();
    let loop_start = Instant::now();
    // Realtime: tick k is due at wall0 + k dt, CLOCK_MONOTONIC ns (wall0
    // moves on an overrun).
    let mut wall0 = sys::monotonic_ns();
    let due = |wall0: u64, tick: u64| wall0 + (tick as f64 * setup.dt * 1e9) as u64;
    let (mut overruns, mut slip) = (0u64, 0u64);
    let mut tick = 0u64;
    let mut stopped = inbox.stop;
    while tick < ticks && !stopped {
        hoods.build(&world, &mut medium, setup.r_body);
        overflow += hoods.overflow;
        let time = tick as f64 * setup.dt;
        let robots = world.live_count() as u32;
        let target = setup.target_at(tick);
        let reference = setup.reference.as_ref().map(|r| r.sample(time));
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
        let mut pending = 0usize;
        for slot in 0..n {
            commands[slot] = None;
            answered[slot] = !world.alive[slot];
            if !world.alive[slot] {
                continue;
            }
            let informed = setup.informed[slot] && reference.is_some();
            sent_at[slot] = sys::monotonic_ns();
            let header = SenseHeader {
                tick,
                time,
                dt: setup.dt,
                sent_ns: sent_at[slot],
                kind: KIND_TICK,
                robots,
                target,
                informed: informed as u32,
                reference: if informed { reference.unwrap_or_default() } else { Default::default() },
                position: world.position[slot],
                velocity: world.velocity[slot],
            };
            let near = hoods.of(slot);
            ports.send(slot, header, near.len(), |k| medium::message(&world, &broadcasts, near[k]))?;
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
            for c in inbox.commands.drain(..) {
                let slot = c.slot as usize;
                if slot >= n || c.kind != KIND_TICK || !world.alive[slot] {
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
                    latency.record_loop(slot, arrived.saturating_sub(sent_at[slot]));
                    last_answer = last_answer.max(arrived);
                    answered[slot] = true;
                    commands[slot] = Some(c.command);
                    pending -= 1;
                    if pending == 0 {
                        latency.record(Hop::Tick, last_answer - t0);
                    }
                } else if c.tick < tick {
                    // Late: it applies from the next tick on, under `hold`.
                    late += 1;
                    last[slot] = Some(c.command);
                } else if c.tick == tick && !answered[slot] {
                    // Realtime, published after this tick's deadline: the
                    // same, but `hold` applies the previous command now.
                    late += 1;
                    too_late[slot] = Some(c.command);
                }
            }
            for s in inbox.gone.drain(..) {
                if s < n && world.alive[s] {
                    world.alive[s] = false;
                    lost += 1;
                    if !answered[s] {
                        answered[s] = true;
                        pending -= 1;
                    }
                    let _ = ports.node.try_cleanup_dead_nodes();
                }
            }
            stopped |= inbox.stop;
        }
        for slot in 0..n {
            if !answered[slot] {
                misses += 1;
                commands[slot] = match rt.missing {
                    Missing::Hold => last[slot],
                    Missing::Zero => None,
                };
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
        invalid += apply_commands(&mut world, &commands, &mut broadcasts, &mut accel, &setup);
        // Nobody left to run: end here rather than tick an empty world.
        stopped |= world.live_count() == 0;
        tick += 1;
        let t = tick as f64 * setup.dt;
        let r = setup.reference.as_ref().map(|r| r.sample(t));
        obs.observe(exp, tick, t, &world, &broadcasts, &hoods, target, r.as_ref(), tick == ticks || stopped);
    }
    let tick_loop = loop_start.elapsed();
    // Tell every robot still there to stop.
    for slot in 0..n {
        if world.alive[slot] {
            let header = SenseHeader { kind: KIND_STOP, ..Default::default() };
            let _ = ports.send(slot, header, 0, |_| Neighbour::default());
        }
    }
    let end = tick as f64 * setup.dt;
    let summary = obs.summary(exp, tick, end, &world, (invalid, overflow), started.elapsed().as_secs_f64());
    obs.finish_run(&summary, Some(&latency.serialize()))?;
    Ok(PhysicsReport {
        summary,
        mode: rt.mode,
        deadline_misses: misses,
        late_commands: late,
        robots_lost: lost,
        overruns,
        slip_s: slip as f64 / 1e9,
        tick_latency_us: latency.stats(Hop::Tick).into(),
        latency_us: HOPS.iter().map(|h| (h.name().to_string(), latency.stats(*h))).collect(),
        worst_robot: latency.worst_robot().map(|(slot, loop_us)| WorstRobot { slot, loop_us }),
        histograms: latency.serialize(),
        first_tick_ns,
        stopped,
        tick_loop_s: tick_loop.as_secs_f64(),
    })
}
