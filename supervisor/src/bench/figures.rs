//! What the bench measured: the figures of each part, read from the
//! measured processes' own reports.

use super::*;
use crate::supervise::RunSummary;
use serde_json::Value;
use std::path::PathBuf;
use swarm_core::latency::HopStats;
use swarm_experiment::recovery::Quantiles;

/// Why a figure could not be measured: the bench's tables say `n/a` and
/// this.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Unmeasured {
    #[error("cannot start {program}: {error}")]
    Start { program: String, error: String },
    #[error("{0}")]
    Wait(String),
    /// The measured process failed: its exit and last words.
    #[error("{0}")]
    Failed(String),
    #[error("unreadable report ({error}): {last}")]
    Unreadable { error: String, last: String },
    #[error("its report has no run")]
    NoRun,
    #[error("its report has no `{0}`")]
    NoField(String),
    /// The experiment of a size could not be set up.
    #[error("{0}")]
    Setup(String),
    #[error("{}: {error}", path.display())]
    Write { path: PathBuf, error: String },
    #[error("config: {0}")]
    Config(String),
    #[error("config: `runtime` is not a table")]
    RuntimeNotATable,
    #[error("the generated scenario does not load: {0}")]
    Scenario(String),
    #[error("the run ended before it could be sampled ({0})")]
    RunEndedEarly(String),
    #[error("the fan-out ended before it could be sampled ({0})")]
    FanoutEndedEarly(String),
    #[error("nothing was measured")]
    Nothing,
}

/// Percentiles of one latency, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pcts {
    pub count: f64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Pcts {
    pub(super) fn of(v: &Value) -> Option<Pcts> {
        Some(Pcts {
            count: v.get("count").and_then(Value::as_f64).unwrap_or(f64::NAN),
            p50: v.get("p50")?.as_f64()?,
            p99: v.get("p99")?.as_f64()?,
            max: v.get("max")?.as_f64()?,
        })
    }
}

/// One `swarm run --json`.
#[derive(Clone, Debug, Default)]
pub struct RunFigures {
    pub ticks: f64,
    pub robots: f64,
    pub ticks_per_s: f64,
    pub deadline_misses: f64,
    pub startup_s: f64,
    pub checksum: String,
    pub tick: Option<Pcts>,
    pub loop_: Option<Pcts>,
    pub jitter: Option<Pcts>,
    /// What a robot-tick cost physics' loop thread, µs (`robot_cost.local_us`).
    pub robot_us: Option<f64>,
}

impl From<HopStats> for Pcts {
    fn from(h: HopStats) -> Pcts {
        Pcts { count: h.count as f64, p50: h.p50, p99: h.p99, max: h.max }
    }
}

impl RunFigures {
    /// The figures of a `swarm run --json` summary.
    pub(super) fn of(s: &RunSummary) -> RunFigures {
        let hop = |h: &str| s.figures.latency_us.get(h).copied().map(Pcts::from);
        RunFigures {
            ticks: s.summary.ticks as f64,
            robots: s.summary.robots as f64,
            ticks_per_s: s.ticks_per_s,
            deadline_misses: s.figures.deadline_misses as f64,
            startup_s: s.startup_s,
            checksum: s.summary.checksum.clone(),
            tick: hop("tick"),
            loop_: hop("loop"),
            jitter: hop("jitter"),
            robot_us: s.figures.robot_cost.as_ref().map(|c| c.local_us),
        }
    }

    /// Deadline misses per robot-tick.
    pub fn miss_rate(&self) -> f64 {
        self.deadline_misses / (self.ticks * self.robots).max(1.0)
    }
}

/// One `swarm-fanout bench --json` run.
#[derive(Clone, Debug, Default)]
pub struct RawFigures {
    pub ticks: f64,
    pub ticks_per_s: f64,
    pub tick: Pcts,
    pub startup_s: f64,
    /// Paced only: per-follower round trip and tick-start jitter.
    pub rt: Option<Pcts>,
    pub jitter: Option<Pcts>,
    pub missed: f64,
}

