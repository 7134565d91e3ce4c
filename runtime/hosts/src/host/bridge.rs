//! One run on a host: its private iceoryx2 namespace, the services of the
//! robots granted to this host (made as physics makes them,
//! [`swarm_transport::ports::SlotPorts`]), their `swarm-agent` processes, and
//! the bridge between those services and the run's Zenoh keys. One thread
//! owns it all and sleeps on the robots' command events and a doorbell the
//! Zenoh callbacks ring.

use super::{Routes, ToBridge};
use crate::codec::{self, CmdFrame};
use crate::protocol::{self, HostCount, OfferBody, StartRequest};
use crate::{Mailbox, ZenohError, zenoh_err};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_core::Neighbour;
use swarm_transport::namespace::{ConfigError, CreateNamespaceError, CreatePrivateError};
use swarm_transport::ports::{Received, SlotPorts, Svc, receive_cmd, send_sense};
use swarm_transport::sys::{DoorbellError, RandomError, TimerError};
use swarm_transport::{self as transport, Activation, CmdKind, Lease, Namespace, Secret, SenseKind, sys};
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
    /// Its relay's liveliness nonce: when that relay goes, so does the robot.
    relay: u64,
    /// The agent's publisher, once its READY carried the local token.
    publisher: Option<UniquePublisherId>,
    node: Option<u128>,
    /// Declared once the robot is ready: its relay ends when it goes.
    _alive: Option<zenoh::liveliness::LivelinessToken>,
    /// The relay's start request, answered at READY.
    starting: Option<Query>,
}

struct Slot {
    sense: Publisher<Svc, [Neighbour], transport::SenseHeader>,
    wake: Notifier<Svc>,
    cmd: Subscriber<Svc, transport::CmdMsg, ()>,
    /// The token the relay must show (from the offer).
    token: u64,
    robot: Option<Robot>,
    /// A start that waits for the previous process to be cleaned up.
    pending: Option<(StartRequest, Query)>,
    /// When the bridge published the last sense (this host's clock).
    sensed_ns: u64,
    cmd_out: zenoh::pubsub::Publisher<'static>,
}

/// What the bridge's thread sleeps on: the robots' command events and the
/// doorbell of its mailbox (apart from the bridge, which they wake).
pub struct Wakers {
    bell: sys::Doorbell,
    /// Every robot of the run here wakes the bridge on this one event.
    cmd_wake: Listener<Svc>,
    /// When the next delayed command is due.
    timer: sys::Timer,
}

