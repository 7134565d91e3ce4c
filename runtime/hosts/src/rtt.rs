//! The raw Zenoh round trip the hosts benchmark (`scripts/hosts-bench.py`)
//! measures a run's network hops against: what Zenoh alone costs to carry,
//! per lockstep tick, the senses of the remote robots to their hosts and
//! their commands back, with nothing else in the way (no
//! iceoryx2, no robot). Either as one frame per host ([`Per::Host`]: the
//! bytes of a host frame, [`crate::frame`], with every sense of that host's
//! robots, and one with their commands back: what a run sends) or as a
//! frame per robot ([`Per::Robot`]: one sense-sized frame each way). Placed as a run places robots ([`crate::client::place`]): the
//! robots "here" send nothing. Echoes are routers, as `swarm host` is; the
//! leader is a client of each (one session per host: the best case).

use crate::{SessionError, ZenohError, zenoh_err};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_core::latency::{Durations, HopStats};
use zenoh::Wait;

/// How the leader frames a tick's senses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Per {
    /// A frame of `bytes` to each remote robot, a command-sized one back.
    Robot,
    /// One frame to each host: a host frame's header and seal, and per
    /// robot there an item head, `bytes` and one message in the table
    /// (as if each robot's message reached the host once); one back with
    /// an item head and a command per robot.
    Host,
}

/// Bytes of a host frame of `robots` items of `item` bytes each.
fn host_frame_bytes(robots: usize, item: usize) -> usize {
    crate::frame::HEAD_BYTES + robots * (crate::frame::ITEM_HEAD_BYTES + item) + crate::frame::SEAL_BYTES
}

/// Bytes of a host frame of `robots` senses of `sense` bytes each and a
/// message per robot in its table.
fn senses_frame_bytes(robots: usize, sense: usize) -> usize {
    host_frame_bytes(robots, sense) + robots * crate::messages::MESSAGE_BYTES
}

/// A frame's first 16 bytes: its slot and tick, little-endian (per host:
/// the host's robots in place of the slot).
fn stamp(frame: &mut [u8], slot: u64, tick: u64) {
    frame[..8].copy_from_slice(&slot.to_le_bytes());
    frame[8..16].copy_from_slice(&tick.to_le_bytes());
}

fn read_stamp(frame: &[u8]) -> Option<(u64, u64)> {
    let slot = u64::from_le_bytes(frame.get(..8)?.try_into().ok()?);
    let tick = u64::from_le_bytes(frame.get(8..16)?.try_into().ok()?);
    Some((slot, tick))
}

/// Why an echo ended early ([`echo`]).
#[derive(Debug, thiserror::Error)]
pub enum EchoError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("stdin: {0}")]
    Stdin(std::io::Error),
    #[error("cannot watch for SIGINT and SIGTERM: {0}")]
    Signals(std::io::Error),
}

/// Why the leader did not measure ([`lead`]).
#[derive(Debug, thiserror::Error)]
pub enum LeadError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("tick {0}: no echo in 10 s")]
    NoEcho(u64),
}

/// The answer to a frame heard on `key` (an `/sense` key): its `/cmd` key
/// and a reply as a host sends one, command-sized (per robot) or, for a
/// host frame (`rtt/h<k>/sense`), a frame with a command per robot; the
/// sense's stamp goes back in it.
fn answer_to(key: &str, sense: &[u8]) -> (String, Vec<u8>) {
    let key = key.replace("/sense", "/cmd");
    let size = match read_stamp(sense) {
        Some((robots, _)) if key.starts_with("rtt/h") => {
            host_frame_bytes(robots.min(1 << 16) as usize, crate::codec::CMD_BYTES)
        }
        _ => crate::codec::CMD_BYTES,
    };
    let mut reply = vec![0u8; size.max(16)];
    let n = sense.len().min(16);
    reply[..n].copy_from_slice(&sense[..n]);
    (key, reply)
}

