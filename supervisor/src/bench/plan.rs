//! What `swarm bench` is asked (`BenchArgs`) and what it will do, checked
//! before anything is measured (`Plan`).

use super::{CHURN, DEFAULT_CONFIG, MAX_PAIRS, MAX_ROBOT_TICKS};
use std::path::{Path, PathBuf};
use swarm_experiment::config::MAX_ROBOTS;
use swarm_experiment::error::InputError;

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
