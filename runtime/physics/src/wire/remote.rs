//! Robots on other hosts, as physics reaches them: each host is one peer
//! ([`HostLink`]). A remote robot's sense goes into its host's frame of the
//! tick, its command, READY and end come back in the host's; a scenario's
//! process action for it is an order in the host's next frame, carried out
//! there. Physics holds no port of a remote robot: a slot whose host is
//! gone gets its ports here when a robot of it next starts here.

use super::admission::Sender;
use super::{ExchangeError, Wire};
use crate::ends::{FromHost, HostLink, News};
use serde::{Deserialize, Serialize};
use swarm_core::latency::{Durations, HopStats};
use swarm_core::tick::Outgoing;
use swarm_core::world::World;
use swarm_experiment::config::place;
use swarm_transport::{
    CmdKind, CmdMsg, ControlKind, ControlMsg, HostOrder, ProcRequest, RequestKind, SenseHeader, sys,
};

/// What physics measured of one host (`physics.json`'s `hosts`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HostReport {
    /// The network's share of each remote robot's loop: its sense leaving
    /// in the host's frame -> its command back, less the time on the host, µs.
    pub network_us: HopStats,
    /// Its robots lost when the host was seen to go, and when (CLOCK_MONOTONIC ns).
    pub robots_lost: usize,
    pub lost_ns: Option<[u64; 2]>,
    pub link: crate::ends::LinkCount,
}

/// The run's hosts, from physics' side.
pub(super) struct Remote {
    pub(super) link: Box<dyn HostLink>,
    hosts: usize,
    /// Per host: it holds the run (robots placed there start there).
    up: Vec<bool>,
    /// Per slot: the host its current process runs on (None: here), and
    /// whether that process said READY there and has not ended.
    at: Vec<Option<usize>>,
    running: Vec<bool>,
    news: Vec<FromHost>,
    /// Commands from the hosts, to take with the local ones: each with its host.
    pub(super) commands: Vec<(CmdMsg, usize)>,
    network: Vec<Durations>,
    lost: Vec<(usize, Option<[u64; 2]>)>,
}

impl Remote {
    /// The hosts of a run of `robots` at the start (each placed by
    /// [`place`]) over `link`.
    pub(super) fn new(link: Box<dyn HostLink>, hosts: usize, robots: usize) -> Remote {
        Remote {
            link,
            hosts,
            up: vec![true; hosts],
            at: (0..robots).map(|slot| place(slot, hosts)).collect(),
            running: vec![false; robots],
            news: Vec::new(),
            commands: Vec::new(),
            network: vec![Durations::default(); hosts],
            lost: vec![(0, None); hosts],
        }
    }

    /// The host `slot`'s current process runs on.
    pub(super) fn host_of(&self, slot: usize) -> Option<usize> {
        self.at.get(slot).copied().flatten()
    }

    /// Where a new process of `slot` starts: a robot added goes where it
    /// is placed, a restarted one stays where it ran; on this machine if
    /// that host is gone.
    fn start_at(&mut self, slot: usize, restart: bool) -> Option<usize> {
        if self.at.len() <= slot {
            self.at.resize(slot + 1, None);
            self.running.resize(slot + 1, false);
        }
        let wanted = if restart { self.at[slot] } else { place(slot, self.hosts) };
        let k = wanted.filter(|&k| self.up[k]);
        self.at[slot] = k;
        k
    }

    /// Host `k` takes no more robots (a scenario killed it, or it went).
    pub(super) fn stop_placing(&mut self, k: usize) {
        if let Some(u) = self.up.get_mut(k) {
            *u = false;
        }
    }

    pub(super) fn report(&self) -> Vec<HostReport> {
        let counts = self.link.counts();
        (0..self.hosts)
            .map(|k| HostReport {
                network_us: self.network[k].stats(),
                robots_lost: self.lost[k].0,
                lost_ns: self.lost[k].1,
                link: counts.get(k).copied().unwrap_or_default(),
            })
            .collect()
    }
}

/// The order a request to the supervisor is, for a robot on a host.
fn order(r: &ProcRequest, kind: RequestKind) -> Option<HostOrder> {
    Some(match kind {
        RequestKind::Spawn => HostOrder::Start { heading: r.heading },
        RequestKind::Restart => HostOrder::Restart { heading: r.heading },
        RequestKind::Kill => HostOrder::Kill,
        RequestKind::Freeze => HostOrder::Freeze,
        RequestKind::Thaw => HostOrder::Thaw,
        RequestKind::Node | RequestKind::Host => return None,
    })
}