fn put_reply(session: &zenoh::Session, key: String, reply: Vec<u8>) -> Result<(), ZenohError> {
    session
        .put(key, reply)
        .express(true)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(zenoh_err("echo reply"))
}

/// Echoes every `rtt/<slot>/sense` frame back on `rtt/<slot>/cmd` until
/// its stdin closes. Says `listening on ENDPOINT` once it does.
pub fn echo(listen: &str) -> Result<(), EchoError> {
    let session = std::sync::Arc::new(crate::open_router(&[listen.to_string()], &[])?);
    let out = session.clone();
    let _sub = session
        .declare_subscriber("rtt/*/sense")
        .callback(move |s| {
            let (key, reply) = answer_to(s.key_expr().as_str(), &s.payload().to_bytes());
            let _ = put_reply(&out, key, reply);
        })
        .wait()
        .map_err(zenoh_err("echo subscriber"))?;
    println!("listening on {listen}");
    let mut sink = String::new();
    while std::io::stdin().read_line(&mut sink).map_err(EchoError::Stdin)? > 0 {}
    Ok(())
}

/// A frame an [`Echo`] heard.
#[derive(Debug)]
pub struct Heard {
    key: String,
    payload: Vec<u8>,
    /// The stamp's first word: per host, the robots the frame is for.
    pub robots: u64,
    pub tick: u64,
}

/// A host's stand-in whose owner answers each frame once it has done what
/// a host does with it (the fan-out baseline's host: its robots' round),
/// on the owner's thread: frames wait in a channel, as a bridge's do.
pub struct Echo {
    session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    heard: mpsc::Receiver<Option<Heard>>,
}

impl Echo {
    /// A router on `listen` whose frames [`Echo::next`] hands out; the
    /// stream ends when stdin closes or on SIGINT or SIGTERM.
    pub fn listen(listen: &str) -> Result<Echo, EchoError> {
        let mut signals =
            signal_hook::iterator::Signals::new([libc::SIGINT, libc::SIGTERM]).map_err(EchoError::Signals)?;
        let session = crate::open_router(&[listen.to_string()], &[])?;
        let (tx, heard) = mpsc::channel();
        let stop = tx.clone();
        std::thread::spawn(move || {
            if signals.forever().next().is_some() {
                let _ = stop.send(None);
            }
        });
        let frames = tx.clone();
        let _sub = session
            .declare_subscriber("rtt/*/sense")
            .callback(move |s| {
                let payload = s.payload().to_bytes().into_owned();
                if let Some((robots, tick)) = read_stamp(&payload) {
                    let key = s.key_expr().as_str().to_string();
                    let _ = frames.send(Some(Heard { key, payload, robots, tick }));
                }
            })
            .wait()
            .map_err(zenoh_err("echo subscriber"))?;
        std::thread::spawn(move || {
            let mut sink = String::new();
            while std::io::stdin().read_line(&mut sink).is_ok_and(|n| n > 0) {}
            let _ = tx.send(None);
        });
        Ok(Echo { session, _sub, heard })
    }

    /// The next frame (sleeping until one comes), `None` once stdin closed
    /// or a signal said stop.
    pub fn next(&self) -> Option<Heard> {
        self.heard.recv().ok().flatten()
    }

    /// Sends `frame`'s answer, as [`echo`] does at once.
    pub fn answer(&self, frame: &Heard) -> Result<(), ZenohError> {
        let (key, reply) = answer_to(&frame.key, &frame.payload);
        put_reply(&self.session, key, reply)
    }

    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

/// What the leader measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RttFigures {
    pub robots: usize,
    pub hosts: usize,
    /// Robots whose frames crossed the network (the rest are "here").
    pub remote: usize,
    pub per: Per,
    /// Bytes of one frame to a host (per host: of the first host's).
    pub frame_bytes: usize,
    pub ticks: u64,
    pub ticks_per_s: f64,
    /// Each frame: sent -> its echo back, µs.
    pub rtt_us: HopStats,
}

