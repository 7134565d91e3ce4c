//! A run's robots on other hosts, from the supervisor's side: the run is
//! offered to every host before physics or any robot starts (a host that
//! cannot be reached or refuses is bad input, exit 2), a remote robot's
//! process here is its relay, a scenario's `host` events are carried out
//! on a thread per host, and at the end each host's account is collected
//! for `--json`'s `hosts`.

use super::threads::HostEvent;
use super::{RunError, fail};
use crossbeam_channel::{Receiver, Sender, unbounded};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use swarm_core::latency::{Durations, HopStats};
use swarm_experiment::config::Experiment;
use swarm_experiment::error::InputError;
use swarm_hosts::client::{self, Links, Plan};
use swarm_hosts::relay::RelayFigures;
use swarm_transport::{HostFaultKind, Secret};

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
    /// How often the host was seen to stop holding the run (killed, or its
    /// link lost), and how often a daemon there took it again.
    pub went: usize,
    pub came_back: usize,
}

/// The hosts of a run being supervised.
pub struct HostRun {
    pub links: Arc<Links>,
    pub run: String,
    pub relay: PathBuf,
    pub endpoints: Vec<String>,
    /// Per host: a scenario has killed it, or it was seen to go. It takes
    /// no more robots (those placed there run here) until it is back.
    killed: Vec<Cell<bool>>,
    /// Per host: how often it went, and came back.
    downs: Vec<Cell<usize>>,
    backs: Vec<Cell<usize>>,
}

impl HostRun {
    /// The host robot `slot` runs on, if not here.
    pub fn host_of(&self, slot: usize) -> Option<&str> {
        client::place(slot, self.endpoints.len()).filter(|&k| !self.killed[k].get()).map(|k| self.endpoints[k].as_str())
    }

    /// Whether robot `slot` runs on host `k` (as placed, not redirected).
    pub fn placed_on(&self, slot: usize, k: usize) -> bool {
        client::place(slot, self.endpoints.len()) == Some(k)
    }

    pub fn killed(&self, k: usize) {
        if let Some(c) = self.killed.get(k) {
            c.set(true);
        }
    }

    /// Host `k` no longer holds the run.
    pub fn down(&self, k: usize) {
        self.killed(k);
        if let Some(c) = self.downs.get(k) {
            c.set(c.get() + 1);
        }
    }

    /// Host `k` holds the run again: robots placed there go there.
    pub fn back(&self, k: usize) {
        if let (Some(c), Some(b)) = (self.killed.get(k), self.backs.get(k)) {
            c.set(false);
            b.set(b.get() + 1);
        }
    }
}

/// The host daemon's words for a scenario's host fault (a cut lasts until
/// its heal: the host's own limit, an hour, is only a backstop).
pub fn fault_words(kind: HostFaultKind, ms: u32) -> String {
    match kind {
        HostFaultKind::Kill => "kill".into(),
        HostFaultKind::Cut => "partition 3600000".into(),
        HostFaultKind::Heal => "partition 0".into(),
        HostFaultKind::Delay => format!("delay {ms}"),
    }
}

/// How often a host that has gone is offered the run again.
const REOFFER_EVERY: Duration = Duration::from_millis(250);

/// What a host's thread is given to do.
enum Job {
    Fault(String),
    /// The host no longer holds the run (its liveliness token went).
    Gone,
    /// A daemon at its endpoint has taken the run again.
    Back,
    Stop,
}

/// A thread per host: it carries out the run's scenario host faults (a
/// query to a host that is dying can take seconds, and must hold up
/// neither the supervisor's loop nor another host's faults; each host's
/// are carried out in the order asked, each one done is an
/// [`HostEvent::Faulted`]), and watches that the host still holds the run.
/// When it goes ([`HostEvent::Down`]: its daemon died, or its link) its
/// session is dropped, a fault for it fails at once, and another thread
/// offers the run there again every [`REOFFER_EVERY`] until a daemon takes
/// it ([`HostEvent::Back`]): robots placed there from then on run there
/// again.
pub struct FaultWorkers {
    to: Vec<Sender<Job>>,
}

impl FaultWorkers {
    pub fn start(h: &HostRun, events: &Sender<HostEvent>) -> FaultWorkers {
        let to = (0..h.endpoints.len())
            .map(|k| {
                let (tx, rx) = unbounded::<Job>();
                let (links, events, me) = (h.links.clone(), events.clone(), tx.clone());
                let spawned = std::thread::Builder::new()
                    .name(format!("host-{k}"))
                    .spawn(move || host_thread(k, &links, &rx, &me, &events));
                if let Err(e) = spawned {
                    eprintln!("host {k}: no thread for its faults: {e}");
                }
                tx
            })
            .collect();
        FaultWorkers { to }
    }