pub struct Bridge {
    args: BridgeArgs,
    ns: Namespace,
    lease: Option<Lease>,
    config: iceoryx2::config::Config,
    node: Node<Svc>,
    spec: PathBuf,
    local: Secret,
    slots: HashMap<usize, Slot>,
    inbox: Arc<Mailbox<ToBridge>>,
    count: HostCount,
    neighbours: Vec<Neighbour>,
    received: Vec<Received>,
    cut_until: Option<Instant>,
    delay: Duration,
    /// The number of the last fault carried out (a replay's is not above it).
    pub(super) last_fault: u64,
    /// Commands held by a delay: when each leaves, its slot, its bytes.
    delayed: std::collections::VecDeque<(u64, usize, Vec<u8>)>,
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

/// The slot a run key names (`swarm/<run>/<slot>/...`).
fn slot_of(key: &str) -> Option<usize> {
    key.split('/').nth(2)?.parse().ok()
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
        let cmd_wake =
            swarm_transport::ports::command_event(&node, args.offer.grants.len()).map_err(|e| port_err(&e))?;
        let wakers = Wakers { bell: sys::Doorbell::new()?, cmd_wake, timer: sys::Timer::new()? };
        for g in &args.offer.grants {
            let ports = SlotPorts::create(&node, g.slot, args.offer.max_neighbours).map_err(|e| port_err(&e))?;
            let cmd_out = args
                .session
                .declare_publisher(protocol::cmd_key(&args.offer.run, g.slot))
                .express(true)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(zenoh_err("command publisher"))?;
            let SlotPorts { sense, wake, cmd } = ports;
            let slot = Slot { sense, wake, cmd, token: g.token, robot: None, pending: None, sensed_ns: 0, cmd_out };
            slots.insert(g.slot, slot);
        }
        ns.tighten();
        let inbox = Mailbox::new(&wakers.bell)?;
        let mut b = Bridge {
            ns,
            lease: Some(lease),
            config,
            node,
            spec,
            local: Secret::fresh()?,
            slots,
            inbox,
            count: HostCount::default(),
            neighbours: Vec::new(),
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

    /// The run's keys: senses, starts, relays and the supervisor coming and
    /// going, the end, faults.
    fn declare(&mut self) -> Result<(), ZenohError> {
        let run = self.args.offer.run.clone();
        let s = self.args.session.clone();
        let max = codec::max_sense_bytes(self.args.offer.max_neighbours);
        let post = |f: Box<OnSample>| {
            let inbox = self.inbox.clone();
            move |sample| f(&inbox, sample)
        };
        let sense = s
            .declare_subscriber(format!("swarm/{run}/*/sense"))
            .callback(post(Box::new(move |inbox, sample| {
                let bytes = sample.payload();
                match slot_of(sample.key_expr().as_str()) {
                    Some(slot) if bytes.len() <= max => inbox.post(ToBridge::Sense {
                        slot,
                        bytes: bytes.to_bytes().into_owned(),
                        at_ns: sys::monotonic_ns(),
                    }),
                    _ => inbox.post(ToBridge::Rejected),
                }
            })))
            .wait()
            .map_err(zenoh_err("sense subscriber"))?;
        let relays = s
            .liveliness()
            .declare_subscriber(format!("swarm/{run}/*/relay/*"))
            .callback(post(Box::new(|inbox, sample| {
                let key = sample.key_expr().as_str();
                let nonce = key.rsplit('/').next().and_then(|n| u64::from_str_radix(n, 16).ok());
                if sample.kind() == zenoh::sample::SampleKind::Delete
                    && let (Some(slot), Some(nonce)) = (slot_of(key), nonce)
                {
                    inbox.post(ToBridge::RelayGone { slot, nonce });
                }
            })))
            .wait()
            .map_err(zenoh_err("relay liveliness"))?;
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
        let starts = s
            .declare_queryable(format!("swarm/{run}/*/start"))
            .callback(move |q| match slot_of(q.key_expr().as_str()) {
                Some(slot) => inbox.post(ToBridge::Start { slot, query: q }),
                None => inbox.post(ToBridge::Rejected),
            })
            .wait()
            .map_err(zenoh_err("start queryable"))?;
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
        self._zenoh = vec![
            Box::new(here),
            Box::new(sense),
            Box::new(relays),
            Box::new(supervisor),
            Box::new(starts),
            Box::new(end),
            Box::new(fault),
        ];
        Ok(())
    }

    /// Until the run ends: senses in, commands out, robots started and
    /// reaped. Returns the supervisor's end query, if it asked.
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
            // Whatever woke it (a timeout too: a wake-up iceoryx2 lost), every
            // robot's command topic: a few of them, shared memory each.
            w.cmd_wake.try_wait(|_| {}).map_err(ServeError::Listener)?;
            for &slot in &slots {
                self.commands(slot)?;
            }
            w.bell.clear();
            self.inbox.drain(&mut events);
            for e in std::mem::take(&mut events) {
                if let Some(end) = self.on(e)? {
                    return Ok(end);
                }
            }
            self.send_delayed(&w.timer)?;
        }
    }

    /// Sends the delayed commands that are due; arms the timer for the next.
    fn send_delayed(&mut self, timer: &sys::Timer) -> Result<(), ServeError> {
        let now = sys::monotonic_ns();
        while let Some((due, slot, _)) = self.delayed.front()
            && *due <= now
        {
            let slot = *slot;
            let Some((_, _, bytes)) = self.delayed.pop_front() else { break };
            if let Some(s) = self.slots.get(&slot) {
                s.cmd_out.put(bytes).wait().map_err(zenoh_err("send command"))?;
            }
        }
        if let Some((due, ..)) = self.delayed.front() {
            timer.fire_at(*due)?;
        }
        Ok(())
    }

