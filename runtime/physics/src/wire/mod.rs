//! The physics process's executor: each tick's senses go out over iceoryx2
//! and the agents' commands come back ([`Exchange`]); a scenario's process
//! side becomes requests to the supervisor ([`Processes`]).
//!
//! [`Wire`] holds one part per concern: who may act for a slot
//! ([`admission`]), the scenario's process faults ([`procs`]) and host
//! faults ([`hosts`]), the gathering of each mode ([`lockstep`],
//! [`realtime`]) and what the exchange measures ([`figures`]).

mod admission;
pub mod figures;
mod hosts;
mod inbox;
mod lockstep;
mod processes;
mod procs;
pub mod realtime;
mod remote;

use crate::ends::{Foreign, HostLink, ShapeSink};
use admission::Admission;
use figures::Figures;
use hosts::{HostFaults, awaited};
use procs::Procs;
use realtime::Realtime;
pub use remote::HostReport;
use remote::Remote;
use std::time::{Duration, Instant};
use swarm_core::latency::{Hop, HopStats};
use swarm_core::tick::{Exchange, Outgoing, Reply, Swarm};
use swarm_core::world::World;
use swarm_experiment::config::{Experiment, Mode};
use swarm_experiment::drive::{Executor, Mark};
use swarm_experiment::freezes::Freezes;
use swarm_transport::ports::{
    AskError, Cause, Inbox, Ports, PumpError, ReceiveCommandError, Received, SendSenseError, Sleep,
};
use swarm_transport::{RequestKind, Secret, SenseHeader, sys};

