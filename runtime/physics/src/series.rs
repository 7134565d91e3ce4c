//! The control loop's latency over time (`latency.csv`): at each metric
//! sample, the p50 and p99 of the loop latencies recorded since the one
//! before. Rows are kept in memory (a few dozen bytes a sample) and written
//! with `latency.hdr` when the run ends: nothing here touches a file on the
//! tick path.

use swarm_core::latency::Durations;
pub use swarm_core::latency::{LatencyRow, Percentiles};

/// The rows so far and the latencies of the row being gathered.
pub struct LoopSeries {
    /// Ticks between rows: the metric samples' `sample_every`.
    every: u64,
    dt: f64,
    now: Durations,
    count: u64,
    pub rows: Vec<LatencyRow>,
}

impl LoopSeries {
    pub fn new(every: u64, dt: f64) -> LoopSeries {
        LoopSeries { every: every.max(1), dt, now: Durations::default(), count: 0, rows: Vec::new() }
    }

    /// One robot's loop latency, ns.
    pub fn record(&mut self, ns: u64) {
        self.now.record(ns);
        self.count += 1;
    }

    fn cut(&mut self, ticks: u64) {
        // As the observer stamps its samples (`Swarm::time`), so the rows'
        // times are the metric rows' own.
        let time = ticks as f64 * self.dt;
        let loop_us = self.now.drain().map(|s| Percentiles { p50: s.p50, p99: s.p99 });
        self.rows.push(LatencyRow { time, count: std::mem::take(&mut self.count), loop_us });
    }

    /// `ticks` ticks are done: a row if that is a metric sample.
    pub fn ticked(&mut self, ticks: u64) {
        if ticks.is_multiple_of(self.every) {
            self.cut(ticks);
        }
    }

    /// The run ended after `ticks` ticks: its last sample's row, unless
    /// that tick had its row already.
    pub fn end(&mut self, ticks: u64) {
        let time = ticks as f64 * self.dt;
        if ticks > 0 && self.rows.last().is_none_or(|r| r.time < time) {
            self.cut(ticks);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_per_metric_sample_and_one_at_the_end() {
        let mut s = LoopSeries::new(10, 0.01);
        for tick in 0..25u64 {
            if tick < 10 {
                s.record(1_000 * (tick + 1));
            }
            s.ticked(tick + 1);
        }
        s.end(25);
        s.end(25);
        let times: Vec<f64> = s.rows.iter().map(|r| r.time).collect();
        assert_eq!(times, vec![10.0 * 0.01, 20.0 * 0.01, 25.0 * 0.01]);
        assert_eq!(s.rows[0].count, 10);
        let p = s.rows[0].loop_us.unwrap();
        assert!(p.p50 <= p.p99 && (p.p50 - 5.0).abs() < 0.1, "{p:?}");
        assert_eq!((s.rows[1].count, s.rows[1].loop_us), (0, None), "no latency since the row before");
    }
}
