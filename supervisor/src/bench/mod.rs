//! `swarm bench`: the measurement suite. Every figure is measured against a
//! baseline taken in the same invocation, on the same machine and load:
//!
//! 1. lockstep scaling: ticks/s of `swarm run --mode lockstep` for each N,
//!    next to the in-process executor (`simulate`, in this process) and the
//!    raw iceoryx2 fan-out of the same N (`swarm-fanout`, variant `per`: the
//!    runtime's wiring without robot work);
//! 2. realtime capacity: the largest N whose realtime run meets the deadline
//!    (one tick, `dt`) for at least 99.9 % of robot-ticks, found by growing
//!    then bisecting; and the control-loop p99 at `--robots` N against the raw
//!    fan-out paced at the same rate (`swarm-fanout --pace-ms`);
//! 3. join and kill: a generated scenario adds and kills robots under
//!    `swarm run`; its `membership` figures (add → first command, SIGKILL →
//!    iceoryx2 resources removed), or why there are none;
//! 4. memory: resident and proportional set size of every agent process (and
//!    of physics, and of the raw fan-out's followers) in the middle of a run.
//!
//! Each measured swarm is a subprocess (`swarm run … --json`), so the bench
//! measures exactly what a user gets. The results go to `bench.csv` (one row
//! per figure: `section,n,metric,value,note`) in the bench directory and to
//! a table on stdout. A part that cannot be measured says `n/a` and why; the
//! bench itself only fails on bad input (exit 2) or when it cannot write.

use crate::supervise::RunSummary;
use serde_json::Value;
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use swarm_experiment::config::{self, Experiment, MAX_ROBOTS, Mode, Overrides, Priority};
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate;
use swarm_output::rundir;

mod figures;
mod table;

pub use figures::*;
pub use table::table;
use table::{load_average, rows, write_csv};

/// Share of robot-ticks that must meet the deadline for a size to count as
/// realtime-capable.
pub const ON_TIME: f64 = 0.999;
/// The targets (issue 13 and before), printed next to the figures: every
/// ratio against the baseline measured in the same invocation.
pub const TARGET_P99_RATIO: f64 = 2.0;
pub const TARGET_PSS_MIB: f64 = 4.0;
/// Lockstep: `swarm run` at least this share of the raw fan-out's ticks/s,
/// at every size.
pub const TARGET_LOCKSTEP_RATIO: f64 = 0.9;
/// Realtime at `--robots`: the run's share of late robot-ticks at most the
/// fan-out's plus this (percentage points).
pub const TARGET_MISS_PP: f64 = 0.1;
/// A realtime join: add -> first command, p50, µs.
pub const TARGET_JOIN_US: f64 = 20_000.0;
/// SIGKILL -> the robot's iceoryx2 resources removed, p50: within this many ticks (issue 11).
pub const TARGET_KILL_CLEANUP_TICKS: f64 = 2.0;
/// Most alternating pairs per lockstep size.
const MAX_PAIRS: usize = 20;
/// Most robot-ticks `--robot-ticks` may ask of one lockstep run.
const MAX_ROBOT_TICKS: u64 = 100_000_000;
/// The config the bench scales when none is given.
pub const DEFAULT_CONFIG: &str = "configs/paper/letter-g.toml";
/// Robots added and killed in each round of the join/kill scenario.
const CHURN: usize = 5;

