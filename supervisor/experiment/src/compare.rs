//! Several experiments on the same seeds, side by side (`swarm compare`, the
//! paper's Fig. 3(c)): each config's trials run through [`run_trials`], so its
//! table is exactly what `swarm trials` gives for the same config and seeds,
//! and the entering and coverage rates over time become a mean and a min–max
//! band per config.
//!
//! Only like can be compared: the configs must agree on the robot count and
//! the duration (a bigger swarm takes longer, a longer run ends fuller), which
//! [`check`] says otherwise. Sample times may differ (another `dt` or
//! `sample_every`); then every series is resampled linearly onto the coarsest
//! config's times, so no config's curve gets detail another lacks.

use crate::config::Experiment;
use crate::trials::{EventRow, Series, Spread, TrialsReport, run_trials};
use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};
use swarm_shape::Robot;

/// Why configs cannot be compared.
#[derive(Clone, Debug, PartialEq)]
pub enum CompareError {
    /// Fewer than two configs.
    TooFew(usize),
    /// The configs differ in what a comparison must hold equal.
    Differ(Vec<Difference>),
}

/// One figure the configs disagree on, with each config's value.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// `robot count` or `duration`.
    pub what: &'static str,
    /// Each config's file and its value, in words (`200`, `30 s`).
    pub values: Vec<(PathBuf, String)>,
}

impl fmt::Display for CompareError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CompareError::TooFew(n) => write!(f, "swarm compare needs at least two configs, got {n}"),
            CompareError::Differ(diffs) => {
                let parts: Vec<String> = diffs
                    .iter()
                    .map(|d| {
                        let each: Vec<String> = d.values.iter().map(|(p, v)| format!("{}: {v}", p.display())).collect();
                        format!("{} ({})", d.what, each.join(", "))
                    })
                    .collect();
                write!(
                    f,
                    "the configs differ in {}; compare runs configs of the same robot count and duration \
                     (--robots N and --duration S set them for all)",
                    parts.join(" and ")
                )
            }
        }
    }
}

impl std::error::Error for CompareError {}

/// Checks that `exps` can be compared: at least two, all of one robot count
/// and one duration.
pub fn check(exps: &[Experiment]) -> Result<(), CompareError> {
    if exps.len() < 2 {
        return Err(CompareError::TooFew(exps.len()));
    }
    let mut diffs = Vec::new();
    if exps.iter().any(|e| e.run.robots != exps[0].run.robots) {
        let values = exps.iter().map(|e| (e.origin.config_path.clone(), e.run.robots.to_string())).collect();
        diffs.push(Difference { what: "robot count", values });
    }
    if exps.iter().any(|e| e.run.duration != exps[0].run.duration) {
        let values = exps.iter().map(|e| (e.origin.config_path.clone(), format!("{} s", e.run.duration))).collect();
        diffs.push(Difference { what: "duration", values });
    }
    if diffs.is_empty() { Ok(()) } else { Err(CompareError::Differ(diffs)) }
}

/// The legend names of `paths`: each file's stem, and `stem (2)`, `stem (3)`
/// for a stem seen before, so every config keeps a name of its own.
pub fn names(paths: &[&Path]) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(paths.len());
    for p in paths {
        let stem = p.file_stem().map_or_else(|| "config".into(), |s| s.to_string_lossy().into_owned());
        let mut name = stem.clone();
        let mut k = 1;
        while out.contains(&name) {
            k += 1;
            name = format!("{stem} ({k})");
        }
        out.push(name);
    }
    out
}

/// A rate over trials at each time: the mean, the least and the most.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Band {
    pub mean: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

/// A config's entering and coverage rates (shares, 0 to 1) over time, across
/// its trials. A trial that ended early counts up to its end.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Bands {
    pub time_s: Vec<f64>,
    pub entering: Band,
    pub coverage: Band,
}

/// One config of a comparison: its Fig. 3(b) figures (from its
/// [`TrialsReport`], unchanged) and its bands over time.
#[derive(Clone, Debug, Serialize)]
pub struct Compared {
    /// The legend name (the file's stem).
    pub name: String,
    pub config: String,
    /// Seconds between this config's own metric samples (`dt · sample_every`).
    pub sample_step_s: f64,
    pub converged: usize,
    /// Over the converged trials only.
    pub convergence_time_s: Option<Spread>,
    pub entering_rate: Spread,
    pub coverage_rate: Spread,
    pub uniformity: Spread,
    pub min_distance_m: Option<Spread>,
    /// Each trial's final checksum (trial i: seed first_seed + i), to replay
    /// one with `swarm sim --seed`.
    pub checksums: Vec<String>,
    pub wall_s: f64,
    pub series: Bands,
    /// Per scenario event: recovered k/N, time to recover, dip, detection.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<EventRow>,
}

