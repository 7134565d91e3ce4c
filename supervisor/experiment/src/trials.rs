//! Many seeded trials of one experiment, spread over the machine's cores: the
//! statistics of Fig. 3(b).

use crate::config::Experiment;
use crate::in_process::simulate;
use crate::observer::{Sample, Summary};
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Minimum, median and maximum of a figure across trials.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 };
        Some(Spread { min: v[0], median, max: v[n - 1] })
    }
}

/// One trial's entering and coverage rates at its metric samples (every
/// `sample_every` ticks and the last tick), for figures over time. Kept from
/// the samples the observer takes anyway, so keeping it costs no simulation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Seconds since the start.
    pub time: Vec<f64>,
    /// Shares, 0 to 1.
    pub entering: Vec<f64>,
    pub coverage: Vec<f64>,
}

impl Series {
    pub fn of(samples: &[Sample]) -> Series {
        Series {
            time: samples.iter().map(|s| s.time).collect(),
            entering: samples.iter().map(|s| s.entering).collect(),
            coverage: samples.iter().map(|s| s.coverage).collect(),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct TrialsReport {
    pub config: String,
    pub robots: usize,
    pub trials: usize,
    pub first_seed: u64,
    pub converged: usize,
    /// Over the converged trials only.
    pub convergence_time_s: Option<Spread>,
    pub entering_rate: Spread,
    pub coverage_rate: Spread,
    pub uniformity: Spread,
    pub uniformity_per_robot: Spread,
    pub min_distance_m: Option<Spread>,
    pub collisions: Spread,
    pub negotiation_error_m: Spread,
    pub wall_s: f64,
    pub runs: Vec<Summary>,
    /// Each run's series, in the order of `runs` (not in `trials.json`: the
    /// figures of `swarm compare` draw them).
    #[serde(skip)]
    pub series: Vec<Series>,
}

/// Runs `trials` trials with seeds `exp.seed`, `exp.seed + 1`, … on `workers`
/// threads, so that trial `i` can be replayed with `swarm sim --seed`.
pub fn run_trials(exp: &Experiment, trials: usize, workers: usize, progress: impl Fn(usize) + Sync) -> TrialsReport {
    let started = std::time::Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<(usize, Summary, Series)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..workers.clamp(1, trials.max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= trials {
                        break;
                    }
                    let mut e = exp.clone();
                    e.seed = exp.seed.wrapping_add(i as u64);
                    let out = simulate(&e, |_| {});
                    let series = Series::of(&out.samples);
                    results.lock().unwrap_or_else(|p| p.into_inner()).push((i, out.summary, series));
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
            });
        }
    });
    let mut runs = results.into_inner().unwrap_or_else(|p| p.into_inner());
    runs.sort_by_key(|r| r.0);
    let (runs, series): (Vec<Summary>, Vec<Series>) = runs.into_iter().map(|r| (r.1, r.2)).unzip();
    let pick =
        |f: fn(&Summary) -> f64| Spread::of(&runs.iter().map(f).collect::<Vec<_>>()).expect("at least one trial");
    let conv: Vec<f64> = runs.iter().filter_map(|r| r.convergence_time_s).collect();
    let mind: Vec<f64> = runs.iter().filter_map(|r| r.min_distance_m).collect();
    TrialsReport {
        config: exp.config_path.display().to_string(),
        robots: exp.robots,
        trials,
        first_seed: exp.seed,
        converged: conv.len(),
        convergence_time_s: Spread::of(&conv),
        entering_rate: pick(|r| r.entering_rate),
        coverage_rate: pick(|r| r.coverage_rate),
        uniformity: pick(|r| r.uniformity),
        uniformity_per_robot: pick(|r| r.uniformity_per_robot),
        min_distance_m: Spread::of(&mind),
        collisions: pick(|r| r.collisions as f64),
        negotiation_error_m: pick(|r| r.negotiation_error_m),
        wall_s: started.elapsed().as_secs_f64(),
        runs,
        series,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_median_of_odd_and_even() {
        assert_eq!(Spread::of(&[3.0, 1.0, 2.0]), Some(Spread { min: 1.0, median: 2.0, max: 3.0 }));
        assert_eq!(Spread::of(&[4.0, 1.0, 2.0, 3.0]).unwrap().median, 2.5);
        assert_eq!(Spread::of(&[]), None);
    }
}
