//! Each robot's loop latency, kept to name the worst robot: coarser than a
//! hop's histogram and packed for the tick's sake. Physics records one value
//! per robot and tick; an HDR histogram per robot (some 35 KB each, 35 MB at
//! 1000 robots) made each record a cache and TLB miss, about 0.4 µs of
//! physics a robot-tick. Here every robot's counts of one bucket sit side by
//! side (`counts[bucket * stride + slot]`): a tick's robots, whose latencies
//! are alike, land in a few lines of a few buckets.
//!
//! Buckets are log-linear: 64 ns units, then 32 buckets per power of two, so
//! from 2 µs up a bucket is at most 1/32 (3.1 %) of its values wide (below,
//! 64 ns); a percentile reads as
//! the highest value of its bucket (as an HDR histogram's does), never above
//! the robot's largest value, which is kept exactly, as is its count. Values
//! from 2³⁷ ns (137 s) on count in the top bucket. The table is made once for
//! every slot the run may have (zeroed pages the process never touches cost
//! no memory): a slot touches the counts of the few buckets its latencies
//! fall in, 4 bytes each, and an ended robot's stay as they are, never read
//! again, so a churn of robots costs a few bytes each.

use super::HopStats;

/// log₂ of the buckets per power of two.
const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// log₂ of the unit, ns.
const UNIT_BITS: u32 = 6;
/// Units a value may have (less one): 2³¹ units of 64 ns.
const TOP_UNITS: u64 = (1 << 31) - 1;
/// Buckets: `SUB` exact ones below `SUB` units, then `SUB` per power of two
/// up to 2³¹ units.
const BUCKETS: usize = (31 - SUB_BITS as usize + 1) * SUB;

/// The bucket of `ns`.
fn bucket(ns: u64) -> usize {
    let u = (ns >> UNIT_BITS).min(TOP_UNITS);
    if u < SUB as u64 {
        return u as usize;
    }
    let e = 63 - u.leading_zeros();
    let k = (e - SUB_BITS + 1) as usize;
    k * SUB + (u >> (e - SUB_BITS)) as usize - SUB
}

/// The highest value, ns, that falls in bucket `b`.
fn highest(b: usize) -> u64 {
    let (k, m) = (b / SUB, (b % SUB) as u64);
    let units = if k == 0 { m } else { ((m + SUB as u64 + 1) << (k - 1)) - 1 };
    (units << UNIT_BITS) | ((1 << UNIT_BITS) - 1)
}

/// One robot's count and largest value; a retired robot records no more.
#[derive(Clone, Copy, Debug, Default)]
struct Robot {
    count: u64,
    max: u64,
    retired: bool,
}

/// Every robot's loop latencies, by slot.
#[derive(Clone, Debug, Default)]
pub(super) struct Robots {
    counts: Vec<u32>,
    /// Slots the counts have room for.
    stride: usize,
    robots: Vec<Robot>,
}

impl Robots {
    pub(super) fn new(robots: usize) -> Robots {
        let mut r = Robots::default();
        r.grow(robots);
        r.robots.resize(robots, Robot::default());
        r
    }

    /// Room for `slots` slots (at least twice as many as before).
    fn grow(&mut self, slots: usize) {
        let stride = slots.max(2 * self.stride).max(1);
        let mut counts = vec![0u32; BUCKETS * stride];
        if self.stride > 0 {
            for (new, old) in counts.chunks_exact_mut(stride).zip(self.counts.chunks_exact(self.stride)) {
                new[..self.stride].copy_from_slice(old);
            }
        }
        self.counts = counts;
        self.stride = stride;
    }

    /// Robot `slot`'s loop closed after `ns` (nothing once it is retired).
    pub(super) fn record(&mut self, slot: usize, ns: u64) {
        if slot >= self.robots.len() {
            if slot >= self.stride {
                self.grow(slot + 1);
            }
            self.robots.resize(slot + 1, Robot::default());
        }
        let r = &mut self.robots[slot];
        if r.retired {
            return;
        }
        r.count += 1;
        r.max = r.max.max(ns);
        let c = &mut self.counts[bucket(ns) * self.stride + slot];
        *c = c.saturating_add(1);
    }

    /// Robot `slot`, if it recorded something and is not retired.
    fn live(&self, slot: usize) -> Option<&Robot> {
        self.robots.get(slot).filter(|r| r.count > 0 && !r.retired)
    }

    /// Robot `slot`'s figures: None if it recorded nothing or is retired.
    pub(super) fn stats(&self, slot: usize) -> Option<HopStats> {
        let r = self.live(slot)?;
        let at = |q: f64| self.value_at(slot, r, q) as f64 / 1e3;
        Some(HopStats {
            count: r.count,
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            p999: at(0.999),
            max: r.max as f64 / 1e3,
        })
    }

