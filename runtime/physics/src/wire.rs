//! The physics process's executor: each tick's senses go out over iceoryx2
//! and the agents' commands come back ([`Exchange`]); a scenario's process
//! side becomes requests to the supervisor ([`Processes`]).

use super::phases::Phases;
use super::ports::{Inbox, Ports, Received, Sleep};
use super::series::LoopSeries;
use super::{EventWindows, MAX_LAG};
use iceoryx2::identifiers::UniquePublisherId;
use std::collections::{HashSet, VecDeque};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_core::latency::{Durations, Hop, HopStats, Latency};
use swarm_core::tick::{Exchange, Outgoing, Reply, Swarm};
use swarm_core::world::World;
use swarm_experiment::config::{Experiment, Mode, place};
use swarm_experiment::drive::{Executor, Mark};
use swarm_experiment::driver::{HostChange, Processes};
use swarm_experiment::freezes::Freezes;
use swarm_formation::BinaryGrid;
use swarm_formation::gray::GrayShape;
use swarm_formation::spec::{drawn_path, rows_of};
use swarm_transport::{
    CmdKind, ControlKind, ControlMsg, HostFaultKind, ProcRequest, RequestKind, Secret, SenseHeader, sys,
};

/// A process fault the supervisor has not confirmed yet.
#[derive(Clone, Copy, Debug)]
struct Unconfirmed {
    /// The event's entry in the driver's stats.
    stat: usize,
    /// When physics asked for it, CLOCK_MONOTONIC ns.
    asked_ns: u64,
    /// A freeze (confirmed by FROZEN), else a kill, removal or restart
    /// (confirmed by GONE).
    freeze: bool,
}

/// A scenario's host fault the supervisor has not carried out yet (each
/// host's are carried out in order).
#[derive(Clone, Copy, Debug)]
struct HostAsk {
    /// The event's entry in the driver's stats (a fault's start).
    stat: Option<usize>,
    asked_ns: u64,
    /// Lockstep waits for it before the next tick (a cut, heal or delay:
    /// the link must be as the scenario says when the senses go out).
    wait: bool,
}

/// [`Wire::awaited`], of the fields it reads.
fn awaited(mode: Mode, cut: &[bool], slot: usize) -> bool {
    mode != Mode::Lockstep || !place(slot, cut.len()).is_some_and(|k| cut[k])
}

/// The realtime schedule: tick k is due at `wall0 + k·dt` (CLOCK_MONOTONIC
/// ns). A tick that starts more than [`MAX_LAG`] late moves `wall0` by its lag
/// (the schedule slips), so the ticks after a stall get their whole window
/// instead of running back to back with none.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    wall0: u64,
    dt_ns: f64,
}

impl Schedule {
    fn due(&self, tick: u64) -> u64 {
        self.wall0 + (tick as f64 * self.dt_ns) as u64
    }

    /// Tick `tick` starts at `now`: its lag, and whether the schedule slipped.
    fn start(&mut self, tick: u64, now: u64) -> (u64, bool) {
        let lag = now.saturating_sub(self.due(tick));
        let slipped = lag > MAX_LAG.as_nanos() as u64;
        if slipped {
            self.wall0 += lag;
        }
        (lag, slipped)
    }
}

/// Realtime: the first read of a tick's commands comes this long before its
/// deadline (a quarter of the tick, at least 1 ms, at most 5 ms): by then
/// most robots have answered, and reading 200 command topics takes about
/// 0.5 ms that the next tick would otherwise wait for.
fn early_read_ns(dt: f64) -> u64 {
    ((dt * 1e9 / 4.0) as u64).clamp(1_000_000, 5_000_000)
}

/// Counters of the exchange.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tally {
    /// Commands that came after their tick's deadline.
    pub late: u64,
    /// Robots whose process ended that the scenario did not end.
    pub lost: u64,
    /// Control messages of an unknown kind, and commands that said neither
    /// tick nor ready.
    pub malformed: u64,
    /// Commands and READYs from processes that are not the slot's robot.
    pub rejected: u64,
}

