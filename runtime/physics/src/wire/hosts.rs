//! A scenario's host faults as physics carries them: asked of the
//! supervisor one after another per host, and, for lockstep, which hosts'
//! links are cut now (their robots are not waited for).

use std::collections::VecDeque;
use swarm_experiment::config::{Mode, place};
use swarm_experiment::driver::HostChange;
use swarm_transport::{ControlMsg, HostFaultKind, sys};

/// A scenario's host fault the supervisor has not carried out yet (each
/// host's are carried out in order).
#[derive(Clone, Copy, Debug)]
struct HostAsk {
    /// The event's entry in the driver's stats (a fault's start).
    stat: Option<usize>,
    asked_ns: u64,
    /// Lockstep waits for it before the next tick (a cut, heal or delay:
    /// the link must be as the scenario says when the senses go out).
    wait: bool,
}

/// Per host of the run: the faults asked and not yet carried out, and
/// whether its link is cut.
pub(super) struct HostFaults {
    asks: Vec<VecDeque<HostAsk>>,
    cut: Vec<bool>,
}

/// Whether a tick waits for `slot`'s answer: lockstep does not wait for a
/// robot of a host the scenario has cut (`cut`, per host). Its sense still
/// goes out and the host drops it, so its ticks are deadline misses and it
/// holds its last command, as `swarm sim` has it.
pub(super) fn awaited(mode: Mode, cut: &[bool], slot: usize) -> bool {
    mode != Mode::Lockstep || !place(slot, cut.len()).is_some_and(|k| cut[k])
}

impl HostFaults {
    /// No fault yet on any of `hosts` hosts.
    pub(super) fn new(hosts: usize) -> HostFaults {
        HostFaults { asks: vec![VecDeque::new(); hosts], cut: vec![false; hosts] }
    }

    /// Per host: whether the scenario has cut its link.
    pub(super) fn cut(&self) -> &[bool] {
        &self.cut
    }

    /// Host faults lockstep waits for before the next tick.
    pub(super) fn waiting(&self) -> bool {
        self.asks.iter().flatten().any(|a| a.wait)
    }

    /// The run goes on without waiting for the faults asked so far.
    pub(super) fn stop_waiting(&mut self) {
        self.asks.iter_mut().flatten().for_each(|a| a.wait = false);
    }

    /// The supervisor has carried out the next fault asked of host
    /// `msg.slot`: the event's detection (stat, seconds), for a fault whose
    /// start lockstep waited for. A kill's detection is its robots' (their
    /// host's liveliness token goes).
    pub(super) fn done(&mut self, msg: &ControlMsg) -> Option<(usize, f64)> {
        let ask = self.asks.get_mut(msg.slot as usize).and_then(VecDeque::pop_front)?;
        let stat = ask.stat.filter(|_| ask.wait)?;
        Some((stat, msg.seen_ns.saturating_sub(ask.asked_ns) as f64 / 1e9))
    }

    /// The scenario changes host `k` (`stat`: the event's entry when it
    /// starts): the fault to ask of the supervisor and its delay, ms.
    pub(super) fn change(&mut self, k: usize, change: &HostChange, stat: Option<usize>) -> (HostFaultKind, u32) {
        let (fault, ms) = match change {
            HostChange::Kill(_) => (HostFaultKind::Kill, 0),
            HostChange::Cut => (HostFaultKind::Cut, 0),
            HostChange::Heal => (HostFaultKind::Heal, 0),
            HostChange::Delay(ms) => (HostFaultKind::Delay, *ms),
        };
        if let Some(c) = self.cut.get_mut(k) {
            match fault {
                HostFaultKind::Cut => *c = true,
                HostFaultKind::Heal => *c = false,
                HostFaultKind::Kill | HostFaultKind::Delay => {}
            }
        }
        let wait = fault != HostFaultKind::Kill;
        if let Some(q) = self.asks.get_mut(k) {
            q.push_back(HostAsk { stat, asked_ns: sys::monotonic_ns(), wait });
        }
        (fault, ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_transport::ControlKind;

    #[test]
    fn lockstep_waits_for_no_robot_of_a_cut_host_and_a_carried_out_cut_is_detected() {
        let mut hosts = HostFaults::new(2);
        let on_host_1: Vec<usize> = (0..8).filter(|&s| place(s, 2) == Some(1)).collect();
        assert!(!on_host_1.is_empty());
        let (fault, _) = hosts.change(1, &HostChange::Cut, Some(7));
        assert!(matches!(fault, HostFaultKind::Cut));
        assert!(hosts.waiting(), "lockstep waits for the cut before the next tick");
        for &slot in &on_host_1 {
            assert!(!awaited(Mode::Lockstep, hosts.cut(), slot), "slot {slot}");
            assert!(awaited(Mode::Realtime, hosts.cut(), slot), "realtime awaits every robot");
        }
        let seen = sys::monotonic_ns() + 1_000_000;
        let (stat, s) = hosts.done(&ControlMsg::new(ControlKind::HostFault, 1, seen, None)).expect("a detection");
        assert_eq!(stat, 7);
        assert!(s >= 0.001, "{s}");
        assert!(!hosts.waiting());
        hosts.change(1, &HostChange::Heal, None);
        assert!(on_host_1.iter().all(|&slot| awaited(Mode::Lockstep, hosts.cut(), slot)));
        assert_eq!(hosts.done(&ControlMsg::new(ControlKind::HostFault, 1, seen, None)), None, "a heal ends no event");
    }
}