    /// Robot `slot`'s 99th percentile, ns (None if it recorded nothing or is retired).
    pub(super) fn live_p99(&self, slot: usize) -> Option<u64> {
        let r = self.live(slot)?;
        Some(self.value_at(slot, r, 0.99))
    }

    /// Robot `slot` ends for good: it records no more, and its counts are
    /// not read again (left as they are: zeroing them would touch a page of
    /// every bucket).
    pub(super) fn retire(&mut self, slot: usize) {
        if let Some(r) = self.robots.get_mut(slot) {
            r.retired = true;
        }
    }

    #[cfg(test)]
    pub(super) fn is_retired(&self, slot: usize) -> bool {
        self.robots.get(slot).is_none_or(|r| r.retired)
    }

    pub(super) fn slots(&self) -> usize {
        self.robots.len()
    }

    /// The value at quantile `q` of `r`, robot `slot`: the highest of the
    /// bucket its rank falls in, at most its largest value.
    fn value_at(&self, slot: usize, r: &Robot, q: f64) -> u64 {
        let rank = ((q * r.count as f64).ceil() as u64).clamp(1, r.count);
        let mut seen = 0u64;
        for b in 0..BUCKETS {
            seen += self.counts[b * self.stride + slot] as u64;
            if seen >= rank {
                return highest(b).min(r.max);
            }
        }
        r.max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_every_value_in_order_and_are_at_most_a_32nd_wide() {
        let mut last = 0;
        for b in 0..BUCKETS {
            let hi = highest(b);
            let lo = if b == 0 { 0 } else { highest(b - 1) + 1 };
            assert!(hi >= lo && (b == 0 || lo == last + 1), "bucket {b}: {lo}..={hi} after {last}");
            assert_eq!(bucket(lo), b);
            assert_eq!(bucket(hi), b);
            if lo >= 64 * SUB as u64 {
                assert!((hi - lo + 1) as f64 / lo as f64 <= 1.0 / 32.0 + 1e-12, "bucket {b}: {lo}..={hi}");
            }
            last = hi;
        }
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
        assert_eq!(highest(BUCKETS - 1), (1 << 37) - 1);
    }

    #[test]
    fn a_robots_percentiles_are_within_a_bucket_and_its_count_and_max_exact() {
        let mut r = Robots::new(2);
        let values: Vec<u64> = (1..=1000u64).map(|i| i * 997 + 50_000).collect();
        for &v in &values {
            r.record(1, v);
        }
        let s = r.stats(1).unwrap();
        assert_eq!(s.count, 1000);
        assert_eq!(s.max, *values.last().unwrap() as f64 / 1e3);
        for (q, got) in [(0.5, s.p50), (0.9, s.p90), (0.99, s.p99)] {
            let exact = values[(q * 1000.0) as usize - 1] as f64 / 1e3;
            assert!(got >= exact && got <= exact * (1.0 + 1.0 / 32.0), "q {q}: {got} against {exact}");
        }
        assert!(s.p50 <= s.p90 && s.p90 <= s.p99 && s.p99 <= s.p999 && s.p999 <= s.max);
        assert_eq!(r.stats(0), None);
    }

    /// Slots past the table's room grow it twice (5, then 40): what each
    /// slot had recorded before keeps its place, its median apart from its
    /// largest values.
    #[test]
    fn slots_past_the_tables_room_keep_what_every_slot_recorded() {
        let mut r = Robots::new(1);
        let low = |slot: u64| 10_000 * (slot + 1);
        let high = |slot: u64| 1_000_000 * (slot + 1);
        let record = |r: &mut Robots, slot: usize| {
            let (lo, hi) = (low(slot as u64), high(slot as u64));
            for k in 0..100 {
                r.record(slot, if k < 90 { lo } else { hi });
            }
        };
        for slot in [0, 5, 40] {
            record(&mut r, slot);
        }
        assert_eq!(r.slots(), 41);
        for slot in [0usize, 5, 40] {
            let s = r.stats(slot).unwrap();
            let (lo, hi) = (low(slot as u64) as f64 / 1e3, high(slot as u64) as f64 / 1e3);
            assert_eq!(s.count, 100);
            assert!(s.p50 >= lo && s.p50 <= lo * (1.0 + 1.0 / 32.0), "slot {slot}: p50 {} against {lo}", s.p50);
            assert_eq!((s.p99, s.max), (hi, hi), "slot {slot}");
        }
        assert_eq!(r.stats(1), None);
        r.retire(5);
        r.record(5, 5_000_000_000);
        assert!(r.is_retired(5) && r.live_p99(5).is_none() && r.stats(5).is_none());
        assert_eq!(r.live_p99(0), Some(1_000_000));
    }
}