/// Loop latency while scenario events act and while none do.
#[derive(Default)]
struct Windows {
    scenario: bool,
    active: Vec<usize>,
    per_event: Vec<Durations>,
    during: Durations,
    outside: Durations,
}

impl Windows {
    fn record(&mut self, ns: u64) {
        if !self.scenario {
            return;
        }
        if self.active.is_empty() {
            self.outside.record(ns);
        } else {
            self.during.record(ns);
        }
        for &i in &self.active {
            self.per_event[i].record(ns);
        }
    }
}

/// Each slot's process, as physics knows it.
#[derive(Clone, Debug, Default)]
struct Proc {
    /// Its current process has said it is ready (one that is not is
    /// starting: spawned, or restarted).
    ready: bool,
    /// When physics asked for this added robot's process, until its first
    /// command.
    join_ns: Option<u64>,
    /// The scenario ended or replaced this process: its exit is no loss.
    expected_exit: bool,
    unconfirmed: Vec<Unconfirmed>,
    /// The publisher whose READY carried this slot's token: the slot's
    /// commands are taken from it alone.
    publisher: Option<UniquePublisherId>,
}

/// The physics process's side of every tick and scenario action.
pub struct Wire<'a> {
    ports: &'a Ports,
    /// Each slot's token (see `swarm_transport::admission`), drawn once.
    tokens: Vec<u64>,
    /// Every publisher ever admitted: a dead robot's last commands, after its
    /// slot has a new process, are stale, not forged.
    admitted: HashSet<UniquePublisherId>,
    /// Wakes on commands and control messages.
    sleep: Sleep<'a>,
    /// Wakes on control messages and the realtime timer only.
    control_only: Sleep<'a>,
    timer: &'a sys::Timer,
    mode: Mode,
    /// Lockstep: how long a tick waits for its commands.
    deadline: Duration,
    /// Realtime: how long before the deadline the commands are read first.
    early_read_ns: u64,
    ready_timeout: Duration,
    procs: Vec<Proc>,
    /// Per host of the run: the faults asked and not yet carried out, and
    /// whether its link is cut.
    host_asks: Vec<VecDeque<HostAsk>>,
    cut: Vec<bool>,
    requests: Vec<ProcRequest>,
    stops: Vec<usize>,
    detected: Vec<(usize, f64)>,
    inbox: Inbox,
    /// The commands being taken (the inbox's buffer, swapped: no allocation).
    scratch: Vec<Received>,
    /// This tick: when each robot's sense went out, how many answers are
    /// still to come, when the tick started, its deadline.
    sent_at: Vec<u64>,
    pending: usize,
    t0: u64,
    schedule: Schedule,
    pub overruns: u64,
    pub slip_ns: u64,
    pub stop: bool,
    pub tally: Tally,
    pub latency: Latency,
    pub joins: Durations,
    /// Of a join: asking -> its READY read.
    pub joins_ready: Durations,
    windows: Windows,
    /// Where each tick's time goes, and where its misses fall.
    pub phases: Phases,
    sample_every: u64,
    /// When the tick loop ended.
    pub loop_end: Option<Instant>,
    /// Loop latency since a person watching last asked (`--serve` only).
    pub recent: Option<Durations>,
    /// Loop latency per metric sample (`latency.csv`).
    pub series: LoopSeries,
    /// The freezes in force (the run directory's writer marks them).
    pub freezes: Freezes,
    /// Where shapes drawn during the run go for the robots (the folder of
    /// their spec); None when some robots could not read it (other hosts).
    pub shapes_dir: Option<PathBuf>,
}

