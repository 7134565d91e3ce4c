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

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;
use swarm_experiment::config::{self, Mode, Overrides, Priority};
use swarm_experiment::error::InputError;
use swarm_output::rundir;

mod figures;
mod plan;
mod process;
mod suite;
mod table;

pub use figures::*;
pub use plan::{BenchArgs, Plan};
pub use suite::fanout_tag;
use suite::{Bench, fanout_binary};
pub use table::table;
use table::{load_average, rows, write_csv};

/// Share of robot-ticks that must meet the deadline for a size to count as
/// realtime-capable.
pub const ON_TIME: f64 = 0.999;
/// The targets, printed next to the figures: every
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
/// SIGKILL -> the robot's iceoryx2 resources removed, p50: within this many ticks.
pub const TARGET_KILL_CLEANUP_TICKS: f64 = 2.0;
/// Most alternating pairs per lockstep size.
const MAX_PAIRS: usize = 20;
/// Most robot-ticks `--robot-ticks` may ask of one lockstep run.
const MAX_ROBOT_TICKS: u64 = 100_000_000;
/// The config the bench scales when none is given.
pub const DEFAULT_CONFIG: &str = "configs/paper/letter-g.toml";
/// Robots added and killed in each round of the join/kill scenario.
const CHURN: usize = 5;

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
    if let Some(p) = &exp.origin.scenario_path {
        return Err(InputError::new(
            Some(&plan.config),
            format!("the bench scales a plain experiment; this config plays a scenario ({})", p.display()),
        ));
    }
    for w in &exp.origin.warnings {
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
        dt: exp.run.dt,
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
        dt: exp.run.dt,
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
        .and_then(|()| std::fs::write(report.dir.join("bench.txt"), &text).map_err(WriteResultsError::Table));
    out_raw!("{text}");
    match written {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: writing the results: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// Why the bench's results could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteResultsError {
    #[error("{}: {source}", path.display())]
    Csv { path: std::path::PathBuf, source: std::io::Error },
    #[error(transparent)]
    Table(std::io::Error),
}

#[cfg(test)]
mod tests {
    use super::suite::churn_scenario;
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
        let failed = Probe { n: 5, run: Err(Unmeasured::Failed("no".into())) };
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