impl RawFigures {
    pub(super) fn of(v: &Value, ticks: usize) -> Result<RawFigures, Unmeasured> {
        let r = v.get("runs").and_then(|r| r.get(0)).ok_or(Unmeasured::NoRun)?;
        let num = |k: &str| r.get(k).and_then(Value::as_f64).ok_or_else(|| Unmeasured::NoField(k.to_string()));
        let paced = r.get("pace_ms").is_some_and(|p| !p.is_null());
        Ok(RawFigures {
            ticks: ticks as f64,
            ticks_per_s: num("ticks_per_s")?,
            tick: Pcts { count: ticks as f64, p50: num("p50_us")?, p99: num("p99_us")?, max: num("max_us")? },
            startup_s: num("startup_ms")? / 1000.0,
            rt: if paced { r.get("rt_us").and_then(Pcts::of) } else { None },
            jitter: if paced { r.get("jitter_us").and_then(Pcts::of) } else { None },
            missed: r.get("missed_replies").and_then(Value::as_f64).unwrap_or(0.0),
        })
    }

    pub fn miss_rate(&self, n: usize) -> f64 {
        self.missed / (self.ticks * n as f64).max(1.0)
    }
}

/// Resident and proportional set size of a group of processes, KiB.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Memory {
    pub processes: usize,
    pub rss_mean: f64,
    pub rss_max: f64,
    pub pss_mean: f64,
    pub pss_max: f64,
}

impl Memory {
    pub(super) fn of(samples: &[(u64, u64)]) -> Option<Memory> {
        if samples.is_empty() {
            return None;
        }
        let n = samples.len() as f64;
        Some(Memory {
            processes: samples.len(),
            rss_mean: samples.iter().map(|s| s.0 as f64).sum::<f64>() / n,
            rss_max: samples.iter().map(|s| s.0).max().unwrap_or(0) as f64,
            pss_mean: samples.iter().map(|s| s.1 as f64).sum::<f64>() / n,
            pss_max: samples.iter().map(|s| s.1).max().unwrap_or(0) as f64,
        })
    }
}

/// One size of the lockstep scaling: alternating pairs of the raw fan-out
/// and `swarm run`, each side's median, and the median of the pairs' ratios.
/// Each round measures `swarm run` both ways it can wake its robots, each
/// against the fan-out variant that wakes its followers alike: `--wake
/// semaphore` (the default) against `per-sem`, `--wake socket` against
/// `per`. The figures are over the pairs that succeeded; `failures` names
/// the others.
#[derive(Clone, Debug)]
pub struct Scaling {
    pub n: usize,
    pub ticks: u64,
    /// The median run (`--wake semaphore`, the default) by ticks/s over the
    /// pairs whose run succeeded (the lower middle one of an even count), or
    /// why none did.
    pub run: Result<RunFigures, Unmeasured>,
    /// In-process executor: ticks/s and its checksum.
    pub sim: (f64, String),
    /// The median fan-out (`per`), as `run`.
    pub raw: Result<RawFigures, Unmeasured>,
    /// Every round, in the order measured: the runs woken by semaphore and
    /// the `per` fan-outs.
    pub runs: Vec<Result<RunFigures, Unmeasured>>,
    pub raws: Vec<Result<RawFigures, Unmeasured>>,
    /// The fan-out woken through semaphores (`per-sem`), `runs`' pair.
    pub semaphores: Vec<Result<RawFigures, Unmeasured>>,
    /// The runs woken by socket (`--wake socket`), `raws`' pair.
    pub socket_runs: Vec<Result<RunFigures, Unmeasured>>,
}

/// A size's measurements, round by round, as `Scaling::of` takes them.
#[derive(Clone, Debug, Default)]
pub struct Rounds {
    pub runs: Vec<Result<RunFigures, Unmeasured>>,
    pub raws: Vec<Result<RawFigures, Unmeasured>>,
    pub semaphores: Vec<Result<RawFigures, Unmeasured>>,
    pub socket_runs: Vec<Result<RunFigures, Unmeasured>>,
}

/// Each round's a/b by ticks/s, in the order measured (rounds where either
/// side failed left out).
fn ratios<A, B>(
    a: &[Result<A, Unmeasured>],
    b: &[Result<B, Unmeasured>],
    tps_a: impl Fn(&A) -> f64,
    tps_b: impl Fn(&B) -> f64,
) -> Vec<f64> {
    a.iter().zip(b).filter_map(|(a, b)| Some(tps_a(a.as_ref().ok()?) / tps_b(b.as_ref().ok()?))).collect()
}

