//! Robots on several hosts (issue 14). A robot on another machine looks to
//! physics exactly like a local one: the supervisor starts a [`relay`] in
//! the remote robot's place, which opens that slot's iceoryx2 topics,
//! proves itself with the slot's token and carries each sense's bytes over
//! Zenoh to the robot's host, and its commands back. On that host the
//! [`host`] daemon runs the unchanged `swarm-agent` behind a [`host::bridge`]
//! that creates the slot's services in a private namespace, as physics
//! does. The robot never learns where it is; every message it gets is the
//! one physics sent, bit for bit ([`codec`]), so lockstep across hosts ends
//! with `swarm sim`'s checksum.
//!
//! ```text
//! physics --sense/<slot>--> swarm-relay --swarm/<run>/<slot>/sense--> swarm host --sense/<slot>--> swarm-agent
//!         <--cmd/<slot>----             <--swarm/<run>/<slot>/cmd---             <--cmd/<slot>---
//! ```
//!
//! The supervisor's side ([`client`]) offers the run to each host before any
//! robot starts (signed with the host key), and collects what each host
//! counted when the run ends.

#![deny(unsafe_code)]

pub mod client;
pub mod codec;
pub mod host;
pub mod protocol;
pub mod relay;
pub mod rtt;

use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use swarm_transport::sys::{Doorbell, Ringer};

fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

fn dbg<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e:?}")
}

/// Messages handed from Zenoh's threads to the thread that owns the
/// iceoryx2 ports, which sleeps on the mailbox's [`Doorbell`] beside its
/// iceoryx2 events. Bounded: past [`Mailbox::LIMIT`] unread messages more
/// are dropped and counted, never queued without end.
pub struct Mailbox<T> {
    queue: Mutex<VecDeque<T>>,
    ringer: Ringer,
    pub dropped: AtomicU64,
}

impl<T> Mailbox<T> {
    pub const LIMIT: usize = 4096;

    pub fn new(bell: &Doorbell) -> Result<std::sync::Arc<Mailbox<T>>, String> {
        Ok(std::sync::Arc::new(Mailbox {
            queue: Mutex::new(VecDeque::new()),
            ringer: bell.ringer()?,
            dropped: AtomicU64::new(0),
        }))
    }

    pub fn post(&self, t: T) {
        let Ok(mut q) = self.queue.lock() else { return };
        if q.len() >= Self::LIMIT {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        q.push_back(t);
        drop(q);
        self.ringer.ring();
    }

    /// Moves every message into `into`.
    pub fn drain(&self, into: &mut Vec<T>) {
        if let Ok(mut q) = self.queue.lock() {
            into.extend(q.drain(..));
        }
    }
}

pub use swarm_experiment::config::check_endpoint;

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<(), String> {
    c.insert_json5(key, value).map_err(|e| format!("zenoh config {key} = {value}: {e}"))
}

fn quoted(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into())
}

/// Common to every session of a run: no scouting (a run reaches only the
/// endpoints it names), no timestamps, no admin space.
fn base_config(mode: &str) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", &format!("\"{mode}\""))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(&mut c, "timestamping/enabled", "false")?;
    set(&mut c, "adminspace/enabled", "false")?;
    Ok(c)
}

/// A session that reaches one host only: a client of its router. Opening
/// fails at once when the host cannot be reached.
pub fn open_client(endpoint: &str) -> Result<zenoh::Session, String> {
    use zenoh::Wait;
    check_endpoint(endpoint).map_err(|e| e.to_string())?;
    let mut c = base_config("client")?;
    set(&mut c, "connect/endpoints", &quoted(&[endpoint.to_string()]))?;
    set(&mut c, "connect/timeout_ms", "5000")?;
    set(&mut c, "connect/exit_on_failure", "true")?;
    zenoh::open(c).wait().map_err(|e| format!("cannot reach {endpoint}: {e}"))
}

/// A host's session: a Zenoh router listening on `listen` (and connecting
/// to `connect`, if given).
pub fn open_router(listen: &[String], connect: &[String]) -> Result<zenoh::Session, String> {
    use zenoh::Wait;
    for e in listen.iter().chain(connect) {
        check_endpoint(e).map_err(|e| e.to_string())?;
    }
    let mut c = base_config("router")?;
    set(&mut c, "listen/endpoints", &quoted(listen))?;
    set(&mut c, "connect/endpoints", &quoted(connect))?;
    zenoh::open(c).wait().map_err(err("cannot open the host's Zenoh router"))
}
