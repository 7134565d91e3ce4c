//! The `swarm` command line. Exit codes: 0 ok, 1 the run failed, 2 bad input.
//!
//! One module per command group: `run` (`swarm run`), `sim` (`swarm sim`
//! and `swarm trials`, with the summary they print), `compare`, `report`
//! (`swarm report` and `swarm export`) and `host`.

mod compare;
mod host;
mod report;
mod run;
mod sim;

pub use compare::CompareArgs;
pub use host::HostArgs;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use swarm_experiment::config::{self, Experiment, Overrides};
use swarm_experiment::error::InputError;
use swarm_output::{progress, rundir};

/// Where every command's `--help` says the reference is.
const REFERENCE: &str = "Reference: docs/guide.md";

#[derive(Parser, Debug)]
#[command(name = "swarm", version, about = "A multi-process runtime for robot swarms")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run an experiment with every robot and the world in one process.
    #[command(after_help = REFERENCE)]
    Sim {
        #[command(flatten)]
        common: Common,
        /// Watch and steer the run in a browser: serve a page on ADDR
        /// (default 127.0.0.1:8080; port 0 picks a free one), pace the run to
        /// real time, and print the page's URL with its token.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
        serve: Option<String>,
        /// Watch the run in the Foxglove app: serve it over the Foxglove
        /// WebSocket protocol on ADDR (default 127.0.0.1:8765; port 0 picks
        /// a free one), pace it to real time, and print the ws:// URL (with
        /// its token) to open in Foxglove.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765", conflicts_with = "serve")]
        foxglove: Option<String>,
    },
    /// Run an experiment with one OS process per robot and a physics process,
    /// joined by iceoryx2 shared memory.
    #[command(after_help = REFERENCE)]
    Run {
        #[command(flatten)]
        common: Common,
        /// lockstep (physics waits for every command) or realtime (wall-clock ticks).
        #[arg(long, value_parser = ["lockstep", "realtime"])]
        mode: Option<String>,
        /// How swarm-agent robots are woken for their sense: semaphore or
        /// socket; instead of the config's `runtime.wake`.
        #[arg(long, value_parser = ["semaphore", "socket"])]
        wake: Option<String>,
        /// Every robot runs this program: its words, split as a shell would
        /// (no shell runs), like "python3 -m swarm_robot.formation";
        /// instead of the config's `runtime.agent` and `[[runtime.agents]]`.
        #[arg(long, value_name = "CMD ARGS")]
        agent: Option<String>,
        /// Test only: make one robot misbehave, SLOT:crash@TICK, SLOT:nan@TICK or SLOT:hang@TICK.
        #[arg(long, hide = true)]
        misbehave: Vec<String>,
        /// Run robots on these `swarm host` daemons too (tcp/HOST:PORT,...),
        /// instead of the config's `runtime.hosts`: slot s runs at place
        /// s mod (1 + hosts) of this machine, then the hosts in order.
        #[arg(long, value_delimiter = ',', value_name = "ENDPOINT")]
        hosts: Option<Vec<String>>,
        /// The hosts' key file (the one `swarm host --key` made), instead
        /// of the config's `runtime.host_key`.
        #[arg(long, value_name = "FILE")]
        host_key: Option<PathBuf>,
        /// Watch and steer the run in a browser: serve a page on ADDR
        /// (default 127.0.0.1:8080; port 0 picks a free one) with the loop's
        /// latency, and print the page's URL with its token. Lockstep is
        /// paced to real time while serving.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
        serve: Option<String>,
        /// Watch the run in the Foxglove app: serve it over the Foxglove
        /// WebSocket protocol on ADDR (default 127.0.0.1:8765; port 0 picks
        /// a free one), with a per-tick latency channel, and print the
        /// ws:// URL (with its token). Lockstep is paced to real time.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765", conflicts_with = "serve")]
        foxglove: Option<String>,
    },
    /// Run robots for runs started on other machines: a daemon (a Zenoh
    /// router) that takes the robots a `swarm run --hosts` offers it and
    /// runs them with its own swarm-agent.
    #[command(after_help = REFERENCE)]
    Host(HostArgs),
    /// Run seeded trials of an experiment (on every core) and report statistics.
    #[command(after_help = REFERENCE)]
    Trials {
        #[command(flatten)]
        common: Common,
        /// Number of trials; trial i uses seed + i.
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// Worker threads (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Run several configs on the same seeds and compare them: entering and
    /// coverage rate over time (mean and min–max band per config, Fig. 3(c))
    /// and the Fig. 3(b) table of each.
    #[command(after_help = REFERENCE)]
    Compare(CompareArgs),
    /// Draw a run directory's figures (PNG and SVG) and write its report.md.
    #[command(after_help = REFERENCE)]
    Report {
        /// A run directory written by `swarm sim` or `swarm run`.
        run_dir: PathBuf,
        /// Snapshot times, seconds (default: start, middle, end, and before each shape switch).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        at: Option<Vec<String>>,
    },
    /// Run the measurement suite (lockstep scaling, realtime capacity and
    /// latency, join and kill, memory) against baselines measured in the same
    /// run; writes bench.csv and prints a table.
    #[command(after_help = REFERENCE)]
    Bench(crate::bench::BenchArgs),
    /// Export a run directory's recording for other tools.
    #[command(after_help = REFERENCE)]
    Export {
        /// A run directory written by `swarm sim` or `swarm run`.
        run_dir: PathBuf,
        /// Per-robot trajectories as CSV, one row per robot per frame.
        #[arg(long)]
        csv: bool,
        /// The run as MCAP for Foxglove: robots and the placed shape (3D),
        /// metrics (Plot) and scenario events (Log).
        #[arg(long)]
        mcap: bool,
        /// Where to write (default: RUN_DIR/trajectories.csv or RUN_DIR/run.mcap).
        #[arg(long)]
        to: Option<PathBuf>,
    },
}