/// The leader's side of the round trip, a tick at a time ([`Leader::send`],
/// then [`Leader::wait`]), so another baseline can do its own work between.
pub struct Leader {
    sessions: Vec<zenoh::Session>,
    subs: Vec<zenoh::pubsub::Subscriber<()>>,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    /// What goes out each tick: (key, stamp's first word, frame bytes, session).
    remote: Vec<(String, usize, usize, usize)>,
    index: std::collections::HashMap<String, usize>,
    echoes: mpsc::Receiver<(String, u64, Instant)>,
    frames: Vec<Vec<u8>>,
    sent_at: Vec<Instant>,
    rtt: Durations,
    robots: usize,
    hosts: usize,
    /// Robots placed on a host.
    pub placed: usize,
    per: Per,
}

impl Leader {
    /// Sessions to every host (echoes, in placement order) with their
    /// routes in place: `robots` placed as a run places them, each remote
    /// one's sense `bytes` long, framed `per`.
    pub fn connect(hosts: &[String], robots: usize, bytes: usize, per: Per) -> Result<Leader, LeadError> {
        let (tx, echoes) = mpsc::channel::<(String, u64, Instant)>();
        let mut sessions = Vec::new();
        let mut subs = Vec::new();
        for h in hosts {
            let s = crate::open_client(h)?;
            let tx = tx.clone();
            subs.push(
                s.declare_subscriber("rtt/*/cmd")
                    .callback(move |sample| {
                        if let Some((_, tick)) = read_stamp(&sample.payload().to_bytes()) {
                            let key = sample.key_expr().as_str().replace("/cmd", "/sense");
                            let _ = tx.send((key, tick, Instant::now()));
                        }
                    })
                    .wait()
                    .map_err(zenoh_err("echo subscriber"))?,
            );
            sessions.push(s);
        }
        let placed: Vec<(usize, usize)> =
            (0..robots).filter_map(|s| crate::client::place(s, hosts.len()).map(|k| (s, k))).collect();
        let on_host = |k: usize| placed.iter().filter(|p| p.1 == k).count();
        // Per robot the stamp's word is the slot; per host the host's robots
        // (the echo sizes its answer by them). Echoes are matched by key.
        let remote: Vec<(String, usize, usize, usize)> = match per {
            Per::Robot => placed.iter().map(|&(s, k)| (format!("rtt/{s}/sense"), s, bytes.max(16), k)).collect(),
            Per::Host => (0..hosts.len())
                .filter(|&k| on_host(k) > 0)
                .map(|k| (format!("rtt/h{k}/sense"), on_host(k), senses_frame_bytes(on_host(k), bytes).max(16), k))
                .collect(),
        };
        let publishers = remote
            .iter()
            .map(|(key, _, _, k)| {
                sessions[*k]
                    .declare_publisher(key.clone())
                    .express(true)
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .wait()
                    .map_err(zenoh_err("sense publisher"))
            })
            .collect::<Result<Vec<_>, ZenohError>>()?;
        // Every echo's route is in place before the clock starts.
        std::thread::sleep(Duration::from_millis(500));
        let index = remote.iter().enumerate().map(|(i, r)| (r.0.clone(), i)).collect();
        let frames = remote.iter().map(|r| vec![0u8; r.2]).collect();
        let sent_at = vec![Instant::now(); remote.len()];
        Ok(Leader {
            sessions,
            subs,
            publishers,
            index,
            frames,
            sent_at,
            rtt: Durations::default(),
            robots,
            hosts: hosts.len(),
            placed: placed.len(),
            per,
            remote,
            echoes,
        })
    }

    /// Tick `tick`'s frames, one to each host (or remote robot).
    pub fn send(&mut self, tick: u64) -> Result<(), LeadError> {
        for (i, (p, r)) in self.publishers.iter().zip(&self.remote).enumerate() {
            stamp(&mut self.frames[i], r.1 as u64, tick);
            self.sent_at[i] = Instant::now();
            p.put(self.frames[i].clone()).wait().map_err(zenoh_err("send"))?;
        }
        Ok(())
    }

