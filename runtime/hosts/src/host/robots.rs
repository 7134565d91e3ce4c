//! The robots of one run on a host: per granted slot its services (made by
//! the bridge as physics makes them), its robot process and what it was
//! asked. Physics' orders start, kill, stop, freeze and thaw them; each
//! sense goes to its robot; their READYs, commands, freezes and ends are
//! gathered, in order, into [`Said`] items the bridge writes into its frame
//! to physics.

use super::{Allowed, Routes, ToBridge};
use crate::Mailbox;
use crate::codec::CmdFrame;
use crate::protocol::{HostCount, OfferBody};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::prelude::*;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use swarm_core::Neighbour;
use swarm_experiment::config::Wake;
use swarm_transport::ports::{Received, SemSvc, SlotPorts, Svc};
use swarm_transport::sys::{self, RandomError};
use swarm_transport::{self as transport, Activation, CmdKind, HostOrder, RobotNodes, Secret, SenseHeader, SenseKind};

/// A robot's sense or command topic failed, in the words of the code that
/// reads and writes them.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PortError(String);

fn port_err(e: impl std::fmt::Display) -> PortError {
    PortError(e.to_string())
}

/// What a robot said (or what became of it) for the frame to physics.
pub enum Said {
    Ready(usize),
    Command(usize, CmdFrame),
    Frozen(usize),
    Gone(usize),
}

/// How the robots are started: the run's spec file and namespace, the
/// host's programs, and where their exits go.
pub struct Launch {
    pub spec: PathBuf,
    pub prefix: String,
    pub root: PathBuf,
    pub agent: PathBuf,
    pub allowed: Vec<Allowed>,
    pub routes: Routes,
    pub reaper: std::sync::mpsc::Sender<()>,
    pub inbox: Arc<Mailbox<ToBridge>>,
}

/// How slot `slot`'s robot is woken: the host's own swarm-agent as the run
/// says, any other program by socket (`Program::wake`).
pub(super) fn wake_of(offer: &OfferBody, slot: usize) -> Wake {
    let program = offer.grants.iter().find(|g| g.slot == slot).map_or(0, |g| g.program);
    match offer.programs.get(program) {
        Some(Some(_)) => Wake::Socket,
        _ => offer.wake,
    }
}

/// A granted slot's robot process.
struct Robot {
    pid: u32,
    /// The agent's publisher, once its READY proved the local token, and
    /// the proof each of its messages carries
    /// (`swarm_transport::admission::proof`).
    publisher: Option<(UniquePublisherId, u64)>,
    node: Option<RobotNodes>,
    /// Stopped by a scenario's freeze: not waited for.
    frozen: bool,
}

struct Slot {
    ports: SlotPorts,
    robot: Option<Robot>,
    /// A start that waits for the previous process to end: its heading.
    pending: Option<f64>,
    /// The tick of the sense it was handed and has not answered.
    asked: Option<u64>,
    /// When the frame that carried that sense came (this host's clock).
    sensed_ns: u64,
    /// In [`Robots::watch`].
    watched: bool,
}

impl Slot {
    /// Whether a pass must read its command topic: its robot was asked and
    /// has not answered, or has not said READY yet.
    fn awaited(&self) -> bool {
        self.asked.is_some() || self.robot.as_ref().is_some_and(|r| r.publisher.is_none())
    }
}