/// `swarm bench` as typed.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct BenchArgs {
    /// Experiment config scaled to every N (default: configs/paper/letter-g.toml,
    /// looked up from the current folder and from the binary's).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The short suite (under 2 minutes on 2 cores): 1 s of lockstep per size,
    /// 3 s realtime windows, 5 capacity probes.
    #[arg(long)]
    pub quick: bool,
    /// Swarm sizes of the lockstep scaling (default 10,50,100,200,400).
    #[arg(long, value_delimiter = ',', value_name = "N,N..")]
    pub sizes: Option<Vec<String>>,
    /// Simulated seconds of each lockstep run, at least (default 5, quick 1).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// Robot-ticks of each lockstep run, at least: small swarms run more
    /// ticks, so that start-up and warm-up weigh little (default 100000,
    /// quick 0).
    #[arg(long, value_name = "R")]
    pub robot_ticks: Option<u64>,
    /// Alternating pairs (fan-out, run) measured at each lockstep size; the
    /// figures are each side's median (default 5, quick 1).
    #[arg(long, value_name = "K")]
    pub pairs: Option<usize>,
    /// Wall seconds of each realtime run: capacity probes and the latency
    /// comparison (default 60, quick 3).
    #[arg(long, value_name = "S")]
    pub window: Option<f64>,
    /// Most realtime runs the capacity search makes (default 10, quick 5).
    #[arg(long, value_name = "K")]
    pub probes: Option<usize>,
    /// First size the capacity search tries (default 100).
    #[arg(long, value_name = "N")]
    pub capacity_start: Option<usize>,
    /// Largest size the capacity search tries (default 1000).
    #[arg(long, value_name = "N")]
    pub capacity_max: Option<usize>,
    /// Swarm size of the latency comparison, join/kill and memory (default 200).
    #[arg(long, value_name = "N")]
    pub robots: Option<usize>,
    /// The bench directory (default: runs/bench-<UTC time>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress lines on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What the bench will do, checked.
#[derive(Clone, Debug)]
pub struct Plan {
    pub config: PathBuf,
    pub quick: bool,
    pub sizes: Vec<usize>,
    pub seconds: f64,
    /// Each lockstep run's robot-ticks, at least.
    pub robot_ticks: u64,
    /// Alternating (fan-out, run) pairs per lockstep size.
    pub pairs: usize,
    pub window: f64,
    pub probes: usize,
    pub capacity_start: usize,
    pub capacity_max: usize,
    pub robots: usize,
    /// Rounds of add + kill in the join/kill scenario.
    pub rounds: usize,
    /// Wall seconds of the memory runs.
    pub memory_window: f64,
    pub quiet: bool,
}

fn positive(name: &str, v: Option<f64>, default: f64) -> Result<f64, InputError> {
    match v {
        None => Ok(default),
        Some(s) if s.is_finite() && s > 0.0 && s <= 86_400.0 => Ok(s),
        Some(s) => {
            Err(InputError::new(None, format!("--{name} takes a positive number of seconds (at most a day), got {s}")))
        }
    }
}

fn size(name: &str, v: usize) -> Result<usize, InputError> {
    if (1..=MAX_ROBOTS).contains(&v) {
        Ok(v)
    } else {
        Err(InputError::new(None, format!("--{name} takes a robot count from 1 to {MAX_ROBOTS}, got {v}")))
    }
}

impl Plan {
    /// Simulated seconds of each lockstep run of `n` robots: `--seconds`, or
    /// longer where `--robot-ticks` asks for more ticks.
    pub fn lockstep_seconds(&self, n: usize, dt: f64) -> f64 {
        let ticks = self.robot_ticks.div_ceil(n.max(1) as u64);
        self.seconds.max(ticks as f64 * dt)
    }

