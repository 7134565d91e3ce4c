//! One run on a host: its private iceoryx2 namespace, the services of the
//! robots granted to this host (made as physics makes them,
//! [`swarm_transport::ports::SlotPorts`]), their robot processes, and the
//! bridge between those services and physics: per tick one sealed frame in
//! ([`crate::frame`]: every sense of this host's robots, and physics' orders:
//! start, kill, stop, freeze, thaw) and one out (their commands, READYs,
//! freezes and ends). The frame out goes once every robot asked has
//! answered (a frozen or dead one is not asked), at once when it holds news
//! physics waits for, and after the offer's hold for the commands in hand
//! when some robot is slow (its command follows in a later frame). One
//! thread owns it all and sleeps on the robots' command events, a doorbell
//! the Zenoh callbacks ring and a timer.

use super::{Routes, ToBridge};
use crate::codec::CmdFrame;
use crate::frame::{Direction, FrameKey, Opened, Opener, Sealer};
use crate::protocol::{self, HostCount, OfferBody};
use crate::{Mailbox, ZenohError, zenoh_err};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_core::Neighbour;
use swarm_experiment::config::Wake;
use swarm_transport::namespace::{ConfigError, CreateNamespaceError, CreatePrivateError};
use swarm_transport::ports::{self, Received, SemSvc, SlotPorts, Svc};
use swarm_transport::sys::{DoorbellError, RandomError, TimerError};
use swarm_transport::{
    self as transport, Activation, CmdKind, HostOrder, Lease, Namespace, RobotNodes, Secret, SenseHeader, SenseKind,
    sys,
};
use zenoh::Wait;
use zenoh::query::Query;

/// Why a bridge could not take its run ([`Bridge::open`]); the offer is
/// refused in these words.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(transparent)]
    Namespace(#[from] CreateNamespaceError),
    #[error(transparent)]
    SpecFile(#[from] CreatePrivateError),
    #[error("{0}")]
    SpecWrite(std::io::Error),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("host's semaphore node: {0:?}")]
    SemaphoreNode(NodeCreationFailure),
    #[error("host node: {0:?}")]
    Node(NodeCreationFailure),
    /// A slot's services, in the words of the code that makes them.
    #[error("{0}")]
    Ports(String),
    #[error(transparent)]
    Doorbell(#[from] DoorbellError),
    #[error(transparent)]
    Timer(#[from] TimerError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error(transparent)]
    Random(#[from] RandomError),
}

/// Why a bridge stopped before its run ended ([`Bridge::serve`]).
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("waitset: {0:?}")]
    WaitSet(WaitSetCreateError),
    #[error("attach: {0:?}")]
    Attach(WaitSetAttachmentError),
    #[error("wait: {0:?}")]
    Wait(WaitSetRunError),
    #[error("command listener: {0:?}")]
    Listener(ListenerWaitError),
    /// A slot's sense or command topic, in the words of the code that reads
    /// and writes them.
    #[error("{0}")]
    Ports(String),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error(transparent)]
    Timer(#[from] TimerError),
}

/// What a Zenoh sample of the run becomes in the bridge's mailbox.
type OnSample = dyn Fn(&Mailbox<ToBridge>, zenoh::sample::Sample) + Send + Sync;

/// What a bridge is given.
pub struct BridgeArgs {
    pub offer: OfferBody,
    pub session: Arc<zenoh::Session>,
    pub agent: PathBuf,
    pub allowed: Vec<super::Allowed>,
    pub key: Secret,
    pub routes: Routes,
    pub reaper: std::sync::mpsc::Sender<()>,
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
}

/// What the bridge's thread sleeps on: the robots' command events and the
/// doorbell of its mailbox (apart from the bridge, which they wake).
pub struct Wakers {
    bell: sys::Doorbell,
    /// Every robot of the run here wakes the bridge on this one event.
    cmd_wake: Listener<Svc>,
    /// When the commands in hand go without the robots yet to answer, and
    /// when the next delayed frame is due.
    timer: sys::Timer,
}

/// What one item of the frame being written is, for the rule that a frame
/// names a slot once per kind (a second one waits for the next frame).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Item {
    Ready,
    Command,
    Frozen,
    Gone,
}