/// A whole comparison, as `--json` prints it and `compare.json` holds it.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub trials: usize,
    pub first_seed: u64,
    pub robots: usize,
    pub duration_s: f64,
    /// True when the configs' sample times differed and every series was
    /// resampled linearly onto the coarsest config's times.
    pub resampled: bool,
    pub configs: Vec<Compared>,
    /// The output directory (set by the CLI).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dir: Option<String>,
}

/// A config's trials, ready to compare.
pub struct Contender {
    pub name: String,
    /// The experiment's duration, s.
    pub duration_s: f64,
    /// `dt · sample_every`, s.
    pub sample_step_s: f64,
    pub report: TrialsReport,
}

/// Runs `trials` trials of each experiment on the seeds `seed`, `seed + 1`, …
/// (every experiment the same), one experiment after the other, each on
/// `workers` threads. `progress` gets the trials done over all experiments.
/// The experiments are assumed [`check`]ed.
pub fn compare<R: Robot>(
    exps: &[(String, Experiment)],
    seed: u64,
    trials: usize,
    workers: usize,
    progress: impl Fn(usize) + Sync,
) -> Comparison {
    let contenders: Vec<Contender> = exps
        .iter()
        .enumerate()
        .map(|(k, (name, exp))| {
            let mut e = exp.clone();
            e.run.seed = seed;
            let report = run_trials::<R>(&e, trials, workers, |done| progress(k * trials + done));
            Contender {
                name: name.clone(),
                duration_s: exp.run.duration,
                sample_step_s: exp.run.dt * exp.run.sample_every as f64,
                report,
            }
        })
        .collect();
    Comparison::of(&contenders)
}

impl Comparison {
    /// The comparison of trials already run (on the same seeds, of one robot
    /// count and duration).
    pub fn of(contenders: &[Contender]) -> Comparison {
        let (times, resampled) = common_times(contenders);
        let configs = contenders
            .iter()
            .map(|c| {
                let r = &c.report;
                Compared {
                    name: c.name.clone(),
                    config: r.config.clone(),
                    sample_step_s: c.sample_step_s,
                    converged: r.converged,
                    convergence_time_s: r.convergence_time_s,
                    entering_rate: r.entering_rate,
                    coverage_rate: r.coverage_rate,
                    uniformity: r.uniformity,
                    min_distance_m: r.min_distance_m,
                    checksums: r.runs.iter().map(|s| s.checksum.clone()).collect(),
                    wall_s: r.wall_s,
                    series: bands(&r.series, &times),
                    events: r.events.clone(),
                }
            })
            .collect();
        let first = contenders.first().map(|c| &c.report);
        Comparison {
            trials: first.map_or(0, |r| r.trials),
            first_seed: first.map_or(0, |r| r.first_seed),
            robots: first.map_or(0, |r| r.robots),
            duration_s: contenders.first().map_or(0.0, |c| c.duration_s),
            resampled,
            configs,
            dir: None,
        }
    }
}

/// A config's sample times: those of its longest trial (the others are the
/// same, or a prefix when a trial ended early).
fn sample_times(r: &TrialsReport) -> &[f64] {
    r.series.iter().map(|s| s.time.as_slice()).max_by_key(|t| t.len()).unwrap_or(&[])
}

/// The times every config's bands are taken at, and whether they had to be
/// resampled: the shared sample times if every config has the same (to the
/// bit), else the coarsest config's.
fn common_times(contenders: &[Contender]) -> (Vec<f64>, bool) {
    let Some(first) = contenders.first() else { return (Vec::new(), false) };
    let same = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let t0 = sample_times(&first.report);
    if contenders.iter().all(|c| same(sample_times(&c.report), t0)) {
        return (t0.to_vec(), false);
    }
    let coarsest = contenders.iter().max_by(|a, b| a.sample_step_s.total_cmp(&b.sample_step_s)).unwrap_or(first);
    (sample_times(&coarsest.report).to_vec(), true)
}

