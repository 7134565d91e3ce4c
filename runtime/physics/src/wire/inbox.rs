//! What the inbox holds, taken: READYs admitted, processes ended, freezes
//! and host faults confirmed, and this tick's commands into its replies.

use super::Wire;
use super::admission::Sender;
use super::hosts::awaited;
use swarm_core::latency::Hop;
use swarm_core::tick::Reply;
use swarm_core::world::World;
use swarm_experiment::config::Mode;
use swarm_transport::ports::Received;
use swarm_transport::{CmdKind, CmdMsg, ControlKind, ControlMsg, ProcRequest, RequestKind, sys};

impl Wire<'_> {
    /// The supervisor says `msg.slot`'s process ended. True if that was a
    /// loss (not the scenario's doing).
    fn gone(&mut self, msg: &ControlMsg, world: &mut World) -> bool {
        let slot = msg.slot as usize;
        if slot >= world.len() {
            return false;
        }
        let lost = match self.procs.ended(msg) {
            None | Some(true) => false,
            Some(false) => {
                self.admission.unready(slot);
                let lost = world.acts(slot);
                world.alive[slot] = false;
                lost
            }
        };
        // A robot that ended for good (a restart's stays alive) never comes
        // back: a join takes a new slot. Its ports and its latency histogram
        // go with it.
        if !world.alive[slot] {
            self.ports.close_slot(slot);
            self.figures.latency.retire(slot);
        }
        lost
    }

    /// The READYs the inbox holds: each admitted (its node told to the
    /// supervisor) or rejected.
    fn readies(&mut self) {
        for k in 0..self.inbox.commands.len() {
            let Received { msg: c, from } = self.inbox.commands[k];
            if CmdKind::try_from(c.kind) != Ok(CmdKind::Ready) {
                continue;
            }
            let slot = c.slot as usize;
            if !self.admission.admit(slot, c.proof, from.value()) {
                self.figures.tally.rejected += 1;
                continue;
            }
            if let Some(asked) = self.procs.join_asked(slot) {
                self.figures.joins_ready.record(sys::monotonic_ns().saturating_sub(asked));
            }
            let node = ProcRequest { pid: c.pid, node: c.node, wake_node: c.wake_node, ..Default::default() };
            self.procs.ask_with(RequestKind::Node, slot, node);
        }
    }

    /// Handles what the inbox holds besides this tick's commands: robots
    /// that said ready, processes that ended, freezes applied. Marks the
    /// ended ones in `replies` (if given) as gone.
    pub(super) fn admin(&mut self, world: &mut World, mut replies: Option<&mut [Reply]>) {
        self.readies();
        self.figures.tally.malformed += std::mem::take(&mut self.inbox.unknown);
        // A host's end hands back its robots' ends: read those too.
        while !self.inbox.control.is_empty() {
            self.control(world, replies.as_deref_mut());
        }
    }

    /// The control messages the inbox holds.
    fn control(&mut self, world: &mut World, mut replies: Option<&mut [Reply]>) {
        for g in std::mem::take(&mut self.inbox.control) {
            match ControlKind::try_from(g.kind) {
                Ok(ControlKind::Gone) => {
                    if self.gone(&g, world) {
                        self.figures.lost(g.slot as usize);
                    }
                    let awaited = awaited(self.mode, self.hosts.cut(), g.slot as usize);
                    if let Some(r) = replies.as_deref_mut().and_then(|r| r.get_mut(g.slot as usize))
                        && r.pending()
                    {
                        *r = Reply::Gone;
                        self.pending -= awaited as usize;
                    }
                }
                Ok(ControlKind::HostFault) => {
                    if let Some((stat, s)) = self.hosts.done(&g) {
                        self.procs.detected(stat, s);
                    }
                }
                Ok(ControlKind::Frozen) => self.procs.frozen(&g),
                Ok(ControlKind::HostDown) => self.host_down(&g, world),
                Ok(ControlKind::HostBack) => self.host_back(&g),
                Ok(ControlKind::Stop) | Err(_) => {}
            }
        }
    }

    /// Takes this tick's commands from the inbox (and the hosts') into `replies`.
    pub(super) fn take_commands(
        &mut self,
        tick: u64,
        deadline: u64,
        world: &World,
        replies: &mut [Reply],
        last: &mut u64,
    ) {
        let at = Taken { tick, deadline, received: sys::monotonic_ns() };
        std::mem::swap(&mut self.inbox.commands, &mut self.scratch);
        let mut local = std::mem::take(&mut self.scratch);
        for Received { msg: c, from } in local.drain(..) {
            match CmdKind::try_from(c.kind) {
                Ok(CmdKind::Tick) => {}
                Ok(CmdKind::Ready) => continue,
                Err(_) => {
                    self.figures.tally.malformed += 1;
                    continue;
                }
            }
            // Only the slot's admitted publisher, with its proof, acts for
            // it; a predecessor's leftovers are stale, anything else forged.
            let sender = self.admission.sender(c.slot as usize, c.proof, from.value());
            self.take(&c, sender, at, world, replies, last);
        }
        self.scratch = local;
        // The hosts' commands, timed only on a pass that has some (most
        // passes are a local robot's wake-up: two clock reads each would
        // cost more than what they time).
        let Some(r) = self.remote.as_mut().filter(|r| !r.commands.is_empty()) else { return };
        let t0 = sys::thread_cpu_ns();
        let mut remote = std::mem::take(&mut r.commands);
        for (c, host) in remote.drain(..) {
            // A host's frame is sealed for the run and that host, and names
            // only slots placed there.
            let sender = self.host_sender(c.slot as usize, host);
            self.take(&c, sender, at, world, replies, last);
        }
        if let Some(r) = self.remote.as_mut() {
            r.commands = remote;
        }
        let c = &mut self.figures.cost;
        c.remote_gather_ns += (sys::thread_cpu_ns() - t0).saturating_sub(c.clock_ns);
    }

    /// Takes one command of `sender` into `replies`.
    fn take(&mut self, c: &CmdMsg, sender: Sender, at: Taken, world: &World, replies: &mut [Reply], last: &mut u64) {
        let Taken { tick, deadline, received } = at;
        let slot = c.slot as usize;
        match sender {
            Sender::Robot => {}
            Sender::Stale => return,
            Sender::Forged => {
                self.figures.tally.rejected += 1;
                return;
            }
        }
        // Only a robot asked this tick may answer.
        let Some(reply) = replies.get_mut(slot).filter(|r| world.acts(slot) && r.asked()) else { return };
        let on_time = self.mode == Mode::Lockstep || c.sent_ns <= deadline;
        let figures = &mut self.figures;
        if c.tick == tick && reply.pending() && on_time {
            figures.latency.record(Hop::SenseToWake, c.woke_ns.saturating_sub(self.sent_at[slot]));
            figures.computed(slot, c.compute_ns);
            // Realtime reads commands at set times (a quarter tick before
            // the deadline, and at it): the loop ends when the robot
            // published (the sample is in shared memory from then on),
            // and there is no hop to physics.
            let arrived = match self.mode {
                Mode::Lockstep => {
                    figures.latency.record(Hop::CommandToPhysics, received.saturating_sub(c.sent_ns));
                    received
                }
                Mode::Realtime => c.sent_ns,
            };
            figures.looped(slot, arrived.saturating_sub(self.sent_at[slot]));
            *last = (*last).max(arrived);
            if let Some(asked) = self.procs.joined(slot) {
                figures.joins.record(arrived.saturating_sub(asked));
            }
            *reply = Reply::Answered(c.command);
            // A cut robot's answer leaked through: taken, never awaited.
            self.pending -= awaited(self.mode, self.hosts.cut(), slot) as usize;
            if self.pending == 0 {
                figures.latency.record(Hop::Tick, *last - self.t0);
            }
        } else if c.tick < tick {
            // An earlier tick's: held from now on (unless this tick's
            // answer came already).
            figures.tally.late += 1;
            if let Reply::Waiting { late, .. } = reply {
                *late = Some(c.command);
            }
        } else if c.tick == tick
            && let Reply::Waiting { after, .. } = reply
        {
            // Realtime, published after this tick's deadline: held from
            // the next tick on.
            figures.tally.late += 1;
            *after = Some(c.command);
        }
    }
}

/// When a batch of commands is taken: the tick, its deadline and when
/// physics read them (CLOCK_MONOTONIC ns).
#[derive(Clone, Copy)]
struct Taken {
    tick: u64,
    deadline: u64,
    received: u64,
}
