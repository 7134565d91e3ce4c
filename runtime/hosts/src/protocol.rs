//! What the supervisor, physics and the host daemons say to each other
//! over Zenoh besides the frames themselves ([`crate::frame`]): the key
//! expressions (every one of a run under `swarm/<run>/`), the run's offer
//! to a host and its answer, the run's end, faults. All of it is
//! JSON of bounded size, checked before it is believed.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use swarm_experiment::config::Wake;
use swarm_transport::Secret;
use swarm_transport::sys::RandomError;

/// The largest control message a host reads (an offer carries the robot
/// spec: shapes as grids).
pub const MAX_CONTROL_BYTES: usize = 8 << 20;

/// Offers go here (each host is reached by a session of its own, so the
/// key need not name it).
pub const OFFER_KEY: &str = "swarm/host/offer";

/// A run's id: 32 hex digits, drawn by the supervisor.
pub fn run_id() -> Result<String, RandomError> {
    Ok(Secret::fresh()?.to_hex())
}

/// Whether `s` can be a run id (it becomes part of key expressions).
pub fn is_run_id(s: &str) -> bool {
    s.len() == 32 && s.bytes().all(|b| b.is_ascii_hexdigit())
}

/// Where one host's frames of a run go, one way ([`crate::frame`]): the
/// host is named by its place in the run's list (0 = the first given).
pub fn frames_key(run: &str, host: usize, to_host: bool) -> String {
    let way = if to_host { "to-host" } else { "to-physics" };
    format!("swarm/{run}/frames/{host}/{way}")
}
/// A host holding a run (liveliness, declared by its bridge with the `tag`
/// of the offer it took): the run's supervisor learns from it that the
/// host is gone, and offers the run again until a daemon there takes it.
pub fn host_key(run: &str, tag: u64) -> String {
    format!("swarm/{run}/host/{tag:016x}")
}
/// The supervisor of a run (liveliness): a host ends the run when it goes.
pub fn supervisor_key(run: &str) -> String {
    format!("swarm/{run}/supervisor")
}
pub fn end_key(run: &str) -> String {
    format!("swarm/{run}/end")
}
/// A scenario's `host` action (kill, partition, delay).
pub fn fault_key(run: &str) -> String {
    format!("swarm/{run}/fault")
}

/// One slot a host may run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Grant {
    pub slot: usize,
    /// The robot program it runs: an index into [`OfferBody::programs`].
    #[serde(default)]
    pub program: usize,
}

/// What a host is asked to take on (the signed part of an [`Offer`]).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OfferBody {
    pub run: String,
    /// Seconds since the Unix epoch when the supervisor made it: a host
    /// refuses an offer older than [`OFFER_TTL_S`] (a replayed one).
    pub issued_s: u64,
    pub grants: Vec<Grant>,
    /// Robots it runs at the start (the rest of the grants are for robots a
    /// scenario adds).
    pub robots: usize,
    pub max_neighbours: usize,
    /// The robot spec, as every robot of the run is told it (JSON).
    pub spec: String,
    pub ready_timeout_s: f64,
    /// The last part of the host's liveliness key for this run
    /// ([`host_key`]): fresh for each offer.
    #[serde(default)]
    pub tag: u64,
    /// The run's robot programs, by their words (`None`: the host's own
    /// swarm-agent). A host runs only those its own command line allows.
    #[serde(default)]
    pub programs: Vec<Option<Vec<String>>>,
    /// The host's place in the run's list of hosts: its frames' name.
    pub host: usize,
    /// How long the bridge holds a tick's commands for robots that have not
    /// answered before it sends those it has, ms.
    pub hold_ms: u64,
    /// The run's seed, of which the bridge makes each robot's own
    /// (`swarm_transport::robot_seed`), as the supervisor does for its own
    /// robots. Never told to a robot.
    pub seed: u64,
    /// How the host's own swarm-agent robots are woken (`[runtime] wake`;
    /// other programs: by socket), as physics wakes the run's others.
    pub wake: Wake,
}

/// How long an offer is good for, s.
pub const OFFER_TTL_S: u64 = 120;

/// An offer: its body (JSON) and the body's MAC under the host key.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Offer {
    pub body: String,
    pub mac: String,
}

/// A host's answer to an offer.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub enum Answer {
    Accepted { robots_max: usize },
    Refused(String),
}