/// The frame to physics being written.
struct Reply {
    sealer: Sealer,
    /// Items were written since the last seal, and which.
    written: HashSet<(Item, usize)>,
    /// It holds news physics waits for (a READY, an end, a freeze): it goes
    /// at once.
    news: bool,
    /// Of the tick of the last frame of senses.
    tick: u64,
}

pub struct Bridge {
    args: BridgeArgs,
    ns: Namespace,
    lease: Option<Lease>,
    config: iceoryx2::config::Config,
    /// Owns the slots' ports, as `_sem_node` the semaphore ones.
    _node: Node<Svc>,
    /// The node of the semaphore wake-ups, if a slot here wakes by one.
    _sem_node: Option<Node<SemSvc>>,
    spec: PathBuf,
    local: Secret,
    slots: HashMap<usize, Slot>,
    inbox: Arc<Mailbox<ToBridge>>,
    count: HostCount,
    opener: Opener,
    opened: Opened,
    reply: Reply,
    out: zenoh::pubsub::Publisher<'static>,
    /// How long the commands in hand wait for robots yet to answer, and
    /// until when this frame's do.
    hold_ns: u64,
    hold_until: Option<u64>,
    received: Vec<Received>,
    cut_until: Option<Instant>,
    delay: Duration,
    /// The number of the last fault carried out (a replay's is not above it).
    pub(super) last_fault: u64,
    /// Frames held by a delay: when each leaves, its bytes.
    delayed: std::collections::VecDeque<(u64, Vec<u8>)>,
    /// Keeps the run's Zenoh subscribers and queryables declared.
    _zenoh: Vec<Box<dyn std::any::Any + Send>>,
}

/// Runs the bridge of an accepted offer; answers the offer (accepted once
/// every service exists, or refused with why). True if the run ended by
/// its supervisor's end (it is over for good: no offer of it is taken
/// again).
pub fn run(args: BridgeArgs, offer: Query) -> bool {
    // An offer whose supervisor is not there (a replayed one, or one for a
    // run that is over) is refused: its bridge would wait for an end that
    // never comes.
    let supervisor = protocol::supervisor_key(&args.offer.run);
    let present = args.session.liveliness().get(&supervisor).timeout(Duration::from_secs(2)).wait();
    if !present.is_ok_and(|r| r.recv().is_ok()) {
        super::answer(&offer, &protocol::Answer::Refused("no supervisor of the run is there".into()));
        return false;
    }
    match Bridge::open(args) {
        Ok((mut b, w)) => {
            let robots_max = b.slots.len();
            super::answer(&offer, &protocol::Answer::Accepted { robots_max });
            drop(offer);
            let query = b.serve(&w).unwrap_or_else(|e| {
                eprintln!("swarm host: run {}: {e}", b.args.offer.run);
                None
            });
            b.stop_robots(&w);
            // Its listener goes before the namespace it lives in.
            drop(w);
            let ended = query.is_some();
            b.finish(query);
            ended
        }
        Err(e) => {
            super::answer(&offer, &protocol::Answer::Refused(e.to_string()));
            false
        }
    }
}

/// How slot `slot`'s robot is woken: the host's own swarm-agent as the run
/// says, any other program by socket (`Program::wake`).
fn wake_of(offer: &OfferBody, slot: usize) -> Wake {
    let program = offer.grants.iter().find(|g| g.slot == slot).map_or(0, |g| g.program);
    match offer.programs.get(program) {
        Some(Some(_)) => Wake::Socket,
        _ => offer.wake,
    }
}

