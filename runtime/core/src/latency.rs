//! Latency of the control loop, hop by hop, in HDR histograms (nanoseconds,
//! 3 significant digits). Pure bookkeeping: the caller takes the timestamps.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

mod robots;

/// The hops of one robot-tick, and the tick itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hop {
    /// Physics published the sense → the agent woke with it.
    SenseToWake,
    /// The agent's behaviour step.
    Compute,
    /// The agent published its command → physics received it.
    CommandToPhysics,
    /// Physics published the sense → physics received the command.
    Loop,
    /// Physics publishing a tick → having all its commands (or its deadline).
    Tick,
    /// Realtime only: a tick's start against the wall-clock schedule.
    Jitter,
}

pub const HOPS: [Hop; 6] = [Hop::SenseToWake, Hop::Compute, Hop::CommandToPhysics, Hop::Loop, Hop::Tick, Hop::Jitter];

impl Hop {
    pub fn name(self) -> &'static str {
        match self {
            Hop::SenseToWake => "sense_to_wake",
            Hop::Compute => "compute",
            Hop::CommandToPhysics => "command_to_physics",
            Hop::Loop => "loop",
            Hop::Tick => "tick",
            Hop::Jitter => "jitter",
        }
    }
}

/// Percentiles of one hop, µs, and how many values were recorded.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HopStats {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 600_000_000_000, 3).expect("valid bounds")
}

/// Every hop's histogram, plus each robot's loop latency (to name the worst).
#[derive(Clone, Debug)]
pub struct Latency {
    hops: Vec<Histogram<u64>>,
    /// Each slot's loop latency while its robot may still answer, coarser
    /// than a hop's (a bucket from 2 µs up is at most 3.1 % wide:
    /// [`robots`]); not read once it has ended for good ([`Latency::retire`]).
    per_robot: robots::Robots,
    /// The worst of the retired robots: slot, p99 (ns) and figures.
    retired_worst: Option<(usize, u64, HopStats)>,
}

impl Default for Latency {
    fn default() -> Self {
        Latency::new(0)
    }
}

impl Latency {
    /// For `robots` slots (more grow the per-robot table, which costs a
    /// copy of it: give the most the run may have).
    pub fn new(robots: usize) -> Latency {
        Latency {
            hops: HOPS.iter().map(|_| histogram()).collect(),
            per_robot: robots::Robots::new(robots),
            retired_worst: None,
        }
    }

    fn index(hop: Hop) -> usize {
        HOPS.iter().position(|h| *h == hop).expect("listed")
    }

    /// Records `ns` for `hop` (clamped into the histogram's range).
    pub fn record(&mut self, hop: Hop, ns: u64) {
        let h = &mut self.hops[Self::index(hop)];
        let _ = h.record(ns.clamp(1, h.high()));
    }

    /// Records one robot's loop latency (also into the swarm's `Loop` hop).
    pub fn record_loop(&mut self, slot: usize, ns: u64) {
        self.record(Hop::Loop, ns);
        self.per_robot.record(slot, ns);
    }

    /// Robot `slot` has ended for good (a join takes a new slot): it
    /// records no more, and only what naming the worst robot needs of its
    /// figures is kept aside.
    pub fn retire(&mut self, slot: usize) {
        let figures = self.per_robot.live_p99(slot).zip(self.per_robot.stats(slot));
        self.per_robot.retire(slot);
        let Some((p99, stats)) = figures else { return };
        if self.retired_worst.is_none_or(|(_, worst, _)| p99 >= worst) {
            self.retired_worst = Some((slot, p99, stats));
        }
    }

    pub fn histogram(&self, hop: Hop) -> &Histogram<u64> {
        &self.hops[Self::index(hop)]
    }

    pub fn stats(&self, hop: Hop) -> HopStats {
        stats_of(self.histogram(hop))
    }

    /// The robot (by slot, for the operator) with the highest p99 loop latency.
    pub fn worst_robot(&self) -> Option<(usize, HopStats)> {
        let r = &self.per_robot;
        let live = (0..r.slots()).filter_map(|i| Some((i, r.live_p99(i)?))).max_by_key(|(_, p99)| *p99);
        let stats = |i: usize| r.stats(i).expect("a robot with a p99 recorded something");
        match (live, self.retired_worst) {
            (Some((i, p99)), Some((_, worst, _))) if p99 >= worst => Some((i, stats(i))),
            (Some((i, _)), None) => Some((i, stats(i))),
            (_, Some((slot, _, stats))) => Some((slot, stats)),
            (None, None) => None,
        }
    }