impl<'a> Wire<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ports: &'a Ports,
        sleep: Sleep<'a>,
        control_only: Sleep<'a>,
        timer: &'a sys::Timer,
        exp: &Experiment,
        secret: Secret,
    ) -> Wire<'a> {
        let rt = exp.runtime;
        Wire {
            ports,
            tokens: (0..rt.max_robots.max(exp.robots)).map(|slot| secret.token(slot)).collect(),
            admitted: HashSet::new(),
            sleep,
            control_only,
            timer,
            mode: rt.mode,
            deadline: Duration::from_secs_f64(rt.deadline),
            early_read_ns: early_read_ns(exp.dt),
            ready_timeout: Duration::from_secs_f64(rt.ready_timeout),
            procs: vec![Proc::default(); exp.robots],
            host_asks: vec![VecDeque::new(); exp.hosts.endpoints.len()],
            cut: vec![false; exp.hosts.endpoints.len()],
            requests: Vec::new(),
            stops: Vec::new(),
            detected: Vec::new(),
            inbox: Inbox::default(),
            scratch: Vec::new(),
            sent_at: Vec::new(),
            pending: 0,
            t0: 0,
            schedule: Schedule { wall0: sys::monotonic_ns(), dt_ns: exp.dt * 1e9 },
            overruns: 0,
            slip_ns: 0,
            stop: false,
            tally: Tally::default(),
            latency: Latency::new(exp.robots),
            joins: Durations::default(),
            joins_ready: Durations::default(),
            windows: Windows { scenario: exp.scenario.is_some(), ..Windows::default() },
            phases: Phases::default(),
            sample_every: exp.sample_every.max(1),
            loop_end: None,
            recent: None,
            series: LoopSeries::new(exp.sample_every, exp.dt),
            freezes: Freezes::default(),
            shapes_dir: None,
        }
    }

    /// The realtime schedule starts now.
    pub fn start_clock(&mut self) {
        self.schedule.wall0 = sys::monotonic_ns();
    }

    fn ask(&mut self, kind: RequestKind, slot: usize, heading: f64) {
        self.ask_with(kind, slot, ProcRequest { heading, ..Default::default() });
    }

    fn ask_with(&mut self, kind: RequestKind, slot: usize, r: ProcRequest) {
        self.requests.push(ProcRequest { kind: kind.into(), slot: slot as u32, sent_ns: sys::monotonic_ns(), ..r });
    }

    /// Whether this tick waits for `slot`'s answer: lockstep does not wait
    /// for a robot of a host the scenario has cut. Its sense still goes out
    /// and the host drops it, so its ticks are deadline misses and it holds
    /// its last command, as `swarm sim` has it.
    fn awaited(&self, slot: usize) -> bool {
        awaited(self.mode, &self.cut, slot)
    }

    /// Host faults lockstep waits for before the next tick.
    fn host_waiting(&self) -> bool {
        self.host_asks.iter().flatten().any(|a| a.wait)
    }

    /// The supervisor has carried out the next fault asked of host `msg.slot`.
    fn host_done(&mut self, msg: &ControlMsg) {
        let Some(ask) = self.host_asks.get_mut(msg.slot as usize).and_then(VecDeque::pop_front) else { return };
        // A kill's detection is its robots' (their relays end).
        if let Some(stat) = ask.stat.filter(|_| ask.wait) {
            self.detected.push((stat, msg.seen_ns.saturating_sub(ask.asked_ns) as f64 / 1e9));
        }
    }

    /// The scenario takes `slot`'s process down.
    fn down(&mut self, slot: usize, stat: usize) {
        let p = &mut self.procs[slot];
        p.expected_exit = true;
        p.unconfirmed.push(Unconfirmed { stat, asked_ns: sys::monotonic_ns(), freeze: false });
    }

    /// The supervisor says `msg.slot`'s process ended. True if that was a
    /// loss (not the scenario's doing).
    fn gone(&mut self, msg: &ControlMsg, world: &mut World) -> bool {
        let slot = msg.slot as usize;
        let Some(p) = self.procs.get_mut(slot).filter(|_| slot < world.len()) else { return false };
        for f in p.unconfirmed.iter().filter(|f| !f.freeze) {
            let from = msg.killed_at().unwrap_or(f.asked_ns);
            self.detected.push((f.stat, msg.seen_ns.saturating_sub(from) as f64 / 1e9));
        }
        p.unconfirmed.retain(|f| f.freeze);
        if std::mem::take(&mut p.expected_exit) {
            return false;
        }
        p.ready = false;
        let lost = world.acts(slot);
        world.alive[slot] = false;
        lost
    }

    /// Handles what the inbox holds besides this tick's commands: robots
    /// that said ready, processes that ended, freezes applied. Marks the
    /// ended ones in `replies` (if given) as gone.
    fn admin(&mut self, world: &mut World, mut replies: Option<&mut [Reply]>) {
        for k in 0..self.inbox.commands.len() {
            let Received { msg: c, from } = self.inbox.commands[k];
            if CmdKind::try_from(c.kind) != Ok(CmdKind::Ready) {
                continue;
            }
            let slot = c.slot as usize;
            match self.procs.get_mut(slot) {
                // Admitted: the slot's commands come from this publisher now
                // (a restarted robot's new process replaces the old one).
                Some(p) if self.tokens.get(slot) == Some(&c.token) => {
                    if let Some(asked) = p.join_ns {
                        self.joins_ready.record(sys::monotonic_ns().saturating_sub(asked));
                    }
                    p.ready = true;
                    p.publisher = Some(from);
                    self.admitted.insert(from);
                    let node = ProcRequest { pid: c.pid, node: c.node, ..Default::default() };
                    self.ask_with(RequestKind::Node, slot, node);
                }
                _ => self.tally.rejected += 1,
            }
        }
        self.tally.malformed += std::mem::take(&mut self.inbox.unknown);
        for g in std::mem::take(&mut self.inbox.control) {
            match ControlKind::try_from(g.kind) {
                Ok(ControlKind::Gone) => {
                    self.tally.lost += self.gone(&g, world) as u64;
                    let awaited = self.awaited(g.slot as usize);
                    if let Some(r) = replies.as_deref_mut().and_then(|r| r.get_mut(g.slot as usize))
                        && r.pending()
                    {
                        *r = Reply::Gone;
                        self.pending -= awaited as usize;
                    }
                }
                Ok(ControlKind::HostFault) => self.host_done(&g),
                Ok(ControlKind::Frozen) => {
                    let Some(p) = self.procs.get_mut(g.slot as usize) else { continue };
                    if let Some(k) = p.unconfirmed.iter().position(|f| f.freeze) {
                        let f = p.unconfirmed.remove(k);
                        self.detected.push((f.stat, g.seen_ns.saturating_sub(f.asked_ns) as f64 / 1e9));
                    }
                }
                Ok(ControlKind::Stop) | Err(_) => {}
            }
        }
    }

    /// Robots whose process is starting and has not said ready.
    fn waiting(&self, world: &World) -> Vec<usize> {
        (0..world.len()).filter(|&i| world.acts(i) && !self.procs[i].ready).collect()
    }

    /// Robots whose process never said ready within the ready timeout (a
    /// program that hangs before its READY, or opened the wrong topics):
    /// counted as lost, their processes stopped; the run goes on.
    pub fn give_up(&mut self, world: &mut World, slots: &[usize]) {
        for &slot in slots {
            eprintln!("robot {slot} did not start within {} s: counted as lost", self.ready_timeout.as_secs_f64());
            world.alive[slot] = false;
            self.tally.lost += 1;
            self.procs[slot].expected_exit = true;
            self.ask(RequestKind::Kill, slot, 0.0);
        }
    }

    /// Waits until every starting robot has said ready (or is gone) and
    /// every host fault lockstep waits for is carried out, at most the ready
    /// timeout. Returns the robots that did not make it; a stop (SIGINT)
    /// ends the wait early.
    pub fn wait_ready(&mut self, world: &mut World) -> Result<Vec<usize>, String> {
        let by = Instant::now() + self.ready_timeout;
        self.ports.in_use.set(world.len());
        loop {
            let missing = self.waiting(world);
            let now = Instant::now();
            if (missing.is_empty() && !self.host_waiting()) || now >= by || self.inbox.stop {
                self.stop |= self.inbox.stop;
                if self.host_waiting() && now >= by {
                    eprintln!(
                        "a scenario's host fault was not carried out within {} s: the run goes on",
                        self.ready_timeout.as_secs_f64()
                    );
                    self.host_asks.iter_mut().flatten().for_each(|a| a.wait = false);
                }
                return Ok(missing);
            }
            self.ports.pump(&self.sleep, by - now, &mut self.inbox, Some(&|_| true))?;
            self.admin(world, None);
            self.inbox.commands.clear();
        }
    }

    /// Sends the scenario's requests to the supervisor and its stops to robots.
    fn flush(&mut self) -> Result<(), String> {
        for r in std::mem::take(&mut self.requests) {
            self.ports.ask(r)?;
        }
        for slot in std::mem::take(&mut self.stops) {
            self.ports.stop(slot)?;
        }
        Ok(())
    }

    /// Takes this tick's commands from the inbox into `replies`.
    fn take_commands(&mut self, tick: u64, deadline: u64, world: &World, replies: &mut [Reply], last: &mut u64) {
        let received = sys::monotonic_ns();
        std::mem::swap(&mut self.inbox.commands, &mut self.scratch);
        for Received { msg: c, from } in self.scratch.drain(..) {
            let slot = c.slot as usize;
            match CmdKind::try_from(c.kind) {
                Ok(CmdKind::Tick) => {}
                Ok(CmdKind::Ready) => continue,
                Err(_) => {
                    self.tally.malformed += 1;
                    continue;
                }
            }
            // Only the slot's admitted publisher, with the slot's token, acts
            // for it; a predecessor's leftovers are stale, anything else forged.
            let admitted = self.procs.get(slot).is_some_and(|p| p.publisher == Some(from));
            let token = self.tokens.get(slot) == Some(&c.token);
            if !admitted || !token {
                if !self.admitted.contains(&from) || !token {
                    self.tally.rejected += 1;
                }
                continue;
            }
            // Only a robot asked this tick may answer.
            let Some(reply) = replies.get_mut(slot).filter(|r| world.acts(slot) && r.asked()) else { continue };
            let on_time = self.mode == Mode::Lockstep || c.sent_ns <= deadline;
            if c.tick == tick && reply.pending() && on_time {
                self.latency.record(Hop::SenseToWake, c.woke_ns.saturating_sub(self.sent_at[slot]));
                self.latency.record(Hop::Compute, c.compute_ns);
                // Realtime reads commands at set times (a quarter tick before
                // the deadline, and at it): the loop ends when the robot
                // published (the sample is in shared memory from then on),
                // and there is no hop to physics.
                let arrived = match self.mode {
                    Mode::Lockstep => {
                        self.latency.record(Hop::CommandToPhysics, received.saturating_sub(c.sent_ns));
                        received
                    }
                    Mode::Realtime => c.sent_ns,
                };
                let looped = arrived.saturating_sub(self.sent_at[slot]);
                self.latency.record_loop(slot, looped);
                self.windows.record(looped);
                self.series.record(looped);
                if let Some(r) = &mut self.recent {
                    r.record(looped);
                }
                *last = (*last).max(arrived);
                if let Some(asked) = self.procs[slot].join_ns.take() {
                    self.joins.record(arrived.saturating_sub(asked));
                }
                *reply = Reply::Answered(c.command);
                // A cut robot's answer leaked through: taken, never awaited.
                self.pending -= awaited(self.mode, &self.cut, slot) as usize;
                if self.pending == 0 {
                    self.latency.record(Hop::Tick, *last - self.t0);
                }
            } else if c.tick < tick {
                // An earlier tick's: held from now on (unless this tick's
                // answer came already).
                self.tally.late += 1;
                if let Reply::Waiting { late, .. } = reply {
                    *late = Some(c.command);
                }
            } else if c.tick == tick
                && let Reply::Waiting { after, .. } = reply
            {
                // Realtime, published after this tick's deadline: held from
                // the next tick on.
                self.tally.late += 1;
                *after = Some(c.command);
            }
        }
    }

    /// The figures of the event windows, if the run has a scenario.
    pub fn event_windows(&self) -> Option<EventWindows> {
        let w = &self.windows;
        w.scenario.then(|| EventWindows { during_us: w.during.stats(), outside_us: w.outside.stats() })
    }
}

