//! A scenario's process side as physics carries it out: the requests it
//! sends the supervisor (spawn, kill, freeze, thaw, restart, host faults),
//! the stops it sends robots, and the faults not yet confirmed, whose
//! confirmations are the events' detection times.

use swarm_transport::{ControlMsg, ProcRequest, RequestKind, sys};

/// A process fault the supervisor has not confirmed yet.
#[derive(Clone, Copy, Debug)]
struct Unconfirmed {
    /// The event's entry in the driver's stats.
    stat: usize,
    /// When physics asked for it, CLOCK_MONOTONIC ns.
    asked_ns: u64,
    /// A freeze (confirmed by FROZEN), else a kill, removal or restart
    /// (confirmed by GONE).
    freeze: bool,
}

/// Each slot's process, as the scenario's faults know it.
#[derive(Clone, Debug, Default)]
struct Proc {
    /// When physics asked for this added robot's process, until its first
    /// command.
    join_ns: Option<u64>,
    /// The scenario ended or replaced this process: its exit is no loss.
    expected_exit: bool,
    unconfirmed: Vec<Unconfirmed>,
}

/// The requests and stops to send at the next boundary, and the faults
/// asked and not yet confirmed.
pub(super) struct Procs {
    slots: Vec<Proc>,
    requests: Vec<ProcRequest>,
    stops: Vec<usize>,
    detected: Vec<(usize, f64)>,
}

/// Seconds from `from` to `to`, CLOCK_MONOTONIC ns.
fn seconds(from: u64, to: u64) -> f64 {
    to.saturating_sub(from) as f64 / 1e9
}

impl Procs {
    /// `robots` robots, none asked anything.
    pub(super) fn new(robots: usize) -> Procs {
        Procs { slots: vec![Proc::default(); robots], requests: Vec::new(), stops: Vec::new(), detected: Vec::new() }
    }

    /// Asks the supervisor for `kind` of `slot` at the next boundary.
    pub(super) fn ask(&mut self, kind: RequestKind, slot: usize, heading: f64) {
        self.ask_with(kind, slot, ProcRequest { heading, ..Default::default() });
    }

    pub(super) fn ask_with(&mut self, kind: RequestKind, slot: usize, r: ProcRequest) {
        self.requests.push(ProcRequest { kind: kind.into(), slot: slot as u32, sent_ns: sys::monotonic_ns(), ..r });
    }

    /// Tells `slot`'s robot to exit at the next boundary.
    pub(super) fn stop(&mut self, slot: usize) {
        self.stops.push(slot);
    }

    /// The requests and stops to send now.
    pub(super) fn outgoing(&mut self) -> (Vec<ProcRequest>, Vec<usize>) {
        (std::mem::take(&mut self.requests), std::mem::take(&mut self.stops))
    }

    /// A run that ends now starts no process (the bodies were added all the
    /// same, as in `swarm sim`).
    pub(super) fn drop_starts(&mut self) {
        self.requests
            .retain(|r| !matches!(RequestKind::try_from(r.kind), Ok(RequestKind::Spawn | RequestKind::Restart)));
    }

    /// Slot `slot` is added: its process is asked for now.
    pub(super) fn added(&mut self, slot: usize) {
        self.slots.resize_with(slot + 1, Proc::default);
        self.slots[slot].join_ns = Some(sys::monotonic_ns());
    }

    /// When the added robot `slot`'s process was asked for, while it has
    /// not answered yet.
    pub(super) fn join_asked(&self, slot: usize) -> Option<u64> {
        self.slots.get(slot).and_then(|p| p.join_ns)
    }

    /// The added robot `slot` answered: when its process was asked for.
    pub(super) fn joined(&mut self, slot: usize) -> Option<u64> {
        self.slots.get_mut(slot).and_then(|p| p.join_ns.take())
    }

    /// The scenario takes `slot`'s process down (event `stat`).
    pub(super) fn down(&mut self, slot: usize, stat: usize) {
        let p = &mut self.slots[slot];
        p.expected_exit = true;
        p.unconfirmed.push(Unconfirmed { stat, asked_ns: sys::monotonic_ns(), freeze: false });
    }

    /// `slot`'s process ends, and that is no loss (a host killed with it,
    /// after its event; a robot that never started).
    pub(super) fn expect_exit(&mut self, slot: usize) {
        self.slots[slot].expected_exit = true;
    }

    /// The scenario freezes `slot` (event `stat`).
    pub(super) fn freeze(&mut self, slot: usize, stat: usize) {
        self.slots[slot].unconfirmed.push(Unconfirmed { stat, asked_ns: sys::monotonic_ns(), freeze: true });
    }

    /// The supervisor says `msg.slot`'s process ended: the detections of the
    /// faults that ended it. Some(true) if the scenario expected it, None
    /// for a slot physics does not know.
    pub(super) fn ended(&mut self, msg: &ControlMsg) -> Option<bool> {
        let p = self.slots.get_mut(msg.slot as usize)?;
        for f in p.unconfirmed.iter().filter(|f| !f.freeze) {
            let from = msg.killed_at().unwrap_or(f.asked_ns);
            self.detected.push((f.stat, seconds(from, msg.seen_ns)));
        }
        p.unconfirmed.retain(|f| f.freeze);
        Some(std::mem::take(&mut p.expected_exit))
    }

    /// The supervisor says it froze `msg.slot`: the oldest freeze asked is
    /// detected.
    pub(super) fn frozen(&mut self, msg: &ControlMsg) {
        let Some(p) = self.slots.get_mut(msg.slot as usize) else { return };
        if let Some(k) = p.unconfirmed.iter().position(|f| f.freeze) {
            let f = p.unconfirmed.remove(k);
            self.detected.push((f.stat, seconds(f.asked_ns, msg.seen_ns)));
        }
    }

    /// A detection found elsewhere (a host fault carried out).
    pub(super) fn detected(&mut self, stat: usize, seconds: f64) {
        self.detected.push((stat, seconds));
    }

    /// The detections since the last call.
    pub(super) fn detections(&mut self) -> Vec<(usize, f64)> {
        std::mem::take(&mut self.detected)
    }

    /// Whether some fault asked has not been confirmed.
    pub(super) fn unconfirmed(&self) -> bool {
        self.slots.iter().any(|p| !p.unconfirmed.is_empty())
    }
}
