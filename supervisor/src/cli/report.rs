//! `swarm report` and `swarm export`: what a run directory becomes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarm_experiment::error::InputError;
use swarm_output::{export, foxglove, report, rundir};

/// Parses `--at` times.
fn parse_times(at: &[String]) -> Result<Vec<f64>, InputError> {
    at.iter()
        .map(|t| match t.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
            _ => Err(InputError::new(None, format!("--at takes times in seconds, like --at 0,10,20; got {t:?}"))),
        })
        .collect()
}

/// `swarm report`.
pub(super) fn report_cmd(run_dir: &Path, at: Option<&[String]>) -> Result<ExitCode, InputError> {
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
pub(super) fn export_cmd(run_dir: &Path, csv: bool, mcap: bool, to: Option<PathBuf>) -> Result<ExitCode, InputError> {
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
