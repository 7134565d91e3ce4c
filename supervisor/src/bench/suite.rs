//! The suite's parts, each measured against its baseline: lockstep
//! scaling, realtime capacity and latency, join and kill, memory.

use super::process::{last_words, parse_json, run_sampled, run_to_end, trim};
use super::{CHURN, LeaderSched, Plan};
use super::{
    Latency, Membership, Memory, MemoryPart, Pcts, Probe, RawFigures, Realtime, Rounds, RunFigures, Scaling, Unmeasured,
};
use crate::supervise::RunSummary;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use swarm_experiment::config::{self, Experiment, Overrides};
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate;
use swarm_formation::Brain;

/// `swarm-fanout`, next to the running `swarm`.
pub(super) fn fanout_binary() -> Result<PathBuf, InputError> {
    crate::supervise::sibling_binary("swarm-fanout", "the raw fan-out baseline")
}

pub(super) struct Bench<'a> {
    pub(super) plan: &'a Plan,
    pub(super) dir: PathBuf,
    pub(super) exe: PathBuf,
    pub(super) fanout: PathBuf,
    pub(super) dt: f64,
    /// Start-up of the lockstep runs by size, for timing the memory sample.
    pub(super) startups: Vec<(usize, f64, f64)>,
    /// Fan-out runs so far (each gets its own iceoryx2 prefix).
    pub(super) fanouts: std::cell::Cell<usize>,
    /// The fan-out leader's `--leader-sched` when paced (realtime) and not.
    pub(super) leader_sched: LeaderSched,
}