    pub fn new(a: &BenchArgs) -> Result<Plan, InputError> {
        let sizes = match &a.sizes {
            None => vec![10, 50, 100, 200, 400],
            Some(list) => {
                let mut out = Vec::new();
                for s in list {
                    match s.trim().parse::<usize>() {
                        Ok(n) if (1..=MAX_ROBOTS).contains(&n) => out.push(n),
                        _ => {
                            return Err(InputError::new(
                                None,
                                format!(
                                    "--sizes takes robot counts from 1 to {MAX_ROBOTS}, like --sizes 10,50,200; got {s:?}"
                                ),
                            ));
                        }
                    }
                }
                if out.is_empty() {
                    return Err(InputError::new(None, "--sizes needs at least one robot count"));
                }
                out
            }
        };
        let q = a.quick;
        let probes = a.probes.unwrap_or(if q { 5 } else { 10 });
        if probes == 0 {
            return Err(InputError::new(None, "--probes must be at least 1"));
        }
        let capacity_start = size("capacity-start", a.capacity_start.unwrap_or(100))?;
        let capacity_max = size("capacity-max", a.capacity_max.unwrap_or(1000).max(a.capacity_start.unwrap_or(0)))?;
        if let (Some(s), Some(m)) = (a.capacity_start, a.capacity_max)
            && s > m
        {
            return Err(InputError::new(
                None,
                format!("--capacity-start ({s}) is above --capacity-max ({m}): the search has no room"),
            ));
        }
        let robots = size("robots", a.robots.unwrap_or(200))?;
        if robots + CHURN > MAX_ROBOTS {
            return Err(InputError::new(
                None,
                format!("--robots is at most {}: the join/kill run adds {CHURN} more", MAX_ROBOTS - CHURN),
            ));
        }
        let window = positive("window", a.window, if q { 3.0 } else { 60.0 })?;
        let pairs = a.pairs.unwrap_or(if q { 1 } else { 5 });
        if !(1..=MAX_PAIRS).contains(&pairs) {
            return Err(InputError::new(None, format!("--pairs takes 1 to {MAX_PAIRS}; got {pairs}")));
        }
        let robot_ticks = a.robot_ticks.unwrap_or(if q { 0 } else { 100_000 });
        if robot_ticks > MAX_ROBOT_TICKS {
            return Err(InputError::new(
                None,
                format!(
                    "--robot-ticks is at most {MAX_ROBOT_TICKS} (a lockstep run per size and pair); got {robot_ticks}"
                ),
            ));
        }
        Ok(Plan {
            config: find_config(a.config.as_deref())?,
            quick: q,
            sizes,
            seconds: positive("seconds", a.seconds, if q { 1.0 } else { 5.0 })?,
            robot_ticks,
            pairs,
            window,
            probes,
            capacity_start,
            capacity_max,
            robots,
            rounds: if q { 1 } else { 5 },
            memory_window: window.min(if q { 3.0 } else { 10.0 }),
            quiet: a.quiet,
        })
    }
}

/// The config given, or the default one found from the current folder, the
/// binary's folder and its parents, or the source tree it was built from.
fn find_config(given: Option<&Path>) -> Result<PathBuf, InputError> {
    if let Some(p) = given {
        return Ok(p.to_path_buf());
    }
    let mut tried = vec![PathBuf::from(DEFAULT_CONFIG)];
    if let Ok(exe) = std::env::current_exe() {
        tried.extend(exe.ancestors().skip(1).map(|d| d.join(DEFAULT_CONFIG)));
    }
    tried.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(DEFAULT_CONFIG));
    tried.into_iter().find(|p| p.is_file()).ok_or_else(|| {
        InputError::new(None, format!("cannot find {DEFAULT_CONFIG} here or above the binary: pass --config FILE"))
    })
}

/// `swarm-fanout`, next to the running `swarm`.
fn fanout_binary() -> Result<PathBuf, InputError> {
    crate::supervise::sibling_binary("swarm-fanout", "the raw fan-out baseline")
}

// ---------------------------------------------------------------------------
// Running things

/// A measured subprocess: killed if the bench lets go of it early.
struct Running {
    child: Child,
    out: Option<std::thread::JoinHandle<String>>,
    err: Option<std::thread::JoinHandle<String>>,
}

struct Finished {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl Running {
    fn spawn(cmd: &mut Command) -> Result<Running, String> {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start {:?}: {e}", cmd.get_program()))?;
        let drain = |mut r: Box<dyn Read + Send>| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = r.read_to_string(&mut s);
                s
            })
        };
        let out = child.stdout.take().map(|o| drain(Box::new(o)));
        let err = child.stderr.take().map(|e| drain(Box::new(e)));
        Ok(Running { child, out, err })
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn exited(&mut self) -> bool {
        !matches!(self.child.try_wait(), Ok(None))
    }

    fn finish(mut self) -> Result<Finished, String> {
        let status = self.child.wait().map_err(|e| e.to_string())?;
        let text = |h: Option<std::thread::JoinHandle<String>>| h.and_then(|h| h.join().ok()).unwrap_or_default();
        Ok(Finished { status, stdout: text(self.out.take()), stderr: text(self.err.take()) })
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The last meaningful line a failed process wrote.
fn last_words(f: &Finished) -> String {
    let line = f.stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim();
    let line = line.strip_prefix("error: ").unwrap_or(line);
    match f.status.code() {
        Some(c) => format!("exit {c}: {line}"),
        None => format!("{}: {line}", f.status),
    }
}

fn parse_json<T: serde::de::DeserializeOwned>(f: &Finished) -> Result<T, String> {
    if !f.status.success() {
        return Err(last_words(f));
    }
    serde_json::from_str(f.stdout.trim()).map_err(|e| format!("unreadable report ({e}): {}", last_words(f)))
}

/// Processes whose parent is `parent` and whose name (`comm`) is `name`.
fn children_named(parent: u32, name: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return out };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid …; comm may hold spaces and parentheses
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let comm = &stat[open + 1..close];
        let mut rest = stat[close + 1..].split_whitespace();
        let state = rest.next().unwrap_or("");
        if comm == name && state != "Z" && rest.next().and_then(|p| p.parse::<u32>().ok()) == Some(parent) {
            out.push(pid);
        }
    }
    out
}

