//! `swarm sim` and `swarm trials`: the in-process executor, and the
//! summaries they print.

use super::{Common, prepare_run_dir};
use crate::serve::Viewer;
use std::path::Path;
use std::process::ExitCode;
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate_recorded;
use swarm_experiment::observer::Summary;
use swarm_experiment::trials::{Spread, TrialsReport, run_trials};
use swarm_formation::Brain;
use swarm_output::figure;
use swarm_output::{figures, progress, rundir};

/// `swarm sim`.
pub(super) fn sim_cmd(common: &Common, viewer: Option<Viewer>) -> Result<ExitCode, InputError> {
    let exp = common.load()?;
    let over = common.overrides()?;
    let dir = prepare_run_dir(common, &exp, &over, "sim")?;
    let bar =
        progress::bar(exp.ticks(), &format!("sim {}", exp.run.name), "ticks", common.progress() && viewer.is_none());
    let ticks = exp.ticks() as f64;
    let writer = match rundir::RunWriter::open(&dir, &exp) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: the run failed: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    let progress = |f: f64| bar.set_position((f * ticks).round() as u64);
    let served = match viewer {
        None => Ok(simulate_recorded::<Brain>(&exp, Box::new(writer), progress)),
        Some(Viewer::Page(addr)) => crate::serve::sim(&exp, addr, &dir, Box::new(writer), progress),
        Some(Viewer::Foxglove(addr)) => crate::serve::foxglove(&exp, addr, Box::new(writer), progress),
    };
    let (mut out, mut obs) = match served {
        Ok(done) => done,
        Err(e) => {
            if common.out.is_none() {
                let _ = std::fs::remove_dir_all(&dir);
            }
            return Err(e);
        }
    };
    bar.finish_and_clear();
    out.summary.run_dir = Some(dir.display().to_string());
    let written = obs
        .finish_run(None)
        .map_err(|e| e.to_string())
        .and_then(|()| rundir::write_json(&dir.join(rundir::SUMMARY), &out.summary).map_err(|e| e.to_string()));
    if let Err(e) = written {
        eprintln!("error: the run failed: {e}");
        return Ok(ExitCode::from(1));
    }
    if let Some(f) = &common.dump_final {
        let mut csv = String::from("x,y,pcx,pcy,phi\n");
        for (i, p) in out.world.position.iter().enumerate() {
            if out.world.alive[i] {
                let c = out.broadcasts[i].and_then(|b| swarm_shape::interpretation::read(&b)).unwrap_or_default();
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
pub(super) fn warn_short_events(s: &Summary) {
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
pub(super) fn trials_cmd(common: &Common, trials: usize, jobs: Option<usize>) -> Result<ExitCode, InputError> {
    if trials == 0 {
        return Err(InputError::new(None, "--trials must be at least 1"));
    }
    let exp = common.load()?;
    let workers = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = progress::bar(trials as u64, &format!("trials {}", exp.run.name), "trials", common.progress());
    let report = run_trials::<Brain>(&exp, trials, workers, |done| bar.set_position(done as u64));
    bar.finish_and_clear();
    let dir = rundir::claim(common.out.as_deref(), &format!("{}-trials", exp.run.name))?;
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

/// Why the trials' files could not be written.
#[derive(Debug, thiserror::Error)]
enum WriteTrialsError {
    #[error("{0}")]
    Report(String),
    #[error(transparent)]
    Recovery(#[from] swarm_output::recovery::RecoveryCsvError),
    #[error(transparent)]
    Plot(#[from] swarm_output::files::WriteError),
}

/// Writes the trials' report (JSON) and their Fig. 3(b)-style plot.
fn write_trials(dir: &Path, report: &TrialsReport) -> Result<Vec<String>, WriteTrialsError> {
    rundir::write_json(&dir.join("trials.json"), report).map_err(|e| WriteTrialsError::Report(e.to_string()))?;
    if !report.events.is_empty() {
        let blocks = [(report.config.as_str(), report.events.as_slice())];
        swarm_output::recovery::write_csv(&dir.join(swarm_output::recovery::CSV), &blocks)?;
    }
    Ok(figure!(dir, "trials", (1200, 760), figures::trials, report)?)
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("never".into(), |v| format!("{v:.3}{unit}"))
}

pub(super) fn print_summary(s: &Summary) {
    out!(
        "{} — {} robots, seed {}, {:.2} s simulated in {:.2} s wall",
        s.config,
        s.robots,
        s.seed,
        s.duration_s,
        s.wall_s
    );
    out!("  convergence time   {}", opt(s.convergence_time_s, " s"));
    if s.shape_robots == Some(0) {
        out!("  entering, coverage and negotiation do not apply: no robot's law forms the shape");
    } else {
        out!("  entering rate      {:.1} %", 100.0 * s.entering_rate);
        out!("  coverage rate      {:.1} %", 100.0 * s.coverage_rate);
    }
    out!("  uniformity         {:.4} (per robot {:.5})", s.uniformity, s.uniformity_per_robot);
    out!("  min distance       {}", opt(s.min_distance_m, " m"));
    out!("  collisions         {}", s.collisions);
    out!(
        "  groups             {} (largest {:.0} % of the robots; at most {} during the run)",
        s.groups,
        100.0 * s.largest_group_share,
        s.groups_max
    );
    if s.shape_robots != Some(0) {
        out!(
            "  negotiation error  {:.4} m (settled below 0.1 m from {})",
            s.negotiation_error_m,
            opt(s.negotiation_settled_s, " s")
        );
    }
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
