//! Many seeded trials of one experiment, spread over the machine's cores: the
//! statistics of Fig. 3(b).

use crate::config::Experiment;
use crate::driver::EventStats;
use crate::in_process::simulate;
use crate::observer::{Sample, Summary};
use crate::recovery::Quantiles;
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use swarm_shape::Robot;

/// Minimum, median and maximum of a figure across trials.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl Spread {
    /// [`Quantiles::of`] without the 90th percentile (one median rule).
    pub fn of(values: &[f64]) -> Option<Spread> {
        Quantiles::of(values).map(|q| Spread { min: q.min, median: q.median, max: q.max })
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
    /// Per scenario event (each firing of it): what it did over the trials.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<EventRow>,
    pub runs: Vec<Summary>,
    /// Each run's series, in the order of `runs` (not in `trials.json`: the
    /// figures of `swarm compare` draw them).
    #[serde(skip)]
    pub series: Vec<Series>,
}

/// Runs `trials` trials of robots `R` with seeds `exp.run.seed`, `exp.run.seed + 1`, … on `workers`
/// threads, so that trial `i` can be replayed with `swarm sim --seed`.
pub fn run_trials<R: Robot>(
    exp: &Experiment,
    trials: usize,
    workers: usize,
    progress: impl Fn(usize) + Sync,
) -> TrialsReport {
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
                    e.run.seed = exp.run.seed.wrapping_add(i as u64);
                    let out = simulate::<R>(&e, |_| {});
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
        config: exp.origin.config_path.display().to_string(),
        robots: exp.run.robots,
        trials,
        first_seed: exp.run.seed,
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
        events: event_rows(&runs),
        runs,
        series,
    }
}

/// One scenario event over many trials: how often and how fast the swarm
/// recovered from it, how deep the dip went, how long detection took.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EventRow {
    /// The event's index in the scenario, and which firing of it (0 for the
    /// first: `every` repeats it).
    pub event: usize,
    pub firing: usize,
    /// Its name, or `event <k>`, with its action (`kill 30 %`-like labels
    /// come from the scenario's name).
    pub label: String,
    pub action: String,
    /// When it fired and, for a lasting one, ended (medians over the
    /// trials), s.
    pub start_s: f64,
    pub end_s: Option<f64>,
    /// Trials in which it fired.
    pub trials: usize,
    /// Of those, the trials in which the swarm recovered before the end.
    pub recovered: usize,
    /// Over the recovered trials, s.
    pub recovery_s: Option<Quantiles>,
    /// Each trial's time to recover, s, in trial order: one per trial in
    /// which it fired (so `trials` of them; the i-th is trial i whenever it
    /// fired in every trial), `None` where the swarm did not recover. The
    /// points of the recovery figure.
    pub recovery_each_s: Vec<Option<f64>>,
    /// The dip's lowest entering and coverage (shares) over the trials.
    pub dip_entering: Option<Quantiles>,
    pub dip_coverage: Option<Quantiles>,
    /// From the fault to the supervisor knowing (process faults), s.
    pub detection_s: Option<Quantiles>,
}

/// The per-event rows of many runs of one scenario. A firing is matched
/// across runs by its event and its order among that event's firings.
pub fn event_rows(runs: &[Summary]) -> Vec<EventRow> {
    let mut keys: Vec<(usize, usize)> = Vec::new();
    let mut groups: Vec<Vec<&EventStats>> = Vec::new();
    for run in runs {
        let mut seen: Vec<usize> = Vec::new();
        for e in run.events.iter().filter(|e| e.action != "stop") {
            let firing = seen.iter().filter(|&&k| k == e.event).count();
            seen.push(e.event);
            let key = (e.event, firing);
            match keys.iter().position(|&k| k == key) {
                Some(i) => groups[i].push(e),
                None => {
                    keys.push(key);
                    groups.push(vec![e]);
                }
            }
        }
    }
    let mut rows: Vec<EventRow> =
        keys.into_iter().zip(groups).map(|((event, firing), g)| row(event, firing, &g)).collect();
    rows.sort_by(|a, b| a.start_s.total_cmp(&b.start_s).then(a.event.cmp(&b.event)).then(a.firing.cmp(&b.firing)));
    rows
}

fn row(event: usize, firing: usize, g: &[&EventStats]) -> EventRow {
    let pick =
        |f: &dyn Fn(&EventStats) -> Option<f64>| Quantiles::of(&g.iter().filter_map(|e| f(e)).collect::<Vec<_>>());
    let first = g[0];
    let mut label = first.name.clone().unwrap_or_else(|| format!("event {} ({})", event + 1, first.action));
    if firing > 0 {
        label = format!("{label} #{}", firing + 1);
    }
    EventRow {
        event,
        firing,
        label,
        action: first.action.clone(),
        start_s: pick(&|e| Some(e.start_s)).map_or(first.start_s, |q| q.median),
        end_s: pick(&|e| e.end_s).map(|q| q.median),
        trials: g.len(),
        recovered: g.iter().filter(|e| e.effect.recovered).count(),
        recovery_s: pick(&|e| e.effect.recovery_s),
        recovery_each_s: g.iter().map(|e| e.effect.recovery_s.filter(|_| e.effect.recovered)).collect(),
        dip_entering: pick(&|e| e.effect.dip.map(|d| d.entering)),
        dip_coverage: pick(&|e| e.effect.dip.map(|d| d.coverage)),
        detection_s: pick(&|e| e.detection_s),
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

    /// One trial's firing of a kill at 10 s: recovered after `recovery_s`,
    /// or not at all.
    fn fired(recovery_s: Option<f64>) -> EventStats {
        serde_json::from_value(serde_json::json!({
            "event": 0, "name": "kill 30 %", "action": "kill", "start_s": 10.0, "end_s": null,
            "targets": 6, "detection_s": null, "before": null, "effect_s": 10.1, "dip": null,
            "recovered": recovery_s.is_some(), "recovery_s": recovery_s,
        }))
        .unwrap()
    }

    #[test]
    fn per_trial_recovery_times_line_up_with_the_trials_and_are_none_where_not_recovered() {
        let g = [fired(Some(4.0)), fired(None), fired(Some(2.5)), fired(None)];
        let r = row(0, 0, &g.iter().collect::<Vec<_>>());
        assert_eq!(r.recovery_each_s, [Some(4.0), None, Some(2.5), None]);
        assert_eq!((r.trials, r.recovered), (4, 2));
        let q = r.recovery_s.unwrap();
        assert_eq!((q.min, q.max), (2.5, 4.0), "the quantiles are over the same values");
    }
}