impl Exchange for Wire<'_> {
    type Error = String;

    fn reachable(&self, slot: usize) -> bool {
        self.procs.get(slot).is_some_and(|p| p.ready)
    }

    fn begin(&mut self, tick: u64, slots: usize) -> Result<(), String> {
        // Admitted robots' nodes (and, without a scenario, nothing else:
        // `prepare` sends a scenario's requests).
        self.flush()?;
        self.sent_at.resize(slots, 0);
        self.pending = 0;
        self.t0 = sys::monotonic_ns();
        let mut lag = 0;
        if self.mode == Mode::Realtime {
            let slipped;
            (lag, slipped) = self.schedule.start(tick, self.t0);
            self.latency.record(Hop::Jitter, lag);
            if slipped {
                self.overruns += 1;
                self.slip_ns += lag;
            }
        }
        self.phases.begin(self.t0, lag, slots);
        Ok(())
    }

    fn send(&mut self, slot: usize, sense: &Outgoing) -> Result<(), String> {
        let now = sys::monotonic_ns();
        self.sent_at[slot] = now;
        self.phases.sent(slot);
        let n = &sense.neighbours;
        let wake = self.mode == Mode::Lockstep;
        self.ports.send(slot, SenseHeader::tick(sense, now, wake), n.len(), |k| n.get(k))?;
        self.pending += self.awaited(slot) as usize;
        Ok(())
    }

    fn gather(&mut self, tick: u64, world: &mut World, replies: &mut [Reply]) -> Result<bool, String> {
        self.phases.gathering(sys::monotonic_ns());
        let mut last_answer = self.t0;
        let deadline = match self.mode {
            Mode::Lockstep => {
                let deadline = sys::monotonic_ns() + self.deadline.as_nanos() as u64;
                self.lockstep_gather(tick, deadline, world, replies, &mut last_answer)?;
                deadline
            }
            Mode::Realtime => {
                let deadline = self.schedule.due(tick + 1);
                self.realtime_gather(tick, deadline, world, replies, &mut last_answer)?;
                deadline
            }
        };
        if self.pending > 0 {
            self.latency.record(Hop::Tick, sys::monotonic_ns() - self.t0);
            let sample = (tick + 1).is_multiple_of(self.sample_every);
            for (slot, r) in replies.iter().enumerate() {
                // A cut host's robots miss by the scenario, not the deadline.
                if r.pending() && self.awaited(slot) {
                    self.phases.missed(slot, sample);
                }
            }
        }
        self.phases.gathered(sys::monotonic_ns(), (self.mode == Mode::Realtime).then_some(deadline));
        self.series.ticked(tick + 1);
        Ok(self.stop)
    }
}