/// The median of the successes in `v` by `key` (the lower middle one of an
/// even count: a measured one), or the first failure if none succeeded.
fn median<T: Clone>(v: &[Result<T, Unmeasured>], key: impl Fn(&T) -> f64) -> Result<T, Unmeasured> {
    let mut ok: Vec<&T> = v.iter().filter_map(|x| x.as_ref().ok()).collect();
    ok.sort_by(|a, b| key(a).total_cmp(&key(b)));
    match ok.get(ok.len().saturating_sub(1) / 2) {
        Some(x) => Ok((*x).clone()),
        None => Err(v.iter().find_map(|x| x.as_ref().err().cloned()).unwrap_or(Unmeasured::Nothing)),
    }
}

impl Scaling {
    pub(super) fn of(n: usize, ticks: u64, sim: (f64, String), rounds: Rounds) -> Scaling {
        let Rounds { runs, raws, semaphores, socket_runs } = rounds;
        Scaling {
            n,
            ticks,
            run: median(&runs, |r| r.ticks_per_s),
            sim,
            raw: median(&raws, |r| r.ticks_per_s),
            runs,
            raws,
            semaphores,
            socket_runs,
        }
    }

    /// A size that could not be set up.
    pub(super) fn failed(n: usize, why: Unmeasured) -> Scaling {
        let rounds = Rounds {
            runs: vec![Err(why.clone())],
            raws: vec![Err(why.clone())],
            semaphores: vec![Err(why.clone())],
            socket_runs: vec![Err(why)],
        };
        Scaling::of(n, 0, (f64::NAN, String::new()), rounds)
    }

    /// The median run woken by socket, as `run`.
    pub fn socket_run(&self) -> Result<RunFigures, Unmeasured> {
        median(&self.socket_runs, |r| r.ticks_per_s)
    }

    /// Each round's socket run / `per`, ticks/s, in the order measured.
    pub fn socket_pair_ratios(&self) -> Vec<f64> {
        ratios(&self.socket_runs, &self.raws, |r| r.ticks_per_s, |r| r.ticks_per_s)
    }

    /// The socket run against its fan-out, `per`: the median of the rounds' ratios.
    pub fn socket_ratio(&self) -> Option<f64> {
        Quantiles::of(&self.socket_pair_ratios()).map(|q| q.median)
    }

    /// Physics' cost per robot-tick (`robot_us`) woken by socket and by
    /// semaphore: the medians over the rounds where both were measured,
    /// before and after.
    pub fn robot_us(&self) -> Option<(f64, f64)> {
        let pairs: Vec<(f64, f64)> = (self.socket_runs.iter().zip(&self.runs))
            .filter_map(|(a, b)| Some((a.as_ref().ok()?.robot_us?, b.as_ref().ok()?.robot_us?)))
            .collect();
        let socket = Quantiles::of(&pairs.iter().map(|p| p.0).collect::<Vec<_>>())?.median;
        let semaphore = Quantiles::of(&pairs.iter().map(|p| p.1).collect::<Vec<_>>())?.median;
        Some((socket, semaphore))
    }

    /// The median semaphore fan-out, as `raw`.
    pub fn semaphore(&self) -> Result<RawFigures, Unmeasured> {
        median(&self.semaphores, |r| r.ticks_per_s)
    }

    /// per-sem/per, ticks/s: the median of the pairs' ratios (each pair's
    /// two fan-outs measured back to back).
    pub fn semaphore_ratio(&self) -> Option<f64> {
        let r = ratios(&self.semaphores, &self.raws, |r| r.ticks_per_s, |r| r.ticks_per_s);
        Quantiles::of(&r).map(|q| q.median)
    }

    /// Each round's run (woken by semaphore) / its fan-out (`per-sem`),
    /// ticks/s, in the order measured (rounds where either side failed left
    /// out).
    pub fn pair_ratios(&self) -> Vec<f64> {
        ratios(&self.runs, &self.semaphores, |r| r.ticks_per_s, |r| r.ticks_per_s)
    }

    /// run/raw (the default, woken by semaphore, against `per-sem`): the
    /// median of the ratios of the pairs where both sides succeeded. Each pair is measured back to back, so a drift of the
    /// machine's speed over the pairs cancels within a pair, not across the
    /// two sides' medians.
    pub fn ratio(&self) -> Option<f64> {
        // The one median of the project (the mean of the middle two of an
        // even count); `median` above picks a measured run instead.
        Quantiles::of(&self.pair_ratios()).map(|q| q.median)
    }

