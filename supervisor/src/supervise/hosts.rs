//! A run's robots on other hosts, from the supervisor's side: the run is
//! offered to every host before physics or any robot starts (a host that
//! cannot be reached or refuses is bad input, exit 2), a remote robot's
//! process here is its relay, and at the end each host's account is
//! collected for `--json`'s `hosts`.

use super::{RunError, fail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;
use swarm_core::latency::{Durations, HopStats};
use swarm_experiment::config::Experiment;
use swarm_experiment::error::InputError;
use swarm_hosts::client::{self, Links, Plan};
use swarm_hosts::relay::RelayFigures;
use swarm_transport::Secret;

/// What `--json` says of one host.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HostFigures {
    pub endpoint: String,
    /// Robots placed there at the start.
    pub robots: usize,
    /// Robot processes the host started, and those alive when the run
    /// ended (`None`: the host did not answer the run's end: it was killed).
    pub processes_spawned: Option<usize>,
    pub processes_alive_at_end: Option<usize>,
    /// Frames and messages the host refused.
    pub rejected: Option<u64>,
    /// Frames from the host its relays refused.
    pub relay_rejected: u64,
    /// The network's share of each remote robot's loop: the sense leaving
    /// this machine -> its command back, less the time on the host, µs.
    pub network_us: HopStats,
    /// Its robots whose relay learnt the host no longer runs them, and when
    /// the first and the last did (CLOCK_MONOTONIC, ns): after a host's
    /// death, how long the run took to know.
    pub robots_lost: usize,
    pub lost_ns: Option<[u64; 2]>,
}

/// The hosts of a run being supervised.
pub struct HostRun {
    pub links: Links,
    pub run: String,
    pub relay: PathBuf,
    pub endpoints: Vec<String>,
}

impl HostRun {
    /// The host robot `slot` runs on, if not here.
    pub fn host_of(&self, slot: usize) -> Option<&str> {
        client::place(slot, self.endpoints.len()).map(|k| self.endpoints[k].as_str())
    }
}

/// Offers the run to its hosts (none: `None`).
pub fn offer(exp: &Experiment, secret: &Secret, spec: &str) -> Result<Option<HostRun>, RunError> {
    let hosts = &exp.hosts;
    if hosts.endpoints.is_empty() {
        return Ok(None);
    }
    let relay = super::sibling_binary("swarm-relay", "relay binary")?;
    let key_path = hosts.key.as_deref().unwrap_or(Path::new(""));
    let key = swarm_hosts::protocol::read_key(key_path).map_err(|e| RunError::Input(InputError::new(None, e)))?;
    let run = swarm_hosts::protocol::run_id().map_err(fail)?;
    let plan = Plan {
        run: &run,
        secret,
        robots: exp.robots,
        max_robots: exp.runtime.max_robots.max(exp.robots),
        max_neighbours: exp.max_neighbours,
        spec,
        ready_timeout: Duration::from_secs_f64(exp.runtime.ready_timeout),
    };
    let links = client::offer(&hosts.endpoints, &key, &plan)
        .map_err(|e| RunError::Input(InputError::new(Some(&exp.config_path), e.to_string())))?;
    Ok(Some(HostRun { links, run, relay, endpoints: hosts.endpoints.clone() }))
}

/// Ends the run on every host and gathers each one's figures (with its
/// relays', which they left in the run's folder `files`).
pub fn finish(h: &HostRun, exp: &Experiment, files: &Path) -> Vec<HostFigures> {
    let counts = h.links.end();
    let mut relays: Vec<RelayFigures> = Vec::new();
    if let Ok(rd) = std::fs::read_dir(files) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("relay-")
                && let Ok(text) = std::fs::read_to_string(e.path())
                && let Ok(f) = serde_json::from_str(&text)
            {
                relays.push(f);
            }
        }
    }
    h.endpoints
        .iter()
        .enumerate()
        .map(|(k, endpoint)| {
            let mut network = Durations::default();
            let mut relay_rejected = 0;
            let mut lost: Vec<u64> = Vec::new();
            for r in relays.iter().filter(|r| &r.host == endpoint) {
                relay_rejected += r.rejected;
                lost.extend(r.lost_ns);
                for &ns in &r.network_ns {
                    network.record(ns);
                }
            }
            let count = counts.get(k).copied().flatten();
            HostFigures {
                endpoint: endpoint.clone(),
                robots: client::slots_of(k, h.endpoints.len(), exp.robots).len(),
                processes_spawned: count.map(|c| c.processes_spawned),
                processes_alive_at_end: count.map(|c| c.processes_alive_at_end),
                rejected: count.map(|c| c.rejected),
                relay_rejected,
                network_us: network.stats(),
                robots_lost: lost.len(),
                lost_ns: lost.iter().min().zip(lost.iter().max()).map(|(a, b)| [*a, *b]),
            }
        })
        .collect()
}