impl Bench<'_> {
    pub(super) fn say(&self, line: impl AsRef<str>) {
        if !self.plan.quiet {
            eprintln!("bench: {}", line.as_ref());
        }
    }

    fn swarm_run(&self, n: usize, seconds: f64, mode: &str, sub: &str) -> Command {
        let out = self.dir.join(sub);
        let mut c = Command::new(&self.exe);
        c.arg("run")
            .arg(&self.plan.config)
            .args(["--robots", &n.to_string(), "--duration", &seconds.to_string(), "--mode", mode])
            .args(["--json", "--quiet", "--out"])
            .arg(&out);
        c
    }

    pub(super) fn run(&self, n: usize, seconds: f64, mode: &str, sub: &str) -> Result<RunFigures, Unmeasured> {
        self.run_to_end(&mut self.swarm_run(n, seconds, mode, sub), sub)
    }

    /// A lockstep run whose robots are woken by `wake` (`--wake`).
    fn lockstep(&self, n: usize, seconds: f64, wake: &str, sub: &str) -> Result<RunFigures, Unmeasured> {
        self.run_to_end(self.swarm_run(n, seconds, "lockstep", sub).args(["--wake", wake]), sub)
    }

    fn run_to_end(&self, c: &mut Command, sub: &str) -> Result<RunFigures, Unmeasured> {
        let f = run_to_end(c)?;
        trim(&self.dir.join(sub));
        Ok(RunFigures::of(&parse_json(&f)?))
    }

    /// The raw fan-out (`variant` `per`, or `per-sem`: woken through
    /// semaphores): lockstep, or paced every `dt` when `paced`.
    fn fanout(&self, n: usize, ticks: usize, paced: bool, variant: &str) -> Command {
        let mut c = Command::new(&self.fanout);
        c.args(["bench", "--n", &n.to_string(), "--ticks", &ticks.to_string(), "--variant", variant, "--json"])
            // the runtime's roots live on tmpfs too
            .args(["--root-base", "/dev/shm", "--prefix", &fanout_prefix(std::process::id(), self.fanouts.get())])
            .args(["--leader-sched", if paced { self.leader_sched.paced } else { self.leader_sched.lockstep }]);
        self.fanouts.set(self.fanouts.get() + 1);
        if paced {
            c.args(["--pace-ms", &format!("{}", self.dt * 1000.0)]);
        }
        c
    }

    pub(super) fn raw(&self, n: usize, ticks: usize, paced: bool, name: &str) -> Result<RawFigures, Unmeasured> {
        self.raw_of("per", n, ticks, paced, name)
    }

    fn raw_of(&self, variant: &str, n: usize, ticks: usize, paced: bool, name: &str) -> Result<RawFigures, Unmeasured> {
        let f = run_to_end(&mut self.fanout(n, ticks, paced, variant))?;
        let _ = std::fs::write(self.dir.join(name), &f.stdout);
        RawFigures::of(&parse_json::<Value>(&f)?, ticks)
    }

    pub(super) fn ticks(&self, seconds: f64) -> usize {
        ((seconds / self.dt).round() as usize).max(1)
    }

    pub(super) fn scaling(&mut self, exp_of: &dyn Fn(usize, f64) -> Result<Experiment, InputError>) -> Vec<Scaling> {
        let mut rows = Vec::new();
        for &n in &self.plan.sizes {
            let seconds = self.plan.seconds;
            let exp = exp_of(n, seconds).and_then(|e| {
                let longer = self.plan.lockstep_seconds(n, e.run.dt);
                if longer > seconds { exp_of(n, longer) } else { Ok(e) }
            });
            let exp = match exp {
                Ok(e) => e,
                Err(e) => {
                    rows.push(Scaling::failed(n, Unmeasured::Setup(e.to_string())));
                    continue;
                }
            };
            let ticks = exp.ticks();
            let (sim_tps, checksum) = sim_ticks_per_s(&exp);
            let mut rounds = Rounds::default();
            for k in 0..self.plan.pairs {
                let tag = if k == 0 { String::new() } else { format!("-{}", k + 1) };
                let t = ticks as usize;
                let per = || self.raw(n, t, false, &format!("raw-lockstep-{n}{tag}.json"));
                let per_sem = || self.raw_of("per-sem", n, t, false, &format!("raw-sem-lockstep-{n}{tag}.json"));
                let socket = || self.lockstep(n, exp.run.duration, "socket", &format!("lockstep-socket-{n}{tag}"));
                let semaphore = || self.lockstep(n, exp.run.duration, "semaphore", &format!("lockstep-{n}{tag}"));
                // Each run right after (or before) its own fan-out variant;
                // which goes first alternates: a drift of the machine's speed
                // during the rounds then favours neither.
                let (raw, socket_run, sem, run) = if k % 2 == 0 {
                    let (raw, socket_run) = (per(), socket());
                    let (sem, run) = (per_sem(), semaphore());
                    (raw, socket_run, sem, run)
                } else {
                    let (run, sem) = (semaphore(), per_sem());
                    let (socket_run, raw) = (socket(), per());
                    (raw, socket_run, sem, run)
                };
                let tps = |r: Option<f64>| r.map_or("n/a".into(), |t| format!("{t:.0}"));
                self.say(format!(
                    "lockstep N={n} pair {}/{}: run --wake semaphore {} ticks/s, raw per-sem {}; run --wake socket {}, raw per {}",
                    k + 1,
                    self.plan.pairs,
                    tps(run.as_ref().ok().map(|r| r.ticks_per_s)),
                    tps(sem.as_ref().ok().map(|r| r.ticks_per_s)),
                    tps(socket_run.as_ref().ok().map(|r| r.ticks_per_s)),
                    tps(raw.as_ref().ok().map(|r| r.ticks_per_s)),
                ));
                rounds.runs.push(run);
                rounds.raws.push(raw);
                rounds.semaphores.push(sem);
                rounds.socket_runs.push(socket_run);
            }
            let s = Scaling::of(n, ticks, (sim_tps, checksum), rounds);
            if let (Ok(r), Ok(b)) = (&s.run, &s.raw) {
                self.startups.push((n, r.startup_s, b.startup_s));
            }
            self.say(format!(
                "lockstep N={n}: run {} ticks/s, in-process {sim_tps:.0}, raw {} (medians of {})",
                s.run.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
                s.raw.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
                self.plan.pairs,
            ));
            rows.push(s);
        }
        rows
    }

    /// Grows from `capacity_start` (doubling) until a size fails, then
    /// bisects between the largest pass and the smallest failure.
    pub(super) fn capacity(&self, what: &str, probe_at: &dyn Fn(usize) -> Result<Realtime, Unmeasured>) -> Vec<Probe> {
        let p = self.plan;
        let mut probes: Vec<Probe> = Vec::new();
        let (mut lo, mut hi) = (0usize, None::<usize>);
        let mut n = p.capacity_start;
        for _ in 0..p.probes {
            let probe = Probe { n, run: probe_at(n) };
            self.say(format!(
                "capacity of {what} N={n}: {}",
                match &probe.run {
                    Ok(r) => format!("{:.3} % of robot-ticks missed the deadline", 100.0 * r.miss_rate()),
                    Err(e) => format!("failed: {e}"),
                }
            ));
            if probe.passed() {
                lo = lo.max(n);
            } else {
                hi = Some(hi.map_or(n, |h| h.min(n)));
            }
            probes.push(probe);
            let next = match hi {
                None if n >= p.capacity_max => break,
                None => (2 * n).min(p.capacity_max),
                Some(h) => {
                    // close enough: within 1/16 of the size, or adjacent
                    if h <= lo + 1 || (h - lo) * 16 <= h {
                        break;
                    }
                    (lo + h) / 2
                }
            };
            if next == 0 || probes.iter().any(|q| q.n == next) {
                break;
            }
            n = next;
        }
        probes
    }

    pub(super) fn latency(&self) -> Latency {
        let n = self.plan.robots;
        let ticks = self.ticks(self.plan.window);
        let raw = self.raw(n, ticks, true, &format!("raw-latency-{n}.json"));
        let run = self.run(n, self.plan.window, "realtime", &format!("latency-{n}"));
        self.say(format!(
            "latency N={n}: loop p99 run {}, raw {}",
            run.as_ref().ok().and_then(|r| r.loop_).map_or("n/a".into(), |l| format!("{:.0} µs", l.p99)),
            raw.as_ref().ok().and_then(|r| r.rt).map_or("n/a".into(), |l| format!("{:.0} µs", l.p99)),
        ));
        Latency { n, run, raw }
    }

    pub(super) fn membership(&self, exp: &Experiment) -> Membership {
        let n = self.plan.robots;
        let figures = self.membership_figures(exp, n);
        self.say(format!(
            "join/kill N={n}: {}",
            match &figures {
                Ok((j, k)) => format!("join p50 {:.0} µs, kill cleanup p50 {:.0} µs", j.p50, k.p50),
                Err(e) => format!("n/a: {e}"),
            }
        ));
        Membership { n, figures }
    }

    fn membership_figures(&self, exp: &Experiment, n: usize) -> Result<(Pcts, Pcts), Unmeasured> {
        let rounds = self.plan.rounds;
        let config = self.dir.join("membership-config.toml");
        let scenario = self.dir.join("membership-scenario.toml");
        let write = |path: &Path, text: String| {
            std::fs::write(path, text).map_err(|e| Unmeasured::Write { path: path.to_path_buf(), error: e.to_string() })
        };
        write(&config, derived_config(exp, n + CHURN * rounds)?)?;
        write(&scenario, churn_scenario(rounds))?;
        let seconds = 2.0 * rounds as f64 + 2.0;
        // Check what we wrote before spending a run on it.
        let over = Overrides {
            robots: Some(n as u64),
            duration: Some(seconds),
            scenario: Some(scenario.clone()),
            ..Default::default()
        };
        config::load(&config, &over).map_err(|e| Unmeasured::Scenario(e.to_string()))?;
        let sub = format!("membership-{n}");
        let mut c = Command::new(&self.exe);
        c.arg("run")
            .arg(&config)
            .args(["--robots", &n.to_string(), "--duration", &seconds.to_string(), "--mode", "realtime"])
            .arg("--scenario")
            .arg(&scenario)
            .args(["--json", "--quiet", "--out"])
            .arg(self.dir.join(&sub));
        let f = run_to_end(&mut c)?;
        trim(&self.dir.join(&sub));
        let s: RunSummary = parse_json(&f)?;
        Ok((Pcts::from(s.membership.join_us), Pcts::from(s.membership.kill_cleanup_us)))
    }

    pub(super) fn memory(&self) -> MemoryPart {
        let n = self.plan.robots;
        let w = self.plan.memory_window;
        // Sample in the middle of the tick loop: after the start-up measured
        // at the nearest size (or a second), then half the window.
        let nearest = self.startups.iter().min_by_key(|s| s.0.abs_diff(n)).copied();
        let (run_up, raw_up) = nearest.map_or((1.0, 1.0), |s| (s.1, s.2));
        let half = Duration::from_secs_f64(w / 2.0);
        let mut cmd = self.swarm_run(n, w, "realtime", &format!("memory-{n}"));
        let sampled = run_sampled(&mut cmd, "swarm-agent", n, half + Duration::from_secs_f64(run_up));
        trim(&self.dir.join(format!("memory-{n}")));
        let (agents, physics, at) = match sampled {
            Ok((_, Some(s))) if !s.procs.is_empty() => {
                (Ok(Memory::of(&s.procs).expect("not empty")), s.physics.and_then(|p| Memory::of(&[p])), s.at_s)
            }
            Ok((f, _)) => (Err(Unmeasured::RunEndedEarly(last_words(&f))), None, 0.0),
            Err(e) => (Err(e), None, 0.0),
        };
        let mut raw_cmd = self.fanout(n, self.ticks(w), true, "per");
        let raw = match run_sampled(&mut raw_cmd, "swarm-fanout", n, half + Duration::from_secs_f64(raw_up)) {
            Ok((_, Some(s))) if !s.procs.is_empty() => Ok(Memory::of(&s.procs).expect("not empty")),
            Ok((f, _)) => Err(Unmeasured::FanoutEndedEarly(last_words(&f))),
            Err(e) => Err(e),
        };
        self.say(format!(
            "memory N={n}: agent PSS {}, raw follower PSS {}",
            agents.as_ref().map_or("n/a".into(), |m| format!("{:.2} MiB", m.pss_mean / 1024.0)),
            raw.as_ref().map_or("n/a".into(), |m| format!("{:.2} MiB", m.pss_mean / 1024.0)),
        ));
        MemoryPart { n, agents, physics, raw, sampled_at_s: at }
    }
}