    /// What failed, pair by pair (a failed run is never left out silently).
    pub fn failures(&self) -> Vec<String> {
        let mut out = Vec::new();
        for k in 0..self.runs.len() {
            let err = |v: &[Result<RunFigures, Unmeasured>]| v.get(k).and_then(|r| r.as_ref().err()).cloned();
            let raw_err = |v: &[Result<RawFigures, Unmeasured>]| v.get(k).and_then(|r| r.as_ref().err()).cloned();
            for (what, e) in [
                ("swarm run --wake semaphore", err(&self.runs)),
                ("fan-out per-sem", raw_err(&self.semaphores)),
                ("swarm run --wake socket", err(&self.socket_runs)),
                ("fan-out per", raw_err(&self.raws)),
            ] {
                if let Some(e) = e {
                    out.push(format!("pair {} of {}, {what}: {e}", k + 1, self.runs.len()));
                }
            }
        }
        out
    }

    /// The lowest and highest run/raw of a single pair.
    pub fn pair_range(&self) -> Option<(f64, f64)> {
        let r = self.pair_ratios();
        let lo = r.iter().copied().reduce(f64::min)?;
        Some((lo, r.iter().copied().fold(lo, f64::max)))
    }

    /// Whether every run without deadline misses ended with the in-process
    /// executor's checksum (None: no run qualifies).
    pub fn same_bits(&self) -> Option<bool> {
        let clean: Vec<&RunFigures> = (self.runs.iter().chain(&self.socket_runs))
            .filter_map(|r| r.as_ref().ok())
            .filter(|r| r.deadline_misses == 0.0)
            .collect();
        (!clean.is_empty()).then(|| clean.iter().all(|r| r.checksum == self.sim.1))
    }
}

/// What a realtime run (of the swarm or of the paced raw fan-out) says
/// about one size.
#[derive(Clone, Copy, Debug, Default)]
pub struct Realtime {
    pub robot_ticks: f64,
    pub misses: f64,
    /// The control loop: sense sent -> command back (raw: tick sent to a
    /// follower -> its reply read), on-time ones only.
    pub loop_: Option<Pcts>,
    /// How late ticks started against the wall-clock schedule.
    pub jitter: Option<Pcts>,
}

impl Realtime {
    pub fn miss_rate(&self) -> f64 {
        self.misses / self.robot_ticks.max(1.0)
    }
}

impl From<&RunFigures> for Realtime {
    fn from(r: &RunFigures) -> Realtime {
        Realtime { robot_ticks: r.ticks * r.robots, misses: r.deadline_misses, loop_: r.loop_, jitter: r.jitter }
    }
}

impl RawFigures {
    pub(super) fn realtime(&self, n: usize) -> Realtime {
        Realtime { robot_ticks: self.ticks * n as f64, misses: self.missed, loop_: self.rt, jitter: self.jitter }
    }
}

/// One realtime run of the capacity search.
#[derive(Clone, Debug)]
pub struct Probe {
    pub n: usize,
    pub run: Result<Realtime, Unmeasured>,
}

impl Probe {
    pub fn passed(&self) -> bool {
        self.run.as_ref().is_ok_and(|r| r.robot_ticks > 0.0 && r.miss_rate() <= 1.0 - ON_TIME)
    }
}

/// The realtime loop latency at `--robots`, against the paced raw fan-out.
#[derive(Clone, Debug)]
pub struct Latency {
    pub n: usize,
    pub run: Result<RunFigures, Unmeasured>,
    pub raw: Result<RawFigures, Unmeasured>,
}

#[derive(Clone, Debug)]
pub struct Membership {
    pub n: usize,
    /// (join, kill → cleanup), or why not.
    pub figures: Result<(Pcts, Pcts), Unmeasured>,
}

#[derive(Clone, Debug)]
pub struct MemoryPart {
    pub n: usize,
    pub agents: Result<Memory, Unmeasured>,
    pub physics: Option<Memory>,
    pub raw: Result<Memory, Unmeasured>,
    /// Seconds after the first robot started when the agents were sampled.
    pub sampled_at_s: f64,
}

/// Everything `swarm bench` measured.
#[derive(Clone, Debug)]
pub struct Report {
    pub plan: Plan,
    pub dir: PathBuf,
    pub dt: f64,
    pub scaling: Vec<Scaling>,
    /// The capacity search of `swarm run`, and of the raw fan-out.
    pub probes: Vec<Probe>,
    pub raw_probes: Vec<Probe>,
    pub latency: Latency,
    pub membership: Membership,
    pub memory: MemoryPart,
    pub wall_s: f64,
    /// The machine's 1-minute load average when the bench started and ended
    /// (other work shares the cores).
    pub load: (f64, f64),
    /// The raw fan-out leader's scheduling: the one `swarm run`'s physics
    /// gets (`fifo` where permitted), so the two are compared like for like.
    pub leader_sched: super::LeaderSched,
}

