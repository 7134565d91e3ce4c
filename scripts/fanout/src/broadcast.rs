//! The leader's side of the ticks: publish tick `k` to every live follower and wake it, and
//! re-notify the ones that have not answered.

use std::time::Instant;

use anyhow::{Result, anyhow};
use iceoryx2::port::notifier::{ListenerKey, Notifier};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::wire::{ALL, KIND_TICK, SemSvc, Svc, Tick, Variant, sem};

/// The leader's notifiers on the tick events, as `leader::Ports` creates them.
pub enum TickNotifiers {
    /// datagram-socket events (`Svc`): one per follower, or one for all
    Socket(Vec<Notifier<Svc>>),
    /// semaphore events (`SemSvc`, `per-sem`): one per follower
    Semaphore(Vec<Notifier<SemSvc>>),
}

/// How the leader reaches follower i.
pub enum Wake {
    /// one notifier per follower (per) or one for all (shared)
    Notifiers(Vec<Notifier<Svc>>),
    /// one notifier, one ListenerKey per follower (keyed)
    Keyed(Box<Notifier<Svc>>, Vec<ListenerKey>),
    /// one semaphore notifier per follower (per-sem)
    Semaphores(Vec<Notifier<SemSvc>>),
}

impl Wake {
    /// Once every follower's listener is registered (they are all ready): with `keyed`, look up
    /// each follower's key by its listener's name `f<index>`.
    pub fn new(variant: Variant, notifiers: TickNotifiers, n: usize) -> Result<Wake> {
        let mut notifiers = match notifiers {
            TickNotifiers::Semaphore(nts) => return Ok(Wake::Semaphores(nts)),
            TickNotifiers::Socket(nts) => nts,
        };
        if variant != Variant::Keyed {
            return Ok(Wake::Notifiers(notifiers));
        }
        let notifier = notifiers.pop().expect("one notifier");
        let mut keys: Vec<Option<ListenerKey>> = vec![None; n];
        notifier.for_each_listener(|monofier, details| {
            if let Some(i) = details.listener_name.as_str().strip_prefix('f').and_then(|s| s.parse::<usize>().ok())
                && i < n
            {
                keys[i] = Some(monofier.listener_key());
            }
            CallbackProgression::Continue
        });
        let keys: Option<Vec<ListenerKey>> = keys.into_iter().collect();
        Ok(Wake::Keyed(Box::new(notifier), keys.ok_or_else(|| anyhow!("not every follower's listener was found"))?))
    }

    /// Wake follower `i` (or, with one shared notifier, everybody); returns the listeners reached.
    fn notify(&self, i: usize) -> Result<usize> {
        match self {
            Wake::Notifiers(nts) => sem(nts[i.min(nts.len() - 1)].notify(), "notify"),
            Wake::Keyed(nt, keys) => {
                sem(nt.notify_single_listener(&keys[i]), "notify_single_listener")?;
                Ok(1)
            }
            Wake::Semaphores(nts) => sem(nts[i].notify(), "notify"),
        }
    }
}

/// The tick publishers and their wake-ups, and who is still there to receive them.
pub struct Broadcast {
    /// one publisher (shared) or one per follower
    pubs: Vec<Publisher<Svc, Tick, ()>>,
    wake: Wake,
    /// false for a follower killed by `--kill-at`
    pub alive: Vec<bool>,
    /// when each follower's tick message went out (paced round trips)
    pub sent: Vec<Instant>,
    /// (samples delivered, listeners notified) short of the expected counts, summed over ticks
    pub short: (u64, u64),
}

impl Broadcast {
    pub fn new(pubs: Vec<Publisher<Svc, Tick, ()>>, wake: Wake, n: usize) -> Broadcast {
        Broadcast { pubs, wake, alive: vec![true; n], sent: vec![Instant::now(); n], short: (0, 0) }
    }

    /// Publish tick `k` of `kind` to every live follower and notify it.
    pub fn send_all(&mut self, k: u64, kind: u32) -> Result<()> {
        let shared = self.pubs.len() == 1;
        let per_service = if shared { self.alive.iter().filter(|a| **a).count() } else { 1 };
        for (i, p) in self.pubs.iter().enumerate() {
            if !shared && !self.alive[i] {
                continue; // a killed follower's service: nobody to wake
            }
            let now = Instant::now();
            if shared {
                self.sent.iter_mut().for_each(|c| *c = now);
            } else {
                self.sent[i] = now;
            }
            let target = if shared { ALL } else { i as u32 };
            let sample = sem(p.loan_uninit(), "loan_uninit")?;
            let sample =
                sample.write_payload(Tick { tick: k, kind, target, data: [k as f64, target as f64, 0.5, 0.25] });
            // send() returns the number of subscribers that got the sample
            let delivered = sem(sample.send(), "send")?;
            // notify() returns the number of listeners it reached
            let notified = self.wake.notify(i)?;
            // (at exit a follower may already be gone when its notification is sent)
            if kind == KIND_TICK && (delivered < per_service || notified < per_service) {
                let (a, b) = self.short;
                let (da, db) = (per_service - delivered.min(per_service), per_service - notified.min(per_service));
                if a + b < 5 {
                    eprintln!(
                        "warning: tick {k} service {i}: sample delivered to {delivered}, notification to {notified} of {per_service}"
                    );
                }
                self.short = (a + da as u64, b + db as u64);
            }
        }
        Ok(())
    }

    /// Re-notify the followers that have not replied yet (only after a stall without progress);
    /// returns the notifications sent.
    pub fn kick(&self, replied: &[bool]) -> Result<u64> {
        if let Wake::Notifiers(nts) = &self.wake
            && nts.len() == 1
        {
            sem(nts[0].notify(), "notify")?;
            return Ok(1);
        }
        let mut kicks = 0;
        for (i, _) in replied.iter().enumerate().filter(|(_, r)| !**r) {
            self.wake.notify(i)?;
            kicks += 1;
        }
        Ok(kicks)
    }
}