impl Wire<'_> {
    /// Lockstep: sleeps on the robots' wake-ups until every command is in or
    /// the deadline passes. Reads the inbox at least once (robots gone, a
    /// stop), even when nothing is pending.
    fn lockstep_gather(
        &mut self,
        tick: u64,
        deadline: u64,
        world: &mut World,
        replies: &mut [Reply],
        last: &mut u64,
    ) -> Result<(), String> {
        let mut drained = false;
        self.ports.in_use.set(world.len());
        loop {
            let now = sys::monotonic_ns();
            let done = self.pending == 0 || now >= deadline;
            if done && drained {
                return Ok(());
            }
            let timeout = if done { Duration::ZERO } else { Duration::from_nanos(deadline - now) };
            // Only the robots still awaited this tick: the others (answered,
            // gone, frozen, held, on a cut host) may say what they like.
            let (mode, cut) = (self.mode, &self.cut);
            let wanted = |s: usize| replies.get(s).is_some_and(Reply::pending) && awaited(mode, cut, s);
            self.ports.pump(&self.sleep, timeout, &mut self.inbox, Some(&wanted))?;
            drained = true;
            self.admin(world, Some(replies));
            self.take_commands(tick, deadline, world, replies, last);
            self.stop |= self.inbox.stop;
        }
    }

    /// Realtime: a command is on time when its robot published it by the
    /// deadline (its own CLOCK_MONOTONIC stamp), however late physics gets to
    /// read it. Physics sleeps on the clock and control messages alone (a
    /// wake-up per command would steal the robots' cores) and reads the
    /// commands twice: a quarter of a tick before the deadline ([`early_read_ns`]), when most are
    /// in, and at the deadline only the slots still unanswered, so the next
    /// tick waits for that short read alone.
    fn realtime_gather(
        &mut self,
        tick: u64,
        deadline: u64,
        world: &mut World,
        replies: &mut [Reply],
        last: &mut u64,
    ) -> Result<(), String> {
        let early = deadline.saturating_sub(self.early_read_ns);
        self.ports.in_use.set(world.len());
        for (at, all) in [(early, true), (deadline, false)] {
            self.timer.fire_at(at).map_err(|e| e.to_string())?;
            // Control messages (robots gone, a stop) are read at least once
            // per read, even when the tick started too late to wait at all.
            let mut waited = false;
            loop {
                let now = sys::monotonic_ns();
                if now >= at && waited {
                    break;
                }
                let timeout = Duration::from_nanos(at.saturating_sub(now));
                self.ports.pump(&self.control_only, timeout, &mut self.inbox, None)?;
                self.admin(world, Some(replies));
                self.stop |= self.inbox.stop;
                waited = true;
            }
            let unanswered = |slot: usize| replies.get(slot).is_none_or(|r| !matches!(r, Reply::Answered(_)));
            self.ports.sweep(&mut self.inbox.commands, |s| all || unanswered(s))?;
            self.admin(world, Some(replies));
            self.take_commands(tick, deadline, world, replies, last);
        }
        Ok(())
    }
}