/// (Rss, Pss) of a process, KiB, from /proc/PID/smaps_rollup.
fn rss_pss(pid: u32) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some((field("Rss:")?, field("Pss:")?))
}

fn run_to_end(cmd: &mut Command) -> Result<Finished, String> {
    Running::spawn(cmd)?.finish()
}

/// (Rss, Pss) in KiB of the processes sampled in the middle of a run.
struct Sampled {
    procs: Vec<(u64, u64)>,
    physics: Option<(u64, u64)>,
    /// Seconds from the first such process to the sample.
    at_s: f64,
}

/// Runs `cmd` to its end; once `count` of its children named `comm` exist
/// and `after` has passed since the first appeared, reads their memory (and
/// that of a physics child) once.
fn run_sampled(
    cmd: &mut Command,
    comm: &str,
    count: usize,
    after: Duration,
) -> Result<(Finished, Option<Sampled>), String> {
    let mut child = Running::spawn(cmd)?;
    let mut got = None;
    let mut first: Option<Instant> = None;
    while !child.exited() {
        std::thread::sleep(Duration::from_millis(10));
        let kids = children_named(child.pid(), comm);
        if first.is_none() && !kids.is_empty() {
            first = Some(Instant::now());
        }
        if let Some(f) = first
            && kids.len() >= count
            && f.elapsed() >= after
        {
            let at_s = f.elapsed().as_secs_f64();
            let procs = kids.iter().filter_map(|&p| rss_pss(p)).collect();
            let physics = children_named(child.pid(), "swarm-physics").into_iter().next().and_then(rss_pss);
            got = Some(Sampled { procs, physics, at_s });
            break;
        }
    }
    Ok((child.finish()?, got))
}

/// Drops a run directory's recording (the bench keeps the summary, metrics
/// and latency histograms; recordings of long realtime probes are large).
fn trim(dir: &Path) {
    let _ = std::fs::remove_file(dir.join("recording.bin"));
}

struct Bench<'a> {
    plan: &'a Plan,
    dir: PathBuf,
    exe: PathBuf,
    fanout: PathBuf,
    dt: f64,
    /// Start-up of the lockstep runs by size, for timing the memory sample.
    startups: Vec<(usize, f64, f64)>,
    /// Fan-out runs so far (each gets its own iceoryx2 prefix).
    fanouts: std::cell::Cell<usize>,
    /// The fan-out leader's `--leader-sched` when paced (realtime) and not.
    leader_sched: LeaderSched,
}