impl Bridge {
    fn open(args: BridgeArgs) -> Result<(Bridge, Wakers), OpenError> {
        let (ns, lease) = Namespace::create(&transport::runs_root(), std::process::id())?;
        let spec = ns.files().join("robot.json");
        transport::create_private(&spec)?.write_all(args.offer.spec.as_bytes()).map_err(OpenError::SpecWrite)?;
        let config = ns.config()?;
        let node = NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(OpenError::Node)?;
        let mut slots = HashMap::new();
        let port_err = |e: &dyn std::fmt::Display| OpenError::Ports(e.to_string());
        let offer = &args.offer;
        let cmd_wake = swarm_transport::ports::command_event(&node, offer.grants.len()).map_err(|e| port_err(&e))?;
        let wakers = Wakers { bell: sys::Doorbell::new()?, cmd_wake, timer: sys::Timer::new()? };
        let sem_node = match offer.grants.iter().any(|g| wake_of(offer, g.slot) == Wake::Semaphore) {
            true => Some(ports::semaphore_node(&config, "bridge").map_err(OpenError::SemaphoreNode)?),
            false => None,
        };
        for g in &offer.grants {
            let sem = sem_node.as_ref().filter(|_| wake_of(offer, g.slot) == Wake::Semaphore);
            let ports = SlotPorts::create(&node, sem, g.slot, offer.max_neighbours).map_err(|e| port_err(&e))?;
            slots.insert(g.slot, Slot { ports, robot: None, pending: None, asked: None, sensed_ns: 0 });
        }
        ns.tighten();
        let inbox = Mailbox::new(&wakers.bell)?;
        let key = FrameKey::new(&args.key, &offer.run, offer.tag);
        let host = offer.host as u32;
        let out = args
            .session
            .declare_publisher(protocol::frames_key(&offer.run, offer.host, false))
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(zenoh_err("frame publisher"))?;
        let mut b = Bridge {
            ns,
            lease: Some(lease),
            config,
            _node: node,
            _sem_node: sem_node,
            spec,
            local: Secret::fresh()?,
            opener: Opener::new(key, Direction::ToHost, host, offer.grants.len(), offer.max_neighbours),
            opened: Opened::default(),
            reply: Reply {
                sealer: Sealer::new(key, Direction::ToPhysics, host),
                written: HashSet::new(),
                news: false,
                tick: 0,
            },
            out,
            hold_ns: offer.hold_ms.clamp(1, 1000) * 1_000_000,
            hold_until: None,
            slots,
            inbox,
            count: HostCount::default(),
            received: Vec::new(),
            _zenoh: Vec::new(),
            cut_until: None,
            last_fault: 0,
            delay: Duration::ZERO,
            delayed: Default::default(),
            args,
        };
        b.declare()?;
        Ok((b, wakers))
    }

