//! Physics' side of the run's hosts: each host is one peer. Per host and
//! tick one sealed frame ([`crate::frame`]) goes out with every sense of the
//! host's robots and the orders for them, and the host's frames come back
//! with their commands, READYs and ends. Physics opens one Zenoh client
//! session per host; frames arrive on Zenoh's threads and wait in a bounded
//! [`Mailbox`] whose doorbell physics sleeps on beside its iceoryx2 events.
//! A host that takes the run again is reached from a thread of its own
//! (its session can take seconds to open, or never does): its frames wait,
//! a bounded few, until it is linked, and physics' loop never waits for it.

use crate::frame::{Direction, FrameKey, Opened, Opener, Sealer};
use crate::{Mailbox, SessionError, ZenohError, protocol, zenoh_err};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use swarm_core::tick::Neighbours;
use swarm_experiment::config::place;
use swarm_physics::ends::{Foreign, FromHost, HostCommand, HostLink, LinkCount, News};
use swarm_transport::sys::{self, Doorbell, DoorbellError};
use swarm_transport::{CmdKind, HostOrder, Secret, SenseHeader};
use zenoh::Wait;

/// What physics is told of the run's hosts (on stdin, after the
/// experiment): the run's id, the host key its frames' keys derive from,
/// and per host (in the run's order) its endpoint and the tag of the offer
/// it took.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PeerPlan {
    pub run: String,
    pub key: String,
    pub endpoints: Vec<String>,
    pub tags: Vec<u64>,
}

/// The links could not be made ([`Peers::connect`]).
#[derive(Debug, thiserror::Error)]
pub enum PeersError {
    #[error("the host plan: the key is not 32 hex digits")]
    Key,
    #[error("the host plan names {endpoints} hosts and {tags} tags")]
    Tags { endpoints: usize, tags: usize },
    #[error(transparent)]
    Doorbell(#[from] DoorbellError),
    #[error("host {endpoint}: {source}")]
    Session { endpoint: String, source: SessionError },
    #[error("host {endpoint}: {source}")]
    Zenoh { endpoint: String, source: ZenohError },
}

/// A frame as it arrived.
struct Arrived {
    host: usize,
    /// Zenoh's own buffer (no copy on its thread; read in place when it
    /// arrived in one piece).
    bytes: zenoh::bytes::ZBytes,
    at_ns: u64,
}

/// Frames held for a host being linked again, at most (older ones go
/// first: the host refuses none for the gap, a sequence number only grows).
const HELD_MAX: usize = 64;

/// One host's link.
struct Peer {
    endpoint: String,
    /// None while the host is gone.
    zenoh: Option<Zenoh>,
    /// The session to a host that took the run again, being opened, and
    /// the frames sealed for it meanwhile.
    coming: Option<std::sync::mpsc::Receiver<Result<Zenoh, PeersError>>>,
    held: std::collections::VecDeque<Vec<u8>>,
    sealer: Sealer,
    opener: Opener,
    /// Items were written since the last seal, and which (a frame names a
    /// slot once per kind of item: a second one goes in the next frame).
    open: bool,
    written: foldhash::HashSet<(u8, usize)>,
    count: LinkCount,
}

struct Zenoh {
    publisher: zenoh::pubsub::Publisher<'static>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    // Dropped last: the session of the two above.
    _session: zenoh::Session,
}

/// Every host of the run, from physics.
pub struct Peers {
    run: String,
    key: Secret,
    hosts: usize,
    max_robots: usize,
    max_neighbours: usize,
    peers: Vec<Peer>,
    mailbox: Arc<Mailbox<Arrived>>,
    /// Frames too big to look at, refused in Zenoh's callback.
    oversized: Arc<Vec<AtomicU64>>,
    arrived: Vec<Arrived>,
    opened: Opened,
}

impl Peers {
    /// Links to every host of `plan`, ringing `bell` when a frame comes;
    /// robots up to `max_robots`, senses of at most `max_neighbours`.
    pub fn connect(
        plan: &PeerPlan,
        bell: &Doorbell,
        max_robots: usize,
        max_neighbours: usize,
    ) -> Result<Peers, PeersError> {
        let key = Secret::from_hex(&plan.key).map_err(|_| PeersError::Key)?;
        if plan.tags.len() != plan.endpoints.len() {
            return Err(PeersError::Tags { endpoints: plan.endpoints.len(), tags: plan.tags.len() });
        }
        let hosts = plan.endpoints.len();
        let mut peers = Peers {
            run: plan.run.clone(),
            key,
            hosts,
            max_robots,
            max_neighbours,
            peers: Vec::new(),
            mailbox: Mailbox::new(bell)?,
            oversized: Arc::new((0..hosts).map(|_| AtomicU64::new(0)).collect()),
            arrived: Vec::new(),
            opened: Opened::default(),
        };
        for (k, (endpoint, &tag)) in plan.endpoints.iter().zip(&plan.tags).enumerate() {
            let (sealer, opener) = peers.keys(k, tag);
            peers.peers.push(Peer {
                endpoint: endpoint.clone(),
                zenoh: None,
                coming: None,
                held: Default::default(),
                sealer,
                opener,
                open: false,
                written: Default::default(),
                count: LinkCount::default(),
            });
            peers.peers[k].zenoh = Some(peers.to(k).link()?);
        }
        Ok(peers)
    }

