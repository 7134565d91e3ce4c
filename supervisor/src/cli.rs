//! The `swarm` command line. Exit codes: 0 ok, 1 the run failed, 2 bad input.

use crate::supervise::{Misbehaviour, RunError};
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarm_experiment::compare::{self, CompareError, compare};
use swarm_experiment::config::{self, Experiment, Mode, Overrides};
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate_recorded;
use swarm_experiment::observer::Summary;
use swarm_experiment::trials::{Spread, TrialsReport, run_trials};
use swarm_output::figure;
use swarm_output::{export, figures, foxglove, progress, report, rundir};

#[derive(Parser, Debug)]
#[command(name = "swarm", version, about = "A multi-process runtime for robot swarms")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run an experiment with every robot and the world in one process.
    Sim {
        #[command(flatten)]
        common: Common,
        /// Watch and steer the run in a browser: serve a page on ADDR
        /// (default 127.0.0.1:8080; port 0 picks a free one), pace the run to
        /// real time, and print the page's URL with its token.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
        serve: Option<String>,
    },
    /// Run an experiment with one OS process per robot and a physics process,
    /// joined by iceoryx2 shared memory.
    Run {
        #[command(flatten)]
        common: Common,
        /// lockstep (physics waits for every command) or realtime (wall-clock ticks).
        #[arg(long, value_parser = ["lockstep", "realtime"])]
        mode: Option<String>,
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
    },
    /// Run robots for runs started on other machines: a daemon (a Zenoh
    /// router) that takes the robots a `swarm run --hosts` offers it and
    /// runs them with its own swarm-agent.
    Host(HostArgs),
    /// Run seeded trials of an experiment (on every core) and report statistics.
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
    Compare(CompareArgs),
    /// Draw a run directory's figures (PNG and SVG) and write its report.md.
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
    Bench(crate::bench::BenchArgs),
    /// Export a run directory's recording for other tools.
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

#[derive(Args, Debug)]
pub struct HostArgs {
    /// Where runs reach this host.
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Also connect to this Zenoh endpoint (a router between networks).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// The host key: a run's offer must be signed with it. Made (0600) if
    /// the file does not exist; give `swarm run --host-key` a copy.
    #[arg(long, value_name = "FILE")]
    pub key: PathBuf,
    /// Robots this host runs at most, over every run it holds.
    #[arg(long, default_value_t = 256)]
    pub max_robots: usize,
    /// The robot program (default: the swarm-agent beside this swarm). It
    /// is the only program the host starts: a run never names one.
    #[arg(long, value_name = "PATH")]
    pub agent: Option<PathBuf>,
    /// Also runs this robot program when a run asks for it by the same
    /// words (`swarm run --agent`, `[runtime] agent`): its words, split as a
    /// shell would. Repeat for more. No other program is ever started.
    #[arg(long, value_name = "WORDS")]
    pub allow_agent: Vec<String>,
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Experiment configs (TOML), at least two, of one robot count and
    /// duration; the legend names each by its file stem.
    #[arg(required = true, value_name = "CONFIG")]
    pub configs: Vec<PathBuf>,
    /// Trials per config; trial i of every config uses seed + i.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// First seed, for every config (default: the first config's seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of robots, for every config instead of its own.
    #[arg(long)]
    pub robots: Option<u64>,
    /// Simulated seconds, for every config instead of its own.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Worker threads (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The output directory (default: runs/compare-<A>-vs-<B>…-<UTC time>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// A scenario for every config (instead of each config's own
    /// `run.scenario`): adds the per-event recovery table. Repeat it for a
    /// study: one comparison per scenario, each in a folder of its own, and
    /// the recovery of every scenario side by side.
    #[arg(long, value_name = "FILE")]
    pub scenario: Vec<PathBuf>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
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

fn parse_mode(m: &str) -> Mode {
    if m == "realtime" { Mode::Realtime } else { Mode::Lockstep }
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
        for w in &exp.warnings {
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
    let dir = rundir::claim(common.out.as_deref(), &exp.name)?;
    rundir::prepare(&dir, exp, over, executor)?;
    Ok(dir)
}

/// Parses `--at` times.
fn parse_times(at: &[String]) -> Result<Vec<f64>, InputError> {
    at.iter()
        .map(|t| match t.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
            _ => Err(InputError::new(None, format!("--at takes times in seconds, like --at 0,10,20; got {t:?}"))),
        })
        .collect()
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
        Command::Run { common, mode, agent, misbehave, hosts, host_key, serve } => {
            let how = RunHow {
                mode: mode.as_deref(),
                agent: agent.as_deref(),
                misbehave: &misbehave,
                serve: serve.as_deref(),
            };
            run_cmd(&common, &how, hosts, host_key)
        }
        Command::Host(args) => host_cmd(&args),
        Command::Sim { common, serve } => sim_cmd(&common, serve.as_deref()),
        Command::Trials { common, trials, jobs } => trials_cmd(&common, trials, jobs),
        Command::Compare(args) => compare_cmd(&args),
        Command::Report { run_dir, at } => report_cmd(&run_dir, at.as_deref()),
        Command::Bench(args) => crate::bench::main(&args),
        Command::Export { run_dir, csv, mcap, to } => export_cmd(&run_dir, csv, mcap, to),
    }
}