/// The granted slots and their robots.
pub struct Robots {
    slots: foldhash::HashMap<usize, Slot>,
    /// Every slot, in order.
    order: Vec<usize>,
    offer: OfferBody,
    launch: Launch,
    /// The tokens of this host's robots (physics' are not theirs).
    local: Secret,
    config: iceoryx2::config::Config,
    /// Owns the slots' ports, and the semaphore wake-ups' node if a slot
    /// here wakes by one.
    _nodes: (Node<Svc>, Option<Node<SemSvc>>),
    received: Vec<Received>,
    /// The slots a pass reads ([`Slot::awaited`] when they went in; those
    /// no longer are leave after the pass): a pass reads the robots it
    /// waits for, not every robot of the host. At worst (one answer a
    /// pass) a tick's passes read w²/2 topics for w robots, half of what
    /// reading every robot on every pass did; the command event carries
    /// no id to say who answered.
    watch: Vec<usize>,
    /// Robots asked that have not answered.
    asked: usize,
    /// The next pass reads every robot's topic (set by each frame of
    /// senses): what a robot sent unasked is read once a tick, even while
    /// some robot stays awaited.
    sweep: bool,
    /// What the robots said since the bridge last took it, in order.
    pub said: Vec<Said>,
}

impl Robots {
    /// The robots of `offer`'s slots, whose services `ports` are (made on
    /// `node`), none started yet.
    pub fn new(
        offer: OfferBody,
        launch: Launch,
        config: iceoryx2::config::Config,
        nodes: (Node<Svc>, Option<Node<SemSvc>>),
        ports: Vec<(usize, SlotPorts)>,
    ) -> Result<Robots, RandomError> {
        let slots: foldhash::HashMap<usize, Slot> = ports
            .into_iter()
            .map(|(slot, ports)| {
                (slot, Slot { ports, robot: None, pending: None, asked: None, sensed_ns: 0, watched: false })
            })
            .collect();
        let mut order: Vec<usize> = slots.keys().copied().collect();
        order.sort_unstable();
        Ok(Robots {
            slots,
            order,
            offer,
            launch,
            local: Secret::fresh()?,
            config,
            _nodes: nodes,
            received: Vec::new(),
            watch: Vec::new(),
            asked: 0,
            sweep: false,
            said: Vec::new(),
        })
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether `slot` is granted here.
    pub fn has(&self, slot: usize) -> bool {
        self.slots.contains_key(&slot)
    }

    /// Whether some robot asked has not answered.
    pub fn waiting(&self) -> bool {
        self.asked > 0
    }

    /// Sets what `s`'s robot was asked, keeping the count of robots asked.
    fn ask(asked: &mut usize, s: &mut Slot, tick: Option<u64>) {
        *asked = *asked + tick.is_some() as usize - s.asked.is_some() as usize;
        s.asked = tick;
    }

    /// Puts `slot` (whose state `s` is) among those a pass reads, if it
    /// is awaited.
    fn watch(watch: &mut Vec<usize>, slot: usize, s: &mut Slot) {
        if s.awaited() && !s.watched {
            s.watched = true;
            watch.push(slot);
        }
    }

    /// Hands `slot`'s robot its sense, if it is ready; a sense of a kind it
    /// does not know is counted and dropped.
    pub fn hand(
        &mut self,
        slot: usize,
        mut h: SenseHeader,
        n: &[Neighbour],
        at_ns: u64,
        count: &mut HostCount,
    ) -> Result<(), PortError> {
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        let Some(r) = s.robot.as_ref().filter(|r| r.publisher.is_some()) else { return Ok(()) };
        if SenseKind::try_from(h.kind).is_err() {
            count.rejected += 1;
            return Ok(());
        }
        // The bridge gathers commands as they come: the robot always wakes
        // it, whatever physics asked.
        h.wake = 1;
        // A frozen robot is not waited for (its sense waits for it).
        let asked = (!r.frozen && SenseKind::try_from(h.kind) == Ok(SenseKind::Tick)).then_some(h.tick);
        s.ports.send(h, n.len(), |k| n[k]).map_err(port_err)?;
        Robots::ask(&mut self.asked, s, asked);
        s.sensed_ns = at_ns;
        Robots::watch(&mut self.watch, slot, s);
        self.sweep = true;
        Ok(())
    }

    /// Carries out physics' order for `slot`'s robot.
    pub fn order(&mut self, slot: usize, order: HostOrder, count: &mut HostCount) {
        let Some(s) = self.slots.get_mut(&slot) else { return };
        match order {
            HostOrder::Start { heading } | HostOrder::Restart { heading } => match &s.robot {
                // Its predecessor goes first: the sense topic admits one subscriber.
                Some(r) => {
                    sys::signal(r.pid, libc::SIGKILL);
                    s.pending = Some(heading);
                }
                None => self.spawn(slot, heading, count),
            },
            HostOrder::Kill => {
                // A restart waiting for its predecessor is off too.
                s.pending = None;
                if let Some(r) = &s.robot {
                    sys::signal(r.pid, libc::SIGKILL);
                }
            }
            HostOrder::Stop => {
                s.pending = None;
                if s.robot.is_some() {
                    let _ = s.ports.send(SenseHeader::stop(), 0, |_| Neighbour::default());
                }
            }
            HostOrder::Freeze | HostOrder::Thaw => {
                let freeze = order == HostOrder::Freeze;
                let Some(r) = s.robot.as_mut() else { return };
                sys::signal(r.pid, if freeze { libc::SIGSTOP } else { libc::SIGCONT });
                r.frozen = freeze;
                if freeze {
                    Robots::ask(&mut self.asked, s, None);
                    self.said.push(Said::Frozen(slot));
                }
            }
        }
    }

    /// Starts `slot`'s robot facing `heading`, with a token of this host's.
    fn spawn(&mut self, slot: usize, heading: f64, count: &mut HostCount) {
        let seed = swarm_transport::robot_seed(self.offer.seed, slot);
        let line = Activation { slot, heading, seed, token: self.local.token(slot) }.line();
        let l = &self.launch;
        // The slot's program: checked against the host's own list when the
        // offer was taken.
        let program = self.offer.grants.iter().find(|g| g.slot == slot).map_or(0, |g| g.program);
        let allowed = self.offer.programs.get(program).cloned().flatten().and_then(|argv| {
            let allowed = l.allowed.iter().find(|a| a.argv == argv)?;
            Some((allowed.exe.clone(), argv))
        });
        let mut cmd = match &allowed {
            Some((exe, argv)) => {
                let mut c = std::process::Command::new(exe);
                std::os::unix::process::CommandExt::arg0(&mut c, &argv[0]);
                c.args(&argv[1..]);
                c
            }
            None => std::process::Command::new(&l.agent),
        };
        if std::env::var_os(crate::OWN_ZENOH_RUNTIME).is_some() {
            cmd.env_remove("ZENOH_RUNTIME").env_remove(crate::OWN_ZENOH_RUNTIME);
        }
        cmd.arg("--spec").arg(&l.spec);
        cmd.args(["--prefix", &l.prefix, "--root", &l.root.display().to_string()]);
        cmd.args(["--parent", &std::process::id().to_string()]);
        if wake_of(&self.offer, slot) == Wake::Semaphore {
            cmd.args(["--wake", "semaphore"]);
        }
        cmd.stdin(std::process::Stdio::piped()).stdout(std::process::Stdio::null());
        let spawned = super::spawn_routed(&l.routes, &mut cmd, &l.inbox);
        let _ = l.reaper.send(());
        match spawned {
            Ok(mut child) => {
                count.processes_spawned += 1;
                if let Some(mut stdin) = child.stdin.take() {
                    let _ = stdin.write_all(line.as_bytes());
                }
                let robot = Robot { pid: child.id(), publisher: None, node: None, frozen: false };
                if let Some(s) = self.slots.get_mut(&slot) {
                    s.robot = Some(robot);
                    // Its READY is awaited.
                    Robots::watch(&mut self.watch, slot, s);
                }
            }
            Err(e) => {
                eprintln!("swarm host: run {}: robot {slot} could not start: {e}", self.offer.run);
                self.said.push(Said::Gone(slot));
            }
        }
    }

    /// What the robots awaited published: a READY, then commands (dropped
    /// while `cut`), each into [`Robots::said`]. On a pass that awaits none
    /// (or no more), and on the first after a frame of senses, every
    /// robot's topic is read: what a robot sent unasked (a late command, a
    /// forged one) is read, and counted, within a tick.
    pub fn gather(&mut self, cut: bool, count: &mut HostCount) -> Result<(), PortError> {
        let everyone = self.watch.is_empty() || std::mem::take(&mut self.sweep);
        for k in 0..self.watch.len() {
            self.commands(self.watch[k], cut, count)?;
        }
        let slots = &mut self.slots;
        self.watch.retain(|slot| {
            let Some(s) = slots.get_mut(slot) else { return false };
            s.watched = s.awaited();
            s.watched
        });
        if everyone || self.watch.is_empty() {
            for k in 0..self.order.len() {
                self.commands(self.order[k], cut, count)?;
            }
        }
        Ok(())
    }

    fn commands(&mut self, slot: usize, cut: bool, count: &mut HostCount) -> Result<(), PortError> {
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        self.received.clear();
        s.ports.receive(slot, &mut self.received).map_err(port_err)?;
        let local = &self.local;
        for Received { msg: c, from } in self.received.drain(..) {
            let Some(r) = s.robot.as_mut() else { continue };
            // From the publisher the process proved at READY with its proof;
            // before that, a READY with the sender's own.
            let (owner, proof) = r
                .publisher
                .unwrap_or_else(|| (from, swarm_transport::admission::proof(local.token(slot), slot, from.value())));
            if owner != from || c.proof != proof {
                count.rejected += 1;
                continue;
            }
            match CmdKind::try_from(c.kind) {
                Ok(CmdKind::Ready) if r.publisher.is_none() => {
                    r.publisher = Some((from, proof));
                    r.node = Some(RobotNodes::new(c.node, c.wake_node));
                    self.said.push(Said::Ready(slot));
                }
                Ok(CmdKind::Tick) if r.publisher.is_some() => {
                    if s.asked == Some(c.tick) {
                        Robots::ask(&mut self.asked, s, None);
                    }
                    // A partition drops the commands.
                    if cut {
                        continue;
                    }
                    let now = sys::monotonic_ns();
                    self.said.push(Said::Command(
                        slot,
                        CmdFrame {
                            tick: c.tick,
                            kind: c.kind,
                            command: c.command,
                            compute_ns: c.compute_ns,
                            residence_ns: now.saturating_sub(s.sensed_ns),
                            since_woke_ns: now.saturating_sub(c.woke_ns),
                        },
                    ));
                }
                _ => count.rejected += 1,
            }
        }
        Ok(())
    }

    /// A robot process ended: its node goes, physics hears it, and a start
    /// that waited for it goes ahead.
    pub fn exited(&mut self, pid: u32, count: &mut HostCount) {
        let Some((&slot, s)) = self.slots.iter_mut().find(|(_, s)| s.robot.as_ref().is_some_and(|r| r.pid == pid))
        else {
            return;
        };
        let Some(r) = s.robot.take() else { return };
        Robots::ask(&mut self.asked, s, None);
        let pending = s.pending.take();
        let cleaned = r.node.is_some_and(|nodes| transport::remove_dead_node(&self.config, pid, nodes));
        if !cleaned {
            transport::cleanup_dead_nodes(&self.config);
        }
        self.said.push(Said::Gone(slot));
        if let Some(heading) = pending {
            self.spawn(slot, heading, count);
        }
    }

    /// Robots of the run still running.
    pub fn alive(&self) -> Vec<u32> {
        self.slots.values().filter_map(|s| s.robot.as_ref().map(|r| r.pid)).collect()
    }

    /// Tells every robot that runs to stop.
    pub fn stop_all(&self) {
        for s in self.slots.values() {
            if s.robot.is_some() {
                let _ = s.ports.send(SenseHeader::stop(), 0, |_| Neighbour::default());
            }
        }
    }

    /// Drops every slot's services (before the namespace they live in goes).
    pub fn close(&mut self) {
        self.slots.clear();
        self.watch.clear();
        self.asked = 0;
    }
}
