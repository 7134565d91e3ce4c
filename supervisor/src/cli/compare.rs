//! `swarm compare`: several configs on the same seeds, and studies over
//! several scenarios.

use super::checked_overrides;
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarm_experiment::compare::{self, CompareError, compare};
use swarm_experiment::config::{self, Experiment, Overrides};
use swarm_experiment::error::InputError;
use swarm_formation::Brain;
use swarm_output::{progress, rundir};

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
pub(super) fn compare_cmd(a: &CompareArgs) -> Result<ExitCode, InputError> {
    if a.configs.len() < 2 {
        return Err(InputError::new(None, CompareError::TooFew(a.configs.len()).to_string()));
    }
    if a.trials == 0 {
        return Err(InputError::new(None, "--trials must be at least 1"));
    }
    let over = checked_overrides(a.seed, a.robots, a.duration)?;
    let scenarios: Vec<Option<PathBuf>> =
        if a.scenario.is_empty() { vec![None] } else { a.scenario.iter().cloned().map(Some).collect() };
    let studies = load_studies(a, &over, &scenarios)?;
    let seed = a.seed.unwrap_or(studies[0][0].run.seed);
    for e in studies[0].iter().filter(|e| e.run.seed != seed) {
        eprintln!(
            "note: {} runs seeds {seed}.. like the others, not its own seed {} (--seed chooses)",
            e.origin.config_path.display(),
            e.run.seed
        );
    }
    let names = compare::names(&a.configs.iter().map(PathBuf::as_path).collect::<Vec<_>>());
    let dir = rundir::claim(a.out.as_deref(), &compare_dir_name(&names))?;
    let stems = scenario_stems(&scenarios);
    let dirs: Vec<PathBuf> =
        if scenarios.len() > 1 { stems.iter().map(|s| dir.join(s)).collect() } else { vec![dir.clone()] };
    prepare_dirs(&dirs)?;
    let workers = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let total = (a.trials * a.configs.len() * scenarios.len()) as u64;
    let bar = progress::bar(total, "compare", "trials", progress::wanted(a.quiet));
    let per = (a.trials * a.configs.len()) as u64;
    let mut done = Vec::with_capacity(studies.len());
    for (k, (exps, d)) in studies.into_iter().zip(&dirs).enumerate() {
        let entries: Vec<(String, Experiment)> = names.iter().cloned().zip(exps).collect();
        let mut cmp =
            compare::<Brain>(&entries, seed, a.trials, workers, |n| bar.set_position(k as u64 * per + n as u64));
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
    print_comparisons(&done, &dirs, &stems);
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

/// Every config for every scenario, loaded and checked (each warning said
/// once).
fn load_studies(
    a: &CompareArgs,
    over: &Overrides,
    scenarios: &[Option<PathBuf>],
) -> Result<Vec<Vec<Experiment>>, InputError> {
    let mut studies = Vec::with_capacity(scenarios.len());
    let mut warned = std::collections::HashSet::new();
    for sc in scenarios {
        let over = Overrides { scenario: sc.clone(), ..over.clone() };
        let mut exps = Vec::with_capacity(a.configs.len());
        for path in &a.configs {
            let exp = config::load(path, &over)?;
            for w in exp.origin.warnings.iter().filter(|w| warned.insert(w.to_string())) {
                eprintln!("{w}");
            }
            exps.push(exp);
        }
        compare::check(&exps).map_err(|e| InputError::new(None, e.to_string()))?;
        studies.push(exps);
    }
    Ok(studies)
}

/// Makes each comparison's folder and checks that none of its outputs is
/// a link (bad input, before any trial runs).
fn prepare_dirs(dirs: &[PathBuf]) -> Result<(), InputError> {
    let png = format!("{}.png", swarm_output::compare::FIGURE);
    let svg = format!("{}.svg", swarm_output::compare::FIGURE);
    for d in dirs {
        std::fs::create_dir_all(d)
            .map_err(|e| InputError::new(Some(d), format!("cannot create the directory: {e}")))?;
        for f in [png.as_str(), svg.as_str(), swarm_output::compare::MARKDOWN, swarm_output::compare::JSON] {
            swarm_output::files::check_target(&d.join(f))?;
        }
    }
    Ok(())
}

/// Each comparison's heading, table, recovery and where its files are.
fn print_comparisons(done: &[swarm_experiment::compare::Comparison], dirs: &[PathBuf], stems: &[String]) {
    let png = format!("{}.png", swarm_output::compare::FIGURE);
    for (cmp, (d, stem)) in done.iter().zip(dirs.iter().zip(stems)) {
        if done.len() > 1 {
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
}
