//! Where a physics tick's time goes, phase by phase, and where the robot-ticks
//! that missed their deadline fall: the answer to "why is the run less
//! punctual than the raw fan-out", printed by `swarm run --json`
//! as `phases_us` and `misses`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarm_core::latency::{Durations, HopStats};

/// A tick whose start lagged the schedule by more than this counts as a late
/// start in [`Misses::in_late_ticks`].
const LATE_START_NS: u64 = 1_000_000;

/// Deadline misses by what the tick and the robot were doing.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Misses {
    /// By the robot's place in its tick's send order, in tenths: `[0]` were
    /// the first 10 % of senses sent, `[9]` the last.
    pub by_send_tenth: [u64; 10],
    /// In ticks that physics started more than 1 ms behind the schedule.
    pub in_late_ticks: u64,
    /// In ticks at which the observer took a metric sample (coverage).
    pub in_sample_ticks: u64,
}

/// The phases of a tick, in loop order, each timed from the end of the one
/// before (CLOCK_MONOTONIC ns).
#[derive(Default)]
pub struct Phases {
    /// The observer saw the previous tick -> `begin`: the scenario's
    /// boundary, `prepare`, the neighbourhoods.
    prelude: Durations,
    /// `begin` -> `gather`: faults drawn, every sense written and notified.
    sense: Durations,
    /// `gather`: waiting for the commands (realtime: until the deadline).
    wait: Durations,
    /// Realtime: the deadline -> `gather` returned (waking up, reading every
    /// command): the part of `wait` that delays the next tick.
    drain: Durations,
    /// `gather` returned -> the core's tick done: commands applied, world
    /// stepped.
    apply: Durations,
    /// The observer: metrics, coverage at sample ticks, the recording.
    observe: Durations,
    at: Option<u64>,
    /// This tick's start lag and its senses in send order, by slot.
    lag: u64,
    rank: Vec<u32>,
    sent: u32,
    pub misses: Misses,
}

impl Phases {
    /// Records the phase that ends `now` (none before the first mark).
    fn lap(&mut self, now: u64, phase: fn(&mut Phases) -> &mut Durations) {
        if let Some(at) = self.at {
            phase(self).record(now.saturating_sub(at));
        }
        self.at = Some(now);
    }

    /// The tick begins `now`, `lag` ns behind its schedule.
    pub fn begin(&mut self, now: u64, lag: u64, slots: usize) {
        self.lap(now, |p| &mut p.prelude);
        self.lag = lag;
        self.sent = 0;
        self.rank.resize(slots, 0);
    }

    /// `slot`'s sense goes out next.
    pub fn sent(&mut self, slot: usize) {
        if let Some(r) = self.rank.get_mut(slot) {
            *r = self.sent;
        }
        self.sent += 1;
    }

    pub fn gathering(&mut self, now: u64) {
        self.lap(now, |p| &mut p.sense);
    }

    /// `gather` returns `now`; in realtime its deadline was `deadline`.
    pub fn gathered(&mut self, now: u64, deadline: Option<u64>) {
        self.lap(now, |p| &mut p.wait);
        if let Some(d) = deadline {
            self.drain.record(now.saturating_sub(d));
        }
    }

    pub fn ticked(&mut self, now: u64) {
        self.lap(now, |p| &mut p.apply);
    }

    pub fn observed(&mut self, now: u64) {
        self.lap(now, |p| &mut p.observe);
    }

    /// `slot` missed this tick's deadline; `sample` says the tick is one the
    /// observer samples.
    pub fn missed(&mut self, slot: usize, sample: bool) {
        let rank = self.rank.get(slot).copied().unwrap_or(0) as u64;
        let tenth = (rank * 10 / u64::from(self.sent.max(1))).min(9) as usize;
        self.misses.by_send_tenth[tenth] += 1;
        self.misses.in_late_ticks += (self.lag > LATE_START_NS) as u64;
        self.misses.in_sample_ticks += sample as u64;
    }

    /// Each phase's figures, µs, by name.
    pub fn stats(&self) -> BTreeMap<String, HopStats> {
        [
            ("1_prelude", &self.prelude),
            ("2_sense", &self.sense),
            ("3_wait", &self.wait),
            ("3b_drain", &self.drain),
            ("4_apply", &self.apply),
            ("5_observe", &self.observe),
        ]
        .into_iter()
        .map(|(name, d)| (name.to_string(), d.stats()))
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_are_timed_from_the_mark_before_and_misses_fall_by_send_order() {
        let mut p = Phases::default();
        p.observed(1_000);
        p.begin(3_000, 2_000_000, 4);
        for slot in [3, 2, 1, 0] {
            p.sent(slot);
        }
        p.gathering(4_000);
        p.gathered(10_000, Some(9_000));
        assert!((p.stats()["3b_drain"].p50 - 1.0).abs() < 0.01);
        p.ticked(10_500);
        p.observed(12_500);
        let s = p.stats();
        assert_eq!(s["1_prelude"].count, 1);
        assert!((s["1_prelude"].p50 - 2.0).abs() < 0.01, "{:?}", s["1_prelude"]);
        assert!((s["3_wait"].p50 - 6.0).abs() < 0.01);
        assert!((s["5_observe"].p50 - 2.0).abs() < 0.01);
        // Slot 0 went out last of four: the last tenth; slot 3 first.
        p.missed(0, false);
        p.missed(3, true);
        assert_eq!(p.misses.by_send_tenth[7], 1, "{:?}", p.misses);
        assert_eq!(p.misses.by_send_tenth[0], 1);
        assert_eq!(p.misses.in_late_ticks, 2);
        assert_eq!(p.misses.in_sample_ticks, 1);
    }
}