/// `values` (taken at `time`, increasing) at `t`: exact at a sample time,
/// linear between two, `None` outside the samples.
pub fn value_at(time: &[f64], values: &[f64], t: f64) -> Option<f64> {
    let eps = 1e-9 * t.abs().max(1.0);
    let (first, last) = (*time.first()?, *time.last()?);
    if t < first - eps || t > last + eps {
        return None;
    }
    let i = time.partition_point(|&x| x < t);
    if i < time.len() && (time[i] - t).abs() <= eps {
        return values.get(i).copied();
    }
    if i == 0 || i >= time.len() {
        return values.get(i.min(time.len() - 1)).copied();
    }
    let (t0, t1) = (time[i - 1], time[i]);
    let (v0, v1) = (*values.get(i - 1)?, *values.get(i)?);
    Some(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
}

/// The bands of `series` at `times`; a time no trial reaches is left out.
fn bands(series: &[Series], times: &[f64]) -> Bands {
    let mut out = Bands::default();
    for &t in times {
        let entering: Vec<f64> = series.iter().filter_map(|s| value_at(&s.time, &s.entering, t)).collect();
        let coverage: Vec<f64> = series.iter().filter_map(|s| value_at(&s.time, &s.coverage, t)).collect();
        if entering.is_empty() || coverage.is_empty() {
            continue;
        }
        out.time_s.push(t);
        push(&mut out.entering, &entering);
        push(&mut out.coverage, &coverage);
    }
    out
}

fn push(band: &mut Band, v: &[f64]) {
    band.mean.push(v.iter().sum::<f64>() / v.len() as f64);
    band.min.push(v.iter().copied().fold(f64::INFINITY, f64::min));
    band.max.push(v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, parse};

    fn exp(robots: usize, duration: f64, name: &str) -> Experiment {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper").join(name);
        let src = format!(
            "[run]\nrobots = {robots}\nduration = {duration}\n[formation]\nshape = \"../shapes/triangle.txt\"\n"
        );
        parse(&path, &src, &Overrides::default()).unwrap()
    }

    #[test]
    fn only_like_configs_compare_and_the_message_names_each() {
        assert_eq!(check(&[exp(5, 1.0, "a.toml")]), Err(CompareError::TooFew(1)));
        assert_eq!(check(&[exp(5, 1.0, "a.toml"), exp(5, 1.0, "b.toml")]), Ok(()));
        let e = check(&[exp(5, 1.0, "a.toml"), exp(6, 2.0, "b.toml")]).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("robot count (") && text.contains("a.toml: 5") && text.contains("b.toml: 6"), "{text}");
        assert!(text.contains("duration (") && text.contains("a.toml: 1 s") && text.contains("b.toml: 2 s"), "{text}");
        let e = check(&[exp(5, 1.0, "a.toml"), exp(5, 1.5, "b.toml")]).unwrap_err();
        assert!(!e.to_string().contains("robot count ("), "{e}");
    }

    #[test]
    fn names_are_stems_made_unique() {
        let p = [Path::new("x/a.toml"), Path::new("y/a.toml"), Path::new("b.toml"), Path::new("a.toml")];
        assert_eq!(names(&p), ["a", "a (2)", "b", "a (3)"]);
    }

    #[test]
    fn value_at_is_exact_on_samples_linear_between_and_none_outside() {
        let (t, v) = ([0.1, 0.2, 0.30000000000000004], [0.0, 0.5, 1.0]);
        assert_eq!(value_at(&t, &v, 0.2), Some(0.5));
        assert_eq!(value_at(&t, &v, 0.3), Some(1.0));
        assert!((value_at(&t, &v, 0.15).unwrap() - 0.25).abs() < 1e-12);
        assert_eq!(value_at(&t, &v, 0.05), None);
        assert_eq!(value_at(&t, &v, 0.31), None);
        assert_eq!(value_at(&[], &[], 0.0), None);
    }

    fn series(time: &[f64], entering: &[f64]) -> Series {
        Series {
            time: time.to_vec(),
            entering: entering.to_vec(),
            coverage: entering.iter().map(|e| e / 2.0).collect(),
        }
    }

    #[test]
    fn bands_are_mean_min_and_max_and_a_short_trial_counts_to_its_end() {
        let s = [series(&[1.0, 2.0, 3.0], &[0.2, 0.4, 1.0]), series(&[1.0, 2.0], &[0.4, 0.8])];
        let b = bands(&s, &[1.0, 2.0, 3.0]);
        assert_eq!(b.time_s, [1.0, 2.0, 3.0]);
        assert_eq!(b.entering.min, [0.2, 0.4, 1.0]);
        assert_eq!(b.entering.max, [0.4, 0.8, 1.0]);
        assert!((b.entering.mean[0] - 0.3).abs() < 1e-12 && (b.entering.mean[1] - 0.6).abs() < 1e-12);
        assert_eq!(b.entering.mean[2], 1.0);
        assert_eq!(b.coverage.max, [0.2, 0.4, 0.5]);
    }

    fn contender(step: f64, times: &[f64]) -> Contender {
        let mut report = run_trials::<swarm_formation::Brain>(&exp(3, 0.05, "c.toml"), 1, 1, |_| {});
        report.series = vec![series(times, &vec![1.0; times.len()])];
        Contender { name: "c".into(), duration_s: 0.05, sample_step_s: step, report }
    }

    #[test]
    fn shared_sample_times_stay_and_different_ones_go_to_the_coarsest() {
        let fine = [0.1, 0.2, 0.3, 0.4];
        let coarse = [0.2, 0.4];
        let (t, resampled) = common_times(&[contender(0.1, &fine), contender(0.1, &fine)]);
        assert_eq!((t.as_slice(), resampled), (fine.as_slice(), false));
        let (t, resampled) = common_times(&[contender(0.1, &fine), contender(0.2, &coarse)]);
        assert_eq!((t.as_slice(), resampled), (coarse.as_slice(), true));
    }
}