/// Ticks per second of the in-process executor's tick loop: a run of the
/// experiment less a one-tick run of it, so that both executors' figures
/// leave the start-up out (`swarm run` counts its tick loop alone). Also
/// the run's checksum.
fn sim_ticks_per_s(exp: &Experiment) -> (f64, String) {
    let time = |e: &Experiment| {
        let t = Instant::now();
        let out = simulate::<Brain>(e, |_| {});
        (out.summary, t.elapsed().as_secs_f64())
    };
    let mut one = exp.clone();
    one.run.duration = exp.run.dt;
    time(&one); // warm the caches and the allocator
    let (s, t) = time(exp);
    let (_, t1) = time(&one);
    let tps = if s.ticks > 1 && t > t1 { (s.ticks - 1) as f64 / (t - t1) } else { s.ticks as f64 / t.max(1e-9) };
    (tps, s.checksum)
}

/// What every shared-memory object and root folder of the raw fan-outs of
/// bench process `pid` starts with.
pub fn fanout_tag(pid: u32) -> String {
    format!("bf{pid}k")
}

/// The iceoryx2 prefix of the bench's `k`-th fan-out run.
fn fanout_prefix(pid: u32, k: usize) -> String {
    format!("{}{k}", fanout_tag(pid))
}

/// The experiment's config made to stand alone in another folder (absolute
/// shape paths, no scenario of its own) with services sized for `max_robots`.
pub(super) fn derived_config(exp: &Experiment, max_robots: usize) -> Result<String, Unmeasured> {
    let mut doc: toml_edit::DocumentMut = exp.origin.source.parse().map_err(|e| Unmeasured::Config(format!("{e}")))?;
    let base = exp.origin.config_path.parent().unwrap_or(Path::new("."));
    let abs = |p: &str| -> String {
        let p = base.join(p);
        std::path::absolute(&p).unwrap_or(p).display().to_string()
    };
    if let Some(f) = doc.get_mut("formation").and_then(|f| f.as_table_like_mut()) {
        if let Some(s) = f.get("shape").and_then(|s| s.as_str()).map(abs) {
            f.insert("shape", toml_edit::value(s));
        }
        if let Some(sw) = f.get_mut("switch").and_then(|s| s.as_array_of_tables_mut()) {
            for t in sw.iter_mut() {
                if let Some(s) = t.get("shape").and_then(|s| s.as_str()).map(abs) {
                    t.insert("shape", toml_edit::value(s));
                }
            }
        }
    }
    if let Some(r) = doc.get_mut("run").and_then(|r| r.as_table_like_mut()) {
        r.remove("scenario");
    }
    if doc.get("runtime").is_none() {
        doc.insert("runtime", toml_edit::table());
    }
    let rt = doc["runtime"].as_table_like_mut().ok_or(Unmeasured::RuntimeNotATable)?;
    rt.insert("max_robots", toml_edit::value(max_robots as i64));
    // Lockstep throughput and parity need every command: a deadline no loaded
    // machine misses, unless the config names one (realtime ignores it).
    if !rt.contains_key("deadline_ms") {
        rt.insert("deadline_ms", toml_edit::value(10_000.0));
    }
    Ok(doc.to_string())
}

/// `rounds` times, 2 s apart from t = 2 s: add CHURN robots at the edge, and
/// a second later kill CHURN at random.
pub(super) fn churn_scenario(rounds: usize) -> String {
    let mut s = String::from("# Written by `swarm bench` (join and kill).\n");
    for (action, at, how) in [("add", 2.0, "place = \"edge\""), ("kill", 3.0, "select = \"random\"")] {
        let _ = write!(s, "\n[[event]]\nat = {at:.1}\naction = \"{action}\"\ncount = {CHURN}\n{how}\n");
        if rounds > 1 {
            let _ = writeln!(s, "every = 2.0\ntimes = {rounds}");
        }
    }
    s
}
