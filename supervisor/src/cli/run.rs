//! `swarm run`: one process per robot, supervised.

use super::sim::{print_summary, warn_short_events};
use super::{Common, prepare_run_dir};
use crate::supervise::{Misbehaviour, RunError};
use std::path::PathBuf;
use std::process::ExitCode;
use swarm_experiment::config::{self, Mode, Wake};
use swarm_experiment::error::InputError;
use swarm_experiment::scenario::{Action, ShapeChange};
use swarm_output::rundir;

/// `swarm run`'s own options, as given.
pub(super) struct RunHow<'a> {
    pub(super) mode: Option<&'a str>,
    pub(super) wake: Option<&'a str>,
    pub(super) agent: Option<&'a str>,
    pub(super) misbehave: &'a [String],
    /// `--serve` or `--foxglove`, its address checked.
    pub(super) viewer: Option<crate::serve::Viewer>,
}

fn parse_mode(m: &str) -> Mode {
    if m == "realtime" { Mode::Realtime } else { Mode::Lockstep }
}

fn parse_wake(w: &str) -> Wake {
    if w == "socket" { Wake::Socket } else { Wake::Semaphore }
}

/// `swarm run`.
pub(super) fn run_cmd(
    common: &Common,
    how: &RunHow,
    hosts: Option<Vec<String>>,
    host_key: Option<PathBuf>,
) -> Result<ExitCode, InputError> {
    let RunHow { mode, wake, agent, misbehave, viewer } = *how;
    let mut over = common.overrides()?;
    over.mode = mode.map(parse_mode);
    over.wake = wake.map(parse_wake);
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
        && sc.events.iter().any(|e| matches!(e.action, Action::Shape(ShapeChange::Drawn(_))))
        && !exp.hosts.endpoints.is_empty()
    {
        let path = exp.origin.scenario_path.as_deref();
        return Err(InputError::new(
            path,
            "a drawn shape (`grid`) reaches the robots of this machine only, not those on other hosts: run without hosts, or name a shape file in `[formation] shape` or `[[formation.switch]]`",
        ));
    }
    if let Some(v) = viewer {
        v.can_listen()?;
    }
    let fresh = common.out.is_none();
    let dir = prepare_run_dir(common, &exp, &over, "run")?;
    match crate::supervise::run(&exp, Some(&dir), &bad, viewer) {
        Ok(mut s) => {
            s.summary.run_dir = Some(dir.display().to_string());
            rundir::write_json(&dir.join(rundir::SUMMARY), &s).map_err(|e| InputError::new(Some(&dir), e))?;
            warn_short_events(&s.summary);
            if common.json {
                out!("{}", serde_json::to_string(&s).expect("summary serialises"));
            } else {
                print_summary(&s.summary);
                out!(
                    "  runtime            {:?}, {} processes, {} deadline misses, {} robots lost, tick latency p50 {:.0} µs p99 {:.0} µs max {:.0} µs, physics {:.1} µs CPU a robot-tick, start-up {:.2} s",
                    s.figures.mode,
                    s.processes_spawned,
                    s.figures.deadline_misses,
                    s.figures.robots_lost,
                    s.figures.tick_latency_us.p50,
                    s.figures.tick_latency_us.p99,
                    s.figures.tick_latency_us.max,
                    s.figures.cpu_us_per_robot_tick,
                    s.startup_s
                );
                match &s.figures.robot_cost {
                    Some(c) if c.remote_robot_ticks == 0 => {
                        out!("  robot cost         a robot {:.1} µs of physics' CPU a robot-tick", c.local_us)
                    }
                    Some(c) => out!(
                        "  robot cost         a robot here {:.1} µs of physics' CPU a robot-tick, a robot on a host {:.1} µs ({:.0} %)",
                        c.local_us,
                        c.remote_us,
                        100.0 * c.remote_us / c.local_us.max(1e-9)
                    ),
                    None => {}
                }
                print_failed(&s.failed_robots);
            }
            Ok(match (s.stopped_by_signal, s.failure()) {
                (Some(sig), _) => ExitCode::from(128 + sig as u8),
                (None, Some(why)) => {
                    eprintln!("error: the run failed: {why}");
                    eprintln!("what it recorded is in {}", dir.display());
                    ExitCode::from(1)
                }
                (None, None) => ExitCode::SUCCESS,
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

/// The robot processes that failed, the first few of them by name: where
/// each one's stderr is.
fn print_failed(failed: &[crate::supervise::FailedRobot]) {
    const SHOWN: usize = 5;
    if failed.is_empty() {
        return;
    }
    out!("  failed robots      {} (summary.json's `failed_robots` lists them all)", failed.len());
    for f in failed.iter().take(SHOWN) {
        let who = f.slot.map_or_else(|| format!("a standby ({})", f.pid), |slot| format!("robot {slot}"));
        let why = match &f.stderr {
            Some(path) => format!("its stderr: {path}"),
            None => "it wrote nothing on stderr".into(),
        };
        let ready = if f.said_ready { "" } else { " before its READY" };
        out!("    {who} (`{}`) {}{ready}; {why}", f.program, f.ended);
    }
    if failed.len() > SHOWN {
        out!("    and {} more", failed.len() - SHOWN);
    }
}

/// `--agent "CMD ARGS"`: the words a POSIX shell would make of it.
pub(super) fn split_agent(text: &str) -> Result<Vec<String>, InputError> {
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
