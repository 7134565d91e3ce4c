//! The supervisor's side: where each robot goes, the run offered to every
//! host before any robot starts, the run's end told to each, and its faults.
//!
//! Placement ([`place`], from the experiment): slot `s` goes to place
//! `s mod (1 + H)` of this machine followed by the `H` hosts in the order
//! given: this machine is included, so three places split 32 robots
//! 11/11/10, and a robot a scenario adds goes by the same rule.

use crate::err;
use crate::protocol::{self, Answer, Fault, Grant, HostCount, Offer, OfferBody};
use std::time::Duration;
pub use swarm_experiment::config::{place, slots_of};
use swarm_transport::Secret;
use zenoh::Wait;

/// What the run tells each host.
pub struct Plan<'a> {
    pub run: &'a str,
    pub secret: &'a Secret,
    pub robots: usize,
    pub max_robots: usize,
    pub max_neighbours: usize,
    pub spec: &'a str,
    pub ready_timeout: Duration,
}

/// One host that took the run: its session, and the supervisor's
/// liveliness token there (the host ends the run when it goes).
struct Link {
    endpoint: String,
    session: zenoh::Session,
    _alive: zenoh::liveliness::LivelinessToken,
}

/// The hosts of one run.
pub struct Links {
    run: String,
    key: Secret,
    links: Vec<Link>,
}

/// Why a host did not take the run: its endpoint and what it said.
#[derive(Clone, Debug, PartialEq)]
pub struct HostError {
    pub endpoint: String,
    pub why: String,
}

impl std::fmt::Display for HostError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "host {}: {}", self.endpoint, self.why)
    }
}

/// Offers the run to every host in turn; the first that cannot be reached
/// or refuses ends it (and the hosts that took it hear it end).
pub fn offer(hosts: &[String], key: &Secret, plan: &Plan) -> Result<Links, HostError> {
    let mut links = Links { run: plan.run.to_string(), key: *key, links: Vec::new() };
    for (k, endpoint) in hosts.iter().enumerate() {
        let fail = |why: String| HostError { endpoint: endpoint.clone(), why };
        let session = crate::open_client(endpoint).map_err(fail)?;
        let alive = session
            .liveliness()
            .declare_token(protocol::supervisor_key(plan.run))
            .wait()
            .map_err(|e| fail(format!("liveliness: {e}")))?;
        let grants = slots_of(k, hosts.len(), plan.max_robots)
            .into_iter()
            .map(|slot| Grant { slot, token: plan.secret.token(slot) })
            .collect();
        let body = OfferBody {
            run: plan.run.to_string(),
            issued_s: protocol::now_s(),
            grants,
            robots: slots_of(k, hosts.len(), plan.robots).len(),
            max_neighbours: plan.max_neighbours,
            spec: plan.spec.to_string(),
            ready_timeout_s: plan.ready_timeout.as_secs_f64(),
        };
        let body = serde_json::to_string(&body).map_err(|e| fail(e.to_string()))?;
        let offer = Offer { mac: protocol::mac(key, body.as_bytes()), body };
        let answer =
            ask(&session, protocol::OFFER_KEY, serde_json::to_vec(&offer).unwrap_or_default()).map_err(fail)?;
        match protocol::parse::<Answer>(&answer, "the host's answer").map_err(fail)? {
            Answer::Accepted { .. } => links.links.push(Link { endpoint: endpoint.clone(), session, _alive: alive }),
            Answer::Refused(why) => return Err(fail(format!("refused the run: {why}"))),
        }
    }
    Ok(links)
}

/// One query, one answer.
fn ask(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Result<Vec<u8>, String> {
    let replies = session.get(key).payload(payload).timeout(Duration::from_secs(10)).wait().map_err(err("query"))?;
    match replies.recv() {
        Ok(r) => match r.result() {
            Ok(s) => Ok(s.payload().to_bytes().into_owned()),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        },
        Err(_) => Err("no answer (is a `swarm host` listening there?)".into()),
    }
}

impl Links {
    pub fn endpoints(&self) -> Vec<String> {
        self.links.iter().map(|l| l.endpoint.clone()).collect()
    }

    /// Tells every host the run is over; what each counted (`None`: it did
    /// not answer: killed, or cut off).
    pub fn end(&self) -> Vec<Option<HostCount>> {
        let mac = protocol::mac(&self.key, format!("end {}", self.run).as_bytes());
        self.links
            .iter()
            .map(|l| {
                let got = ask(&l.session, &protocol::end_key(&self.run), mac.clone().into_bytes()).ok()?;
                protocol::parse(&got, "end").ok()
            })
            .collect()
    }

    /// A scenario's fault on host `k` (`kill`, `partition MS`, `delay MS`).
    pub fn fault(&self, k: usize, what: &str) -> Result<(), String> {
        let l = self.links.get(k).ok_or_else(|| format!("no host {k}"))?;
        let mac = protocol::mac(&self.key, format!("{what} {}", self.run).as_bytes());
        let f = Fault { what: what.to_string(), mac };
        let bytes = serde_json::to_vec(&f).map_err(|e| e.to_string())?;
        // A killed host may die before it answers.
        match ask(&l.session, &protocol::fault_key(&self.run), bytes) {
            Ok(_) => Ok(()),
            Err(_) if what == "kill" => Ok(()),
            Err(e) => Err(format!("host {}: {e}", l.endpoint)),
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
