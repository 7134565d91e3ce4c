//! The leader's side of the replies: sleep on the reply event until every follower answered a
//! tick (lockstep, ready, bye), or drain what is there until a deadline (paced).

use std::process::Child;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::wire::{Reply, Svc, sem};

/// How long the leader sleeps without any reply before it checks for lost wake-ups, dead
/// followers and re-notifies the missing ones.
const STALL_SLICE: Duration = Duration::from_millis(100);

/// What happened while waiting for replies beyond the normal path.
#[derive(Debug, Default, Clone, Copy)]
pub struct Stalls {
    /// STALL_SLICE periods that passed without all replies
    pub slices: u64,
    /// replies found by draining the subscriber after a slice timed out (= replies whose
    /// notification never woke us: a lost wake-up on the reply path)
    pub found_without_wakeup: u64,
    /// re-notifications sent to followers that had not replied after a slice timed out
    pub kicks: u64,
}

pub struct ReplyWaiter<'a, 'w, 'g> {
    pub waitset: &'a WaitSet<Svc>,
    pub guard: &'a WaitSetGuard<'w, 'g, Svc>,
    pub listener: &'a Listener<Svc>,
    /// one reply subscriber, or one per follower (`routed`: the event id is the follower index)
    pub subs: &'a [Subscriber<Svc, Reply, ()>],
    pub routed: bool,
}

/// Take every available reply to `want` from one subscriber; returns how many.
fn drain(
    sub: &Subscriber<Svc, Reply, ()>,
    want: u64,
    replied: &mut [bool],
    got: &mut usize,
    on_reply: &mut dyn FnMut(&Reply),
) -> Result<usize> {
    let mut found = 0;
    while let Some(s) = sem(sub.receive(), "receive")? {
        let r = *s.payload();
        let i = r.index as usize;
        if r.tick == want && i < replied.len() && !replied[i] {
            replied[i] = true;
            *got += 1;
            found += 1;
            on_reply(&r);
        }
    }
    Ok(found)
}

impl ReplyWaiter<'_, '_, '_> {
    /// Sleep on the WaitSet until every `alive` follower's reply with `tick == want` arrived.
    /// After every STALL_SLICE without completion it drains the subscriber without a
    /// notification, checks that no follower died (unless `exits_ok`), and calls
    /// `kick(replied)` (not polling: the normal path never times out).
    #[allow(clippy::too_many_arguments)]
    pub fn wait(
        &self,
        want: u64,
        alive: &[bool],
        timeout: Duration,
        children: &mut [Child],
        exits_ok: bool,
        stalls: &mut Stalls,
        kick: &dyn Fn(&[bool]) -> Result<u64>,
        mut on_reply: impl FnMut(&Reply),
    ) -> Result<()> {
        let deadline = Instant::now() + timeout;
        let n = alive.len();
        let expected = alive.iter().filter(|a| **a).count();
        let mut got = 0usize;
        // killed followers count as replied
        let mut replied: Vec<bool> = alive.iter().map(|a| !a).collect();
        let mut err: Option<anyhow::Error> = None;
        let mut ids: Vec<usize> = Vec::with_capacity(64);
        while got < expected {
            let now = Instant::now();
            if now >= deadline {
                let missing: Vec<usize> = (0..n).filter(|&i| !replied[i]).take(10).collect();
                bail!("timeout: {got}/{expected} replies for tick {want}, missing e.g. {missing:?} ({stalls:?})");
            }
            let slice = (deadline - now).min(STALL_SLICE);
            let res = self.waitset.wait_and_process_once_with_timeout(
                |id| {
                    if !id.has_event_from(self.guard) {
                        return CallbackProgression::Continue;
                    }
                    // consume the notifications (with routing: note who notified), then drain
                    ids.clear();
                    let routed = self.routed;
                    if let Err(e) = self.listener.try_wait(|ev| {
                        if routed {
                            ids.push(ev.id.as_value());
                        }
                    }) {
                        err = Some(anyhow!("listener.try_wait: {e:?}"));
                        return CallbackProgression::Stop;
                    }
                    let r = if routed {
                        ids.iter()
                            .filter_map(|&i| self.subs.get(i))
                            .try_for_each(|sub| drain(sub, want, &mut replied, &mut got, &mut on_reply).map(|_| ()))
                    } else {
                        drain(&self.subs[0], want, &mut replied, &mut got, &mut on_reply).map(|_| ())
                    };
                    if let Err(e) = r {
                        err = Some(e);
                        return CallbackProgression::Stop;
                    }
                    CallbackProgression::Continue
                },
                slice,
            );
            if let Some(e) = err.take() {
                return Err(e);
            }
            match res {
                // EINTR (SIGSTOP/SIGCONT, ptrace, any caught signal): just wait again; a real
                // SIGINT/SIGTERM comes back as TerminationRequest from the next call
                Ok(WaitSetRunResult::Interrupt) => {}
                Ok(WaitSetRunResult::TerminationRequest) => bail!("terminated by SIGINT/SIGTERM"),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            if got < expected && Instant::now() >= now + slice {
                stalls.slices += 1;
                // our listener may have gone deaf (see follower.rs): try_wait() resets it
                sem(self.listener.try_wait(|_| {}), "listener.try_wait")?;
                for sub in self.subs {
                    stalls.found_without_wakeup += drain(sub, want, &mut replied, &mut got, &mut on_reply)? as u64;
                }
                for (_, c) in children.iter_mut().enumerate().filter(|(i, _)| !exits_ok && alive[*i]) {
                    if let Some(status) = c.try_wait()? {
                        bail!(
                            "follower pid {} died early ({status}); {got}/{expected} replies for tick {want}",
                            c.id()
                        );
                    }
                }
                if got < expected {
                    stalls.kicks += kick(&replied)?;
                }
            }
        }
        Ok(())
    }

    /// Paced: sleep on the WaitSet for at most `slice`, then read every reply that is there
    /// into `batch` (whatever its tick), woken or not.
    pub fn pump(&self, slice: Duration, batch: &mut Vec<Reply>) -> Result<()> {
        match self.waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, slice) {
            Ok(WaitSetRunResult::TerminationRequest) => bail!("terminated by SIGINT/SIGTERM"),
            Ok(_) => {}
            Err(e) => bail!("waitset: {e:?}"),
        }
        sem(self.listener.try_wait(|_| {}), "listener.try_wait")?;
        batch.clear();
        for sub in self.subs {
            while let Some(s) = sem(sub.receive(), "receive")? {
                batch.push(*s.payload());
            }
        }
        Ok(())
    }
}