/// A tick's exchange, a wait for robots or a request to the supervisor
/// failed in the transport.
#[derive(Debug, thiserror::Error)]
pub enum ExchangeError {
    #[error(transparent)]
    Pump(#[from] PumpError),
    #[error(transparent)]
    Receive(#[from] ReceiveCommandError),
    #[error(transparent)]
    Send(#[from] SendSenseError),
    #[error(transparent)]
    Ask(#[from] AskError),
    /// Arming the realtime timer.
    #[error(transparent)]
    Timer(Cause),
    /// The links to the run's hosts, or a slot's ports opened for a robot
    /// whose host is gone.
    #[error("hosts: {0}")]
    Link(Foreign),
}

/// Where the hosts' doorbell is among what physics sleeps on (after the
/// command and control events): lockstep opens the hosts' frames only on
/// a pass it rang.
pub const SLEEP_BELL: usize = 2;

/// How a tick gathers its commands.
pub enum Gathering<'a> {
    /// Sleeps on the robots' wake-ups until every command is in, at most
    /// `deadline` a tick.
    Lockstep { deadline: Duration },
    /// Sleeps on the clock; see [`realtime`].
    Realtime(Realtime<'a>),
}

/// What [`Wire::new`] is given besides the ports.
pub struct WireOptions<'a> {
    /// Wakes on commands and control messages (lockstep's ticks, and in
    /// both modes the waits for robots to start).
    pub sleep: Sleep<'a>,
    pub gathering: Gathering<'a>,
    /// A person watches (`--serve`): the loop's recent latency is kept.
    pub watched: bool,
    /// Where shapes drawn during the run go for the robots; None when some
    /// robots could not read them (on other hosts).
    pub shapes: Option<Box<dyn ShapeSink>>,
    /// `--hosts`: the links to the hosts, and the bell they ring when a
    /// frame comes (also in `sleep`).
    pub hosts: Option<(Box<dyn HostLink>, &'a sys::Doorbell)>,
}

/// The physics process's side of every tick and scenario action.
pub struct Wire<'a> {
    ports: &'a Ports,
    sleep: Sleep<'a>,
    gathering: Gathering<'a>,
    mode: Mode,
    ready_timeout: Duration,
    sample_every: u64,
    admission: Admission,
    procs: Procs,
    hosts: HostFaults,
    inbox: Inbox,
    /// The commands being taken (the inbox's buffer, swapped: no allocation).
    scratch: Vec<Received>,
    /// This tick: when each robot's sense went out, how many answers are
    /// still to come, when the tick started.
    sent_at: Vec<u64>,
    pending: usize,
    t0: u64,
    /// The loop thread's CPU clock at the tick's start.
    cpu0: u64,
    stop: bool,
    figures: Figures,
    /// The freezes in force (the run directory's writer marks them).
    freezes: Freezes,
    shapes: Option<Box<dyn ShapeSink>>,
    /// Robots on other hosts.
    remote: Option<Remote>,
    /// With hosts: the robots here whose sense of this tick is written and
    /// who are woken once the hosts' frames are out.
    unwoken: Vec<usize>,
    bell: Option<&'a sys::Doorbell>,
    /// The tick whose senses went out last, and whether it is gathering
    /// (the hosts' part of it is timed).
    tick: u64,
    in_gather: bool,
}

impl<'a> Wire<'a> {
    /// The exchange of `exp` over `ports`, admitting each slot's robot by
    /// its token from `secret`.
    pub fn new(ports: &'a Ports, exp: &Experiment, secret: &Secret, options: WireOptions<'a>) -> Wire<'a> {
        let rt = exp.runtime;
        let WireOptions { sleep, gathering, watched, shapes, hosts } = options;
        let (link, bell) = hosts.unzip();
        let remote = link.map(|l| Remote::new(l, exp.hosts.endpoints.len(), exp.run.robots));
        let mode = match gathering {
            Gathering::Lockstep { .. } => Mode::Lockstep,
            Gathering::Realtime(_) => Mode::Realtime,
        };
        Wire {
            ports,
            sleep,
            gathering,
            mode,
            ready_timeout: Duration::from_secs_f64(rt.ready_timeout),
            sample_every: exp.run.sample_every.max(1),
            admission: Admission::new(secret, rt.max_robots.max(exp.run.robots), exp.run.robots),
            procs: Procs::new(exp.run.robots),
            hosts: HostFaults::new(exp.hosts.endpoints.len()),
            inbox: Inbox::default(),
            scratch: Vec::new(),
            sent_at: Vec::new(),
            pending: 0,
            t0: 0,
            cpu0: 0,
            stop: false,
            figures: Figures::new(exp, watched),
            freezes: Freezes::default(),
            shapes,
            remote,
            unwoken: Vec::new(),
            bell,
            tick: 0,
            in_gather: false,
        }
    }

    /// The realtime schedule starts now.
    pub fn start_clock(&mut self) {
        if self.remote.is_some() {
            self.figures.threads_at_start = sys::threads_cpu_s();
        }
        self.figures.cost.calibrate();
        self.figures.loop_cpu_start_ns = sys::thread_cpu_ns();
        if let Gathering::Realtime(r) = &mut self.gathering {
            r.start_clock();
        }
    }

    /// Asked to stop (a signal, the supervisor's stop).
    pub fn stopping(&self) -> bool {
        self.stop
    }

    /// The freezes in force, shared with whoever marks them.
    pub fn freezes(&self) -> Freezes {
        self.freezes.clone()
    }

    /// What the exchange measured.
    pub fn figures(&self) -> &Figures {
        &self.figures
    }

    /// Whether this tick waits for `slot`'s answer (see [`awaited`]).
    fn awaited(&self, slot: usize) -> bool {
        awaited(self.mode, self.hosts.cut(), slot)
    }

    /// Robots whose process never said ready within the ready timeout (a
    /// program that hangs before its READY, or opened the wrong topics):
    /// counted as lost, their processes stopped; the run goes on.
    pub fn give_up(&mut self, world: &mut World, slots: &[usize]) {
        for &slot in slots {
            eprintln!("robot {slot} did not start within {} s: counted as lost", self.ready_timeout.as_secs_f64());
            world.alive[slot] = false;
            self.figures.lost(slot);
            self.procs.expect_exit(slot);
            self.procs.ask(RequestKind::Kill, slot, 0.0);
        }
        self.why_hosts_did_not_start(slots);
    }

    /// Waits until every starting robot has said ready (or is gone) and
    /// every host fault lockstep waits for is carried out, at most the ready
    /// timeout. Returns the robots that did not make it; a stop (SIGINT)
    /// ends the wait early.
    pub fn wait_ready(&mut self, world: &mut World) -> Result<Vec<usize>, ExchangeError> {
        let by = Instant::now() + self.ready_timeout;
        self.ports.in_use.set(world.len());
        loop {
            let missing = self.admission.starting(world);
            let now = Instant::now();
            if (missing.is_empty() && !self.hosts.waiting()) || now >= by || self.inbox.stop {
                self.stop |= self.inbox.stop;
                if self.hosts.waiting() && now >= by {
                    eprintln!(
                        "a scenario's host fault was not carried out within {} s: the run goes on",
                        self.ready_timeout.as_secs_f64()
                    );
                    self.hosts.stop_waiting();
                }
                return Ok(missing);
            }
            // While the supervisor hands the joins their processes.
            self.ports.open_ahead_due();
            self.ports.pump(&self.sleep, by - now, &mut self.inbox, Some(&|_| true))?;
            self.take_news();
            self.admin(world, None);
            self.inbox.commands.clear();
            if let Some(r) = self.remote.as_mut() {
                r.commands.clear();
            }
        }
    }

    /// Sends the scenario's requests to the supervisor and its stops to robots.
    fn flush(&mut self) -> Result<(), ExchangeError> {
        let (requests, stops) = self.procs.outgoing();
        let any = !requests.is_empty() || !stops.is_empty();
        for r in requests {
            self.route(r)?;
        }
        for slot in stops {
            self.stop_robot(slot)?;
        }
        if any {
            self.flush_hosts(self.tick)?;
        }
        Ok(())
    }
}

impl Exchange for Wire<'_> {
    type Error = ExchangeError;

    fn reachable(&self, slot: usize) -> bool {
        self.admission.ready(slot)
    }

    fn begin(&mut self, tick: u64, slots: usize) -> Result<(), ExchangeError> {
        // Admitted robots' nodes (and, without a scenario, nothing else:
        // `prepare` sends a scenario's requests).
        self.flush()?;
        self.sent_at.resize(slots, 0);
        self.unwoken.clear();
        self.tick = tick;
        self.pending = 0;
        self.t0 = sys::monotonic_ns();
        self.cpu0 = sys::thread_cpu_ns();
        let mut lag = 0;
        if let Gathering::Realtime(r) = &mut self.gathering {
            let slipped;
            (lag, slipped) = r.schedule.start(tick, self.t0);
            self.figures.latency.record(Hop::Jitter, lag);
            if slipped {
                self.figures.overruns += 1;
                self.figures.slip_ns += lag;
            }
        }
        self.figures.phases.begin(self.t0, lag, slots);
        Ok(())
    }

    fn send(&mut self, slot: usize, sense: &Outgoing) -> Result<(), ExchangeError> {
        let now = sys::monotonic_ns();
        self.sent_at[slot] = now;
        self.figures.sent += 1;
        self.figures.phases.sent(slot);
        let n = &sense.neighbours;
        let wake = self.mode == Mode::Lockstep;
        let header = SenseHeader::tick(sense, now, wake);
        let remote = self.send_remote(slot, header, sense)?;
        if !remote && self.remote.is_some() {
            // Woken in `gather`, after the hosts' frames have gone: the
            // hosts' robots start while physics wakes its own, not after.
            self.ports.send_unwoken(slot, header, n.len(), |k| n.get(k))?;
            self.unwoken.push(slot);
        } else if !remote {
            self.ports.send(slot, header, n.len(), |k| n.get(k))?;
        }
        // Its share of the send phase's CPU (`ExchangeCost`).
        let took = sys::monotonic_ns() - now;
        let cost = &mut self.figures.cost;
        if remote { &mut cost.remote } else { &mut cost.local }.count(took);
        self.pending += self.awaited(slot) as usize;
        Ok(())
    }

    fn gather(&mut self, tick: u64, world: &mut World, replies: &mut [Reply]) -> Result<bool, ExchangeError> {
        let flush = sys::thread_cpu_ns();
        let c = &mut self.figures.cost;
        c.send_cpu_ns += (flush - self.cpu0).saturating_sub(c.clock_ns);
        c.send_wall_ns += sys::monotonic_ns() - self.t0;
        // The hosts' senses leave in one frame each.
        let flushed = self.flush_hosts(tick);
        let gather_cpu = sys::thread_cpu_ns();
        if self.remote.is_some() {
            let c = &mut self.figures.cost;
            c.remote_flush_ns += (gather_cpu - flush).saturating_sub(c.clock_ns);
        }
        // The robots here (their wake-ups are theirs: on the gather's clock);
        // each one's sense goes out now. Every robot is woken whatever failed.
        let mut woke = Ok(());
        for k in 0..self.unwoken.len() {
            let slot = self.unwoken[k];
            self.sent_at[slot] = sys::monotonic_ns();
            woke = woke.and(self.ports.wake(slot));
        }
        self.unwoken.clear();
        flushed?;
        woke?;
        self.in_gather = true;
        self.figures.phases.gathering(sys::monotonic_ns());
        let mut last_answer = self.t0;
        let deadline = match self.gathering {
            Gathering::Lockstep { deadline } => {
                let deadline = sys::monotonic_ns() + deadline.as_nanos() as u64;
                self.lockstep_gather(tick, deadline, world, replies, &mut last_answer)?;
                deadline
            }
            Gathering::Realtime(rt) => {
                let deadline = rt.schedule.due(tick + 1);
                self.realtime_gather(rt, tick, deadline, world, replies, &mut last_answer)?;
                deadline
            }
        };
        if self.pending > 0 {
            self.figures.latency.record(Hop::Tick, sys::monotonic_ns() - self.t0);
            let sample = (tick + 1).is_multiple_of(self.sample_every);
            for (slot, r) in replies.iter().enumerate() {
                // A cut host's robots miss by the scenario, not the deadline.
                if r.pending() && self.awaited(slot) {
                    self.figures.phases.missed(slot, sample);
                }
            }
        }
        let realtime = (self.mode == Mode::Realtime).then_some(deadline);
        self.in_gather = false;
        self.figures.cost.gather_cpu_ns += sys::thread_cpu_ns() - gather_cpu;
        self.figures.phases.gathered(sys::monotonic_ns(), realtime);
        self.figures.series.ticked(tick + 1);
        Ok(self.stop)
    }
}

impl Executor for Wire<'_> {
    fn stopped(&self) -> bool {
        self.stop
    }

