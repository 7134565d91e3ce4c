//! A scenario's `host` events on the run's hosts: what each host is left
//! with (killed, cuts and delays in force), and what a firing asks of the
//! executor.

use super::{HostChange, Processes, Stage};
use crate::config::place;
use crate::scenario::HostFault;

/// One of the run's hosts as the scenario has left it.
#[derive(Clone, Debug, Default)]
pub(super) struct HostState {
    killed: bool,
    /// Partitions in force (they nest: the link is back when the last ends).
    cuts: u32,
    /// Delays in force, by firing: (tag, ms). The longest applies.
    delays: Vec<(usize, u32)>,
}

impl HostState {
    fn delay(&self) -> u32 {
        self.delays.iter().map(|d| d.1).max().unwrap_or(0)
    }
}

/// What a `host` event did when it fired: its robots, how it is shown.
pub(super) struct HostFired {
    pub targets: usize,
    pub selection: String,
    pub outcome: String,
    pub killed: usize,
}

/// Fires `fault` on host `h` (1 = the first; firing `tag`, stats entry
/// `stat`) as the scenario has left the hosts. A kill takes the host's
/// robots out of the world at once, as `kill` does; a partition or delay is
/// the executor's.
pub(super) fn host_fires<P: Processes + ?Sized>(
    hosts: &mut [HostState],
    stage: &mut Stage<P>,
    (h, fault): (usize, HostFault),
    tag: usize,
    stat: usize,
) -> HostFired {
    let selection = match fault {
        HostFault::Delay { ms, .. } => format!("host {h}: delay {ms} ms"),
        f => format!("host {h}: {}", f.name()),
    };
    let mut fired = HostFired { targets: 0, selection, outcome: "ok".into(), killed: 0 };
    let n = hosts.len();
    let Some(k) = h.checked_sub(1).filter(|&k| k < n) else {
        // Only a live event can get here (a file's are checked against the run).
        fired.outcome = format!("ignored: the run has no host {h}");
        return fired;
    };
    let state = &mut hosts[k];
    if state.killed {
        fired.outcome = format!("ignored: host {h} was killed");
        return fired;
    }
    let world = &stage.swarm.world;
    let slots: Vec<usize> = (0..world.len()).filter(|&s| world.acts(s) && place(s, n) == Some(k)).collect();
    fired.targets = slots.len();
    match fault {
        HostFault::Kill => {
            for &s in &slots {
                stage.swarm.remove(s);
            }
            state.killed = true;
            fired.killed = slots.len();
            stage.procs.host(k, HostChange::Kill(slots), Some(stat));
        }
        HostFault::Partition { .. } => {
            state.cuts += 1;
            if state.cuts == 1 {
                stage.procs.host(k, HostChange::Cut, Some(stat));
            }
        }
        HostFault::Delay { ms, .. } => {
            let before = state.delay();
            state.delays.push((tag, ms));
            if state.delay() != before {
                stage.procs.host(k, HostChange::Delay(state.delay()), Some(stat));
            }
        }
    }
    fired
}

/// A partition or delay of host `h` (1 = the first; firing `tag`) ends.
pub(super) fn host_ends<P: Processes + ?Sized>(
    hosts: &mut [HostState],
    stage: &mut Stage<P>,
    (h, fault): (usize, HostFault),
    tag: usize,
) {
    let Some(k) = h.checked_sub(1).filter(|&k| k < hosts.len()) else { return };
    let state = &mut hosts[k];
    if state.killed {
        return;
    }
    match fault {
        HostFault::Partition { .. } if state.cuts > 0 => {
            state.cuts -= 1;
            if state.cuts == 0 {
                stage.procs.host(k, HostChange::Heal, None);
            }
        }
        HostFault::Delay { .. } => {
            let before = state.delay();
            state.delays.retain(|d| d.0 != tag);
            if state.delay() != before {
                stage.procs.host(k, HostChange::Delay(state.delay()), None);
            }
        }
        _ => {}
    }
}
