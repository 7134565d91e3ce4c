//! The supervisor's loop, from the robots' start until physics ends: it
//! sleeps on the channels of its helper threads (`threads`) and acts on what
//! comes: a process ended, a request of physics, a clean-up done, a signal,
//! a host's news.

use super::control::Control;
use super::fates::{Ending, Fates};
use super::hosts;
use super::robots::{Launcher, Proc, Robots};
use super::threads::{CleanError, Cleaned, Dead, Exit, HostEvent, Inputs, Leftover, RequestsError};
use crossbeam_channel::{Sender, after, at, never, select};
use signal_hook::consts::{SIGCONT, SIGKILL, SIGSTOP};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use swarm_core::latency::Durations;
use swarm_transport::{ControlKind, ControlMsg, HostFaultKind, ProcRequest, RequestKind, RobotNodes, sys};

/// The supervisor tops its standby pool up after this long without an
/// event (see `Serving::serve`).
const REFILL_AFTER: Duration = Duration::from_millis(20);

/// After a SIGINT or SIGTERM, physics has this long to end in order
/// (continued first, if something had stopped it); then it is killed and the
/// run ends without its report.
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// Where the run's stop stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stopping {
    /// No signal has come.
    No,
    /// A signal came and the stop went to physics: it must end by then.
    Until(Instant),
    /// Physics did not end within [`STOP_GRACE`] of the signal: killed.
    Killed,
}

/// One thing the loop acts on, from whichever channel it came.
enum Input {
    Exited(Exit),
    Request(ProcRequest),
    RequestsFailed(RequestsError),
    Cleaned(Cleaned),
    CleanerFailed(CleanError),
    Signal(i32),
    Host(HostEvent),
}

impl From<Result<ProcRequest, RequestsError>> for Input {
    fn from(r: Result<ProcRequest, RequestsError>) -> Input {
        r.map_or_else(Input::RequestsFailed, Input::Request)
    }
}

impl From<Result<Cleaned, CleanError>> for Input {
    fn from(r: Result<Cleaned, CleanError>) -> Input {
        r.map_or_else(Input::CleanerFailed, Input::Cleaned)
    }
}

/// The supervisor's main loop, from the robots' start until physics ends.
pub struct Serving<'a> {
    control: &'a Control,
    launcher: &'a Launcher<'a>,
    pub(super) robots: Robots,
    pub(super) physics_status: Option<i32>,
    pub(super) signal: Option<i32>,
    pub(super) stopping: Stopping,
    /// By pid (a slot's next process may die before the last is cleaned):
    /// when the scenario's SIGKILL went out.
    killed_at: HashMap<u32, u64>,
    /// Restarted slots: the heading of the process that replaces the dead one.
    respawn: HashMap<usize, f64>,
    pub(super) cleanup: Durations,
    pub(super) scans: Durations,
    pub(super) by_id: usize,
    pub(super) node_scans: usize,
    ended: Vec<Ended>,
    pub(super) clean_tx: Sender<Vec<Dead>>,
    /// `--hosts`: carries out the scenario's `host` events.
    faults: Option<hosts::FaultWorkers>,
    /// How the robots' processes ended.
    pub(super) fates: Fates,
    /// A program is dead (none of its processes said READY, all ended):
    /// the run was stopped.
    pub(super) dead_program: bool,
}