/// `swarm run`'s own options, as given.
struct RunHow<'a> {
    mode: Option<&'a str>,
    agent: Option<&'a str>,
    misbehave: &'a [String],
    serve: Option<&'a str>,
}

/// `swarm run`.
fn run_cmd(
    common: &Common,
    how: &RunHow,
    hosts: Option<Vec<String>>,
    host_key: Option<PathBuf>,
) -> Result<ExitCode, InputError> {
    let RunHow { mode, agent, misbehave, serve } = *how;
    let serve = serve.map(crate::serve::address).transpose()?;
    let mut over = common.overrides()?;
    over.mode = mode.map(parse_mode);
    over.agent = agent.map(split_agent).transpose()?;
    for h in hosts.iter().flatten() {
        config::check_endpoint(h).map_err(|e| InputError::new(None, format!("--hosts: {e}")))?;
    }
    over.hosts = hosts;
    over.host_key = host_key;
    let mut bad = Vec::new();
    for m in misbehave {
        match m.split_once(':').and_then(|(s, w)| Some((s.parse().ok()?, w))) {
            Some((slot, what)) if swarm_transport::agent::Misbehave::parse(what).is_some() => {
                bad.push(Misbehaviour { slot, what: what.to_string() })
            }
            _ => {
                return Err(InputError::new(
                    None,
                    format!("--misbehave takes SLOT:crash@T, SLOT:nan@T or SLOT:hang@T, got {m}"),
                ));
            }
        }
    }
    // Check the config before making a directory for it.
    let exp = config::load(&common.config, &over)?;
    if let Some(sc) = &exp.scenario
        && sc.events.iter().any(|e| e.grid.is_some())
        && !exp.hosts.endpoints.is_empty()
    {
        let path = exp.scenario_path.as_deref();
        return Err(InputError::new(
            path,
            "a drawn shape (`grid`) reaches the robots of this machine only, not those on other hosts: run without hosts, or use a shape file in `formation.shapes`",
        ));
    }
    if let Some(addr) = serve {
        crate::serve::can_listen(addr)?;
    }
    let fresh = common.out.is_none();
    let dir = prepare_run_dir(common, &exp, &over, "run")?;
    match crate::supervise::run(&exp, Some(&dir), &bad, serve) {
        Ok(mut s) => {
            s.summary.run_dir = Some(dir.display().to_string());
            rundir::write_json(&dir.join(rundir::SUMMARY), &s).map_err(|e| InputError::new(Some(&dir), e))?;
            warn_short_events(&s.summary);
            if common.json {
                out!("{}", serde_json::to_string(&s).expect("summary serialises"));
            } else {
                print_summary(&s.summary);
                out!(
                    "  runtime            {:?}, {} processes, {} deadline misses, {} robots lost, tick latency p50 {:.0} µs p99 {:.0} µs max {:.0} µs, start-up {:.2} s",
                    s.figures.mode,
                    s.processes_spawned,
                    s.figures.deadline_misses,
                    s.figures.robots_lost,
                    s.figures.tick_latency_us.p50,
                    s.figures.tick_latency_us.p99,
                    s.figures.tick_latency_us.max,
                    s.startup_s
                );
            }
            Ok(match s.stopped_by_signal {
                Some(sig) => ExitCode::from(128 + sig as u8),
                None => ExitCode::SUCCESS,
            })
        }
        Err(RunError::Input(e)) => {
            if fresh {
                let _ = std::fs::remove_dir_all(&dir);
            }
            Err(e)
        }
        Err(RunError::Failed(e)) => {
            eprintln!("error: the run failed: {e}");
            eprintln!("what it recorded is in {}", dir.display());
            Ok(ExitCode::from(1))
        }
    }
}