#[derive(Args, Debug)]
pub struct Common {
    /// Experiment config (TOML).
    pub config: PathBuf,
    /// Seed of the initial layout and random choices.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of robots, instead of the config's.
    #[arg(long)]
    pub robots: Option<u64>,
    /// Shape file (ASCII grid or PNG), instead of the config's first shape.
    #[arg(long)]
    pub shape: Option<PathBuf>,
    /// Simulated seconds, instead of the config's.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
    /// The output directory (default: runs/<config>-<UTC time>, or
    /// runs/<config>-trials-<UTC time> for trials).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// A scenario (timeline of membership changes and faults), instead of
    /// the config's `run.scenario`.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Write the final positions as CSV (x, y) to this file.
    #[arg(long, hide = true)]
    pub dump_final: Option<PathBuf>,
}

/// The overrides every command shares, checked: a duration must be a
/// positive number of seconds, a swarm at least one robot.
fn checked_overrides(seed: Option<u64>, robots: Option<u64>, duration: Option<f64>) -> Result<Overrides, InputError> {
    if let Some(d) = duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(InputError::new(None, format!("--duration must be a positive number of seconds, got {d}")));
    }
    if robots == Some(0) {
        return Err(InputError::new(None, "--robots must be at least 1"));
    }
    Ok(Overrides { seed, robots, duration, ..Default::default() })
}

impl Common {
    fn overrides(&self) -> Result<Overrides, InputError> {
        Ok(Overrides {
            shape: self.shape.clone(),
            scenario: self.scenario.clone(),
            ..checked_overrides(self.seed, self.robots, self.duration)?
        })
    }

    fn load(&self) -> Result<Experiment, InputError> {
        let over = self.overrides()?;
        let exp = config::load(&self.config, &over)?;
        for w in &exp.origin.warnings {
            eprintln!("{w}");
        }
        Ok(exp)
    }

    fn progress(&self) -> bool {
        progress::wanted(self.quiet)
    }
}

/// Claims the run directory and writes what is known before the run.
fn prepare_run_dir(common: &Common, exp: &Experiment, over: &Overrides, executor: &str) -> Result<PathBuf, InputError> {
    let dir = rundir::claim(common.out.as_deref(), &exp.run.name)?;
    rundir::prepare(&dir, exp, over, executor)?;
    Ok(dir)
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode, InputError> {
    match cli.command {
        Command::Run { common, mode, wake, agent, misbehave, hosts, host_key, serve, foxglove } => {
            let how = run::RunHow {
                mode: mode.as_deref(),
                wake: wake.as_deref(),
                agent: agent.as_deref(),
                misbehave: &misbehave,
                viewer: crate::serve::Viewer::of(serve.as_deref(), foxglove.as_deref())?,
            };
            run::run_cmd(&common, &how, hosts, host_key)
        }
        Command::Host(args) => host::host_cmd(&args),
        Command::Sim { common, serve, foxglove } => {
            sim::sim_cmd(&common, crate::serve::Viewer::of(serve.as_deref(), foxglove.as_deref())?)
        }
        Command::Trials { common, trials, jobs } => sim::trials_cmd(&common, trials, jobs),
        Command::Compare(args) => compare::compare_cmd(&args),
        Command::Report { run_dir, at } => report::report_cmd(&run_dir, at.as_deref()),
        Command::Bench(args) => crate::bench::main(&args),
        Command::Export { run_dir, csv, mcap, to } => report::export_cmd(&run_dir, csv, mcap, to),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn every_commands_help_ends_with_where_the_reference_is() {
        let mut cli = Cli::command();
        for name in ["sim", "run", "trials", "compare", "report", "export", "bench", "host"] {
            let sub = cli.find_subcommand_mut(name).unwrap_or_else(|| panic!("no command {name}"));
            for help in [sub.render_help().to_string(), sub.render_long_help().to_string()] {
                assert!(help.trim_end().ends_with(REFERENCE), "{name}: {help}");
            }
        }
    }
}
