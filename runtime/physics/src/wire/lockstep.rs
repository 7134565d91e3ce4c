//! Lockstep gathering: a tick waits for every awaited robot's command, or
//! its deadline.

use super::hosts::awaited;
use super::{ExchangeError, Wire};
use std::time::Duration;
use swarm_core::tick::Reply;
use swarm_core::world::World;
use swarm_transport::sys;

impl Wire<'_> {
    /// Lockstep: sleeps on the robots' wake-ups until every command is in or
    /// the deadline passes. Reads the inbox at least once (robots gone, a
    /// stop), even when nothing is pending.
    pub(super) fn lockstep_gather(
        &mut self,
        tick: u64,
        deadline: u64,
        world: &mut World,
        replies: &mut [Reply],
        last: &mut u64,
    ) -> Result<(), ExchangeError> {
        let mut drained = false;
        self.ports.in_use.set(world.len());
        loop {
            let now = sys::monotonic_ns();
            let done = self.pending == 0 || now >= deadline;
            if done && drained {
                return Ok(());
            }
            let timeout = if done { Duration::ZERO } else { Duration::from_nanos(deadline - now) };
            // Only the robots still awaited this tick: the others (answered,
            // gone, frozen, held, on a cut host) may say what they like.
            let (mode, cut) = (self.mode, self.hosts.cut());
            let wanted = |s: usize| replies.get(s).is_some_and(Reply::pending) && awaited(mode, cut, s);
            let fired = self.ports.pump(&self.sleep, timeout, &mut self.inbox, Some(&wanted))?;
            // Nothing reaches the hosts' mailbox without ringing its bell
            // after: a pass it did not ring has no frame to open.
            if fired.has(super::SLEEP_BELL) {
                self.take_news();
            }
            drained = true;
            self.admin(world, Some(replies));
            self.take_commands(tick, deadline, world, replies, last);
            self.stop |= self.inbox.stop;
        }
    }
}