    /// The run's keys: physics' frames, the supervisor coming and going,
    /// the end, faults.
    fn declare(&mut self) -> Result<(), ZenohError> {
        let run = self.args.offer.run.clone();
        let s = self.args.session.clone();
        let most = self.opener.max_bytes();
        let post = |f: Box<OnSample>| {
            let inbox = self.inbox.clone();
            move |sample| f(&inbox, sample)
        };
        let frames = s
            .declare_subscriber(protocol::frames_key(&run, self.args.offer.host, true))
            .callback(post(Box::new(move |inbox, sample| {
                let bytes = sample.payload();
                if bytes.len() > most {
                    return inbox.post(ToBridge::Rejected);
                }
                inbox.post(ToBridge::Frame { bytes: bytes.to_bytes().into_owned(), at_ns: sys::monotonic_ns() })
            })))
            .wait()
            .map_err(zenoh_err("frame subscriber"))?;
        let supervisor = s
            .liveliness()
            .declare_subscriber(protocol::supervisor_key(&run))
            .history(true)
            .callback(post(Box::new(|inbox, sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    inbox.post(ToBridge::End(None));
                }
            })))
            .wait()
            .map_err(zenoh_err("supervisor liveliness"))?;
        let inbox = self.inbox.clone();
        let end = s
            .declare_queryable(protocol::end_key(&run))
            .callback(move |q| inbox.post(ToBridge::End(Some(q))))
            .wait()
            .map_err(zenoh_err("end queryable"))?;
        let inbox = self.inbox.clone();
        let fault = s
            .declare_queryable(protocol::fault_key(&run))
            .callback(move |q| inbox.post(ToBridge::Fault(q)))
            .wait()
            .map_err(zenoh_err("fault queryable"))?;
        // Last: the supervisor sees the host hold the run once it can take
        // robots, and sees it go when the daemon or its link dies.
        let here = s
            .liveliness()
            .declare_token(protocol::host_key(&run, self.args.offer.tag))
            .wait()
            .map_err(zenoh_err("host liveliness"))?;
        self._zenoh = vec![Box::new(here), Box::new(frames), Box::new(supervisor), Box::new(end), Box::new(fault)];
        Ok(())
    }

    /// Until the run ends: frames in, senses out to the robots, their
    /// commands gathered into frames back, robots started and reaped.
    /// Returns the supervisor's end query, if it asked.
    fn serve(&mut self, w: &Wakers) -> Result<Option<Query>, ServeError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(ServeError::WaitSet)?;
        let _cmds = waitset.attach_notification(&w.cmd_wake).map_err(ServeError::Attach)?;
        let _bell = waitset.attach_notification(&w.bell).map_err(ServeError::Attach)?;
        let _timer = waitset.attach_notification(&w.timer).map_err(ServeError::Attach)?;
        let mut events = Vec::new();
        let mut slots: Vec<usize> = self.slots.keys().copied().collect();
        slots.sort_unstable();
        loop {
            waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::from_millis(200))
                .map_err(ServeError::Wait)?;
            w.bell.clear();
            self.inbox.drain(&mut events);
            for e in std::mem::take(&mut events) {
                if let Some(end) = self.on(e)? {
                    return Ok(end);
                }
            }
            // Whatever woke it (a timeout too: a wake-up iceoryx2 lost), every
            // robot's command topic: shared memory each.
            w.cmd_wake.try_wait(|_| {}).map_err(ServeError::Listener)?;
            for &slot in &slots {
                self.commands(slot)?;
            }
            self.send(&w.timer)?;
        }
    }

    /// Sends the frame being written when it is due: at once if it holds
    /// news, once every robot asked has answered, or when the hold of the
    /// commands in hand is over; then the delayed frames that are due. Arms
    /// the timer for the next of those.
    fn send(&mut self, timer: &sys::Timer) -> Result<(), ServeError> {
        let now = sys::monotonic_ns();
        let waiting = self.slots.values().any(|s| s.asked.is_some());
        let held_out = self.hold_until.is_some_and(|t| now >= t);
        if held_out {
            self.hold_until = waiting.then_some(now + self.hold_ns);
        }
        if !waiting {
            self.hold_until = None;
        }
        if !self.reply.written.is_empty() && (self.reply.news || !waiting || held_out) {
            self.seal()?;
        }
        while let Some((due, _)) = self.delayed.front()
            && *due <= now
        {
            let Some((_, bytes)) = self.delayed.pop_front() else { break };
            self.out.put(bytes).wait().map_err(zenoh_err("send frame"))?;
        }
        let next = self.delayed.front().map(|d| d.0).into_iter().chain(self.hold_until).min();
        // Re-arming clears an expiry nobody read: with no deadline, far away.
        timer.fire_at(next.unwrap_or(now + 3_600_000_000_000))?;
        Ok(())
    }

    /// Seals the frame being written and sends it (after the delay in force).
    fn seal(&mut self) -> Result<(), ServeError> {
        let r = &mut self.reply;
        r.sealer.set_tick(r.tick);
        let bytes = r.sealer.seal();
        r.written.clear();
        r.news = false;
        let delay = self.delay.as_nanos() as u64;
        if delay > 0 || !self.delayed.is_empty() {
            // In order: a frame never overtakes one held by a longer delay
            // (physics would refuse the held one as a replay).
            let due = (sys::monotonic_ns() + delay).max(self.delayed.back().map_or(0, |d| d.0));
            self.delayed.push_back((due, bytes));
        } else {
            self.out.put(bytes).wait().map_err(zenoh_err("send frame"))?;
        }
        Ok(())
    }

    /// The frame being written, with room for `item` of `slot` (a frame
    /// names a slot once per kind: one that has it goes first).
    fn item(&mut self, item: Item, slot: usize) -> Result<&mut Sealer, ServeError> {
        if self.reply.written.contains(&(item, slot)) {
            self.seal()?;
        }
        if self.reply.written.is_empty() {
            self.reply.sealer.begin(self.reply.tick);
        }
        self.reply.written.insert((item, slot));
        if item != Item::Command {
            self.reply.news = true;
        }
        Ok(&mut self.reply.sealer)
    }

    /// One event from Zenoh or the reaper; `Some` when the run ends here.
    fn on(&mut self, e: ToBridge) -> Result<Option<Option<Query>>, ServeError> {
        match e {
            ToBridge::Frame { bytes, at_ns } => self.frame(&bytes, at_ns)?,
            ToBridge::Exited { pid } => self.exited(pid)?,
            ToBridge::Rejected => self.count.rejected += 1,
            ToBridge::Fault(q) => super::fault::apply(self, q),
            ToBridge::End(q) => {
                if let Some(q) = &q
                    && !self.signed(q, "end")
                {
                    self.count.rejected += 1;
                    return Ok(None);
                }
                return Ok(Some(q));
            }
        }
        Ok(None)
    }

    /// Whether query `q` carries `what`'s MAC for this run under the host key.
    pub(super) fn signed(&self, q: &Query, what: &str) -> bool {
        let mac = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let msg = format!("{what} {}", self.args.offer.run);
        protocol::verify(&self.args.key, msg.as_bytes(), &String::from_utf8_lossy(&mac))
    }

    /// A frame from physics: checked whole (its seal, sequence, size and
    /// slots) before anything in it is done; then its orders, then its
    /// senses, each handed to its robot.
    fn frame(&mut self, bytes: &[u8], at_ns: u64) -> Result<(), ServeError> {
        let mut opened = std::mem::take(&mut self.opened);
        let slots = &self.slots;
        if self.opener.open(bytes, |slot| slots.contains_key(&slot), &mut opened).is_err() {
            self.count.rejected += 1;
            self.opened = opened;
            return Ok(());
        }
        for &(slot, order) in &opened.orders {
            self.order(slot, order)?;
        }
        // A partition drops the senses (the orders are the run's own).
        if !opened.senses.is_empty() && !self.cut() {
            self.reply.tick = opened.tick;
            self.hold_until = Some(at_ns + self.hold_ns);
            for (slot, header, range) in &opened.senses {
                self.hand(*slot, *header, &opened.neighbours[range.clone()], at_ns)?;
            }
        }
        self.opened = opened;
        Ok(())
    }

    /// Hands `slot`'s robot its sense, if it is ready.
    fn hand(&mut self, slot: usize, mut h: SenseHeader, n: &[Neighbour], at_ns: u64) -> Result<(), ServeError> {
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        let Some(r) = s.robot.as_ref().filter(|r| r.publisher.is_some()) else { return Ok(()) };
        if SenseKind::try_from(h.kind).is_err() {
            self.count.rejected += 1;
            return Ok(());
        }
        // The bridge gathers commands as they come: the robot always wakes
        // it, whatever physics asked.
        h.wake = 1;
        // A frozen robot is not waited for (its sense waits for it).
        s.asked = (!r.frozen && SenseKind::try_from(h.kind) == Ok(SenseKind::Tick)).then_some(h.tick);
        s.sensed_ns = at_ns;
        s.ports.send(h, n.len(), |k| n[k]).map_err(|e| ServeError::Ports(e.to_string()))
    }

    /// Carries out physics' order for `slot`'s robot.
    fn order(&mut self, slot: usize, order: HostOrder) -> Result<(), ServeError> {
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        match order {
            HostOrder::Start { heading } | HostOrder::Restart { heading } => match &s.robot {
                // Its predecessor goes first: the sense topic admits one subscriber.
                Some(r) => {
                    sys::signal(r.pid, libc::SIGKILL);
                    s.pending = Some(heading);
                }
                None => self.spawn(slot, heading)?,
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
                    let stop = transport::SenseHeader::stop();
                    let _ = s.ports.send(stop, 0, |_| Neighbour::default());
                }
            }
            HostOrder::Freeze | HostOrder::Thaw => {
                let freeze = order == HostOrder::Freeze;
                let Some(r) = s.robot.as_mut() else { return Ok(()) };
                sys::signal(r.pid, if freeze { libc::SIGSTOP } else { libc::SIGCONT });
                r.frozen = freeze;
                if freeze {
                    s.asked = None;
                    self.item(Item::Frozen, slot)?.frozen(slot);
                }
            }
        }
        Ok(())
    }

    /// Starts `slot`'s robot facing `heading`, with a token of this host's.
    fn spawn(&mut self, slot: usize, heading: f64) -> Result<(), ServeError> {
        let seed = swarm_transport::robot_seed(self.args.offer.seed, slot);
        let line = Activation { slot, heading, seed, token: self.local.token(slot) }.line();
        // The slot's program: checked against the host's own list when the
        // offer was taken.
        let program = self.args.offer.grants.iter().find(|g| g.slot == slot).map_or(0, |g| g.program);
        let allowed = self.args.offer.programs.get(program).cloned().flatten().and_then(|argv| {
            let allowed = self.args.allowed.iter().find(|a| a.argv == argv)?;
            Some((allowed.exe.clone(), argv))
        });
        let mut cmd = match &allowed {
            Some((exe, argv)) => {
                let mut c = std::process::Command::new(exe);
                std::os::unix::process::CommandExt::arg0(&mut c, &argv[0]);
                c.args(&argv[1..]);
                c
            }
            None => std::process::Command::new(&self.args.agent),
        };
        cmd.arg("--spec").arg(&self.spec);
        cmd.args(["--prefix", &self.ns.prefix, "--root", &self.ns.root.display().to_string()]);
        cmd.args(["--parent", &std::process::id().to_string()]);
        if wake_of(&self.args.offer, slot) == Wake::Semaphore {
            cmd.args(["--wake", "semaphore"]);
        }
        cmd.stdin(std::process::Stdio::piped()).stdout(std::process::Stdio::null());
        let spawned = super::spawn_routed(&self.args.routes, &mut cmd, &self.inbox);
        let _ = self.args.reaper.send(());
        match spawned {
            Ok(mut child) => {
                self.count.processes_spawned += 1;
                if let Some(mut stdin) = child.stdin.take() {
                    let _ = stdin.write_all(line.as_bytes());
                }
                let robot = Robot { pid: child.id(), publisher: None, node: None, frozen: false };
                if let Some(s) = self.slots.get_mut(&slot) {
                    s.robot = Some(robot);
                }
            }
            Err(e) => {
                eprintln!("swarm host: run {}: robot {slot} could not start: {e}", self.args.offer.run);
                self.item(Item::Gone, slot)?.gone(slot);
            }
        }
        Ok(())
    }

    /// What `slot`'s robot published: its READY, then its commands, each
    /// into the frame to physics.
    fn commands(&mut self, slot: usize) -> Result<(), ServeError> {
        let cut = self.cut();
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        self.received.clear();
        s.ports.receive(slot, &mut self.received).map_err(|e| ServeError::Ports(e.to_string()))?;
        let local = &self.local;
        let mut items = Vec::new();
        for Received { msg: c, from } in self.received.drain(..) {
            let Some(r) = s.robot.as_mut() else { continue };
            // From the publisher the process proved at READY with its proof;
            // before that, a READY with the sender's own.
            let (owner, proof) = r
                .publisher
                .unwrap_or_else(|| (from, swarm_transport::admission::proof(local.token(slot), slot, from.value())));
            if owner != from || c.proof != proof {
                self.count.rejected += 1;
                continue;
            }
            match CmdKind::try_from(c.kind) {
                Ok(CmdKind::Ready) if r.publisher.is_none() => {
                    r.publisher = Some((from, proof));
                    r.node = Some(RobotNodes::new(c.node, c.wake_node));
                    items.push(None);
                }
                Ok(CmdKind::Tick) if r.publisher.is_some() => {
                    if s.asked == Some(c.tick) {
                        s.asked = None;
                    }
                    // A partition drops the commands.
                    if cut {
                        continue;
                    }
                    let now = sys::monotonic_ns();
                    items.push(Some(CmdFrame {
                        tick: c.tick,
                        kind: c.kind,
                        command: c.command,
                        compute_ns: c.compute_ns,
                        residence_ns: now.saturating_sub(s.sensed_ns),
                        since_woke_ns: now.saturating_sub(c.woke_ns),
                    }));
                }
                _ => self.count.rejected += 1,
            }
        }
        for item in items {
            match item {
                None => self.item(Item::Ready, slot)?.ready(slot),
                Some(c) => self.item(Item::Command, slot)?.command(slot, &c),
            }
        }
        Ok(())
    }

    /// A robot process ended: its node goes, physics hears it, and a start
    /// that waited for it goes ahead.
    fn exited(&mut self, pid: u32) -> Result<(), ServeError> {
        let Some((&slot, s)) = self.slots.iter_mut().find(|(_, s)| s.robot.as_ref().is_some_and(|r| r.pid == pid))
        else {
            return Ok(());
        };
        let Some(r) = s.robot.take() else { return Ok(()) };
        s.asked = None;
        let pending = s.pending.take();
        let cleaned = r.node.is_some_and(|nodes| transport::remove_dead_node(&self.config, pid, nodes));
        if !cleaned {
            transport::cleanup_dead_nodes(&self.config);
        }
        self.item(Item::Gone, slot)?.gone(slot);
        if let Some(heading) = pending {
            self.spawn(slot, heading)?;
        }
        Ok(())
    }

    /// Robots of the run still running.
    fn alive(&self) -> Vec<u32> {
        self.slots.values().filter_map(|s| s.robot.as_ref().map(|r| r.pid)).collect()
    }

    /// Ends the run here: stops its robots (SIGKILL after a grace), counts
    /// those still alive, and drops its Zenoh keys and robots' services.
    fn stop_robots(&mut self, w: &Wakers) {
        for s in self.slots.values() {
            if s.robot.is_some() {
                let _ = s.ports.send(transport::SenseHeader::stop(), 0, |_| Neighbour::default());
            }
        }
        self.reap_for(Duration::from_secs(2), w);
        for pid in self.alive() {
            sys::signal(pid, libc::SIGKILL);
        }
        self.reap_for(Duration::from_secs(2), w);
        self.count.processes_alive_at_end = self.alive().iter().filter(|p| sys::process_exists(**p)).count();
        self._zenoh.clear();
        self.slots.clear();
    }

    /// Removes the run's namespace (every port of it gone first) and
    /// answers the supervisor's end query with the host's account.
    fn finish(&mut self, query: Option<Query>) {
        self.ns.remove();
        if let Some(l) = self.lease.take() {
            l.release();
        }
        if let Some(q) = query {
            let text = serde_json::to_string(&self.count).unwrap_or_default();
            let _ = q.reply(q.key_expr().clone(), text).wait();
        }
    }

    /// Handles robots' exits for at most `within`, until none is left.
    fn reap_for(&mut self, within: Duration, w: &Wakers) {
        let until = Instant::now() + within;
        let mut events = Vec::new();
        while !self.alive().is_empty() && Instant::now() < until {
            let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<Svc>();
            let Ok(waitset) = waitset else { return };
            let Ok(_g) = waitset.attach_notification(&w.bell) else { return };
            let left = until.saturating_duration_since(Instant::now());
            let _ = waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, left);
            w.bell.clear();
            self.inbox.drain(&mut events);
            for e in events.drain(..) {
                if let ToBridge::Exited { pid } = e {
                    // The run is over: nobody to tell.
                    let _ = self.exited(pid);
                }
            }
        }
    }

    pub(super) fn slot_pids(&self) -> Vec<u32> {
        self.alive()
    }

    pub(super) fn run(&self) -> &str {
        &self.args.offer.run
    }

    pub(super) fn key(&self) -> &Secret {
        &self.args.key
    }

    pub(super) fn tag(&self) -> u64 {
        self.args.offer.tag
    }

    pub(super) fn reject(&mut self) {
        self.count.rejected += 1;
    }

    /// A partition: senses and commands are dropped both ways until then.
    pub(super) fn cut_for(&mut self, d: Duration) {
        self.cut_until = Some(Instant::now() + d);
    }

    /// Each command waits `d` before it leaves (0: none).
    pub(super) fn delay(&mut self, d: Duration) {
        self.delay = d;
    }

    fn cut(&mut self) -> bool {
        match self.cut_until {
            Some(t) if Instant::now() < t => true,
            Some(_) => {
                self.cut_until = None;
                false
            }
            None => false,
        }
    }
}