    /// Asks host `k` to carry out `what`; false if it cannot be asked.
    pub fn send(&self, k: usize, what: String) -> bool {
        self.to.get(k).is_some_and(|t| t.send(Job::Fault(what)).is_ok())
    }
}

impl Drop for FaultWorkers {
    fn drop(&mut self) {
        for t in &self.to {
            let _ = t.send(Job::Stop);
        }
    }
}

/// Watches host `k`'s hold of the run: `Job::Gone` to `me` when it goes.
fn watch(k: usize, links: &Links, me: &Sender<Job>) {
    let me = me.clone();
    if let Err(e) = links.watch(k, move || drop(me.send(Job::Gone))) {
        eprintln!("host {}: cannot watch it ({e}): a loss of it will not be seen", k + 1);
    }
}

/// Offers the run to host `k` until a daemon there takes it (`Job::Back`),
/// the run ends, or the host's thread has stopped.
fn reoffer(k: usize, links: Arc<Links>, me: Sender<Job>) {
    let spawned = std::thread::Builder::new().name(format!("host-{k}-offer")).spawn(move || {
        while !links.ending() {
            if links.reoffer(k).is_ok() {
                let _ = me.send(Job::Back);
                return;
            }
            std::thread::sleep(REOFFER_EVERY);
        }
    });
    if let Err(e) = spawned {
        eprintln!("host {}: no thread to offer it the run again: {e}", k + 1);
    }
}

fn host_thread(k: usize, links: &Arc<Links>, rx: &Receiver<Job>, me: &Sender<Job>, events: &Sender<HostEvent>) {
    watch(k, links, me);
    let mut down = false;
    while let Ok(job) = rx.recv() {
        let sent = match job {
            Job::Fault(_) if down => {
                let error = Some(format!("host {} is gone (it is offered the run again)", k + 1));
                events.send(HostEvent::Faulted { host: k, error })
            }
            Job::Fault(what) => {
                let error = links.fault(k, &what).err().map(|e| e.to_string());
                events.send(HostEvent::Faulted { host: k, error })
            }
            Job::Gone if down => Ok(()),
            Job::Gone => {
                down = true;
                links.lost(k);
                reoffer(k, links.clone(), me.clone());
                events.send(HostEvent::Down { host: k })
            }
            Job::Back => {
                down = false;
                watch(k, links, me);
                events.send(HostEvent::Back { host: k })
            }
            Job::Stop => break,
        };
        if sent.is_err() {
            break;
        }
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
    let programs: Vec<_> = exp.agents.programs.iter().map(|p| p.argv.clone()).collect();
    let plan = Plan {
        run: &run,
        secret,
        robots: exp.run.robots,
        max_robots: exp.runtime.max_robots.max(exp.run.robots),
        max_neighbours: exp.robot.max_neighbours,
        spec,
        ready_timeout: Duration::from_secs_f64(exp.runtime.ready_timeout),
        programs: &programs,
        slot_program: &exp.agents.assign(exp.runtime.max_robots.max(exp.run.robots)),
    };
    let links = client::offer(&hosts.endpoints, &key, &plan)
        .map_err(|e| RunError::Input(InputError::new(Some(&exp.origin.config_path), e.to_string())))?;
    Ok(Some(HostRun {
        links: Arc::new(links),
        run,
        relay,
        endpoints: hosts.endpoints.clone(),
        killed: hosts.endpoints.iter().map(|_| Cell::new(false)).collect(),
        downs: hosts.endpoints.iter().map(|_| Cell::new(0)).collect(),
        backs: hosts.endpoints.iter().map(|_| Cell::new(0)).collect(),
    }))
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
                robots: client::slots_of(k, h.endpoints.len(), exp.run.robots).len(),
                processes_spawned: count.map(|c| c.processes_spawned),
                processes_alive_at_end: count.map(|c| c.processes_alive_at_end),
                rejected: count.map(|c| c.rejected),
                relay_rejected,
                network_us: network.stats(),
                robots_lost: lost.len(),
                lost_ns: lost.iter().min().zip(lost.iter().max()).map(|(a, b)| [*a, *b]),
                went: h.downs[k].get(),
                came_back: h.backs[k].get(),
            }
        })
        .collect()
}