impl<'a> Serving<'a> {
    pub fn new(
        control: &'a Control,
        launcher: &'a Launcher<'a>,
        robots: Robots,
        stop_sent: bool,
        clean_tx: Sender<Vec<Dead>>,
        faults: Option<hosts::FaultWorkers>,
    ) -> Serving<'a> {
        Serving {
            control,
            launcher,
            robots,
            physics_status: None,
            signal: None,
            // a signal came before the loop: its stop is already sent
            stopping: if stop_sent { Stopping::Until(Instant::now() + STOP_GRACE) } else { Stopping::No },
            killed_at: HashMap::new(),
            respawn: HashMap::new(),
            cleanup: Durations::default(),
            scans: Durations::default(),
            by_id: 0,
            node_scans: 0,
            ended: Vec::new(),
            clean_tx,
            faults,
            fates: Fates::new(launcher.programs.len()),
            dead_program: false,
        }
    }

    /// Sleeps on every input at once until physics has ended.
    pub fn serve(&mut self, inputs: &Inputs) {
        loop {
            // The standby pool is topped up once nothing has come for
            // REFILL_AFTER: starting a process takes milliseconds, and the
            // other robots of a join (their requests come one by one) wait
            // for none of them.
            let quiet = if self.robots.short() { after(REFILL_AFTER) } else { never() };
            let grace = match self.stopping {
                Stopping::Until(t) => at(t),
                Stopping::No | Stopping::Killed => never(),
            };
            let first = select! {
                recv(inputs.exits) -> m => m.map(Input::Exited),
                recv(inputs.requests) -> m => m.map(Input::from),
                recv(inputs.cleaned) -> m => m.map(Input::from),
                recv(inputs.signals) -> m => m.map(Input::Signal),
                recv(inputs.hosts) -> m => m.map(Input::Host),
                recv(grace) -> _ => {
                    eprintln!("physics did not end within {} s of the signal: killed", STOP_GRACE.as_secs());
                    sys::signal(self.launcher.pgid, SIGKILL);
                    self.stopping = Stopping::Killed;
                    continue;
                }
                recv(quiet) -> _ => {
                    // One at a time: a request that comes meanwhile
                    // waits for one process start at most.
                    self.robots.refill(self.launcher, 1);
                    continue;
                }
            };
            // The run holds a sender of every channel until the loop ends.
            let Ok(first) = first else { break };
            self.drain(inputs, first);
            if self.physics_status.is_some() {
                break;
            }
            self.report_ended();
        }
    }

    /// Acts on `first` and everything already there: the robots of one
    /// kill end together, and one dead-node clean-up serves them all. Exits
    /// come first: a request (a kill, a freeze) never signals a pid already
    /// reaped.
    fn drain(&mut self, inputs: &Inputs, first: Input) {
        let mut first = Some(first);
        loop {
            let mut batch: Vec<Input> = Vec::new();
            if matches!(first, Some(Input::Exited(_))) {
                batch.extend(first.take());
            }
            batch.extend(inputs.exits.try_iter().map(Input::Exited));
            batch.extend(first.take());
            batch.extend(inputs.requests.try_iter().map(Input::from));
            batch.extend(inputs.cleaned.try_iter().map(Input::from));
            batch.extend(inputs.signals.try_iter().map(Input::Signal));
            batch.extend(inputs.hosts.try_iter().map(Input::Host));
            if batch.is_empty() {
                return;
            }
            for e in batch {
                self.on(e);
            }
        }
    }

    fn on(&mut self, input: Input) {
        match input {
            Input::Exited(Exit { pid, status, seen_ns }) => match self.robots.exited(pid) {
                // Physics has ended: the run is over (but the rest of the
                // batch is still read: robots that exited with it).
                Some((Proc::Physics, _)) => self.physics_status = Some(status),
                Some((Proc::Robot(slot), _)) => {
                    self.robot_ended(slot, pid, status);
                    let leftover = match self.robots.node_of.remove(&pid) {
                        Some(nodes) => Leftover::Node { pid, nodes },
                        None => Leftover::Unknown,
                    };
                    self.ended.push(Ended { slot, seen_ns, killed_ns: self.killed_at.remove(&pid), leftover })
                }
                // A standby that had prepared a slot and died (not one that
                // heard the hang-up and closed its ports) leaves that slot's
                // sense subscriber behind: cleaned, so the slot can be had.
                Some((Proc::Standby(program), prepared)) if self.physics_status.is_none() => {
                    self.standby_ended(program, pid, status);
                    if prepared && status != 0 {
                        let dead = Dead { leftover: Leftover::Unknown, killed_ns: None, respawn: None };
                        let _ = self.clean_tx.send(vec![dead]);
                    }
                }
                Some((Proc::Standby(_), _)) | None => {}
            },
            Input::Request(r) => self.on_request(r),
            Input::Signal(sig) => {
                self.signal.get_or_insert(sig);
                // Physics hears the stop only if it runs: whatever stopped
                // it (SIGSTOP, a debugger's stop), it is continued, and
                // killed if it has not ended within the grace.
                if self.stopping == Stopping::No {
                    self.control.stop();
                    sys::signal(self.launcher.pgid, SIGCONT);
                    self.stopping = Stopping::Until(Instant::now() + STOP_GRACE);
                }
            }
            Input::Cleaned(c) => {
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
            Input::RequestsFailed(e) => eprintln!("the scenario's request topic failed: {e}"),
            // As it always read (the cleaner's error names the cleaner).
            Input::CleanerFailed(e) => eprintln!("the scenario's request topic failed: {e}"),
            Input::Host(h) => self.on_host(h),
        }
    }

    /// Robot `slot`'s process `pid` ended with `status`: a failure if the
    /// run did not ask for it; the run stops if its program is dead.
    fn robot_ended(&mut self, slot: usize, pid: u32, status: i32) {
        let program = self.launcher.program_of(slot);
        let how = Ending {
            killed: self.killed_at.contains_key(&pid),
            running: self.physics_status.is_none() && self.stopping == Stopping::No,
            started: self.robots.by_program[program],
        };
        if self.fates.robot_ended(slot, program, pid, status, how) && !self.dead_program {
            self.dead_program = true;
            eprintln!(
                "the robot program `{}`: none of its processes said READY, and every one has ended: the run stops",
                self.launcher.programs[program].shown
            );
            if self.stopping == Stopping::No {
                self.control.stop();
                self.stopping = Stopping::Until(Instant::now() + STOP_GRACE);
            }
        }
    }

    /// A standby process of `program` ended on its own: after
    /// [`super::robots::POOL`] of them the program's pool is no longer
    /// topped up (a program that cannot start would be started again and
    /// again).
    fn standby_ended(&mut self, program: usize, pid: u32, status: i32) {
        if self.fates.standby_ended(program, pid, status) == super::robots::POOL {
            self.robots.pool_target[program] = 0;
            eprintln!(
                "{} standby processes of `{}` ended on their own: its robots that join are started when they do",
                super::robots::POOL,
                self.launcher.programs[program].shown
            );
        }
    }

    /// A host's thread's news.
    fn on_host(&mut self, event: HostEvent) {
        match event {
            HostEvent::Faulted { host, error } => {
                if let Some(e) = error {
                    eprintln!("a scenario's fault of host {} was not carried out: {e}", host + 1);
                }
                self.control.tell(ControlMsg::new(ControlKind::HostFault, host, sys::monotonic_ns(), None));
            }
            HostEvent::Down { host } => {
                if let Some(h) = self.launcher.hosts {
                    h.down(host);
                    // Physics counts its robots gone, and starts those
                    // placed there here from now on.
                    self.control.tell(ControlMsg::new(ControlKind::HostDown, host, sys::monotonic_ns(), None));
                    if self.physics_status.is_none() {
                        eprintln!(
                            "host {} ({}) no longer holds the run: robots placed there run here until it is back",
                            host + 1,
                            h.endpoints[host]
                        );
                    }
                }
            }
            HostEvent::Back { host } => {
                if let Some(h) = self.launcher.hosts {
                    h.back(host);
                    let tag = h.links.tag(host);
                    self.control.tell(ControlMsg::host_back(host, tag, sys::monotonic_ns()));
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
            RequestKind::Node => {
                if let Some(pid) = self.robots.admitted(slot, r.pid, RobotNodes::new(r.node, r.wake_node)) {
                    self.fates.ready(pid, self.launcher.program_of(slot));
                }
            }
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
    /// that host's fault thread. After a kill, robots placed there start on
    /// this machine (physics knows it too: it asked for the kill).
    fn host_fault(&mut self, r: ProcRequest) {
        let k = r.slot as usize;
        let (Ok(kind), Some(h), Some(faults)) = (HostFaultKind::try_from(r.fault), self.launcher.hosts, &self.faults)
        else {
            let error = Some(format!("physics asked for a fault this run cannot carry out ({})", r.fault));
            self.on_host(HostEvent::Faulted { host: k, error });
            return;
        };
        if kind == HostFaultKind::Kill {
            h.killed(k);
        }
        if !faults.send(k, hosts::fault_words(kind, r.ms)) {
            self.on_host(HostEvent::Faulted { host: k, error: Some("its fault thread has ended".into()) });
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

/// A robot's process that exited.
struct Ended {
    slot: usize,
    /// When the supervisor saw it, CLOCK_MONOTONIC ns.
    seen_ns: u64,
    /// When the scenario's SIGKILL went out, if it was one.
    killed_ns: Option<u64>,
    leftover: Leftover,
}