impl Wire<'_> {
    /// The host `slot`'s current process runs on (None: here).
    pub(super) fn host_of(&self, slot: usize) -> Option<usize> {
        self.remote.as_ref().and_then(|r| r.host_of(slot))
    }

    /// Orders the first robots placed on hosts to start (the supervisor
    /// starts those of this machine).
    pub fn start_remote(&mut self, headings: &[f64]) -> Result<(), ExchangeError> {
        let Some(r) = self.remote.as_mut() else { return Ok(()) };
        for (slot, &heading) in headings.iter().enumerate() {
            if let Some(k) = r.host_of(slot) {
                r.link.order(k, slot, HostOrder::Start { heading }).map_err(ExchangeError::Link)?;
            }
        }
        r.link.flush(0).map_err(ExchangeError::Link)
    }

    /// Sends a scenario's request: to the supervisor for a robot of this
    /// machine (its ports opened first if it has none), as an order in its
    /// host's next frame for a robot on a host.
    pub(super) fn route(&mut self, r: ProcRequest) -> Result<(), ExchangeError> {
        let slot = r.slot as usize;
        let kind = RequestKind::try_from(r.kind).ok();
        let host = match (&mut self.remote, kind) {
            (Some(remote), Some(k @ (RequestKind::Spawn | RequestKind::Restart))) => {
                remote.start_at(slot, k == RequestKind::Restart)
            }
            (Some(remote), Some(RequestKind::Kill | RequestKind::Freeze | RequestKind::Thaw)) => remote.host_of(slot),
            _ => None,
        };
        match (host, kind.and_then(|k| order(&r, k)), self.remote.as_mut()) {
            (Some(k), Some(o), Some(remote)) => remote.link.order(k, slot, o).map_err(ExchangeError::Link)?,
            _ => {
                // A slot whose host is gone gets its ports here; one that
                // cannot (descriptors run out) is a robot lost, not the run.
                if matches!(kind, Some(RequestKind::Spawn | RequestKind::Restart))
                    && let Err(e) = self.ports.open_slot(slot)
                {
                    eprintln!("physics: robot {slot} cannot start here: {e}");
                    self.inbox.control.push(ControlMsg::new(ControlKind::Gone, slot, sys::monotonic_ns(), None));
                    return Ok(());
                }
                self.ports.ask(r)?;
                if kind == Some(RequestKind::Spawn) {
                    self.ports.want_ahead(slot);
                }
            }
        }
        Ok(())
    }

    /// Tells `slot`'s robot to exit: over its host's link, or its sense topic.
    pub(super) fn stop_robot(&mut self, slot: usize) -> Result<(), ExchangeError> {
        match (self.host_of(slot), self.remote.as_mut()) {
            (Some(k), Some(r)) => r.link.order(k, slot, HostOrder::Stop).map_err(ExchangeError::Link)?,
            _ => self.ports.stop(slot)?,
        }
        Ok(())
    }

    /// Sends `slot`'s sense in its host's frame: true if it is on a host.
    pub(super) fn send_remote(
        &mut self,
        slot: usize,
        header: SenseHeader,
        sense: &Outgoing,
    ) -> Result<bool, ExchangeError> {
        let Some(r) = self.remote.as_mut() else { return Ok(false) };
        let Some(k) = r.host_of(slot) else { return Ok(false) };
        r.link.sense(k, slot, &header, &sense.neighbours).map_err(ExchangeError::Link)?;
        Ok(true)
    }

    /// Seals and sends every host's frame that holds something.
    pub(super) fn flush_hosts(&mut self, tick: u64) -> Result<(), ExchangeError> {
        match self.remote.as_mut() {
            Some(r) => r.link.flush(tick).map_err(ExchangeError::Link),
            None => Ok(()),
        }
    }

    /// What the hosts sent: READYs admitted, ends and freezes handed to
    /// [`Wire::admin`] as the supervisor's would be, commands kept for
    /// [`Wire::take_commands`].
    pub(super) fn take_news(&mut self) {
        let Some(r) = self.remote.as_mut() else { return };
        let t0 = if self.in_gather { sys::thread_cpu_ns() } else { 0 };
        if let Some(bell) = self.bell {
            bell.clear();
        }
        r.link.receive(&mut r.news);
        let mut all = std::mem::take(&mut r.news);
        for FromHost { host, slot, at_ns, news } in all.drain(..) {
            if r.host_of(slot) != Some(host) {
                // A robot this host no longer runs for the run (its slot
                // started here since): stale.
                continue;
            }
            match news {
                News::Ready => {
                    r.running[slot] = true;
                    self.admission.admit_host(slot);
                    if let Some(asked) = self.procs.join_asked(slot) {
                        self.figures.joins_ready.record(at_ns.saturating_sub(asked));
                    }
                }
                News::Gone => {
                    r.running[slot] = false;
                    self.inbox.control.push(ControlMsg::new(ControlKind::Gone, slot, at_ns, None));
                }
                News::Frozen => self.inbox.control.push(ControlMsg::new(ControlKind::Frozen, slot, at_ns, None)),
                News::Command(c) => {
                    if c.tick == self.tick
                        && let Some(&sent) = self.sent_at.get(slot)
                    {
                        let network = at_ns.saturating_sub(sent).saturating_sub(c.residence_ns);
                        r.network[host].record(network);
                    }
                    let msg = CmdMsg {
                        tick: c.tick,
                        slot: slot as u32,
                        kind: CmdKind::Tick.into(),
                        woke_ns: at_ns.saturating_sub(c.since_woke_ns),
                        sent_ns: at_ns,
                        compute_ns: c.compute_ns,
                        command: c.command,
                        proof: 0,
                        pid: 0,
                        node: 0,
                        wake_node: 0,
                    };
                    r.commands.push((msg, host));
                }
            }
        }
        // Its buffer kept for the next frames.
        r.news = all;
        if self.in_gather {
            let c = &mut self.figures.cost;
            c.remote_gather_ns += (sys::thread_cpu_ns() - t0).saturating_sub(c.clock_ns);
        }
    }

    /// Who sent a command for `slot` from host `host`: the slot's robot if
    /// its process runs there and said READY, else a stale one.
    pub(super) fn host_sender(&self, slot: usize, host: usize) -> Sender {
        match self.host_of(slot) {
            Some(k) if k == host && self.admission.ready(slot) => Sender::Robot,
            Some(k) if k == host => Sender::Stale,
            _ => Sender::Forged,
        }
    }

    /// Host `msg.slot` no longer holds the run: its robots are gone (lost,
    /// unless the scenario killed it), and robots placed there start here.
    pub(super) fn host_down(&mut self, msg: &ControlMsg, world: &World) {
        let k = msg.slot as usize;
        let Some(r) = self.remote.as_mut() else { return };
        if k >= r.hosts {
            return;
        }
        r.stop_placing(k);
        r.link.down(k);
        let mut lost = 0;
        for slot in 0..world.len().min(r.at.len()) {
            if r.at[slot] == Some(k) {
                // Its robots running there (a scenario's kill took them out
                // of the world already); what the host still sends of them
                // is stale from now on, and they start here again.
                lost += std::mem::take(&mut r.running[slot]) as usize;
                r.at[slot] = None;
                self.inbox.control.push(ControlMsg::new(ControlKind::Gone, slot, msg.seen_ns, None));
            }
        }
        r.lost[k] = (r.lost[k].0 + lost, Some([msg.seen_ns, msg.seen_ns]));
    }

    /// A daemon at host `msg.slot` took the run again.
    pub(super) fn host_back(&mut self, msg: &ControlMsg) {
        let k = msg.slot as usize;
        let Some(r) = self.remote.as_mut() else { return };
        if k >= r.hosts {
            return;
        }
        match r.link.back(k, msg.tag) {
            Ok(()) => r.up[k] = true,
            Err(e) => eprintln!("physics: host {} took the run again, but cannot be reached: {e}", k + 1),
        }
    }

    /// A scenario kills host `k`: no robot starts there from now on.
    pub(super) fn host_killed(&mut self, k: usize) {
        if let Some(r) = self.remote.as_mut() {
            r.stop_placing(k);
        }
    }

    /// Says, for each host with a robot among `missing` (which did not start
    /// in time), what its link saw: frames refused (another build, or
    /// another key) or none at all.
    pub(super) fn why_hosts_did_not_start(&self, missing: &[usize]) {
        let Some(r) = self.remote.as_ref() else { return };
        let counts = r.link.counts();
        for (k, c) in counts.iter().enumerate() {
            let n = missing.iter().filter(|&&s| r.host_of(s) == Some(k)).count();
            if n == 0 {
                continue;
            }
            let seen = if c.frames_received == 0 {
                "physics had no frame from it (is its daemon still there, and its link?)".to_string()
            } else if c.frames_refused > 0 {
                format!(
                    "physics refused {} of the {} frames it sent (a host of another build, or with another host key?)",
                    c.frames_refused, c.frames_received
                )
            } else {
                format!("its {} frames were good: its robots did not say ready (see the host's log)", c.frames_received)
            };
            eprintln!("host {}: {n} of its robots did not start: {seen}", k + 1);
        }
    }

    /// What physics measured of each host.
    pub fn host_reports(&self) -> Vec<HostReport> {
        self.remote.as_ref().map(Remote::report).unwrap_or_default()
    }
}