impl Processes for Wire<'_> {
    fn added(&mut self, slot: usize, heading: f64) {
        self.procs.resize_with(slot + 1, Proc::default);
        self.procs[slot].join_ns = Some(sys::monotonic_ns());
        self.ask(RequestKind::Spawn, slot, heading);
    }
    fn killed(&mut self, slot: usize, stat: usize) {
        self.down(slot, stat);
        self.ask(RequestKind::Kill, slot, 0.0);
    }
    fn removed(&mut self, slot: usize, stat: usize) {
        self.down(slot, stat);
        self.stops.push(slot);
    }
    fn restarted(&mut self, slot: usize, heading: f64, stat: usize) {
        self.down(slot, stat);
        self.procs[slot].ready = false;
        self.ask(RequestKind::Restart, slot, heading);
    }
    fn frozen(&mut self, slot: usize, stat: usize) {
        // Every freeze asks (a nested one finds the process stopped
        // already), so each gets its detection; the last thaw continues it.
        self.procs[slot].unconfirmed.push(Unconfirmed { stat, asked_ns: sys::monotonic_ns(), freeze: true });
        self.ask(RequestKind::Freeze, slot, 0.0);
        self.freezes.freeze(slot);
    }
    fn thawed(&mut self, slot: usize) {
        self.ask(RequestKind::Thaw, slot, 0.0);
        self.freezes.thaw(slot);
    }
    fn emulated(&self) -> bool {
        false
    }
    fn shapes(&mut self, shapes: &std::sync::Arc<Vec<GrayShape>>, drawn: &BinaryGrid) -> bool {
        // Beside the robots' spec, before the sense that names it: a robot
        // that meets a target it does not know reads it from there. Robots
        // on other hosts have no such folder.
        let Some(dir) = self.shapes_dir.as_deref() else { return false };
        let path = drawn_path(dir, shapes.len() - 1);
        let tmp = path.with_extension("new");
        let mut text = rows_of(drawn).join("\n");
        text.push('\n');
        let written = swarm_transport::create_private(&tmp)
            .map_err(|e| e.to_string())
            .and_then(|mut f| f.write_all(text.as_bytes()).map_err(|e| e.to_string()))
            .and_then(|()| std::fs::rename(&tmp, &path).map_err(|e| e.to_string()));
        if let Err(e) = written {
            eprintln!("physics: cannot write the drawn shape for the robots: {}: {e}", path.display());
            return false;
        }
        true
    }
    fn host(&mut self, k: usize, change: HostChange, stat: Option<usize>) {
        let (fault, ms) = match change {
            HostChange::Kill(slots) => {
                for slot in slots {
                    match stat {
                        Some(stat) => self.down(slot, stat),
                        None => self.procs[slot].expected_exit = true,
                    }
                }
                (HostFaultKind::Kill, 0)
            }
            HostChange::Cut => (HostFaultKind::Cut, 0),
            HostChange::Heal => (HostFaultKind::Heal, 0),
            HostChange::Delay(ms) => (HostFaultKind::Delay, ms),
        };
        if let Some(c) = self.cut.get_mut(k) {
            match fault {
                HostFaultKind::Cut => *c = true,
                HostFaultKind::Heal => *c = false,
                HostFaultKind::Kill | HostFaultKind::Delay => {}
            }
        }
        let wait = fault != HostFaultKind::Kill;
        if let Some(q) = self.host_asks.get_mut(k) {
            q.push_back(HostAsk { stat, asked_ns: sys::monotonic_ns(), wait });
        }
        self.ask_with(RequestKind::Host, k, ProcRequest { fault: fault.into(), ms, ..Default::default() });
    }
}

