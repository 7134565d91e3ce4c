//! One run on a host: its private iceoryx2 namespace, the services of the
//! robots granted to this host (made as physics makes them,
//! [`swarm_transport::ports::SlotPorts`]), their robot processes, and the
//! bridge between those services and physics ([`super::robots`] keeps the
//! robots themselves): per tick one sealed frame in
//! ([`crate::frame`]: every sense of this host's robots, and physics' orders:
//! start, kill, stop, freeze, thaw) and one out (their commands, READYs,
//! freezes and ends). The frame out goes once every robot asked has
//! answered (a frozen or dead one is not asked), at once when it holds news
//! physics waits for, and after the offer's hold for the commands in hand
//! when some robot is slow (its command follows in a later frame). One
//! thread owns it all and sleeps on the robots' command events, a doorbell
//! the Zenoh callbacks ring and a timer.

use super::robots::{Launch, PortError, Robots, Said};
use super::{Routes, ToBridge};
use crate::frame::{Direction, FrameKey, Opened, Opener, Sealer};
use crate::protocol::{self, HostCount, OfferBody};
use crate::{Mailbox, ZenohError, zenoh_err};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_experiment::config::Wake;
use swarm_transport::namespace::{ConfigError, CreateNamespaceError, CreatePrivateError};
use swarm_transport::ports::{self, SlotPorts, Svc};
use swarm_transport::sys::{DoorbellError, RandomError, TimerError};
use swarm_transport::{self as transport, Lease, Namespace, Secret, sys};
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
    #[error(transparent)]
    Ports(#[from] PortError),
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
    written: foldhash::HashSet<(Item, usize)>,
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
    robots: Robots,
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
            let robots_max = b.robots.len();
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
        let mut slots = Vec::new();
        let port_err = |e: &dyn std::fmt::Display| OpenError::Ports(e.to_string());
        let offer = &args.offer;
        let cmd_wake = swarm_transport::ports::command_event(&node, offer.grants.len()).map_err(|e| port_err(&e))?;
        let wakers = Wakers { bell: sys::Doorbell::new()?, cmd_wake, timer: sys::Timer::new()? };
        let semaphores = offer.grants.iter().any(|g| super::robots::wake_of(offer, g.slot) == Wake::Semaphore);
        let sem_node = match semaphores {
            true => Some(ports::semaphore_node(&config, "bridge").map_err(OpenError::SemaphoreNode)?),
            false => None,
        };
        for g in &offer.grants {
            let sem = sem_node.as_ref().filter(|_| super::robots::wake_of(offer, g.slot) == Wake::Semaphore);
            let ports = SlotPorts::create(&node, sem, g.slot, offer.max_neighbours).map_err(|e| port_err(&e))?;
            slots.push((g.slot, ports));
        }
        ns.tighten();
        let inbox = Mailbox::new(&wakers.bell)?;
        let launch = Launch {
            spec,
            prefix: ns.prefix.clone(),
            root: ns.root.clone(),
            agent: args.agent.clone(),
            allowed: args.allowed.clone(),
            routes: args.routes.clone(),
            reaper: args.reaper.clone(),
            inbox: inbox.clone(),
        };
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
            robots: Robots::new(args.offer.clone(), launch, config, (node, sem_node), slots)?,
            opener: Opener::new(key, Direction::ToHost, host, offer.grants.len(), offer.max_neighbours),
            opened: Opened::default(),
            reply: Reply {
                sealer: Sealer::new(key, Direction::ToPhysics, host),
                written: Default::default(),
                news: false,
                tick: 0,
            },
            out,
            hold_ns: offer.hold_ms.clamp(1, 1000) * 1_000_000,
            hold_until: None,
            inbox,
            count: HostCount::default(),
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
            // Whatever woke it (a timeout too: a wake-up iceoryx2 lost), the
            // command topics of the robots awaited (`Robots::gather`):
            // shared memory each.
            w.cmd_wake.try_wait(|_| {}).map_err(ServeError::Listener)?;
            let cut = self.cut();
            self.robots.gather(cut, &mut self.count)?;
            self.tell()?;
            self.send(&w.timer)?;
        }
    }

    /// Sends the frame being written when it is due: at once if it holds
    /// news, once every robot asked has answered, or when the hold of the
    /// commands in hand is over; then the delayed frames that are due. Arms
    /// the timer for the next of those.
    fn send(&mut self, timer: &sys::Timer) -> Result<(), ServeError> {
        let now = sys::monotonic_ns();
        let waiting = self.robots.waiting();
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

    /// Writes what the robots said into the frame being written.
    fn tell(&mut self) -> Result<(), ServeError> {
        let mut said = std::mem::take(&mut self.robots.said);
        for s in said.drain(..) {
            match s {
                Said::Ready(slot) => self.item(Item::Ready, slot)?.ready(slot),
                Said::Command(slot, c) => self.item(Item::Command, slot)?.command(slot, &c),
                Said::Frozen(slot) => self.item(Item::Frozen, slot)?.frozen(slot),
                Said::Gone(slot) => self.item(Item::Gone, slot)?.gone(slot),
            }
        }
        self.robots.said = said;
        Ok(())
    }

    /// One event from Zenoh or the reaper; `Some` when the run ends here.
    fn on(&mut self, e: ToBridge) -> Result<Option<Option<Query>>, ServeError> {
        match e {
            ToBridge::Frame { bytes, at_ns } => self.frame(&bytes, at_ns)?,
            ToBridge::Exited { pid } => {
                self.robots.exited(pid, &mut self.count);
                self.tell()?;
            }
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
        let robots = &self.robots;
        if self.opener.open(bytes, |slot| robots.has(slot), &mut opened).is_err() {
            self.count.rejected += 1;
            self.opened = opened;
            return Ok(());
        }
        for &(slot, order) in &opened.orders {
            self.robots.order(slot, order, &mut self.count);
        }
        self.tell()?;
        // A partition drops the senses (the orders are the run's own).
        if !opened.senses.is_empty() && !self.cut() {
            self.reply.tick = opened.tick;
            self.hold_until = Some(at_ns + self.hold_ns);
            for (slot, header, range) in &opened.senses {
                self.robots.hand(*slot, *header, &opened.neighbours[range.clone()], at_ns, &mut self.count)?;
            }
        }
        self.opened = opened;
        Ok(())
    }

    /// Ends the run here: stops its robots (SIGKILL after a grace), counts
    /// those still alive, and drops its Zenoh keys and robots' services.
    fn stop_robots(&mut self, w: &Wakers) {
        self.robots.stop_all();
        self.reap_for(Duration::from_secs(2), w);
        for pid in self.robots.alive() {
            sys::signal(pid, libc::SIGKILL);
        }
        self.reap_for(Duration::from_secs(2), w);
        self.count.processes_alive_at_end = self.robots.alive().iter().filter(|p| sys::process_exists(**p)).count();
        self._zenoh.clear();
        self.robots.close();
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
        while !self.robots.alive().is_empty() && Instant::now() < until {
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
                    self.robots.exited(pid, &mut self.count);
                }
            }
        }
    }

    pub(super) fn slot_pids(&self) -> Vec<u32> {
        self.robots.alive()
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