    /// Every hop's histogram in the HDR V2 format, base64, one per line as
    /// `name base64`: mergeable and plottable by standard HDR tools.
    pub fn serialize(&self) -> String {
        use hdrhistogram::serialization::{Serializer, V2Serializer};
        let mut out = String::new();
        for hop in HOPS {
            let mut buf = Vec::new();
            if V2Serializer::new().serialize(self.histogram(hop), &mut buf).is_ok() {
                out.push_str(hop.name());
                out.push(' ');
                out.push_str(&base64(&buf));
                out.push('\n');
            }
        }
        out
    }
}

/// The loop latency's median and 99th percentile over a span, µs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
}

/// The loop latency over one span of a run (one row of `latency.csv`): at a
/// metric sample, what was recorded since the row before.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatencyRow {
    /// The end of the row's span, s (the metric sample's time).
    pub time: f64,
    /// Loop latencies recorded over the span.
    pub count: u64,
    /// `None` when nothing was recorded.
    pub loop_us: Option<Percentiles>,
}

/// A histogram of one kind of event's duration outside the tick (a join, a
/// kill's clean-up), ns.
#[derive(Clone, Debug)]
pub struct Durations(Histogram<u64>);

impl Default for Durations {
    fn default() -> Self {
        Durations(histogram())
    }
}

impl Durations {
    pub fn record(&mut self, ns: u64) {
        let _ = self.0.record(ns.clamp(1, self.0.high()));
    }

    pub fn stats(&self) -> HopStats {
        stats_of(&self.0)
    }

    /// The stats so far, and a fresh start (None if nothing was recorded).
    pub fn drain(&mut self) -> Option<HopStats> {
        if self.0.is_empty() {
            return None;
        }
        let s = self.stats();
        self.0.reset();
        Some(s)
    }
}

fn stats_of(h: &Histogram<u64>) -> HopStats {
    if h.is_empty() {
        return HopStats::default();
    }
    let us = |v: u64| v as f64 / 1e3;
    HopStats {
        count: h.len(),
        p50: us(h.value_at_quantile(0.5)),
        p90: us(h.value_at_quantile(0.9)),
        p99: us(h.value_at_quantile(0.99)),
        p999: us(h.value_at_quantile(0.999)),
        max: us(h.max()),
    }
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_are_ordered_and_count() {
        let mut l = Latency::new(3);
        for i in 1..=1000u64 {
            l.record_loop((i % 3) as usize, i * 1000);
        }
        let s = l.stats(Hop::Loop);
        assert_eq!(s.count, 1000);
        assert!(s.p50 <= s.p90 && s.p90 <= s.p99 && s.p99 <= s.p999 && s.p999 <= s.max);
        assert!((s.p50 - 500.0).abs() < 1.0, "{s:?}");
        assert_eq!(l.stats(Hop::Jitter).count, 0);
        let (_, worst) = l.worst_robot().unwrap();
        assert!(worst.p99 >= 980.0);
        assert_eq!(l.serialize().lines().count(), HOPS.len());
    }

    #[test]
    fn a_retired_robot_is_still_named_the_worst_and_records_no_more() {
        let mut l = Latency::new(3);
        for (slot, us) in [(0, 100), (1, 900), (2, 300)] {
            for _ in 0..50 {
                l.record_loop(slot, us * 1000);
            }
        }
        let before = l.worst_robot().unwrap();
        assert_eq!(before.0, 1);
        l.retire(1);
        l.retire(0);
        assert!(l.per_robot.is_retired(0) && l.per_robot.is_retired(1));
        assert_eq!(l.worst_robot(), Some(before));
        // A retired slot records no more, and a live robot that gets worse
        // is named instead.
        l.record_loop(1, 5_000_000);
        assert!(l.per_robot.live_p99(1).is_none());
        for _ in 0..50 {
            l.record_loop(2, 2_000_000);
        }
        assert_eq!(l.worst_robot().unwrap().0, 2);
        assert_eq!(l.stats(Hop::Loop).count, 201);
    }

    #[test]
    fn base64_matches_the_standard() {
        assert_eq!(base64(b"Man"), "TWFu");
        assert_eq!(base64(b"Ma"), "TWE=");
        assert_eq!(base64(b"M"), "TQ==");
    }
}