/// The largest size that passed (0 if none), and the smallest above it that
/// failed.
pub fn capacity_of(probes: &[Probe]) -> (usize, Option<usize>) {
    let lo = probes.iter().filter(|p| p.passed()).map(|p| p.n).max().unwrap_or(0);
    let hi = probes.iter().filter(|p| !p.passed() && p.n > lo).map(|p| p.n).min();
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(t: f64, robot_us: Option<f64>, checksum: &str) -> Result<RunFigures, Unmeasured> {
        Ok(RunFigures { ticks_per_s: t, robot_us, checksum: checksum.into(), ..Default::default() })
    }

    fn raw(t: f64) -> Result<RawFigures, Unmeasured> {
        Ok(RawFigures { ticks_per_s: t, ..Default::default() })
    }

    fn failed(why: &str) -> Result<RawFigures, Unmeasured> {
        Err(Unmeasured::Failed(why.into()))
    }

    /// Four rounds, a side failing in two of them: each run is set against
    /// its own fan-out variant (semaphore against per-sem, socket against
    /// per), a round missing either side is left out of that pairing only.
    fn rounds() -> Scaling {
        let runs = vec![
            run(100.0, Some(10.0), "c"),
            Err(Unmeasured::Failed("it crashed".into())),
            run(300.0, Some(12.0), "c"),
            run(200.0, Some(11.0), "c"),
        ];
        let socket_runs = vec![
            run(25.0, Some(20.0), "c"),
            run(60.0, Some(30.0), "c"),
            run(75.0, Some(24.0), "c"),
            Err(Unmeasured::Failed("no socket run".into())),
        ];
        let rounds = Rounds {
            runs,
            raws: vec![raw(50.0), failed("no fan-out"), raw(100.0), raw(100.0)],
            semaphores: vec![raw(100.0), raw(100.0), raw(100.0), failed("no per-sem")],
            socket_runs,
        };
        Scaling::of(10, 100, (1.0, "c".into()), rounds)
    }

    #[test]
    fn a_failed_pair_is_named_and_left_out_and_an_even_count_takes_the_middle_two() {
        let s = rounds();
        assert_eq!(s.pair_ratios(), [1.0, 3.0], "the semaphore runs against per-sem; rounds 2 and 4 lack a side");
        assert_eq!(s.ratio(), Some(2.0));
        assert_eq!(s.pair_range(), Some((1.0, 3.0)));
        assert_eq!(s.run.as_ref().unwrap().ticks_per_s, 200.0);
        assert_eq!(s.raw.as_ref().unwrap().ticks_per_s, 100.0);
        assert_eq!(s.semaphore_ratio(), Some(1.5), "per-sem/per of rounds 1 and 3");
        assert_eq!(s.semaphore().unwrap().ticks_per_s, 100.0);
        let f = s.failures();
        assert_eq!(
            f,
            [
                "pair 2 of 4, swarm run --wake semaphore: it crashed",
                "pair 2 of 4, fan-out per: no fan-out",
                "pair 4 of 4, fan-out per-sem: no per-sem",
                "pair 4 of 4, swarm run --wake socket: no socket run",
            ],
            "{f:?}"
        );
        let none = Scaling::failed(10, Unmeasured::Setup("bad config".into()));
        assert_eq!((none.socket_ratio(), none.robot_us()), (None, None));
        assert_eq!((none.ratio(), none.run.unwrap_err().to_string()), (None, "bad config".to_string()));
    }

    #[test]
    fn the_socket_runs_pair_with_per_and_robot_costs_come_before_and_after() {
        let s = rounds();
        assert_eq!(s.socket_pair_ratios(), [0.5, 0.75], "socket runs against per; round 2 has no per, 4 no run");
        assert_eq!(s.socket_ratio(), Some(0.625));
        assert_eq!(s.socket_run().unwrap().ticks_per_s, 60.0);
        assert_eq!(s.robot_us(), Some((22.0, 11.0)), "socket then semaphore, over rounds 1 and 3 where both ran");
        assert_eq!(s.same_bits(), Some(true));
        let mut odd = s.clone();
        odd.socket_runs[1] = run(60.0, None, "d");
        assert_eq!(odd.same_bits(), Some(false), "a socket run's checksum counts too");
    }
}