/// `--agent "CMD ARGS"`: the words a POSIX shell would make of it.
fn split_agent(text: &str) -> Result<Vec<String>, InputError> {
    match shlex::split(text) {
        Some(words) if !words.is_empty() => Ok(words),
        Some(_) => Err(InputError::new(
            None,
            "--agent takes a program and its arguments, like \"python3 -m swarm_robot.formation\"",
        )),
        None => Err(InputError::new(
            None,
            format!("--agent {text:?}: a quote is not closed (or it ends in a lone backslash)"),
        )),
    }
}

/// `swarm host`: runs until SIGINT or SIGTERM. Prints `listening on
/// ENDPOINT` once runs can reach it.
fn host_cmd(a: &HostArgs) -> Result<ExitCode, InputError> {
    for e in a.listen.iter().chain(&a.connect) {
        config::check_endpoint(e).map_err(|e| InputError::new(None, e))?;
    }
    if a.max_robots == 0 {
        return Err(InputError::new(None, "--max-robots must be at least 1"));
    }
    swarm_transport::private_dir(&swarm_transport::runs_root()).map_err(|e| InputError::new(None, e.to_string()))?;
    if !a.key.exists() {
        let key = swarm_transport::Secret::fresh().map_err(|e| InputError::new(None, e.to_string()))?;
        let mut f =
            swarm_transport::create_private(&a.key).map_err(|e| InputError::new(Some(&a.key), e.to_string()))?;
        std::io::Write::write_all(&mut f, format!("{}\n", key.to_hex()).as_bytes())
            .map_err(|e| InputError::new(Some(&a.key), e.to_string()))?;
        eprintln!("swarm host: made a new host key in {}: give `swarm run --host-key` a copy", a.key.display());
    }
    let key = swarm_hosts::protocol::read_key(&a.key).map_err(|e| InputError::new(None, e.to_string()))?;
    let agent = match &a.agent {
        Some(p) if p.is_file() => p.clone(),
        Some(p) => return Err(InputError::new(Some(p), "--agent: no such program")),
        None => crate::supervise::agent_binary()?,
    };
    let mut allowed = Vec::new();
    for words in &a.allow_agent {
        let argv = split_agent(words)?;
        let exe = crate::supervise::programs::find(&argv[0], std::env::var_os("PATH").as_deref())
            .map_err(|why| InputError::new(None, format!("--allow-agent `{words}`: {why}")))?;
        allowed.push(swarm_hosts::host::Allowed { argv, exe });
    }
    let args = swarm_hosts::host::HostArgs {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        key,
        agent,
        allowed,
        max_robots: a.max_robots,
    };
    let listen = a.listen.join(", ");
    match swarm_hosts::host::serve(args, || {
        out!("listening on {listen}");
        let _ = std::io::Write::flush(&mut std::io::stdout());
    }) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: swarm host: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// `swarm sim`.
fn sim_cmd(common: &Common, serve: Option<&str>) -> Result<ExitCode, InputError> {
    let exp = common.load()?;
    let over = common.overrides()?;
    let addr = serve.map(crate::serve::address).transpose()?;
    let dir = prepare_run_dir(common, &exp, &over, "sim")?;
    let bar = progress::bar(exp.ticks(), &format!("sim {}", exp.name), "ticks", common.progress() && serve.is_none());
    let ticks = exp.ticks() as f64;
    let writer = match rundir::RunWriter::open(&dir, &exp) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: the run failed: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    let progress = |f: f64| bar.set_position((f * ticks).round() as u64);
    let (mut out, mut obs) = match addr {
        None => simulate_recorded(&exp, Box::new(writer), progress),
        Some(addr) => match crate::serve::sim(&exp, addr, &dir, Box::new(writer), progress) {
            Ok(done) => done,
            Err(e) => {
                if common.out.is_none() {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                return Err(e);
            }
        },
    };
    bar.finish_and_clear();
    out.summary.run_dir = Some(dir.display().to_string());
    let written = obs.finish_run(None).and_then(|()| rundir::write_json(&dir.join(rundir::SUMMARY), &out.summary));
    if let Err(e) = written {
        eprintln!("error: the run failed: {e}");
        return Ok(ExitCode::from(1));
    }
    if let Some(f) = &common.dump_final {
        let mut csv = String::from("x,y,pcx,pcy,phi\n");
        for (i, p) in out.world.position.iter().enumerate() {
            if out.world.alive[i] {
                let c = out.broadcasts[i].map(|b| swarm_formation::brain::decode(&b)).unwrap_or_default();
                csv.push_str(&format!("{},{},{},{},{}\n", p[0], p[1], c.p[0], c.p[1], c.phi));
            }
        }
        std::fs::write(f, csv).map_err(|e| InputError::new(Some(f), format!("cannot write: {e}")))?;
    }
    warn_short_events(&out.summary);
    if common.json {
        out!("{}", serde_json::to_string(&out.summary).expect("summary serialises"));
    } else {
        print_summary(&out.summary);
    }
    Ok(ExitCode::SUCCESS)
}

/// Says on stderr which events asked for more robots than they could act on
/// (events.csv's outcome says it too).
fn warn_short_events(s: &Summary) {
    for e in s.events.iter().filter(|e| e.short) {
        let what = e.name.clone().map_or_else(|| format!("event {}", e.event + 1), |n| format!("event {n:?}"));
        eprintln!(
            "warning: {what} ({} at {} s) asked for {} robots, hit {}: only {} could be {}",
            e.action,
            e.start_s,
            e.asked,
            e.targets,
            e.targets,
            if e.action == "add" { "added (runtime.max_robots)" } else { "selected" }
        );
    }
}

/// `swarm trials`.
fn trials_cmd(common: &Common, trials: usize, jobs: Option<usize>) -> Result<ExitCode, InputError> {
    if trials == 0 {
        return Err(InputError::new(None, "--trials must be at least 1"));
    }
    let exp = common.load()?;
    let workers = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = progress::bar(trials as u64, &format!("trials {}", exp.name), "trials", common.progress());
    let report = run_trials(&exp, trials, workers, |done| bar.set_position(done as u64));
    bar.finish_and_clear();
    let dir = rundir::claim(common.out.as_deref(), &format!("{}-trials", exp.name))?;
    let written = write_trials(&dir, &report);
    if common.json {
        out!("{}", serde_json::to_string(&report).expect("report serialises"));
    } else {
        print_trials(&report);
        if !report.events.is_empty() {
            out!("  per event ({} in {}):", swarm_output::recovery::CSV, dir.display());
            out_raw!("{}", swarm_output::recovery::table(&[(report.config.as_str(), &report.events)]));
        }
    }
    match written {
        Ok(files) if !common.json => out!("  statistics plot      {}", dir.join(&files[0]).display()),
        Ok(_) => {}
        Err(e) => {
            eprintln!("error: writing the trials plot: {e}");
            return Ok(ExitCode::from(1));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The default output directory's name: `compare-A-vs-B`, or
/// `compare-A-vs-B-and-N-more` beyond two configs (a folder name stays short).
fn compare_dir_name(names: &[String]) -> String {
    let mut name = format!("compare-{}", names.iter().take(2).cloned().collect::<Vec<_>>().join("-vs-"));
    if names.len() > 2 {
        name.push_str(&format!("-and-{}-more", names.len() - 2));
    }
    name.replace(|c: char| c.is_whitespace() || c == '/', "_")
}

/// `swarm compare`: every config loaded and checked before any trial runs,
/// so bad input costs nothing. With several `--scenario`s, one comparison per
/// scenario, each in a folder named by the scenario's stem, and the study's
/// recovery table over all of them.
fn compare_cmd(a: &CompareArgs) -> Result<ExitCode, InputError> {
    if a.configs.len() < 2 {
        return Err(InputError::new(None, CompareError::TooFew(a.configs.len()).to_string()));
    }
    if a.trials == 0 {
        return Err(InputError::new(None, "--trials must be at least 1"));
    }
    let over = checked_overrides(a.seed, a.robots, a.duration)?;
    let scenarios: Vec<Option<PathBuf>> =
        if a.scenario.is_empty() { vec![None] } else { a.scenario.iter().cloned().map(Some).collect() };
    let mut studies = Vec::with_capacity(scenarios.len());
    let mut warned = std::collections::HashSet::new();
    for sc in &scenarios {
        let over = Overrides { scenario: sc.clone(), ..over.clone() };
        let mut exps = Vec::with_capacity(a.configs.len());
        for path in &a.configs {
            let exp = config::load(path, &over)?;
            for w in exp.warnings.iter().filter(|w| warned.insert(w.to_string())) {
                eprintln!("{w}");
            }
            exps.push(exp);
        }
        compare::check(&exps).map_err(|e| InputError::new(None, e.to_string()))?;
        studies.push(exps);
    }
    let seed = a.seed.unwrap_or(studies[0][0].seed);
    for e in studies[0].iter().filter(|e| e.seed != seed) {
        eprintln!(
            "note: {} runs seeds {seed}.. like the others, not its own seed {} (--seed chooses)",
            e.config_path.display(),
            e.seed
        );
    }
    let names = compare::names(&a.configs.iter().map(PathBuf::as_path).collect::<Vec<_>>());
    let dir = rundir::claim(a.out.as_deref(), &compare_dir_name(&names))?;
    let stems = scenario_stems(&scenarios);
    let dirs: Vec<PathBuf> =
        if scenarios.len() > 1 { stems.iter().map(|s| dir.join(s)).collect() } else { vec![dir.clone()] };
    let png = format!("{}.png", swarm_output::compare::FIGURE);
    let svg = format!("{}.svg", swarm_output::compare::FIGURE);
    for d in &dirs {
        std::fs::create_dir_all(d)
            .map_err(|e| InputError::new(Some(d), format!("cannot create the directory: {e}")))?;
        for f in [png.as_str(), svg.as_str(), swarm_output::compare::MARKDOWN, swarm_output::compare::JSON] {
            swarm_output::files::check_target(&d.join(f))?;
        }
    }
    let workers = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let total = (a.trials * a.configs.len() * scenarios.len()) as u64;
    let bar = progress::bar(total, "compare", "trials", progress::wanted(a.quiet));
    let per = (a.trials * a.configs.len()) as u64;
    let mut done = Vec::with_capacity(studies.len());
    for (k, (exps, d)) in studies.into_iter().zip(&dirs).enumerate() {
        let entries: Vec<(String, Experiment)> = names.iter().cloned().zip(exps).collect();
        let mut cmp = compare(&entries, seed, a.trials, workers, |n| bar.set_position(k as u64 * per + n as u64));
        cmp.dir = Some(d.display().to_string());
        match swarm_output::compare::write(d, &cmp) {
            Ok(_) => {}
            Err(swarm_output::files::WriteError::Refused(e)) => return Err(e),
            Err(e) => {
                eprintln!("error: writing the comparison: {e}");
                return Ok(ExitCode::from(1));
            }
        }
        done.push(cmp);
    }
    bar.finish_and_clear();
    if scenarios.len() > 1
        && let Err(e) = swarm_output::compare::write_study(&dir, &stems, &done)
    {
        eprintln!("error: writing the study: {e}");
        return Ok(ExitCode::from(1));
    }
    if a.json {
        let json = if done.len() == 1 { serde_json::to_string(&done[0]) } else { serde_json::to_string(&done) };
        out!("{}", json.expect("comparison serialises"));
        return Ok(ExitCode::SUCCESS);
    }
    for (cmp, (d, stem)) in done.iter().zip(dirs.iter().zip(&stems)) {
        if scenarios.len() > 1 {
            out!("== scenario {stem}");
        }
        out!("{}\n", swarm_output::compare::heading(cmp));
        out_raw!("{}", swarm_output::compare::table(cmp));
        let blocks = swarm_output::compare::event_blocks(cmp);
        if !blocks.is_empty() {
            out!("\n  recovery per event:");
            out_raw!("{}", swarm_output::recovery::table(&blocks));
        }
        out!("\n  figure   {}", d.join(&png).display());
        out!("  table    {}", d.join(swarm_output::compare::MARKDOWN).display());
    }
    if scenarios.len() > 1 {
        out!("\n  study    {}", dir.join(swarm_output::compare::STUDY_MARKDOWN).display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Each scenario's folder name in a study: its file stem, made unique.
fn scenario_stems(scenarios: &[Option<PathBuf>]) -> Vec<String> {
    let paths: Vec<&Path> = scenarios.iter().flatten().map(PathBuf::as_path).collect();
    if paths.len() == scenarios.len() { compare::names(&paths) } else { vec![String::from("run")] }
}

/// `swarm report`.
fn report_cmd(run_dir: &Path, at: Option<&[String]>) -> Result<ExitCode, InputError> {
    let times = at.map(parse_times).transpose()?;
    let rd = rundir::open(run_dir)?;
    let written = match report::write(&rd, times.as_deref()) {
        Ok(w) => w,
        Err(swarm_output::files::WriteError::Refused(e)) => return Err(e),
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    for w in &written.warnings {
        eprintln!("warning: {w}");
    }
    for f in &written.files {
        out!("{}", run_dir.join(f).display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `swarm export`: one format a call. Bad input (no format or two, a bad
/// run directory, a link at the output) exits 2; a failed write exits 1.
fn export_cmd(run_dir: &Path, csv: bool, mcap: bool, to: Option<PathBuf>) -> Result<ExitCode, InputError> {
    match (csv, mcap) {
        (false, false) => return Err(InputError::new(None, "say which format to export: --csv or --mcap")),
        (true, true) => {
            return Err(InputError::new(None, "export one format at a time: --csv or --mcap, not both"));
        }
        _ => {}
    }
    let rd = rundir::open(run_dir)?;
    for w in &rd.warnings {
        eprintln!("warning: {w}");
    }
    let frames = rd.recording.frames.len();
    let (path, written) = if csv {
        let path = to.unwrap_or_else(|| run_dir.join(export::TRAJECTORIES));
        let rows = export::csv(&rd.recording, &path).map(|rows| format!("{rows} rows ({frames} frames)"));
        (path, rows)
    } else {
        let path = to.unwrap_or_else(|| run_dir.join(foxglove::MCAP));
        let counts = foxglove::mcap(&rd, &path).map(|n| {
            format!(
                "{} {}, {} {}, {} {}, {} {} ({frames} frames)",
                foxglove::ROBOTS,
                n.robots,
                foxglove::SHAPE,
                n.shape,
                foxglove::METRICS,
                n.metrics,
                foxglove::EVENTS_TOPIC,
                n.events
            )
        });
        (path, counts)
    };
    match written {
        Ok(what) => {
            eprintln!("{what}");
            out!("{}", path.display());
            Ok(ExitCode::SUCCESS)
        }
        Err(swarm_output::files::WriteError::Refused(e)) => Err(e),
        Err(e) => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// Writes the trials' report (JSON) and their Fig. 3(b)-style plot.
fn write_trials(dir: &Path, report: &TrialsReport) -> Result<Vec<String>, String> {
    rundir::write_json(&dir.join("trials.json"), report)?;
    if !report.events.is_empty() {
        let blocks = [(report.config.as_str(), report.events.as_slice())];
        swarm_output::recovery::write_csv(&dir.join(swarm_output::recovery::CSV), &blocks)
            .map_err(|e| e.to_string())?;
    }
    Ok(figure!(dir, "trials", (1200, 760), figures::trials, report)?)
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("never".into(), |v| format!("{v:.3}{unit}"))
}

fn print_summary(s: &Summary) {
    out!(
        "{} — {} robots, seed {}, {:.2} s simulated in {:.2} s wall",
        s.config,
        s.robots,
        s.seed,
        s.duration_s,
        s.wall_s
    );
    out!("  convergence time   {}", opt(s.convergence_time_s, " s"));
    out!("  entering rate      {:.1} %", 100.0 * s.entering_rate);
    out!("  coverage rate      {:.1} %", 100.0 * s.coverage_rate);
    out!("  uniformity         {:.4} (per robot {:.5})", s.uniformity, s.uniformity_per_robot);
    out!("  min distance       {}", opt(s.min_distance_m, " m"));
    out!("  collisions         {}", s.collisions);
    out!(
        "  negotiation error  {:.4} m (settled below 0.1 m from {})",
        s.negotiation_error_m,
        opt(s.negotiation_settled_s, " s")
    );
    if s.invalid_commands > 0 || s.neighbour_overflow > 0 {
        out!("  invalid commands   {}, neighbour overflow {}", s.invalid_commands, s.neighbour_overflow);
    }
    out!("  checksum           {}", s.checksum);
    if let Some(d) = &s.run_dir {
        out!("  run directory      {d}");
    }
}

fn print_trials(r: &TrialsReport) {
    let row = |name: &str, s: Option<Spread>, scale: f64, unit: &str| match s {
        Some(s) => {
            out!("  {name:<20} {:>10.3} {:>10.3} {:>10.3} {unit}", s.min * scale, s.median * scale, s.max * scale)
        }
        None => out!("  {name:<20} {:>10} {:>10} {:>10}", "-", "-", "-"),
    };
    out!(
        "{} — {} robots, {} trials (seeds {}..{}), {:.1} s wall",
        r.config,
        r.robots,
        r.trials,
        r.first_seed,
        r.first_seed + r.trials as u64 - 1,
        r.wall_s
    );
    out!("  converged            {}/{}", r.converged, r.trials);
    out!("  {:<20} {:>10} {:>10} {:>10}", "", "min", "median", "max");
    row("convergence time", r.convergence_time_s, 1.0, "s");
    row("entering rate", Some(r.entering_rate), 100.0, "%");
    row("coverage rate", Some(r.coverage_rate), 100.0, "%");
    row("uniformity", Some(r.uniformity), 1.0, "");
    row("uniformity/robot", Some(r.uniformity_per_robot), 1.0, "");
    row("min distance", r.min_distance_m, 1.0, "m");
    row("collisions", Some(r.collisions), 1.0, "");
    row("negotiation error", Some(r.negotiation_error_m), 1.0, "m");
}
