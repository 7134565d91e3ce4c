//! Robots on several hosts, each host one peer of physics. Per host and
//! tick one sealed frame ([`frame`]) goes from physics to the host with
//! every sense of the robots it runs and the orders for them (start, kill,
//! freeze...), and one comes back with their commands, READYs and ends
//! ([`peer`]: physics' side). On the host the [`host`] daemon runs the
//! unchanged `swarm-agent` behind a [`host::bridge`] that creates each
//! robot's services in a private namespace as physics does, fans the senses
//! out to them over iceoryx2 and gathers their commands into its frame. The
//! robot never learns where it is; every message it gets is the one physics
//! sent, bit for bit ([`codec`]), so lockstep across hosts ends with `swarm
//! sim`'s checksum. Physics holds no port of a remote robot.
//!
//! ```text
//! physics --swarm/<run>/frames/<k>/to-host----> swarm host (bridge) --sense/<slot>--> swarm-agent x n
//!         <--swarm/<run>/frames/<k>/to-physics--                    <--cmd/<slot>---
//! ```
//!
//! The supervisor's side ([`client`]) offers the run to each host before any
//! robot starts (signed with the host key), carries out the scenario's host
//! faults, watches each host's hold of the run, and collects what each host
//! counted when the run ends.

#![deny(unsafe_code)]

pub mod client;
pub mod codec;
pub mod frame;
pub mod host;
pub mod messages;
pub mod peer;
pub mod protocol;
pub mod rtt;

use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use swarm_transport::sys::{Doorbell, DoorbellError, Ringer};

/// A Zenoh call that failed, and what it was for (a subscriber, a
/// liveliness token, a put...).
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct ZenohError {
    pub what: &'static str,
    pub source: zenoh::Error,
}

/// `.map_err(zenoh_err("what"))`: a Zenoh error, named.
fn zenoh_err(what: &'static str) -> impl FnOnce(zenoh::Error) -> ZenohError {
    move |source| ZenohError { what, source }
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

    pub fn new(bell: &Doorbell) -> Result<std::sync::Arc<Mailbox<T>>, DoorbellError> {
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

    /// Posts `t` however full the mailbox is: for what this process itself
    /// says (a robot's exit, from its reaper), which a flood from the network
    /// must not push out.
    pub fn post_always(&self, t: T) {
        let Ok(mut q) = self.queue.lock() else { return };
        q.push_back(t);
        drop(q);
        self.ringer.ring();
    }

    /// Wakes the mailbox's reader with nothing new in it: something it
    /// looks at on each wake has changed (a host linked again).
    pub fn ring(&self) {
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

/// A Zenoh session could not be opened ([`open_client`], [`open_router`]).
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// An endpoint that is not `tcp/HOST:PORT`, in the check's own words.
    #[error("{0}")]
    Endpoint(String),
    #[error("zenoh config {key} = {value}: {source}")]
    Config { key: &'static str, value: String, source: zenoh::Error },
    #[error("cannot reach {endpoint}: {source}")]
    Reach { endpoint: String, source: zenoh::Error },
    #[error("cannot open the host's Zenoh router: {0}")]
    Router(zenoh::Error),
}

fn set(c: &mut zenoh::Config, key: &'static str, value: &str) -> Result<(), SessionError> {
    c.insert_json5(key, value).map_err(|source| SessionError::Config { key, value: value.to_string(), source })
}

fn checked(endpoint: &str) -> Result<(), SessionError> {
    check_endpoint(endpoint).map_err(|e| SessionError::Endpoint(e.to_string()))
}

fn quoted(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into())
}

/// The Zenoh runtime physics and `swarm host` run their sessions on
/// (`ZENOH_RUNTIME`, which zenoh reads once, from the environment: the
/// supervisor sets it when it starts physics, and the daemon re-executes
/// itself once with it, unless the operator set one). Zenoh's own default
/// is a runtime per pool (`tx`, `rx` with two workers, `app`...), so each
/// frame crosses threads several times each way; each end sends one frame
/// per host and tick, and handing `rx` and `app` over to `tx` runs a
/// frame's send, its reply's read and the callback on one thread: fewer
/// wake-ups per frame (docs/benchmarks.md). Every callback of either end
/// only posts to a mailbox, so none waits for that thread.
pub const ZENOH_RUNTIME: &str = "(rx: (handover: tx), app: (handover: tx))";

/// Set beside `ZENOH_RUNTIME` when `swarm host` set that for itself: the
/// robots it starts get neither, so a robot program that uses Zenoh runs on
/// Zenoh's default runtime, as it does when physics' machine starts it.
pub const OWN_ZENOH_RUNTIME: &str = "SWARM_HOST_OWN_ZENOH_RUNTIME";

/// Common to every session of a run: no scouting (a run reaches only the
/// endpoints it names), no timestamps, no admin space.
fn base_config(mode: &str) -> Result<zenoh::Config, SessionError> {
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
pub fn open_client(endpoint: &str) -> Result<zenoh::Session, SessionError> {
    use zenoh::Wait;
    checked(endpoint)?;
    let mut c = base_config("client")?;
    set(&mut c, "connect/endpoints", &quoted(&[endpoint.to_string()]))?;
    set(&mut c, "connect/timeout_ms", "5000")?;
    set(&mut c, "connect/exit_on_failure", "true")?;
    zenoh::open(c).wait().map_err(|source| SessionError::Reach { endpoint: endpoint.to_string(), source })
}

/// A host's session: a Zenoh router listening on `listen` (and connecting
/// to `connect`, if given).
pub fn open_router(listen: &[String], connect: &[String]) -> Result<zenoh::Session, SessionError> {
    use zenoh::Wait;
    for e in listen.iter().chain(connect) {
        checked(e)?;
    }
    let mut c = base_config("router")?;
    set(&mut c, "listen/endpoints", &quoted(listen))?;
    set(&mut c, "connect/endpoints", &quoted(connect))?;
    zenoh::open(c).wait().map_err(SessionError::Router)
}
