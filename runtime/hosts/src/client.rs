//! The supervisor's side: where each robot goes, the run offered to every
//! host before any robot starts, the run's end told to each, and its faults.
//!
//! Placement ([`place`], from the experiment): slot `s` goes to place
//! `s mod (1 + H)` of this machine followed by the `H` hosts in the order
//! given: this machine is included, so three places split 32 robots
//! 11/11/10, and a robot a scenario adds goes by the same rule.

use crate::protocol::{self, Answer, Fault, Grant, HostCount, Offer, OfferBody, ParseError};
use crate::{SessionError, ZenohError, zenoh_err};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
pub use swarm_experiment::config::{place, slots_of};
use swarm_transport::Secret;
use swarm_transport::sys::RandomError;
use zenoh::Wait;

/// What the run tells each host.
#[derive(Clone)]
pub struct Plan<'a> {
    pub run: &'a str,
    pub robots: usize,
    pub max_robots: usize,
    pub max_neighbours: usize,
    pub spec: &'a str,
    pub ready_timeout: Duration,
    /// The run's robot programs (`None`: swarm-agent), and each slot's.
    pub programs: &'a [Option<Vec<String>>],
    pub slot_program: &'a [usize],
    /// How long a host's bridge holds a tick's commands for its robots yet
    /// to answer before it sends those it has, ms.
    pub hold_ms: u64,
    /// The run's seed: each robot's own seed is made of it and its slot
    /// (`swarm_transport::robot_seed`).
    pub seed: u64,
    /// How swarm-agent robots are woken (`[runtime] wake`).
    pub wake: swarm_experiment::config::Wake,
}

/// One host that took the run: its session, the supervisor's liveliness
/// token there (the host ends the run when it goes), and what watches the
/// host's own token ([`Links::watch`]).
struct Link {
    session: zenoh::Session,
    tag: u64,
    _alive: zenoh::liveliness::LivelinessToken,
    _watch: Option<zenoh::pubsub::Subscriber<()>>,
}

/// The hosts of one run. Each link is replaced when its host comes back
/// ([`Links::reoffer`]); the supervisor's threads share it.
pub struct Links {
    run: String,
    key: Secret,
    endpoints: Vec<String>,
    /// Per host, its offer: each one sent gets a fresh time and tag.
    offers: Vec<OfferBody>,
    links: Vec<Mutex<Option<Link>>>,
    /// Set by [`Links::end`]: a host leaving now is the run's end, not a loss.
    ending: Arc<AtomicBool>,
    /// The last fault's number ([`protocol::Fault`]).
    fault_seq: AtomicU64,
}

/// Why a host did not take the run: its endpoint and what it said.
#[derive(Debug, thiserror::Error)]
#[error("host {endpoint}: {why}")]
pub struct HostError {
    pub endpoint: String,
    #[source]
    pub why: LinkError,
}