    fn prepare(&mut self, swarm: &mut Swarm, stopping: bool) -> Result<bool, ExchangeError> {
        if stopping {
            self.procs.drop_starts();
        }
        self.flush()?;
        // Lockstep: a new or restarted robot acts from this very tick, as in
        // `swarm sim`, and a host's link is as the scenario says. Realtime:
        // a robot acts once it is up, a link changes when it does.
        let settled = || self.admission.starting(&swarm.world).is_empty() && !self.hosts.waiting();
        if stopping || self.mode != Mode::Lockstep || settled() {
            return Ok(false);
        }
        let missing = self.wait_ready(&mut swarm.world)?;
        if self.stop {
            return Ok(true);
        }
        self.give_up(&mut swarm.world, &missing);
        Ok(false)
    }

    fn windows(&mut self, active: &[usize], events: usize) {
        self.figures.open_windows(active, events);
    }

    fn detections(&mut self) -> Vec<(usize, f64)> {
        self.procs.detections()
    }

    fn finish(&mut self, swarm: &mut Swarm) -> Result<(), ExchangeError> {
        self.figures.loop_end = Some(Instant::now());
        self.figures.loop_cpu_ns = Some(sys::thread_cpu_ns() - self.figures.loop_cpu_start_ns);
        // Process faults of the last ticks: wait a little for the supervisor
        // to confirm them, so every event gets its detection time.
        let settle = Instant::now() + Duration::from_millis(500);
        while self.figures.scenario() && self.procs.unconfirmed() && Instant::now() < settle {
            let timeout = settle.saturating_duration_since(Instant::now());
            self.ports.pump(&self.sleep, timeout, &mut self.inbox, Some(&|_| true))?;
            self.take_news();
            self.admin(&mut swarm.world, None);
            self.inbox.commands.clear();
        }
        // Tell every robot to stop: also a process the scenario started for a
        // body that is gone by now.
        for slot in 0..swarm.world.len() {
            let _ = self.stop_robot(slot);
        }
        let _ = self.flush_hosts(swarm.tick);
        self.figures.series.end(swarm.tick);
        Ok(())
    }

    fn event_loop_us(&self, stat: usize) -> Option<HopStats> {
        self.figures.event_loop_us(stat)
    }

    fn recent_loop_us(&mut self) -> Option<HopStats> {
        self.figures.recent_loop_us()
    }

    fn mark(&mut self, mark: Mark) {
        let now = sys::monotonic_ns();
        match mark {
            Mark::Ticked => self.figures.phases.ticked(now),
            Mark::Observed => self.figures.phases.observed(now),
        }
    }
}
