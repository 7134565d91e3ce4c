//! Realtime gathering: each tick is due on the wall clock, and a command
//! counts by its robot's own stamp, whenever physics gets to read it.

use super::{ExchangeError, Wire};
use crate::MAX_LAG;
use std::time::Duration;
use swarm_core::tick::Reply;
use swarm_core::world::World;
use swarm_transport::ports::Sleep;
use swarm_transport::sys;

/// The realtime schedule: tick k is due at `wall0 + k·dt` (CLOCK_MONOTONIC
/// ns). A tick that starts more than [`MAX_LAG`] late moves `wall0` by its lag
/// (the schedule slips), so the ticks after a stall get their whole window
/// instead of running back to back with none.
#[derive(Clone, Copy, Debug)]
pub(super) struct Schedule {
    wall0: u64,
    dt_ns: f64,
}

impl Schedule {
    pub(super) fn due(&self, tick: u64) -> u64 {
        self.wall0 + (tick as f64 * self.dt_ns) as u64
    }

    /// Tick `tick` starts at `now`: its lag, and whether the schedule slipped.
    pub(super) fn start(&mut self, tick: u64, now: u64) -> (u64, bool) {
        let lag = now.saturating_sub(self.due(tick));
        let slipped = lag > MAX_LAG.as_nanos() as u64;
        if slipped {
            self.wall0 += lag;
        }
        (lag, slipped)
    }
}

/// Realtime: the first read of a tick's commands comes this long before its
/// deadline (a quarter of the tick, at least 1 ms, at most 5 ms): by then
/// most robots have answered, and reading 200 command topics takes about
/// 0.5 ms that the next tick would otherwise wait for.
fn early_read_ns(dt: f64) -> u64 {
    ((dt * 1e9 / 4.0) as u64).clamp(1_000_000, 5_000_000)
}

/// What realtime gathering sleeps on and reads by.
#[derive(Clone, Copy)]
pub struct Realtime<'a> {
    /// Wakes on control messages and the timer only.
    control_only: Sleep<'a>,
    timer: &'a sys::Timer,
    /// How long before the deadline the commands are read first.
    early_read_ns: u64,
    pub(super) schedule: Schedule,
}

impl<'a> Realtime<'a> {
    /// Ticks of `dt` s, sleeping on `control_only` and `timer` (one of its
    /// descriptors); the schedule starts at [`Wire::start_clock`].
    pub fn new(control_only: Sleep<'a>, timer: &'a sys::Timer, dt: f64) -> Realtime<'a> {
        let schedule = Schedule { wall0: sys::monotonic_ns(), dt_ns: dt * 1e9 };
        Realtime { control_only, timer, early_read_ns: early_read_ns(dt), schedule }
    }

    /// The schedule starts now.
    pub(super) fn start_clock(&mut self) {
        self.schedule.wall0 = sys::monotonic_ns();
    }
}

impl Wire<'_> {
    /// Realtime: a command is on time when its robot published it by the
    /// deadline (its own CLOCK_MONOTONIC stamp), however late physics gets to
    /// read it. Physics sleeps on the clock and control messages alone (a
    /// wake-up per command would steal the robots' cores) and reads the
    /// commands twice: a quarter of a tick before the deadline ([`early_read_ns`]), when most are
    /// in, and at the deadline only the slots still unanswered, so the next
    /// tick waits for that short read alone.
    pub(super) fn realtime_gather(
        &mut self,
        rt: Realtime<'_>,
        tick: u64,
        deadline: u64,
        world: &mut World,
        replies: &mut [Reply],
        last: &mut u64,
    ) -> Result<(), ExchangeError> {
        let early = deadline.saturating_sub(rt.early_read_ns);
        self.ports.in_use.set(world.len());
        // The senses are out and the robots compute: a join's next slots
        // get their ports now rather than on its path.
        self.ports.open_ahead_due();
        for (at, all) in [(early, true), (deadline, false)] {
            rt.timer.fire_at(at).map_err(|e| ExchangeError::Timer(e.into()))?;
            // Control messages (robots gone, a stop) are read at least once
            // per read, even when the tick started too late to wait at all.
            let mut waited = false;
            loop {
                let now = sys::monotonic_ns();
                if now >= at && waited {
                    break;
                }
                let timeout = Duration::from_nanos(at.saturating_sub(now));
                self.ports.pump(&rt.control_only, timeout, &mut self.inbox, None)?;
                self.take_news();
                self.admin(world, Some(replies));
                self.stop |= self.inbox.stop;
                waited = true;
            }
            let unanswered = |slot: usize| replies.get(slot).is_none_or(|r| !matches!(r, Reply::Answered(_)));
            self.ports.sweep(&mut self.inbox.commands, |s| all || unanswered(s))?;
            self.take_news();
            self.admin(world, Some(replies));
            self.take_commands(tick, deadline, world, replies, last);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After a 300 ms stall the next tick is due a whole dt after the late
    /// one started, not in the past (which would run the 30 missed ticks
    /// back to back, each with no time for any robot to answer).
    #[test]
    fn a_stall_slips_the_schedule_once() {
        let ms = 1_000_000;
        let mut s = Schedule { wall0: 0, dt_ns: 10.0 * ms as f64 };
        assert_eq!(s.start(0, ms), (ms, false), "1 ms late keeps the schedule");
        assert_eq!(s.due(1), 10 * ms);
        assert_eq!(s.start(1, 310 * ms), (300 * ms, true));
        assert_eq!(s.due(2), 320 * ms, "tick 2 gets a whole dt after tick 1 started");
        assert_eq!(s.start(2, 320 * ms), (0, false), "on time again: no second slip");
    }
}