impl Executor for Wire<'_> {
    fn stopped(&self) -> bool {
        self.stop
    }

    fn prepare(&mut self, swarm: &mut Swarm, stopping: bool) -> Result<bool, String> {
        if stopping {
            // No process is started for a run that ends now (the bodies were
            // added all the same, as in `swarm sim`).
            self.requests
                .retain(|r| !matches!(RequestKind::try_from(r.kind), Ok(RequestKind::Spawn | RequestKind::Restart)));
        }
        self.flush()?;
        // Lockstep: a new or restarted robot acts from this very tick, as in
        // `swarm sim`, and a host's link is as the scenario says. Realtime:
        // a robot acts once it is up, a link changes when it does.
        if stopping || self.mode != Mode::Lockstep || (self.waiting(&swarm.world).is_empty() && !self.host_waiting()) {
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
        self.windows.active.clear();
        self.windows.active.extend_from_slice(active);
        self.windows.per_event.resize_with(events, Durations::default);
    }

    fn detections(&mut self) -> Vec<(usize, f64)> {
        std::mem::take(&mut self.detected)
    }

    fn finish(&mut self, swarm: &mut Swarm) -> Result<(), String> {
        self.loop_end = Some(Instant::now());
        // Process faults of the last ticks: wait a little for the supervisor
        // to confirm them, so every event gets its detection time.
        let settle = Instant::now() + Duration::from_millis(500);
        while self.windows.scenario && self.procs.iter().any(|p| !p.unconfirmed.is_empty()) && Instant::now() < settle {
            let timeout = settle.saturating_duration_since(Instant::now());
            self.ports.pump(&self.sleep, timeout, &mut self.inbox, Some(&|_| true))?;
            self.admin(&mut swarm.world, None);
            self.inbox.commands.clear();
        }
        // Tell every robot to stop: also a process the scenario started for a
        // body that is gone by now.
        for slot in 0..swarm.world.len() {
            let _ = self.ports.stop(slot);
        }
        Ok(())
    }

    fn event_loop_us(&self, stat: usize) -> Option<HopStats> {
        self.windows.per_event.get(stat).map(|d| d.stats())
    }

    fn recent_loop_us(&mut self) -> Option<HopStats> {
        self.recent.as_mut().and_then(Durations::drain)
    }

    fn mark(&mut self, mark: Mark) {
        let now = sys::monotonic_ns();
        match mark {
            Mark::Ticked => self.phases.ticked(now),
            Mark::Observed => self.phases.observed(now),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 5: after a 300 ms stall the next tick is due a whole dt after the
    /// late one started, not in the past (which would run the 30 missed
    /// ticks back to back, each with no time for any robot to answer).
    #[test]
    fn issue_5_a_stall_slips_the_schedule_once() {
        let ms = 1_000_000;
        let mut s = Schedule { wall0: 0, dt_ns: 10.0 * ms as f64 };
        assert_eq!(s.start(0, ms), (ms, false), "1 ms late keeps the schedule");
        assert_eq!(s.due(1), 10 * ms);
        assert_eq!(s.start(1, 310 * ms), (300 * ms, true));
        assert_eq!(s.due(2), 320 * ms, "tick 2 gets a whole dt after tick 1 started");
        assert_eq!(s.start(2, 320 * ms), (0, false), "on time again: no second slip");
    }
}