    /// One event from Zenoh or the reaper; `Some` when the run ends here.
    fn on(&mut self, e: ToBridge) -> Result<Option<Option<Query>>, ServeError> {
        match e {
            ToBridge::Sense { slot, bytes, at_ns } => self.sense(slot, &bytes, at_ns)?,
            ToBridge::Start { slot, query } => self.start(slot, query),
            ToBridge::RelayGone { slot, nonce } => {
                if let Some(r) = self.slots.get(&slot).and_then(|s| s.robot.as_ref()).filter(|r| r.relay == nonce) {
                    sys::signal(r.pid, libc::SIGKILL);
                }
            }
            ToBridge::Exited { pid } => self.exited(pid),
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

    fn sense(&mut self, slot: usize, bytes: &[u8], at_ns: u64) -> Result<(), ServeError> {
        let max = self.args.offer.max_neighbours;
        if self.cut() {
            return Ok(());
        }
        let Some(s) = self.slots.get_mut(&slot) else {
            self.count.rejected += 1;
            return Ok(());
        };
        let mut h = match codec::decode_sense(bytes, max, &mut self.neighbours) {
            Ok(h) => h,
            Err(_) => {
                self.count.rejected += 1;
                return Ok(());
            }
        };
        if SenseKind::try_from(h.kind).is_err() {
            self.count.rejected += 1;
            return Ok(());
        }
        // The bridge reads commands as they come (it forwards them at once):
        // the robot always wakes it, whatever physics asked.
        h.wake = 1;
        s.sensed_ns = at_ns;
        let n = &self.neighbours;
        send_sense(&s.sense, &s.wake, h, n.len(), |k| n[k]).map_err(|e| ServeError::Ports(e.to_string()))
    }

    /// A relay asks for its robot: the token must be the slot's.
    fn start(&mut self, slot: usize, query: Query) {
        let req: Option<StartRequest> = query.payload().and_then(|p| protocol::parse(&p.to_bytes(), "start").ok());
        let Some((s, req)) = self.slots.get_mut(&slot).zip(req).filter(|(s, r)| s.token == r.token) else {
            self.count.rejected += 1;
            let _ = query.reply_err("not a robot of this run on this host").wait();
            return;
        };
        if let Some(r) = &s.robot {
            // Its predecessor goes first: the sense topic admits one subscriber.
            sys::signal(r.pid, libc::SIGKILL);
            s.pending = Some((req, query));
            return;
        }
        self.spawn(slot, req, query);
    }

    fn spawn(&mut self, slot: usize, req: StartRequest, query: Query) {
        let heading = f64::from_bits(req.heading_bits);
        let line = Activation { slot, heading, token: self.local.token(slot) }.line();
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
        cmd.stdin(std::process::Stdio::piped()).stdout(std::process::Stdio::null());
        let spawned = super::spawn_routed(&self.args.routes, &mut cmd, &self.inbox);
        let _ = self.args.reaper.send(());
        match spawned {
            Ok(mut child) => {
                self.count.processes_spawned += 1;
                if let Some(mut stdin) = child.stdin.take() {
                    let _ = stdin.write_all(line.as_bytes());
                }
                let robot = Robot {
                    pid: child.id(),
                    relay: req.relay,
                    publisher: None,
                    node: None,
                    _alive: None,
                    starting: Some(query),
                };
                if let Some(s) = self.slots.get_mut(&slot) {
                    s.robot = Some(robot);
                }
            }
            Err(e) => {
                let _ = query.reply_err(format!("the robot could not start: {e}")).wait();
            }
        }
    }

    /// What `slot`'s robot published: its READY, then its commands, each
    /// sent on to the relay at once.
    fn commands(&mut self, slot: usize) -> Result<(), ServeError> {
        let cut = self.cut();
        let delay = self.delay.as_nanos() as u64;
        let Some(s) = self.slots.get_mut(&slot) else { return Ok(()) };
        self.received.clear();
        receive_cmd(&s.cmd, slot, &mut self.received).map_err(|e| ServeError::Ports(e.to_string()))?;
        let token = self.local.token(slot);
        for Received { msg: c, from } in self.received.drain(..) {
            let Some(r) = s.robot.as_mut() else { continue };
            if c.token != token {
                self.count.rejected += 1;
                continue;
            }
            match CmdKind::try_from(c.kind) {
                Ok(CmdKind::Ready) => {
                    r.publisher = Some(from);
                    r.node = Some(c.node);
                    let run = &self.args.offer.run;
                    let alive = self.args.session.liveliness().declare_token(protocol::robot_key(run, slot)).wait();
                    r._alive = alive.ok();
                    if let Some(q) = r.starting.take() {
                        let _ = q.reply(q.key_expr().clone(), "ready").wait();
                    }
                }
                Ok(CmdKind::Tick) if r.publisher == Some(from) => {
                    let now = sys::monotonic_ns();
                    let frame = CmdFrame {
                        tick: c.tick,
                        kind: c.kind,
                        command: c.command,
                        compute_ns: c.compute_ns,
                        residence_ns: now.saturating_sub(s.sensed_ns),
                        since_woke_ns: now.saturating_sub(c.woke_ns),
                    };
                    let bytes = codec::encode_cmd(&frame);
                    if cut {
                        continue;
                    } else if delay > 0 {
                        self.delayed.push_back((now + delay, slot, bytes));
                    } else {
                        s.cmd_out.put(bytes).wait().map_err(zenoh_err("send command"))?;
                    }
                }
                _ => self.count.rejected += 1,
            }
        }
        Ok(())
    }

    /// A robot process ended: its node goes, its liveliness token with it
    /// (its relay ends), and a start that waited for it goes ahead.
    fn exited(&mut self, pid: u32) {
        let Some((&slot, s)) = self.slots.iter_mut().find(|(_, s)| s.robot.as_ref().is_some_and(|r| r.pid == pid))
        else {
            return;
        };
        let Some(r) = s.robot.take() else { return };
        let cleaned = r.node.is_some_and(|raw| transport::remove_dead_node(&self.config, pid, raw));
        if !cleaned {
            self.node.try_cleanup_dead_nodes();
        }
        if let Some(q) = r.starting {
            let _ = q.reply_err("the robot ended before it was ready").wait();
        }
        if let Some((req, q)) = s.pending.take() {
            self.spawn(slot, req, q);
        }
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
                let _ = send_sense(&s.sense, &s.wake, transport::SenseHeader::stop(), 0, |_| Neighbour::default());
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
                    self.exited(pid);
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
