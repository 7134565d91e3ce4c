//! A run's robots on other hosts, from the supervisor's side: the run is
//! offered to every host before physics or any robot starts (a host that
//! cannot be reached or refuses is bad input, exit 2); physics reaches each
//! host itself, one frame per tick each way, and starts, stops and freezes
//! the robots there by orders in its frames, so a remote robot has no
//! process here. A scenario's `host` events are carried out on a thread per
//! host, which also watches that the host still holds the run (physics is
//! told when it goes and comes back), and at the end each host's account is
//! collected for `--json`'s `hosts`.

use super::threads::HostEvent;
use super::{RunError, fail};
use crossbeam_channel::{Receiver, Sender, unbounded};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use swarm_core::latency::HopStats;
use swarm_experiment::config::Experiment;
use swarm_experiment::config::Mode;
use swarm_experiment::error::InputError;
use swarm_hosts::client::{self, Links, Plan};
use swarm_physics::wire::HostReport;
use swarm_transport::HostFaultKind;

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
    /// Frames from the host physics refused.
    pub frames_refused: u64,
    /// Frames and bytes each way (physics' count).
    pub frames_sent: u64,
    pub bytes_sent: u64,
    pub frames_received: u64,
    pub bytes_received: u64,
    /// The network's share of each remote robot's loop: the sense leaving
    /// this machine in the host's frame -> its command back, less the time
    /// on the host, µs.
    pub network_us: HopStats,
    /// Its robots physics lost when the host was seen to go, and when
    /// (CLOCK_MONOTONIC, ns, twice: every one at once): after a host's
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
pub fn offer(exp: &Experiment, spec: &str) -> Result<Option<HostRun>, RunError> {
    let hosts = &exp.hosts;
    if hosts.endpoints.is_empty() {
        return Ok(None);
    }
    let key_path = hosts.key.as_deref().unwrap_or(Path::new(""));
    let key = swarm_hosts::protocol::read_key(key_path).map_err(|e| RunError::Input(InputError::new(None, e)))?;
    let run = swarm_hosts::protocol::run_id().map_err(fail)?;
    let programs: Vec<_> = exp.agents.programs.iter().map(|p| p.argv.clone()).collect();
    // A bridge sends the commands in hand when a robot is this slow:
    // lockstep waits for them all anyway, realtime wants them by the
    // tick's deadline.
    let hold_ms = match exp.runtime.mode {
        Mode::Lockstep => HOLD_MS,
        Mode::Realtime => ((exp.run.dt * 1e3 / 2.0) as u64).clamp(1, HOLD_MS),
    };
    let plan = Plan {
        run: &run,
        robots: exp.run.robots,
        max_robots: exp.runtime.max_robots.max(exp.run.robots),
        max_neighbours: exp.robot.max_neighbours,
        spec,
        ready_timeout: Duration::from_secs_f64(exp.runtime.ready_timeout),
        programs: &programs,
        slot_program: &exp.agents.assign(exp.runtime.max_robots.max(exp.run.robots)),
        hold_ms,
        seed: exp.run.seed,
        wake: exp.runtime.wake,
    };
    let links = client::offer(&hosts.endpoints, &key, &plan)
        .map_err(|e| RunError::Input(InputError::new(Some(&exp.origin.config_path), e.to_string())))?;
    Ok(Some(HostRun {
        links: Arc::new(links),
        endpoints: hosts.endpoints.clone(),
        killed: hosts.endpoints.iter().map(|_| Cell::new(false)).collect(),
        downs: hosts.endpoints.iter().map(|_| Cell::new(0)).collect(),
        backs: hosts.endpoints.iter().map(|_| Cell::new(0)).collect(),
    }))
}

/// How long, at most, a host's bridge holds the commands it has for the
/// robots yet to answer, ms: a slow robot costs its host's others one more
/// frame, never a tick.
const HOLD_MS: u64 = 20;

/// Ends the run on every host and gathers each one's figures, with what
/// physics measured of each (`physics`, in the hosts' order).
pub fn finish(h: &HostRun, exp: &Experiment, physics: &[HostReport]) -> Vec<HostFigures> {
    let counts = h.links.end();
    h.endpoints
        .iter()
        .enumerate()
        .map(|(k, endpoint)| {
            let count = counts.get(k).copied().flatten();
            let p = physics.get(k).cloned().unwrap_or_default();
            HostFigures {
                endpoint: endpoint.clone(),
                robots: client::slots_of(k, h.endpoints.len(), exp.run.robots).len(),
                processes_spawned: count.map(|c| c.processes_spawned),
                processes_alive_at_end: count.map(|c| c.processes_alive_at_end),
                rejected: count.map(|c| c.rejected),
                frames_refused: p.link.frames_refused,
                frames_sent: p.link.frames_sent,
                bytes_sent: p.link.bytes_sent,
                frames_received: p.link.frames_received,
                bytes_received: p.link.bytes_received,
                network_us: p.network_us,
                robots_lost: p.robots_lost,
                lost_ns: p.lost_ns,
                went: h.downs[k].get(),
                came_back: h.backs[k].get(),
            }
        })
        .collect()
}
