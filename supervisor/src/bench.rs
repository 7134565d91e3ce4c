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

use serde_json::Value;
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use swarm_experiment::config::{self, Experiment, MAX_ROBOTS, Mode, Overrides};
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate;
use swarm_output::rundir;

/// Share of robot-ticks that must meet the deadline for a size to count as
/// realtime-capable.
pub const ON_TIME: f64 = 0.999;
/// The targets, printed next to the figures.
pub const TARGET_CAPACITY: usize = 500;
pub const TARGET_P99_RATIO: f64 = 2.0;
pub const TARGET_PSS_MIB: f64 = 4.0;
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
    /// Simulated seconds of each lockstep run (default 5, quick 1).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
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
        Ok(Plan {
            config: find_config(a.config.as_deref())?,
            quick: q,
            sizes,
            seconds: positive("seconds", a.seconds, if q { 1.0 } else { 5.0 })?,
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
// What was measured

/// Percentiles of one latency, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pcts {
    pub count: f64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Pcts {
    fn of(v: &Value) -> Option<Pcts> {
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
}

impl RunFigures {
    fn of(v: &Value) -> Result<RunFigures, String> {
        let num = |k: &str| v.get(k).and_then(Value::as_f64).ok_or_else(|| format!("its summary has no `{k}`"));
        let hop = |h: &str| v.get("latency_us").and_then(|l| l.get(h)).and_then(Pcts::of);
        Ok(RunFigures {
            ticks: num("ticks")?,
            robots: num("robots")?,
            ticks_per_s: num("ticks_per_s")?,
            deadline_misses: num("deadline_misses")?,
            startup_s: num("startup_s")?,
            checksum: v.get("checksum").and_then(Value::as_str).unwrap_or_default().to_string(),
            tick: hop("tick"),
            loop_: hop("loop"),
            jitter: hop("jitter"),
        })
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
    fn of(v: &Value, ticks: usize) -> Result<RawFigures, String> {
        let r = v.get("runs").and_then(|r| r.get(0)).ok_or("its report has no run")?;
        let num = |k: &str| r.get(k).and_then(Value::as_f64).ok_or_else(|| format!("its report has no `{k}`"));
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
    fn of(samples: &[(u64, u64)]) -> Option<Memory> {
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

/// One size of the lockstep scaling.
#[derive(Clone, Debug)]
pub struct Scaling {
    pub n: usize,
    pub ticks: u64,
    pub run: Result<RunFigures, String>,
    /// In-process executor: ticks/s and its checksum.
    pub sim: (f64, String),
    pub raw: Result<RawFigures, String>,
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
    fn realtime(&self, n: usize) -> Realtime {
        Realtime { robot_ticks: self.ticks * n as f64, misses: self.missed, loop_: self.rt, jitter: self.jitter }
    }
}

/// One realtime run of the capacity search.
#[derive(Clone, Debug)]
pub struct Probe {
    pub n: usize,
    pub run: Result<Realtime, String>,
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
    pub run: Result<RunFigures, String>,
    pub raw: Result<RawFigures, String>,
}

#[derive(Clone, Debug)]
pub struct Membership {
    pub n: usize,
    /// (join, kill → cleanup), or why not.
    pub figures: Result<(Pcts, Pcts), String>,
}

#[derive(Clone, Debug)]
pub struct MemoryPart {
    pub n: usize,
    pub agents: Result<Memory, String>,
    pub physics: Option<Memory>,
    pub raw: Result<Memory, String>,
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
}

/// The largest size that passed (0 if none), and the smallest above it that
/// failed.
pub fn capacity_of(probes: &[Probe]) -> (usize, Option<usize>) {
    let lo = probes.iter().filter(|p| p.passed()).map(|p| p.n).max().unwrap_or(0);
    let hi = probes.iter().filter(|p| !p.passed() && p.n > lo).map(|p| p.n).min();
    (lo, hi)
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

fn parse_json(f: &Finished) -> Result<Value, String> {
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
        RunFigures::of(&parse_json(&f)?)
    }

    /// The raw fan-out: lockstep, or paced every `dt` when `paced`.
    fn fanout(&self, n: usize, ticks: usize, paced: bool) -> Command {
        let mut c = Command::new(&self.fanout);
        c.args(["bench", "--n", &n.to_string(), "--ticks", &ticks.to_string(), "--variant", "per", "--json"])
            // the runtime's roots live on tmpfs too
            .args(["--root-base", "/dev/shm", "--prefix", &fanout_prefix(std::process::id(), self.fanouts.get())]);
        self.fanouts.set(self.fanouts.get() + 1);
        if paced {
            c.args(["--pace-ms", &format!("{}", self.dt * 1000.0)]);
        }
        c
    }

    fn raw(&self, n: usize, ticks: usize, paced: bool, name: &str) -> Result<RawFigures, String> {
        let f = run_to_end(&mut self.fanout(n, ticks, paced))?;
        let _ = std::fs::write(self.dir.join(name), &f.stdout);
        RawFigures::of(&parse_json(&f)?, ticks)
    }

    fn ticks(&self, seconds: f64) -> usize {
        ((seconds / self.dt).round() as usize).max(1)
    }

    fn scaling(&mut self, exp_of: &dyn Fn(usize) -> Result<Experiment, InputError>) -> Vec<Scaling> {
        let mut rows = Vec::new();
        for &n in &self.plan.sizes {
            let exp = match exp_of(n) {
                Ok(e) => e,
                Err(e) => {
                    let why = e.to_string();
                    rows.push(Scaling {
                        n,
                        ticks: 0,
                        run: Err(why.clone()),
                        sim: (f64::NAN, String::new()),
                        raw: Err(why),
                    });
                    continue;
                }
            };
            let ticks = exp.ticks();
            let (sim_tps, checksum) = sim_ticks_per_s(&exp);
            let raw = self.raw(n, ticks as usize, false, &format!("raw-lockstep-{n}.json"));
            let run = self.run(n, self.plan.seconds, "lockstep", &format!("lockstep-{n}"));
            if let (Ok(r), Ok(b)) = (&run, &raw) {
                self.startups.push((n, r.startup_s, b.startup_s));
            }
            self.say(format!(
                "lockstep N={n}: run {} ticks/s, in-process {sim_tps:.0}, raw {}",
                run.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
                raw.as_ref().map_or("n/a".into(), |r| format!("{:.0}", r.ticks_per_s)),
            ));
            rows.push(Scaling { n, ticks, run, sim: (sim_tps, checksum), raw });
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
        let v = parse_json(&f)?;
        let m = v.get("membership").ok_or("`swarm run` reported no `membership` figures")?;
        let hop = |k: &str| m.get(k).and_then(Pcts::of).ok_or_else(|| format!("`membership.{k}` is missing"));
        Ok((hop("join_us")?, hop("kill_cleanup_us")?))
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
// Output

/// One figure of `bench.csv`.
struct Row {
    section: &'static str,
    n: Option<usize>,
    metric: &'static str,
    value: Option<f64>,
    note: String,
}

/// A CSV field: one line, quoted if it holds a comma or a quote.
fn csv_field(s: &str) -> String {
    let s = s.replace(['\n', '\r'], " ");
    if s.contains([',', '"']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s }
}

/// Every figure of the report as rows; a figure that could not be measured
/// has no value and says why in `note`.
fn why<T>(e: &Result<T, String>) -> String {
    e.as_ref().err().cloned().unwrap_or_default()
}

fn rows(r: &Report) -> Vec<Row> {
    let mut out = Vec::new();
    let mut put = |section: &'static str, n: Option<usize>, metric: &'static str, value: Option<f64>, note: &str| {
        out.push(Row { section, n, metric, value: value.filter(|v| v.is_finite()), note: note.to_string() })
    };
    for s in &r.scaling {
        let n = Some(s.n);
        let (run, raw) = (s.run.as_ref().ok(), s.raw.as_ref().ok());
        let (rn, bn) = (why(&s.run), why(&s.raw));
        let nf = s.n as f64;
        put("lockstep", n, "ticks", Some(s.ticks as f64), "");
        put("lockstep", n, "run_ticks_per_s", run.map(|r| r.ticks_per_s), &rn);
        put("lockstep", n, "run_robot_ticks_per_s", run.map(|r| r.ticks_per_s * nf), &rn);
        put("lockstep", n, "sim_ticks_per_s", Some(s.sim.0), "");
        put("lockstep", n, "sim_robot_ticks_per_s", Some(s.sim.0 * nf), "");
        put("lockstep", n, "raw_ticks_per_s", raw.map(|r| r.ticks_per_s), &bn);
        put("lockstep", n, "raw_robot_ticks_per_s", raw.map(|r| r.ticks_per_s * nf), &bn);
        put("lockstep", n, "run_vs_raw", run.zip(raw).map(|(a, b)| a.ticks_per_s / b.ticks_per_s), "");
        put("lockstep", n, "run_vs_sim", run.map(|a| a.ticks_per_s / s.sim.0), "");
        put("lockstep", n, "run_tick_p50_us", run.and_then(|r| r.tick).map(|t| t.p50), &rn);
        put("lockstep", n, "run_tick_p99_us", run.and_then(|r| r.tick).map(|t| t.p99), &rn);
        put("lockstep", n, "raw_tick_p50_us", raw.map(|r| r.tick.p50), &bn);
        put("lockstep", n, "raw_tick_p99_us", raw.map(|r| r.tick.p99), &bn);
        put("lockstep", n, "run_deadline_misses", run.map(|r| r.deadline_misses), &rn);
        put("lockstep", n, "run_startup_s", run.map(|r| r.startup_s), &rn);
        put("lockstep", n, "raw_startup_s", raw.map(|r| r.startup_s), &bn);
        let same = run.filter(|r| r.deadline_misses == 0.0).map(|r| (r.checksum == s.sim.1) as u8 as f64);
        put("lockstep", n, "same_bits", same, if same.is_none() { "only without deadline misses" } else { "" });
    }
    for (section, probes) in [("capacity_probe", &r.probes), ("raw_capacity_probe", &r.raw_probes)] {
        for p in probes {
            let n = Some(p.n);
            let run = p.run.as_ref().ok();
            let e = why(&p.run);
            put(section, n, "window_s", Some(r.plan.window), "");
            put(section, n, "robot_ticks", run.map(|r| r.robot_ticks), &e);
            put(section, n, "deadline_misses", run.map(|r| r.misses), &e);
            put(section, n, "miss_rate", run.map(|r| r.miss_rate()), &e);
            put(section, n, "loop_p50_us", run.and_then(|r| r.loop_).map(|l| l.p50), &e);
            put(section, n, "loop_p99_us", run.and_then(|r| r.loop_).map(|l| l.p99), &e);
            put(section, n, "jitter_p99_us", run.and_then(|r| r.jitter).map(|l| l.p99), &e);
            put(section, n, "passed", Some(p.passed() as u8 as f64), "");
        }
    }
    for (section, probes) in [("capacity", &r.probes), ("raw_capacity", &r.raw_probes)] {
        let (lo, hi) = capacity_of(probes);
        let at = probes.iter().find(|p| p.n == lo && lo > 0).and_then(|p| p.run.as_ref().ok());
        let none = if lo == 0 { "no size passed" } else { "" };
        put(section, Some(lo), "capacity", Some(lo as f64), none);
        put(section, Some(lo), "first_failed", hi.map(|h| h as f64), if hi.is_none() { "none failed" } else { "" });
        put(section, Some(lo), "loop_p99_us", at.and_then(|r| r.loop_).map(|l| l.p99), none);
        put(section, Some(lo), "miss_rate", at.map(|r| r.miss_rate()), none);
    }
    let (lo, _) = capacity_of(&r.probes);
    put("capacity", Some(lo), "target", Some(TARGET_CAPACITY as f64), "");
    put("capacity", Some(lo), "met", Some((lo >= TARGET_CAPACITY) as u8 as f64), "");

    let l = &r.latency;
    let n = Some(l.n);
    let (run, raw) = (l.run.as_ref().ok(), l.raw.as_ref().ok());
    let (rn, bn) = (why(&l.run), why(&l.raw));
    let rl = run.and_then(|r| r.loop_);
    let bl = raw.and_then(|r| r.rt);
    put("latency", n, "run_loop_p50_us", rl.map(|x| x.p50), &rn);
    put("latency", n, "run_loop_p99_us", rl.map(|x| x.p99), &rn);
    put("latency", n, "run_loop_max_us", rl.map(|x| x.max), &rn);
    put("latency", n, "raw_loop_p50_us", bl.map(|x| x.p50), &bn);
    put("latency", n, "raw_loop_p99_us", bl.map(|x| x.p99), &bn);
    put("latency", n, "raw_loop_max_us", bl.map(|x| x.max), &bn);
    let ratio = rl.zip(bl).map(|(a, b)| a.p99 / b.p99);
    put("latency", n, "p99_ratio", ratio, "");
    put("latency", n, "target", Some(TARGET_P99_RATIO), "");
    put("latency", n, "met", ratio.map(|x| (x <= TARGET_P99_RATIO) as u8 as f64), "");
    put("latency", n, "run_miss_rate", run.map(|r| r.miss_rate()), &rn);
    put("latency", n, "raw_miss_rate", raw.map(|r| r.miss_rate(l.n)), &bn);
    put("latency", n, "run_jitter_p99_us", run.and_then(|r| r.jitter).map(|j| j.p99), &rn);
    put("latency", n, "raw_jitter_p99_us", raw.and_then(|r| r.jitter).map(|j| j.p99), &bn);

    let m = &r.membership;
    let n = Some(m.n);
    let (f, e) = (m.figures.as_ref().ok(), why(&m.figures));
    put("membership", n, "join_count", f.map(|x| x.0.count), &e);
    put("membership", n, "join_p50_us", f.map(|x| x.0.p50), &e);
    put("membership", n, "join_max_us", f.map(|x| x.0.max), &e);
    put("membership", n, "kill_count", f.map(|x| x.1.count), &e);
    put("membership", n, "kill_cleanup_p50_us", f.map(|x| x.1.p50), &e);
    put("membership", n, "kill_cleanup_max_us", f.map(|x| x.1.max), &e);

    let m = &r.memory;
    let n = Some(m.n);
    let (a, b) = (m.agents.as_ref().ok(), m.raw.as_ref().ok());
    let (ae, be) = (why(&m.agents), why(&m.raw));
    put("memory", n, "agents_sampled", a.map(|x| x.processes as f64), &ae);
    put("memory", n, "sampled_at_s", a.map(|_| m.sampled_at_s), &ae);
    put("memory", n, "agent_rss_mean_kib", a.map(|x| x.rss_mean), &ae);
    put("memory", n, "agent_rss_max_kib", a.map(|x| x.rss_max), &ae);
    put("memory", n, "agent_pss_mean_kib", a.map(|x| x.pss_mean), &ae);
    put("memory", n, "agent_pss_max_kib", a.map(|x| x.pss_max), &ae);
    put("memory", n, "physics_rss_kib", m.physics.as_ref().map(|x| x.rss_mean), "");
    put("memory", n, "physics_pss_kib", m.physics.as_ref().map(|x| x.pss_mean), "");
    put("memory", n, "raw_followers_sampled", b.map(|x| x.processes as f64), &be);
    put("memory", n, "raw_rss_mean_kib", b.map(|x| x.rss_mean), &be);
    put("memory", n, "raw_pss_mean_kib", b.map(|x| x.pss_mean), &be);
    put("memory", n, "raw_pss_max_kib", b.map(|x| x.pss_max), &be);
    put("memory", n, "target_pss_kib", Some(TARGET_PSS_MIB * 1024.0), "");
    put("memory", n, "met", a.map(|x| (x.pss_mean < TARGET_PSS_MIB * 1024.0) as u8 as f64), &ae);

    put("meta", None, "cores", Some(cores() as f64), "");
    put("meta", None, "quick", Some(r.plan.quick as u8 as f64), "");
    put("meta", None, "dt_s", Some(r.dt), "");
    put("meta", None, "wall_s", Some(r.wall_s), "");
    put("meta", None, "load_start", Some(r.load.0), "1-minute load average");
    put("meta", None, "load_end", Some(r.load.1), "1-minute load average");
    out
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<(), String> {
    let mut s = String::from("section,n,metric,value,note\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            r.section,
            r.n.map_or(String::new(), |n| n.to_string()),
            r.metric,
            r.value.map_or(String::new(), |v| format!("{v}")),
            csv_field(&r.note)
        );
    }
    std::fs::write(path, s).map_err(|e| format!("{}: {e}", path.display()))
}

fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find_map(|l| l.strip_prefix("model name").map(|v| v.trim_start_matches([' ', '\t', ':']).to_string()))
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn f0(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("n/a".into(), |v| format!("{v:.0}"))
}

fn f2(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("n/a".into(), |v| format!("{v:.2}"))
}

fn verdict(met: Option<bool>) -> &'static str {
    match met {
        Some(true) => "met",
        Some(false) => "NOT met",
        None => "n/a",
    }
}

/// The table `swarm bench` prints.
pub fn table(r: &Report) -> String {
    let p = &r.plan;
    let hz = 1.0 / r.dt;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "swarm bench{} — {}, {} cores ({}), {:.0} s wall, load average {:.1} at the start, {:.1} at the end",
        if p.quick { " --quick" } else { "" },
        p.config.display(),
        cores(),
        cpu_model(),
        r.wall_s,
        r.load.0,
        r.load.1
    );
    let _ = writeln!(t, "results: {}", r.dir.join("bench.csv").display());

    let _ = writeln!(
        t,
        "\n1. lockstep scaling ({} s simulated per size; run = swarm run, sim = in-process, raw = iceoryx2 fan-out)",
        p.seconds
    );
    let _ = writeln!(
        t,
        "{:>5} {:>10} {:>13} {:>10} {:>10} {:>8} {:>8} {:>10} {:>10} {:>7} {:>9} {:>9}",
        "N",
        "run_tick/s",
        "run_robot_t/s",
        "sim_tick/s",
        "raw_tick/s",
        "run/raw",
        "run/sim",
        "run_p99us",
        "raw_p99us",
        "misses",
        "startup_s",
        "same_bits"
    );
    for s in &r.scaling {
        let run = s.run.as_ref().ok();
        let raw = s.raw.as_ref().ok();
        let same = match run {
            Some(x) if x.deadline_misses == 0.0 => {
                if x.checksum == s.sim.1 {
                    "yes"
                } else {
                    "NO"
                }
            }
            Some(_) => "-",
            None => "n/a",
        };
        let _ = writeln!(
            t,
            "{:>5} {:>10} {:>13} {:>10} {:>10} {:>8} {:>8} {:>10} {:>10} {:>7} {:>9} {:>9}",
            s.n,
            f0(run.map(|x| x.ticks_per_s)),
            f0(run.map(|x| x.ticks_per_s * s.n as f64)),
            f0(Some(s.sim.0)),
            f0(raw.map(|x| x.ticks_per_s)),
            f2(run.zip(raw).map(|(a, b)| a.ticks_per_s / b.ticks_per_s)),
            f2(run.map(|a| a.ticks_per_s / s.sim.0)),
            f0(run.and_then(|x| x.tick).map(|x| x.p99)),
            f0(raw.map(|x| x.tick.p99)),
            f0(run.map(|x| x.deadline_misses)),
            f2(run.map(|x| x.startup_s)),
            same
        );
        for e in [s.run.as_ref().err(), s.raw.as_ref().err()].into_iter().flatten() {
            let _ = writeln!(t, "      n/a: {e}");
        }
    }

    let _ = writeln!(
        t,
        "\n2. realtime capacity at {hz:.0} Hz (≥ {:.1} % of robot-ticks within dt = {} s; {} s per probe)",
        100.0 * ON_TIME,
        r.dt,
        p.window
    );
    let _ = writeln!(
        t,
        "{:>5} {:>5} {:>10} {:>12} {:>12} {:>12} {:>7}",
        "exec", "N", "missed_%", "loop_p50us", "loop_p99us", "jitter_p99us", "passed"
    );
    for (name, probes) in [("run", &r.probes), ("raw", &r.raw_probes)] {
        for pr in probes {
            let run = pr.run.as_ref().ok();
            let _ = writeln!(
                t,
                "{:>5} {:>5} {:>10} {:>12} {:>12} {:>12} {:>7}",
                name,
                pr.n,
                run.map_or("n/a".into(), |x| format!("{:.3}", 100.0 * x.miss_rate())),
                f0(run.and_then(|x| x.loop_).map(|x| x.p50)),
                f0(run.and_then(|x| x.loop_).map(|x| x.p99)),
                f0(run.and_then(|x| x.jitter).map(|x| x.p99)),
                if pr.passed() { "yes" } else { "no" }
            );
            if let Err(e) = &pr.run {
                let _ = writeln!(t, "      n/a: {e}");
            }
        }
    }
    for (name, probes) in [("swarm run", &r.probes), ("raw fan-out", &r.raw_probes)] {
        let (lo, hi) = capacity_of(probes);
        let at = probes.iter().find(|q| q.n == lo && lo > 0).and_then(|q| q.run.as_ref().ok());
        let _ = writeln!(
            t,
            "   capacity of {name:<11} {:>5} robots (first failed: {}){}",
            lo,
            hi.map_or("none".into(), |h| h.to_string()),
            at.and_then(|x| x.loop_).map_or(String::new(), |x| format!(", loop p99 there {:.0} µs", x.p99)),
        );
    }
    let (lo, _) = capacity_of(&r.probes);
    let _ = writeln!(t, "   target ≥ {TARGET_CAPACITY}: {}", verdict(Some(lo >= TARGET_CAPACITY)));
    let l = &r.latency;
    let (run, raw) = (l.run.as_ref().ok(), l.raw.as_ref().ok());
    let (rl, bl) = (run.and_then(|x| x.loop_), raw.and_then(|x| x.rt));
    let ratio = rl.zip(bl).map(|(a, b)| a.p99 / b.p99);
    let _ = writeln!(t, "   loop latency at N = {}, {hz:.0} Hz realtime, µs (raw = fan-out paced every dt):", l.n);
    let _ = writeln!(t, "   {:>6} {:>9} {:>9} {:>9} {:>10} {:>12}", "", "p50", "p99", "max", "missed_%", "jitter_p99");
    for (name, lat, miss, jit) in [
        ("run", rl, run.map(|x| x.miss_rate()), run.and_then(|x| x.jitter)),
        ("raw", bl, raw.map(|x| x.miss_rate(l.n)), raw.and_then(|x| x.jitter)),
    ] {
        let _ = writeln!(
            t,
            "   {:>6} {:>9} {:>9} {:>9} {:>10} {:>12}",
            name,
            f0(lat.map(|x| x.p50)),
            f0(lat.map(|x| x.p99)),
            f0(lat.map(|x| x.max)),
            miss.map_or("n/a".into(), |m| format!("{:.3}", 100.0 * m)),
            f0(jit.map(|x| x.p99))
        );
    }
    for e in [l.run.as_ref().err(), l.raw.as_ref().err()].into_iter().flatten() {
        let _ = writeln!(t, "      n/a: {e}");
    }
    let _ = writeln!(
        t,
        "   p99 run/raw = {} — target ≤ {TARGET_P99_RATIO}: {}",
        f2(ratio),
        verdict(ratio.map(|x| x <= TARGET_P99_RATIO))
    );

    let m = &r.membership;
    let _ = writeln!(
        t,
        "\n3. join and kill at N = {} ({} × add {CHURN} at the edge, kill {CHURN} at random; realtime)",
        m.n, p.rounds
    );
    match &m.figures {
        Ok((j, k)) => {
            let _ = writeln!(t, "   {:>28} {:>6} {:>10} {:>10}", "", "count", "p50_us", "max_us");
            let _ = writeln!(t, "   {:>28} {:>6} {:>10.0} {:>10.0}", "add → first command", j.count, j.p50, j.max);
            let _ =
                writeln!(t, "   {:>28} {:>6} {:>10.0} {:>10.0}", "SIGKILL → resources removed", k.count, k.p50, k.max);
        }
        Err(e) => {
            let _ = writeln!(t, "   n/a: {e}");
        }
    }

    let m = &r.memory;
    let _ = writeln!(
        t,
        "\n4. memory per process at N = {} (from /proc/PID/smaps_rollup, {:.1} s after the first robot started), MiB",
        m.n, m.sampled_at_s
    );
    let _ = writeln!(
        t,
        "   {:>22} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "", "procs", "PSS mean", "PSS max", "RSS mean", "RSS max"
    );
    let mib = |v: f64| format!("{:.2}", v / 1024.0);
    for (name, mem) in [
        ("agent (swarm-agent)", m.agents.as_ref().ok()),
        ("physics", m.physics.as_ref()),
        ("raw fan-out follower", m.raw.as_ref().ok()),
    ] {
        match mem {
            Some(x) => {
                let _ = writeln!(
                    t,
                    "   {:>22} {:>6} {:>9} {:>9} {:>9} {:>9}",
                    name,
                    x.processes,
                    mib(x.pss_mean),
                    mib(x.pss_max),
                    mib(x.rss_mean),
                    mib(x.rss_max)
                );
            }
            None => {
                let _ = writeln!(t, "   {name:>22}    n/a");
            }
        }
    }
    for e in [m.agents.as_ref().err(), m.raw.as_ref().err()].into_iter().flatten() {
        let _ = writeln!(t, "      n/a: {e}");
    }
    let _ = writeln!(
        t,
        "   agent PSS mean {} MiB — target < {TARGET_PSS_MIB} MiB: {}",
        m.agents.as_ref().map_or("n/a".into(), |a| mib(a.pss_mean)),
        verdict(m.agents.as_ref().ok().map(|a| a.pss_mean < TARGET_PSS_MIB * 1024.0))
    );
    t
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
    let mut b =
        Bench { plan, dir: dir.clone(), exe, fanout, dt: exp.dt, startups: Vec::new(), fanouts: Default::default() };
    b.say(format!("writing to {}", dir.display()));

    let exp_of = |n: usize| config::load(&plan.config, &over(n, plan.seconds, Mode::Lockstep));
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
    })
}

/// `swarm bench`: 0 when the suite ran (whatever it measured), 1 when its
/// results could not be written, 2 on bad input.
pub fn main(args: &BenchArgs) -> Result<ExitCode, InputError> {
    let plan = Plan::new(args)?;
    let report = bench(&plan, args.out.as_deref())?;
    let text = table(&report);
    let written = write_csv(&report.dir.join("bench.csv"), &rows(&report))
        .and_then(|()| std::fs::write(report.dir.join("bench.txt"), &text).map_err(|e| e.to_string()));
    print!("{text}");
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
            (BenchArgs { robots: Some(0), ..base.clone() }, "--robots"),
            (BenchArgs { capacity_start: Some(50), capacity_max: Some(10), ..base.clone() }, "--capacity-start"),
        ] {
            let e = Plan::new(&args).unwrap_err();
            assert!(e.message.contains(says), "{says}: {e}");
        }
        let p = Plan::new(&BenchArgs { quick: true, ..base }).unwrap();
        assert_eq!((p.sizes.len(), p.window, p.probes, p.robots), (5, 3.0, 5, 200));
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