/// A host's account of a run, sent when the run ends.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HostCount {
    pub processes_spawned: usize,
    pub processes_alive_at_end: usize,
    /// Frames and control messages refused (malformed, oversized, forged).
    pub rejected: u64,
}

/// A scenario's `host` fault, signed like an offer (`mac` over
/// [`fault_message`]). `seq` grows with each fault of the run: a host
/// carries out a fault only if its `seq` is above every one it has seen, so
/// a recorded fault cannot be replayed within the run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Fault {
    pub what: String,
    pub seq: u64,
    pub mac: String,
}

/// What a fault's MAC covers: the fault, the run, the tag of the offer the
/// host took (so it is good for that host's bridge alone) and the fault's
/// number.
pub fn fault_message(what: &str, run: &str, tag: u64, seq: u64) -> String {
    format!("{what} {run} {tag:016x} {seq}")
}

/// A 128-bit MAC of `msg` under `key`: SipHash-2-4 with a 128-bit output
/// (`siphasher`'s `SipHasher24` keyed with the host key), hex.
pub fn mac(key: &Secret, msg: &[u8]) -> String {
    use siphasher::sip128::Hasher128;
    use std::hash::Hasher;
    let mut h = siphasher::sip128::SipHasher24::new_with_key(&key.bytes());
    h.write(msg);
    format!("{:032x}", h.finish128().as_u128())
}

/// Whether `mac` is `msg`'s MAC under `key` (compared in constant time).
pub fn verify(key: &Secret, msg: &[u8], mac_hex: &str) -> bool {
    let want = mac(key, msg);
    want.len() == mac_hex.len() && want.bytes().zip(mac_hex.bytes()).fold(0u8, |d, (a, b)| d | (a ^ b)) == 0
}

/// A control message refused ([`parse`]); `what` names the message.
#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    #[error("{what}: {len} bytes is more than {MAX_CONTROL_BYTES}")]
    TooLong { what: &'static str, len: usize },
    #[error("{what}: {source}")]
    Json { what: &'static str, source: serde_json::Error },
}

/// Parses a control message: bounded, JSON, of type `T`.
pub fn parse<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &'static str) -> Result<T, ParseError> {
    if bytes.len() > MAX_CONTROL_BYTES {
        return Err(ParseError::TooLong { what, len: bytes.len() });
    }
    serde_json::from_slice(bytes).map_err(|source| ParseError::Json { what, source })
}

pub fn now_s() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// A host key file that cannot be used ([`read_key`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadKeyError {
    #[error("{}: the host key: {source}", .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{}: a host key is 32 hex digits on one line", .path.display())]
    Malformed { path: PathBuf },
}

/// Reads a host key file (32 hex digits, like a run's secret).
pub fn read_key(path: &std::path::Path) -> Result<Secret, ReadKeyError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadKeyError::Read { path: path.into(), source })?;
    Secret::from_hex(&text).map_err(|_| ReadKeyError::Malformed { path: path.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mac_needs_the_key_and_the_message() {
        let (k, other) = (Secret::fresh().unwrap(), Secret::fresh().unwrap());
        let m = mac(&k, b"offer");
        assert_eq!(m.len(), 32);
        assert!(verify(&k, b"offer", &m));
        assert!(!verify(&other, b"offer", &m), "another host's key");
        assert!(!verify(&k, b"offer!", &m), "another message");
        assert!(!verify(&k, b"offer", &m[..31]));
    }

    #[test]
    fn run_ids_are_safe_in_key_expressions() {
        let id = run_id().unwrap();
        assert!(is_run_id(&id));
        assert!(!is_run_id("**") && !is_run_id(&format!("{}/", &id[..31])));
        assert_eq!(frames_key(&id, 3, true), format!("swarm/{id}/frames/3/to-host"));
    }

    #[test]
    fn control_messages_are_bounded() {
        let big = vec![b' '; MAX_CONTROL_BYTES + 1];
        let e = parse::<Offer>(&big, "offer").unwrap_err().to_string();
        assert_eq!(e, format!("offer: {} bytes is more than {MAX_CONTROL_BYTES}", MAX_CONTROL_BYTES + 1));
        assert!(parse::<Offer>(b"{", "offer").is_err());
    }
}