    /// The slots placed on host `k`, of at most `max_robots`.
    fn slots_of(&self, k: usize) -> usize {
        swarm_experiment::config::slots_of(k, self.hosts, self.max_robots).len()
    }

    /// Host `k`'s sealer and opener for the offer tagged `tag`.
    fn keys(&self, k: usize, tag: u64) -> (Sealer, Opener) {
        let key = FrameKey::new(&self.key, &self.run, tag);
        let sealer = Sealer::new(key, Direction::ToHost, k as u32);
        let opener = Opener::new(key, Direction::ToPhysics, k as u32, self.slots_of(k), self.max_neighbours);
        (sealer, opener)
    }

    /// What it takes to link host `k`.
    fn to(&self, k: usize) -> LinkTo {
        LinkTo {
            k,
            endpoint: self.peers[k].endpoint.clone(),
            run: self.run.clone(),
            most: self.peers[k].opener.max_bytes(),
            mailbox: self.mailbox.clone(),
            oversized: self.oversized.clone(),
        }
    }
}

/// What a thread needs to link one host: its index and endpoint, the run,
/// the largest frame it may send, where its frames go.
struct LinkTo {
    k: usize,
    endpoint: String,
    run: String,
    most: usize,
    mailbox: Arc<Mailbox<Arrived>>,
    oversized: Arc<Vec<AtomicU64>>,
}

impl LinkTo {
    /// A session to the host, its frames' publisher and subscriber.
    fn link(self) -> Result<Zenoh, PeersError> {
        let (k, endpoint) = (self.k, self.endpoint.clone());
        let session = crate::open_client(&endpoint)
            .map_err(|source| PeersError::Session { endpoint: endpoint.clone(), source })?;
        let zerr = |source| PeersError::Zenoh { endpoint: endpoint.clone(), source };
        let publisher = session
            .declare_publisher(protocol::frames_key(&self.run, k, true))
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(zenoh_err("frame publisher"))
            .map_err(zerr)?;
        // The first frame (the robots' starts) goes once the host's bridge
        // is seen to listen: a frame sent before would be lost.
        let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !publisher.matching_status().wait().is_ok_and(|m| m.matching()) && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let (mailbox, oversized, most) = (self.mailbox.clone(), self.oversized.clone(), self.most);
        let subscriber = session
            .declare_subscriber(protocol::frames_key(&self.run, k, false))
            .callback(move |sample| {
                let bytes = sample.payload();
                if bytes.len() > most {
                    oversized[k].fetch_add(1, Ordering::Relaxed);
                    return;
                }
                mailbox.post(Arrived { host: k, bytes: bytes.clone(), at_ns: sys::monotonic_ns() });
            })
            .wait()
            .map_err(zenoh_err("frame subscriber"))
            .map_err(zerr)?;
        Ok(Zenoh { publisher, _subscriber: subscriber, _session: session })
    }
}

impl Peers {
    /// Host `k`'s sealer, its frame begun, with room for an item of `kind`
    /// for `slot` (a frame that has one goes first, as the frame of `tick`).
    fn sealer(&mut self, k: usize, kind: u8, slot: usize, tick: u64) -> Result<Option<&mut Sealer>, ZenohError> {
        let Some(p) = self.peers.get_mut(k) else { return Ok(None) };
        if p.open && !p.written.insert((kind, slot)) {
            Peers::send(p, tick)?;
            p.written.insert((kind, slot));
        }
        if !p.open {
            p.sealer.begin(0);
            p.open = true;
        }
        Ok(Some(&mut p.sealer))
    }

    /// Seals host `p`'s frame as the frame of `tick` and sends it (to a host
    /// that is gone: nothing).
    fn send(p: &mut Peer, tick: u64) -> Result<(), ZenohError> {
        p.open = false;
        p.written.clear();
        p.sealer.set_tick(tick);
        // The sealed buffer itself goes to Zenoh (no copy of it).
        let bytes = p.sealer.seal();
        if p.coming.is_some() {
            if p.held.len() == HELD_MAX {
                p.held.pop_front();
            }
            p.held.push_back(bytes);
            return Ok(());
        }
        Peers::put(p, bytes)
    }

    /// Sends one sealed frame to host `p` (to a host that is gone: nothing).
    fn put(p: &mut Peer, bytes: Vec<u8>) -> Result<(), ZenohError> {
        if let Some(z) = &p.zenoh {
            p.count.frames_sent += 1;
            p.count.bytes_sent += bytes.len() as u64;
            z.publisher.put(bytes).wait().map_err(|source| ZenohError { what: "send frame", source })?;
        }
        Ok(())
    }

