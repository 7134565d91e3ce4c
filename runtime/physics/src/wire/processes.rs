//! A scenario's process side under `swarm run`: requests to the supervisor
//! ([`Processes`]), sent at the next boundary.

use super::Wire;
use std::sync::Arc;
use swarm_experiment::driver::{BinaryGrid, GrayShape, HostChange, Processes};
use swarm_transport::{ProcRequest, RequestKind};

impl Processes for Wire<'_> {
    fn added(&mut self, slot: usize, heading: f64) {
        self.procs.added(slot);
        self.admission.grow(slot);
        self.procs.ask(RequestKind::Spawn, slot, heading);
    }
    fn killed(&mut self, slot: usize, stat: usize) {
        self.procs.down(slot, stat);
        self.procs.ask(RequestKind::Kill, slot, 0.0);
    }
    fn removed(&mut self, slot: usize, stat: usize) {
        self.procs.down(slot, stat);
        self.procs.stop(slot);
    }
    fn restarted(&mut self, slot: usize, heading: f64, stat: usize) {
        self.procs.down(slot, stat);
        self.admission.unready(slot);
        self.procs.ask(RequestKind::Restart, slot, heading);
    }
    fn frozen(&mut self, slot: usize, stat: usize) {
        // Every freeze asks (a nested one finds the process stopped
        // already), so each gets its detection; the last thaw continues it.
        self.procs.freeze(slot, stat);
        self.procs.ask(RequestKind::Freeze, slot, 0.0);
        self.freezes.freeze(slot);
    }
    fn thawed(&mut self, slot: usize) {
        self.procs.ask(RequestKind::Thaw, slot, 0.0);
        self.freezes.thaw(slot);
    }
    fn emulated(&self) -> bool {
        false
    }
    fn shapes(&mut self, shapes: &Arc<Vec<GrayShape>>, drawn: &BinaryGrid) -> bool {
        // Beside the robots' spec, before the sense that names it: a robot
        // that meets a target it does not know reads it from there. Robots
        // on other hosts have no such folder.
        self.shapes.as_mut().is_some_and(|sink| sink.drawn(shapes.len() - 1, drawn))
    }
    fn host(&mut self, k: usize, change: HostChange, stat: Option<usize>) {
        if let HostChange::Kill(slots) = &change {
            self.host_killed(k);
            for &slot in slots {
                match stat {
                    Some(stat) => self.procs.down(slot, stat),
                    None => self.procs.expect_exit(slot),
                }
            }
        }
        let (fault, ms) = self.hosts.change(k, &change, stat);
        self.procs.ask_with(RequestKind::Host, k, ProcRequest { fault: fault.into(), ms, ..Default::default() });
    }
}
