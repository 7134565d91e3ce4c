//! What a scenario event did to the formation, judged from the run's metric
//! samples: the level before it, when it took effect, how deep the dip went
//! and when the swarm was back (docs/fault-studies.md has the definitions
//! and a worked example). Pure: both executors' samples give the same
//! figures, and a run directory's metrics.csv could give them again.

use crate::sample::Sample;
use crate::scenario::Study;
use serde::{Deserialize, Serialize};

/// The window before an event that its level is the mean over, s.
pub const BEFORE_S: f64 = 1.0;

/// Entering, coverage (shares, 0 to 1) and the negotiation error (m) at one
/// moment, or their mean or extreme over a stretch.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Level {
    pub entering: f64,
    pub coverage: f64,
    pub negotiation_error_m: f64,
}

/// How the membership changes when an event takes effect, which says which
/// sample first reflects it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Membership {
    /// Robots join (`add`): the first sample with more robots.
    Grows,
    /// Robots leave (`kill`, `remove`, a host's kill): the first with fewer.
    Shrinks,
    /// Nobody joins or leaves (a freeze, a link fault, a shape switch): the
    /// first sample after it.
    Same,
}

/// One event as the judge sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judged {
    pub start_s: f64,
    /// A lasting event's end: it has recovered only from then on.
    pub end_s: Option<f64>,
    pub membership: Membership,
}

/// What the event did, from its samples.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Effect {
    /// The mean over the second before the event (the last sample before
    /// it when none falls in that second; `None` for an event before the
    /// first sample).
    pub before: Option<Level>,
    /// When the swarm first reflected it (a joiner counted, a robot gone), s
    /// since the start; `None` if no sample after it did (the run ended).
    pub effect_s: Option<f64>,
    /// From then on until it recovered (or the run ended): the lowest
    /// entering and coverage, the highest negotiation error.
    pub dip: Option<Level>,
    /// Whether entering and coverage came back within the tolerance of the
    /// level before (or of full, whichever is lower) and held there.
    pub recovered: bool,
    /// From the event to the first moment of that hold, s; `None` when it
    /// did not recover before the run ended.
    pub recovery_s: Option<f64>,
}

/// Judges one event on `samples` (in time order), with `study`'s tolerance
/// and hold. A sample at time t is the state after the tick ending at t, so
/// a sample at the event's own time is the last state before it.
pub fn judge(samples: &[Sample], event: Judged, study: &Study) -> Effect {
    let t0 = event.start_s;
    let eps = 1e-9;
    let (before_all, after) = samples.split_at(samples.partition_point(|s| s.time <= t0 + eps));
    let window = &before_all[before_all.partition_point(|s| s.time < t0 - BEFORE_S - eps)..];
    let last_before = before_all.last();
    let before = match (window.is_empty(), last_before) {
        (false, _) => Some(mean(window)),
        (true, Some(s)) => Some(level(s)),
        (true, None) => None,
    };
    let reflects = |s: &Sample| match (event.membership, last_before) {
        (Membership::Grows, Some(b)) => s.robots > b.robots,
        (Membership::Shrinks, Some(b)) => s.robots < b.robots,
        _ => true,
    };
    let Some(first) = after.iter().position(reflects) else {
        return Effect { before, ..Effect::default() };
    };
    let after = &after[first..];
    let effect_s = after[0].time;
    let target = before.map_or(Level { entering: 1.0, coverage: 1.0, ..Level::default() }, |b| b);
    let ok = |s: &Sample| {
        s.entering >= target.entering.min(1.0) - study.tolerance - eps
            && s.coverage >= target.coverage.min(1.0) - study.tolerance - eps
    };
    let end = samples.last().map_or(t0, |s| s.time);
    let from = event.end_s.unwrap_or(effect_s).max(effect_s);
    let back = (0..after.len()).find(|&i| {
        let t = after[i].time;
        t >= from - eps
            && t + study.hold_s <= end + eps
            && after[i..].iter().take_while(|s| s.time <= t + study.hold_s + eps).all(ok)
    });
    let judged = match back {
        Some(i) => &after[..=i],
        None => after,
    };
    let dip = judged.iter().fold(None, |d: Option<Level>, s| {
        let d = d.unwrap_or(Level { entering: 1.0, coverage: 1.0, negotiation_error_m: 0.0 });
        Some(Level {
            entering: d.entering.min(s.entering),
            coverage: d.coverage.min(s.coverage),
            negotiation_error_m: d.negotiation_error_m.max(s.negotiation_error),
        })
    });
    let recovery_s = back.map(|i| after[i].time - t0);
    Effect { before, effect_s: Some(effect_s), dip, recovered: recovery_s.is_some(), recovery_s }
}