    /// Links the hosts whose sessions have opened since the last call, and
    /// sends them the frames they were sealed meanwhile (in order).
    fn linked(&mut self) -> Result<(), ZenohError> {
        for p in &mut self.peers {
            let Some(rx) = &p.coming else { continue };
            match rx.try_recv() {
                Err(std::sync::mpsc::TryRecvError::Empty) => continue,
                Ok(Ok(z)) => p.zenoh = Some(z),
                Ok(Err(e)) => eprintln!("physics: host {} took the run again, but cannot be reached: {e}", p.endpoint),
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {}
            }
            p.coming = None;
            for bytes in std::mem::take(&mut p.held) {
                Peers::put(p, bytes)?;
            }
        }
        Ok(())
    }

    /// Opens one arrived frame into `into`.
    fn open(&mut self, a: &Arrived, into: &mut Vec<FromHost>) {
        let hosts = self.hosts;
        let Some(p) = self.peers.get_mut(a.host) else { return };
        p.count.frames_received += 1;
        p.count.bytes_received += a.bytes.len() as u64;
        let k = a.host;
        let bytes = a.bytes.to_bytes();
        if p.opener.open(&bytes, |slot| place(slot, hosts) == Some(k), &mut self.opened).is_err() {
            p.count.frames_refused += 1;
            return;
        }
        let o = &self.opened;
        let news = |slot: usize, news: News| FromHost { host: k, slot, at_ns: a.at_ns, news };
        // Ends after commands and READYs: a robot that answered and died
        // within one frame answered first.
        into.extend(o.ready.iter().map(|&s| news(s, News::Ready)));
        for &(slot, c) in &o.commands {
            if CmdKind::try_from(c.kind) != Ok(CmdKind::Tick) {
                p.count.frames_refused += 1;
                continue;
            }
            let command = HostCommand {
                tick: c.tick,
                command: c.command,
                compute_ns: c.compute_ns,
                residence_ns: c.residence_ns,
                since_woke_ns: c.since_woke_ns,
            };
            into.push(news(slot, News::Command(command)));
        }
        into.extend(o.frozen.iter().map(|&s| news(s, News::Frozen)));
        into.extend(o.gone.iter().map(|&s| news(s, News::Gone)));
    }
}

impl HostLink for Peers {
    fn sense(
        &mut self,
        host: usize,
        slot: usize,
        header: &SenseHeader,
        neighbours: &Neighbours<'_>,
    ) -> Result<(), Foreign> {
        if let Some(s) = self.sealer(host, 0, slot, header.tick)? {
            s.sense_of(slot, header, neighbours);
        }
        Ok(())
    }

    fn order(&mut self, host: usize, slot: usize, order: HostOrder) -> Result<(), Foreign> {
        let kind = match order {
            HostOrder::Start { .. } => 1,
            HostOrder::Restart { .. } => 2,
            HostOrder::Kill => 3,
            HostOrder::Stop => 4,
            HostOrder::Freeze => 5,
            HostOrder::Thaw => 6,
        };
        if let Some(s) = self.sealer(host, kind, slot, 0)? {
            s.order(slot, order);
        }
        Ok(())
    }

    fn flush(&mut self, tick: u64) -> Result<(), Foreign> {
        self.linked()?;
        for p in self.peers.iter_mut().filter(|p| p.open) {
            Peers::send(p, tick)?;
        }
        Ok(())
    }

    fn receive(&mut self, into: &mut Vec<FromHost>) {
        // Frames held for a host being linked go as soon as it is (physics
        // may be waiting for its robots' READYs, with no flush).
        if let Err(e) = self.linked() {
            eprintln!("physics: {e}");
        }
        self.mailbox.drain(&mut self.arrived);
        for a in std::mem::take(&mut self.arrived) {
            self.open(&a, into);
        }
    }

    fn down(&mut self, host: usize) {
        if let Some(p) = self.peers.get_mut(host) {
            (p.zenoh, p.coming, p.open) = (None, None, false);
            p.held.clear();
            p.written.clear();
        }
    }

    fn back(&mut self, host: usize, tag: u64) -> Result<(), Foreign> {
        if host >= self.peers.len() {
            return Ok(());
        }
        let (sealer, opener) = self.keys(host, tag);
        let to = self.to(host);
        let p = &mut self.peers[host];
        (p.sealer, p.opener, p.open, p.zenoh) = (sealer, opener, false, None);
        p.written.clear();
        p.held.clear();
        // Its session opens on a thread of its own (seconds, for a host
        // that is slow or gone again): the loop goes on, its frames held.
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let bell = to.mailbox.clone();
        std::thread::Builder::new().name("host-link".into()).spawn(move || {
            let _ = tx.send(to.link());
            // Physics may be asleep waiting for this host's robots, whose
            // start orders are among the frames held: it sends them on waking.
            bell.ring();
        })?;
        p.coming = Some(rx);
        Ok(())
    }

    fn counts(&self) -> Vec<LinkCount> {
        // Frames the full mailbox dropped (from any host: it is shared) count
        // as refused by the first.
        let dropped = self.mailbox.dropped.load(Ordering::Relaxed);
        self.peers
            .iter()
            .zip(self.oversized.iter())
            .enumerate()
            .map(|(k, (p, big))| {
                let refused = p.count.frames_refused + big.load(Ordering::Relaxed) + if k == 0 { dropped } else { 0 };
                LinkCount { frames_refused: refused, ..p.count }
            })
            .collect()
    }
}