impl Bench<'_> {
    fn say(&self, line: impl AsRef<str>) {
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

    fn run(&self, n: usize, seconds: f64, mode: &str, sub: &str) -> Result<RunFigures, String> {
        let f = run_to_end(&mut self.swarm_run(n, seconds, mode, sub))?;
        trim(&self.dir.join(sub));
        Ok(RunFigures::of(&parse_json(&f)?))
    }

    /// The raw fan-out: lockstep, or paced every `dt` when `paced`.
    fn fanout(&self, n: usize, ticks: usize, paced: bool) -> Command {
        let mut c = Command::new(&self.fanout);
        c.args(["bench", "--n", &n.to_string(), "--ticks", &ticks.to_string(), "--variant", "per", "--json"])
            // the runtime's roots live on tmpfs too
            .args(["--root-base", "/dev/shm", "--prefix", &fanout_prefix(std::process::id(), self.fanouts.get())])
            .args(["--leader-sched", if paced { self.leader_sched.paced } else { self.leader_sched.lockstep }]);
        self.fanouts.set(self.fanouts.get() + 1);
        if paced {
            c.args(["--pace-ms", &format!("{}", self.dt * 1000.0)]);
        }
        c
    }

    fn raw(&self, n: usize, ticks: usize, paced: bool, name: &str) -> Result<RawFigures, String> {
        let f = run_to_end(&mut self.fanout(n, ticks, paced))?;
        let _ = std::fs::write(self.dir.join(name), &f.stdout);
        RawFigures::of(&parse_json::<Value>(&f)?, ticks)
    }

    fn ticks(&self, seconds: f64) -> usize {
        ((seconds / self.dt).round() as usize).max(1)
    }

    fn scaling(&mut self, exp_of: &dyn Fn(usize, f64) -> Result<Experiment, InputError>) -> Vec<Scaling> {
        let mut rows = Vec::new();
        for &n in &self.plan.sizes {
            let seconds = self.plan.seconds;
            let exp = exp_of(n, seconds).and_then(|e| {
                let longer = self.plan.lockstep_seconds(n, e.dt);
                if longer > seconds { exp_of(n, longer) } else { Ok(e) }
            });
            let exp = match exp {
                Ok(e) => e,
                Err(e) => {
                    let why = e.to_string();
                    rows.push(Scaling::failed(n, why));
                    continue;
                }
            };
            let ticks = exp.ticks();
            let (sim_tps, checksum) = sim_ticks_per_s(&exp);
            let (mut runs, mut raws) = (Vec::new(), Vec::new());
            for k in 0..self.plan.pairs {
                let tag = if k == 0 { String::new() } else { format!("-{}", k + 1) };
                let raw = || self.raw(n, ticks as usize, false, &format!("raw-lockstep-{n}{tag}.json"));
                let run = || self.run(n, exp.duration, "lockstep", &format!("lockstep-{n}{tag}"));
                // Which goes first alternates: a drift of the machine's speed
                // during the pairs then favours neither.
                let (run, raw) = if k % 2 == 0 {
                    let b = raw();
                    (run(), b)
                } else {
                    let a = run();
                    (a, raw())
                };
                self.say(format!(
                    "lockstep N={n} pair {}/{}: run {} ticks/s, raw {}",
                    k + 1,
                    self.plan.pairs,
                    run.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
                    raw.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
                ));
                runs.push(run);
                raws.push(raw);
            }
            let s = Scaling::of(n, ticks, (sim_tps, checksum), runs, raws);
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
    fn capacity(&self, what: &str, probe_at: &dyn Fn(usize) -> Result<Realtime, String>) -> Vec<Probe> {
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

    fn latency(&self) -> Latency {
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

    fn membership(&self, exp: &Experiment) -> Membership {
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

    fn membership_figures(&self, exp: &Experiment, n: usize) -> Result<(Pcts, Pcts), String> {
        let rounds = self.plan.rounds;
        let config = self.dir.join("membership-config.toml");
        let scenario = self.dir.join("membership-scenario.toml");
        std::fs::write(&config, derived_config(exp, n + CHURN * rounds)?)
            .map_err(|e| format!("{}: {e}", config.display()))?;
        std::fs::write(&scenario, churn_scenario(rounds)).map_err(|e| format!("{}: {e}", scenario.display()))?;
        let seconds = 2.0 * rounds as f64 + 2.0;
        // Check what we wrote before spending a run on it.
        let over = Overrides {
            robots: Some(n as u64),
            duration: Some(seconds),
            scenario: Some(scenario.clone()),
            ..Default::default()
        };
        config::load(&config, &over).map_err(|e| format!("the generated scenario does not load: {e}"))?;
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

    fn memory(&self) -> MemoryPart {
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
            Ok((f, _)) => (Err(format!("the run ended before it could be sampled ({})", last_words(&f))), None, 0.0),
            Err(e) => (Err(e), None, 0.0),
        };
        let mut raw_cmd = self.fanout(n, self.ticks(w), true);
        let raw = match run_sampled(&mut raw_cmd, "swarm-fanout", n, half + Duration::from_secs_f64(raw_up)) {
            Ok((_, Some(s))) if !s.procs.is_empty() => Ok(Memory::of(&s.procs).expect("not empty")),
            Ok((f, _)) => Err(format!("the fan-out ended before it could be sampled ({})", last_words(&f))),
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
        let out = simulate(e, |_| {});
        (out.summary, t.elapsed().as_secs_f64())
    };
    let one = Experiment { duration: exp.dt, ..exp.clone() };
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
fn derived_config(exp: &Experiment, max_robots: usize) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = exp.source.parse().map_err(|e| format!("config: {e}"))?;
    let base = exp.config_path.parent().unwrap_or(Path::new("."));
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
    let rt = doc["runtime"].as_table_like_mut().ok_or("config: `runtime` is not a table")?;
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
fn churn_scenario(rounds: usize) -> String {
    let mut s = String::from("# Written by `swarm bench` (join and kill).\n");
    for (action, at, how) in [("add", 2.0, "place = \"edge\""), ("kill", 3.0, "select = \"random\"")] {
        let _ = write!(s, "\n[[event]]\nat = {at:.1}\naction = \"{action}\"\ncount = {CHURN}\n{how}\n");
        if rounds > 1 {
            let _ = writeln!(s, "every = 2.0\ntimes = {rounds}");
        }
    }
    s
}

// ---------------------------------------------------------------------------

/// Runs the whole suite.
pub fn bench(plan: &Plan, out: Option<&Path>) -> Result<Report, InputError> {
    let started = Instant::now();
    let load_start = load_average();
    let over = |n: usize, seconds: f64, mode: Mode| Overrides {
        robots: Some(n as u64),
        duration: Some(seconds),
        mode: Some(mode),
        ..Default::default()
    };
    // Check everything a user gave before measuring anything.
    let exp = config::load(&plan.config, &over(plan.robots, plan.window, Mode::Realtime))?;
    if let Some(p) = &exp.scenario_path {
        return Err(InputError::new(
            Some(&plan.config),
            format!("the bench scales a plain experiment; this config plays a scenario ({})", p.display()),
        ));
    }
    for w in &exp.warnings {
        eprintln!("{w}");
    }
    crate::supervise::agent_binary()?;
    let fanout = fanout_binary()?;
    let exe = std::env::current_exe().map_err(|e| InputError::new(None, format!("cannot locate swarm itself: {e}")))?;
    let dir = rundir::claim(out, "bench")?;
    let leader_sched = leader_sched(exp.runtime.physics_priority);
    let mut b = Bench {
        plan,
        dir: dir.clone(),
        exe,
        fanout,
        dt: exp.dt,
        startups: Vec::new(),
        fanouts: Default::default(),
        leader_sched,
    };
    b.say(format!("writing to {}", dir.display()));

    let exp_of = |n: usize, seconds: f64| config::load(&plan.config, &over(n, seconds, Mode::Lockstep));
    let scaling = b.scaling(&exp_of);
    let window = plan.window;
    let probes = b
        .capacity("swarm run", &|n| b.run(n, window, "realtime", &format!("capacity-{n}")).map(|r| Realtime::from(&r)));
    let raw_probes = b.capacity("the raw fan-out", &|n| {
        b.raw(n, b.ticks(window), true, &format!("raw-capacity-{n}.json")).map(|r| r.realtime(n))
    });
    let latency = b.latency();
    let membership = b.membership(&exp);
    let memory = b.memory();
    Ok(Report {
        plan: plan.clone(),
        dir,
        dt: exp.dt,
        scaling,
        probes,
        raw_probes,
        latency,
        membership,
        memory,
        wall_s: started.elapsed().as_secs_f64(),
        load: (load_start, load_average()),
        leader_sched,
    })
}

/// The fan-out leader's scheduling, lockstep and paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LeaderSched {
    pub lockstep: &'static str,
    pub paced: &'static str,
}

/// The fan-out leader gets the scheduling `swarm run`'s physics gets in the
/// same mode: SCHED_FIFO where physics asks for it and this user may have
/// it (tried on a thread of its own, which then ends), else the default.
/// (Physics' nice fallback has no fan-out counterpart; where only nice is
/// permitted the leader runs at the default.)
fn leader_sched(physics: Priority) -> LeaderSched {
    let permitted = std::thread::spawn(|| swarm_transport::sys::set_fifo(10).is_ok()).join().unwrap_or(false);
    let fifo = |wanted: bool| if wanted && permitted { "fifo" } else { "other" };
    LeaderSched {
        lockstep: fifo(physics == Priority::Fifo),
        paced: fifo(matches!(physics, Priority::Auto | Priority::Fifo)),
    }
}

/// `swarm bench`: 0 when the suite ran (whatever it measured), 1 when its
/// results could not be written, 2 on bad input.
pub fn main(args: &BenchArgs) -> Result<ExitCode, InputError> {
    let plan = Plan::new(args)?;
    let report = bench(&plan, args.out.as_deref())?;
    let text = table(&report);
    let written = write_csv(&report.dir.join("bench.csv"), &rows(&report))
        .and_then(|()| std::fs::write(report.dir.join("bench.txt"), &text).map_err(|e| e.to_string()));
    out_raw!("{text}");
    match written {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: writing the results: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::table::csv_field;
    use super::*;

    #[test]
    fn bad_sizes_and_seconds_are_input_errors() {
        let base = BenchArgs { config: Some("x.toml".into()), ..Default::default() };
        for (args, says) in [
            (BenchArgs { sizes: Some(vec!["10".into(), "ten".into()]), ..base.clone() }, "--sizes"),
            (BenchArgs { sizes: Some(vec!["0".into()]), ..base.clone() }, "--sizes"),
            (BenchArgs { seconds: Some(0.0), ..base.clone() }, "--seconds"),
            (BenchArgs { window: Some(f64::NAN), ..base.clone() }, "--window"),
            (BenchArgs { probes: Some(0), ..base.clone() }, "--probes"),
            (BenchArgs { pairs: Some(0), ..base.clone() }, "--pairs"),
            (BenchArgs { pairs: Some(MAX_PAIRS + 1), ..base.clone() }, "--pairs"),
            (BenchArgs { robot_ticks: Some(MAX_ROBOT_TICKS + 1), ..base.clone() }, "--robot-ticks"),
            (BenchArgs { robots: Some(0), ..base.clone() }, "--robots"),
            (BenchArgs { capacity_start: Some(50), capacity_max: Some(10), ..base.clone() }, "--capacity-start"),
        ] {
            let e = Plan::new(&args).unwrap_err();
            assert!(e.message.contains(says), "{says}: {e}");
        }
        let p = Plan::new(&BenchArgs { quick: true, ..base.clone() }).unwrap();
        assert_eq!((p.sizes.len(), p.window, p.probes, p.robots, p.pairs), (5, 3.0, 5, 200, 1));
        assert_eq!(p.lockstep_seconds(10, 0.01), 1.0);
        // The full suite: small swarms run longer, to 100000 robot-ticks.
        let p = Plan::new(&base).unwrap();
        assert_eq!((p.pairs, p.robot_ticks), (5, 100_000));
        for (n, seconds) in [(10, 100.0), (50, 20.0), (200, 5.0), (400, 5.0), (300, 5.0)] {
            assert!((p.lockstep_seconds(n, 0.01) - seconds).abs() < 1e-9, "{n}: {}", p.lockstep_seconds(n, 0.01));
        }
    }

    #[test]
    fn the_churn_scenario_repeats_only_when_asked() {
        let one = churn_scenario(1);
        assert_eq!(one.matches("[[event]]").count(), 2);
        assert!(!one.contains("every"));
        assert!(churn_scenario(3).contains("times = 3"));
    }

    #[test]
    fn capacity_is_the_largest_pass_below_the_first_failure() {
        let fig = |missed: f64| Realtime { robot_ticks: 1000.0, misses: missed, ..Default::default() };
        let probe = |n, missed| Probe { n, run: Ok(fig(missed)) };
        assert!(probe(10, 1.0).passed() && !probe(10, 2.0).passed());
        let failed = Probe { n: 5, run: Err("no".into()) };
        assert!(!failed.passed());

        let probes = vec![probe(100, 0.0), probe(200, 50.0), probe(150, 0.0), probe(175, 9.0), failed];
        assert_eq!(capacity_of(&probes), (150, Some(175)));
        assert_eq!(capacity_of(&probes[4..]), (0, Some(5)));
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("a, \"b\""), "\"a, \"\"b\"\"\"");
        assert_eq!(csv_field("plain"), "plain");
    }
}