/// A host did not take the run ([`Links::reoffer`], and each host of [`offer`]).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("liveliness: {0}")]
    Liveliness(zenoh::Error),
    #[error(transparent)]
    Random(#[from] RandomError),
    #[error("{0}")]
    Encode(serde_json::Error),
    #[error(transparent)]
    Ask(#[from] AskError),
    #[error(transparent)]
    Answer(#[from] ParseError),
    #[error("refused the run: {0}")]
    Refused(String),
    #[error("the run is ending")]
    Ending,
}

/// A query to a host that got no good answer ([`ask`]).
#[derive(Debug, thiserror::Error)]
pub enum AskError {
    #[error(transparent)]
    Query(#[from] ZenohError),
    /// The host's error reply, as it said it.
    #[error("{0}")]
    Refused(String),
    #[error("no answer (is a `swarm host` listening there?)")]
    NoAnswer,
    #[error("no answer within {} s (is a `swarm host` listening there?)", .0.as_secs())]
    NoAnswerWithin(Duration),
}

/// A host's hold on the run cannot be watched ([`Links::watch`]).
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    #[error("no link")]
    NoLink,
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
}

/// A scenario's fault did not reach its host ([`Links::fault`]).
#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    #[error("no host {0}")]
    NoHost(usize),
    #[error("host {0} is gone")]
    Gone(String),
    #[error("{0}")]
    Encode(serde_json::Error),
    #[error("host {endpoint}: {source}")]
    Ask { endpoint: String, source: AskError },
}

/// Offers the run to every host in turn; the first that cannot be reached
/// or refuses ends it (and the hosts that took it hear it end).
pub fn offer(hosts: &[String], key: &Secret, plan: &Plan) -> Result<Links, HostError> {
    let offers = (0..hosts.len())
        .map(|k| OfferBody {
            run: plan.run.to_string(),
            issued_s: 0,
            grants: slots_of(k, hosts.len(), plan.max_robots)
                .into_iter()
                .map(|slot| Grant { slot, program: plan.slot_program.get(slot).copied().unwrap_or(0) })
                .collect(),
            robots: slots_of(k, hosts.len(), plan.robots).len(),
            max_neighbours: plan.max_neighbours,
            spec: plan.spec.to_string(),
            ready_timeout_s: plan.ready_timeout.as_secs_f64(),
            tag: 0,
            programs: plan.programs.to_vec(),
            host: k,
            hold_ms: plan.hold_ms,
            seed: plan.seed,
            wake: plan.wake,
        })
        .collect();
    let links = Links {
        run: plan.run.to_string(),
        key: *key,
        endpoints: hosts.to_vec(),
        offers,
        links: hosts.iter().map(|_| Mutex::new(None)).collect(),
        ending: Arc::new(AtomicBool::new(false)),
        fault_seq: AtomicU64::new(0),
    };
    for (k, endpoint) in hosts.iter().enumerate() {
        let link = links.link(k).map_err(|why| HostError { endpoint: endpoint.clone(), why })?;
        *links.slot(k) = Some(link);
    }
    Ok(links)
}

/// How long an offer waits for a daemon that is starting: its port may be
/// open (the session connects) before it answers offers.
pub const OFFER_WAIT: Duration = Duration::from_secs(10);

/// [`ask`], again while nobody answers (with a back-off of 20 ms doubling
/// up to 500 ms) until `wait` has passed: a daemon that is starting answers
/// once its offer queryable is declared.
fn ask_waiting(session: &zenoh::Session, key: &str, payload: &[u8], wait: Duration) -> Result<Vec<u8>, AskError> {
    let until = std::time::Instant::now() + wait;
    let mut pause = Duration::from_millis(20);
    loop {
        match ask(session, key, payload.to_vec()) {
            Err(AskError::NoAnswer) if std::time::Instant::now() + pause < until => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(500));
            }
            Err(AskError::NoAnswer) => return Err(AskError::NoAnswerWithin(wait)),
            other => return other,
        }
    }
}