    /// Sleeps until every echo of `tick` is in (at most `patience` for each).
    pub fn wait(&mut self, tick: u64, patience: Duration) -> Result<(), LeadError> {
        let mut got = 0;
        while got < self.remote.len() {
            let (key, t, at) = self.echoes.recv_timeout(patience).map_err(|_| LeadError::NoEcho(tick))?;
            if let Some(&i) = self.index.get(&key).filter(|_| t == tick) {
                self.rtt.record(at.duration_since(self.sent_at[i]).as_nanos() as u64);
                got += 1;
            }
        }
        Ok(())
    }

    /// Bytes of one frame to a host (per host: of the first host's).
    pub fn frame_bytes(&self) -> usize {
        self.remote.first().map_or(0, |r| r.2)
    }

    /// Each frame's round trip so far; the sessions closed.
    pub fn close(self) -> HopStats {
        let rtt = self.rtt.stats();
        drop(self.publishers);
        drop(self.subs);
        for s in self.sessions {
            let _ = s.close().wait();
        }
        rtt
    }

    /// The figures of `ticks` lockstep ticks that took `took`; the
    /// sessions closed.
    pub fn finish(self, ticks: u64, took: Duration) -> RttFigures {
        let (robots, hosts, remote, per, frame_bytes) =
            (self.robots, self.hosts, self.placed, self.per, self.frame_bytes());
        RttFigures {
            robots,
            hosts,
            remote,
            per,
            frame_bytes,
            ticks,
            ticks_per_s: ticks as f64 / took.as_secs_f64().max(1e-9),
            rtt_us: self.close(),
        }
    }
}

/// `ticks` lockstep ticks: the senses of every remote robot (`bytes` each)
/// to its host, framed `per`, then wait for every echo.
pub fn lead(hosts: &[String], robots: usize, ticks: u64, bytes: usize, per: Per) -> Result<RttFigures, LeadError> {
    let mut leader = Leader::connect(hosts, robots, bytes, per)?;
    let started = Instant::now();
    for tick in 0..ticks {
        leader.send(tick)?;
        leader.wait(tick, Duration::from_secs(10))?;
    }
    Ok(leader.finish(ticks, started.elapsed()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_reads_back_and_a_short_frame_does_not() {
        let mut f = vec![0u8; 40];
        stamp(&mut f, 7, 123);
        assert_eq!(read_stamp(&f), Some((7, 123)));
        assert_eq!(read_stamp(&f[..15]), None);
    }

    /// Per host the raw baseline sends the very bytes a host frame of that
    /// many senses (each robot's message heard once) and commands back has.
    #[test]
    fn a_host_frame_baseline_is_as_long_as_a_sealed_host_frame() {
        use crate::frame::{Direction, FrameKey, Sealer};
        let key = FrameKey::new(&swarm_transport::Secret::from_hex(&"ab".repeat(16)).unwrap(), "r", 1);
        let header = swarm_transport::SenseHeader { informed: 1, has_goal: 1, ..Default::default() };
        let heard = |slot: usize| swarm_core::Neighbour { kind: slot as u32, ..Default::default() };
        let mut out = Sealer::new(key, Direction::ToHost, 0);
        out.begin(1);
        (0..3).for_each(|slot| out.sense(slot, &header, &[heard((slot + 1) % 3); 12]));
        assert_eq!(out.seal().len(), senses_frame_bytes(3, crate::codec::max_sense_bytes(12)));
        let mut back = Sealer::new(key, Direction::ToPhysics, 0);
        back.begin(1);
        let cmd = crate::codec::CmdFrame {
            tick: 1,
            kind: 0,
            command: Default::default(),
            compute_ns: 0,
            residence_ns: 0,
            since_woke_ns: 0,
        };
        (0..3).for_each(|slot| back.command(slot, &cmd));
        assert_eq!(back.seal().len(), host_frame_bytes(3, crate::codec::CMD_BYTES));
    }
}