fn level(s: &Sample) -> Level {
    Level { entering: s.entering, coverage: s.coverage, negotiation_error_m: s.negotiation_error }
}

fn mean(samples: &[Sample]) -> Level {
    let k = samples.len().max(1) as f64;
    samples.iter().fold(Level::default(), |m, s| Level {
        entering: m.entering + s.entering / k,
        coverage: m.coverage + s.coverage / k,
        negotiation_error_m: m.negotiation_error_m + s.negotiation_error / k,
    })
}

/// The least, median, 90th percentile and most of a figure over trials.
/// The median of an even count is the mean of the middle two; the 90th
/// percentile is the nearest rank (the smallest value with at least 90 % of
/// the values at or below it).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Quantiles {
    pub min: f64,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

impl Quantiles {
    pub fn of(values: &[f64]) -> Option<Quantiles> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 };
        let rank = (0.9 * n as f64).ceil() as usize;
        Some(Quantiles { min: v[0], median, p90: v[rank.clamp(1, n) - 1], max: v[n - 1] })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples every 0.1 s from `(time, robots, entering, coverage)`.
    fn series(rows: &[(f64, usize, f64, f64)]) -> Vec<Sample> {
        rows.iter()
            .map(|&(time, robots, entering, coverage)| Sample {
                time,
                robots,
                entering,
                coverage,
                uniformity: 0.0,
                min_distance: None,
                contacts: 0,
                collisions: 0,
                negotiation_error: 0.0,
                mean_speed: 0.0,
                groups: None,
            })
            .collect()
    }

    /// 0..=end s every 0.1 s, each figure a function of time.
    fn run(end: f64, f: impl Fn(f64) -> (usize, f64, f64)) -> Vec<Sample> {
        let rows: Vec<_> = (0..=(end * 10.0).round() as usize)
            .map(|k| {
                let t = k as f64 / 10.0;
                let (n, e, c) = f(t);
                (t, n, e, c)
            })
            .collect();
        series(&rows)
    }

    const STUDY: Study = Study { tolerance: 0.02, hold_s: 1.0 };

    #[test]
    fn a_kill_that_leaves_holes_dips_in_coverage_and_recovers_when_they_close() {
        // 10 robots formed; 3 killed at 5 s; coverage 0.6 until 8 s, full from 9 s.
        let s = run(20.0, |t| {
            if t <= 5.0 {
                (10, 1.0, 1.0)
            } else if t < 8.0 {
                (7, 1.0, 0.6)
            } else {
                (7, 1.0, 0.99)
            }
        });
        let ev = Judged { start_s: 5.0, end_s: None, membership: Membership::Shrinks };
        let e = judge(&s, ev, &STUDY);
        let before = e.before.unwrap();
        assert!((before.entering - 1.0).abs() < 1e-12 && (before.coverage - 1.0).abs() < 1e-12);
        assert!((e.effect_s.unwrap() - 5.1).abs() < 1e-9);
        assert_eq!(e.dip.unwrap().coverage, 0.6);
        assert_eq!(e.dip.unwrap().entering, 1.0, "the survivors are still inside");
        assert!(e.recovered);
        assert!((e.recovery_s.unwrap() - 3.0).abs() < 1e-9, "{:?}", e.recovery_s);
    }

    #[test]
    fn an_add_counts_from_when_the_joiners_are_counted_and_recovers_once_they_are_inside() {
        // The joiners appear at 10.3 s (a slow start), are outside until 15.5 s.
        let s = run(30.0, |t| {
            if t < 10.3 {
                (10, 1.0, 0.95)
            } else if t < 15.5 {
                (12, 10.0 / 12.0, 0.95)
            } else {
                (12, 1.0, 0.96)
            }
        });
        let ev = Judged { start_s: 10.0, end_s: None, membership: Membership::Grows };
        let e = judge(&s, ev, &STUDY);
        assert!((e.effect_s.unwrap() - 10.3).abs() < 1e-9);
        assert!(e.dip.unwrap().entering < 0.9);
        assert!((e.recovery_s.unwrap() - 5.5).abs() < 1e-9, "{:?}", e.recovery_s);
    }

    #[test]
    fn an_event_the_run_ends_before_it_recovers_has_no_recovery_time() {
        let s = run(8.0, |t| if t <= 5.0 { (10, 1.0, 1.0) } else { (7, 1.0, 0.6) });
        let e = judge(&s, Judged { start_s: 5.0, end_s: None, membership: Membership::Shrinks }, &STUDY);
        assert!(!e.recovered);
        assert_eq!(e.recovery_s, None);
        assert_eq!(e.dip.unwrap().coverage, 0.6);
    }

    #[test]
    fn a_recovery_must_hold_for_the_hold_time_and_be_seen_whole() {
        // Back at 6 s for 0.5 s only, then down, then back for good at 8 s.
        let s = run(9.5, |t| {
            let c = if t <= 5.0 || (6.0..6.5).contains(&t) || t >= 8.0 { 1.0 } else { 0.5 };
            (10, 1.0, c)
        });
        let e = judge(&s, Judged { start_s: 5.0, end_s: None, membership: Membership::Same }, &STUDY);
        assert!((e.recovery_s.unwrap() - 3.0).abs() < 1e-9, "{:?}", e.recovery_s);
        // The same, with the run ending before 8 s + the hold: not recovered.
        let cut: Vec<Sample> = s.iter().copied().filter(|x| x.time <= 8.5).collect();
        assert!(!judge(&cut, Judged { start_s: 5.0, end_s: None, membership: Membership::Same }, &STUDY).recovered);
    }

    #[test]
    fn a_lasting_event_recovers_only_after_it_ends() {
        let s = run(20.0, |_| (10, 1.0, 1.0));
        let e = judge(&s, Judged { start_s: 5.0, end_s: Some(8.0), membership: Membership::Same }, &STUDY);
        assert!((e.recovery_s.unwrap() - 3.0).abs() < 1e-9);
    }

    #[test]
    fn the_level_to_return_to_is_the_level_before_not_full() {
        // Coverage 0.9 before; back to 0.89 counts (within 0.02).
        let s = run(20.0, |t| {
            if t <= 5.0 {
                (10, 1.0, 0.9)
            } else if t < 7.0 {
                (9, 1.0, 0.5)
            } else {
                (9, 1.0, 0.89)
            }
        });
        let e = judge(&s, Judged { start_s: 5.0, end_s: None, membership: Membership::Shrinks }, &STUDY);
        assert!((e.recovery_s.unwrap() - 2.0).abs() < 1e-9);
        assert!((e.before.unwrap().coverage - 0.9).abs() < 1e-12);
    }

    #[test]
    fn quantiles_of_odd_even_and_none() {
        let q = Quantiles::of(&[5.0, 1.0, 3.0]).unwrap();
        assert_eq!((q.min, q.median, q.p90, q.max), (1.0, 3.0, 5.0, 5.0));
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        let q = Quantiles::of(&v).unwrap();
        assert_eq!((q.median, q.p90), (10.5, 18.0));
        assert_eq!(Quantiles::of(&[]), None);
    }
}