/// One query, one answer.
fn ask(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Result<Vec<u8>, AskError> {
    let replies =
        session.get(key).payload(payload).timeout(Duration::from_secs(10)).wait().map_err(zenoh_err("query"))?;
    match replies.recv() {
        Ok(r) => match r.result() {
            Ok(s) => Ok(s.payload().to_bytes().into_owned()),
            Err(e) => Err(AskError::Refused(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned())),
        },
        Err(_) => Err(AskError::NoAnswer),
    }
}

impl Links {
    pub fn endpoints(&self) -> Vec<String> {
        self.endpoints.clone()
    }

    /// The tag of the offer host `k` holds now (0: it holds none).
    pub fn tag(&self, k: usize) -> u64 {
        self.slot(k).as_ref().map_or(0, |l| l.tag)
    }

    /// What physics is told of the hosts: its frames' keys derive from the
    /// host key, the run and each host's tag.
    pub fn peer_plan(&self) -> crate::peer::PeerPlan {
        crate::peer::PeerPlan {
            run: self.run.clone(),
            key: self.key.to_hex(),
            endpoints: self.endpoints.clone(),
            tags: (0..self.endpoints.len()).map(|k| self.tag(k)).collect(),
        }
    }

    fn slot(&self, k: usize) -> std::sync::MutexGuard<'_, Option<Link>> {
        self.links[k].lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A session to host `k` that has taken the run (offered afresh: a new
    /// time and tag).
    fn link(&self, k: usize) -> Result<Link, LinkError> {
        let session = crate::open_client(&self.endpoints[k])?;
        let alive = session
            .liveliness()
            .declare_token(protocol::supervisor_key(&self.run))
            .wait()
            .map_err(LinkError::Liveliness)?;
        let tag = swarm_transport::sys::random_u64()?;
        let body = OfferBody { issued_s: protocol::now_s(), tag, ..self.offers[k].clone() };
        let body = serde_json::to_string(&body).map_err(LinkError::Encode)?;
        let offer = Offer { mac: protocol::mac(&self.key, body.as_bytes()), body };
        let offer = serde_json::to_vec(&offer).unwrap_or_default();
        let answer = ask_waiting(&session, protocol::OFFER_KEY, &offer, OFFER_WAIT)?;
        match protocol::parse::<Answer>(&answer, "the host's answer")? {
            Answer::Accepted { .. } => Ok(Link { session, tag, _alive: alive, _watch: None }),
            Answer::Refused(why) => Err(LinkError::Refused(why)),
        }
    }

    /// Calls `gone` once when host `k` no longer holds the run (its daemon
    /// died, or its link did) before the run's end, also if it went before
    /// this was asked (its token is looked for once the watch is in place).
    pub fn watch(&self, k: usize, gone: impl Fn() + Send + Sync + 'static) -> Result<(), WatchError> {
        let mut slot = self.slot(k);
        let link = slot.as_mut().ok_or(WatchError::NoLink)?;
        let key = protocol::host_key(&self.run, link.tag);
        let fire = {
            let (ending, fired) = (self.ending.clone(), AtomicBool::new(false));
            Arc::new(move || {
                if !ending.load(Ordering::SeqCst) && !fired.swap(true, Ordering::SeqCst) {
                    gone()
                }
            })
        };
        let (on_sample, seen) = (fire.clone(), Arc::new(AtomicBool::new(false)));
        let saw = seen.clone();
        let sub = link
            .session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(move |s| match s.kind() {
                zenoh::sample::SampleKind::Put => saw.store(true, Ordering::SeqCst),
                zenoh::sample::SampleKind::Delete => on_sample(),
            })
            .wait()
            .map_err(zenoh_err("host liveliness"))?;
        link._watch = Some(sub);
        drop(slot);
        // The token as it is now comes first (history): none within 2 s, and
        // the host is gone already.
        let until = std::time::Instant::now() + Duration::from_secs(2);
        while !seen.load(Ordering::SeqCst) && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        if !seen.load(Ordering::SeqCst) {
            fire();
        }
        Ok(())
    }

    /// Host `k` has gone: its session goes too (a client session would go
    /// on trying to reach the endpoint, and meet the daemon started there).
    pub fn lost(&self, k: usize) {
        let old = self.slot(k).take();
        drop(old);
    }

    /// Offers the run again to host `k`, which has gone: Ok once a daemon
    /// there has taken it (a new daemon: the one that held the run refuses
    /// an offer it has seen, or a run it holds). A link made while the run
    /// ended is dropped (its host then ends the run: its supervisor's token
    /// went with it).
    pub fn reoffer(&self, k: usize) -> Result<(), LinkError> {
        if self.ending() {
            return Err(LinkError::Ending);
        }
        let link = self.link(k)?;
        let mut slot = self.slot(k);
        if self.ending() {
            return Err(LinkError::Ending);
        }
        *slot = Some(link);
        Ok(())
    }

    /// Whether the run is ending.
    pub fn ending(&self) -> bool {
        self.ending.load(Ordering::SeqCst)
    }

    /// Tells every host the run is over; what each counted (`None`: it did
    /// not answer: killed, or cut off).
    pub fn end(&self) -> Vec<Option<HostCount>> {
        self.ending.store(true, Ordering::SeqCst);
        let mac = protocol::mac(&self.key, format!("end {}", self.run).as_bytes());
        (0..self.links.len())
            .map(|k| {
                let slot = self.slot(k);
                let got = ask(&slot.as_ref()?.session, &protocol::end_key(&self.run), mac.clone().into_bytes()).ok()?;
                protocol::parse(&got, "end").ok()
            })
            .collect()
    }

    /// A scenario's fault on host `k` (`kill`, `partition MS`, `delay MS`).
    pub fn fault(&self, k: usize, what: &str) -> Result<(), FaultError> {
        let endpoint = self.endpoints.get(k).ok_or(FaultError::NoHost(k))?;
        let slot = self.slot(k);
        let l = slot.as_ref().ok_or_else(|| FaultError::Gone(endpoint.clone()))?;
        let seq = self.fault_seq.fetch_add(1, Ordering::SeqCst) + 1;
        // Signed for this link's offer (its tag): good for no other host,
        // and for no daemon that takes the run again.
        let mac = protocol::mac(&self.key, protocol::fault_message(what, &self.run, l.tag, seq).as_bytes());
        let f = Fault { what: what.to_string(), seq, mac };
        let bytes = serde_json::to_vec(&f).map_err(FaultError::Encode)?;
        // A killed host may die before it answers.
        match ask(&l.session, &protocol::fault_key(&self.run), bytes) {
            Ok(_) => Ok(()),
            Err(_) if what == "kill" => Ok(()),
            Err(source) => Err(FaultError::Ask { endpoint: endpoint.clone(), source }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placement_is_round_robin_with_this_machine_first() {
        assert_eq!((0..6).map(|s| place(s, 2)).collect::<Vec<_>>(), [None, Some(0), Some(1), None, Some(0), Some(1)]);
        assert_eq!(place(5, 0), None, "no hosts: every robot here");
        let split: Vec<usize> = (0..2).map(|k| slots_of(k, 2, 32).len()).collect();
        assert_eq!(split, [11, 10], "32 robots three ways: 11 here, 11 and 10");
    }
}
