//! A run's end: every process of it gone, and what it measured gathered
//! into the summary.

use super::fates::Fates;
use super::robots::{Proc, Robots};
use super::stderr::Captured;
use super::threads::Exit;
use super::{FailedRobot, HostFigures, Membership, NeverReady, ProgramCount, Run, RunError, RunSummary, fail};
use crossbeam_channel::Receiver;
use signal_hook::consts::{SIGCONT, SIGKILL};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use swarm_core::latency::Durations;
use swarm_physics::PhysicsReport;
use swarm_transport::sys;

/// Physics has ended and told the robots to stop: frozen robots must run to
/// hear it, standby ones hear the hang-up. Gives them a moment, then makes
/// sure. Returns how many of the run's processes are still alive.
pub fn teardown(pgid: u32, mut children: HashMap<u32, Proc>, exits: &Receiver<Exit>) -> usize {
    sys::signal_group(pgid, SIGCONT);
    let reap = |children: &mut HashMap<u32, Proc>, within: Duration| {
        let until = Instant::now() + within;
        while !children.is_empty() {
            match exits.recv_deadline(until) {
                Ok(exit) => drop(children.remove(&exit.pid)),
                Err(_) => break,
            }
        }
    };
    reap(&mut children, Duration::from_secs(3));
    if !children.is_empty() {
        sys::signal_group(pgid, SIGKILL);
        reap(&mut children, Duration::from_secs(5));
    }
    children.keys().filter(|pid| sys::process_exists(**pid)).count()
}

/// Kills a run's process group when dropped (a no-op once it is empty).
pub struct GroupGuard(pub u32);

impl Drop for GroupGuard {
    fn drop(&mut self) {
        sys::signal_group(self.0, SIGKILL);
    }
}

/// What the supervisor itself counted over the run.
pub struct Counted {
    pub robots: Robots,
    /// The run's processes still alive after the teardown.
    pub alive: usize,
    /// When the first robot was spawned, CLOCK_MONOTONIC ns.
    pub spawn_ns: u64,
    pub supervisor_sched: String,
    pub signal: Option<i32>,
    /// Physics did not end within the grace after the signal: killed.
    pub physics_killed: bool,
    pub cleanup: Durations,
    pub scans: Durations,
    pub by_id: usize,
    pub node_scans: usize,
    pub fates: Fates,
    /// Each robot process's stderr, by pid (none without a run directory).
    pub stderr: HashMap<u32, Captured>,
}

impl Run<'_> {
    /// The run's summary: physics' report (which it writes as it ends; none
    /// means it failed) with what the supervisor counted.
    pub(super) fn summary(
        &self,
        physics_status: Option<i32>,
        c: Counted,
        hosts: impl FnOnce(&[swarm_physics::wire::HostReport]) -> Vec<HostFigures>,
    ) -> Result<RunSummary, RunError> {
        let status = physics_status.unwrap_or(-1);
        let report: PhysicsReport = match std::fs::read_to_string(self.files.join("physics.json")) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| fail(format!("physics report: {e}")))?,
            Err(_) if c.physics_killed => {
                return Err(fail(format!(
                    "the physics process did not end within {} s of the signal and was killed: the run has no report",
                    super::serving::STOP_GRACE.as_secs()
                )));
            }
            Err(_) => {
                return Err(fail(format!("the physics process {} without a report", sys::describe_status(status))));
            }
        };
        let ticks_per_s = report.summary.ticks as f64 / report.tick_loop_s.max(1e-9);
        let (failed_robots, never_ready) = self.failures(&c);
        Ok(RunSummary {
            summary: report.summary,
            figures: report.figures,
            processes_spawned: c.robots.spawned,
            robot_processes: c.robots.robot_processes,
            programs: self.program_counts(&c.robots.by_program, &report.programs),
            processes_alive_at_end: c.alive,
            shm_objects_left: 0,
            startup_s: report.first_tick_ns.saturating_sub(c.spawn_ns) as f64 / 1e9,
            ticks_per_s,
            supervisor_sched: c.supervisor_sched,
            stopped_by_signal: c.signal,
            membership: Membership {
                join_us: report.join_us,
                join_ready_us: report.join_ready_us,
                kill_cleanup_us: c.cleanup.stats(),
                cleanup_scan_us: c.scans.stats(),
                nodes_cleaned_by_id: c.by_id,
                node_scans: c.node_scans,
            },
            event_windows: report.event_windows,
            hosts: hosts(&report.hosts),
            failed_robots,
            never_ready,
        })
    }

    /// The robot processes that failed, each with where its stderr is, and
    /// the programs none of whose processes said READY.
    fn failures(&self, c: &Counted) -> (Vec<FailedRobot>, Vec<NeverReady>) {
        let shown = |p: usize| self.binaries.agents[p].shown.clone();
        let path = |pid: u32| c.stderr.get(&pid).and_then(|k| k.path.as_ref()).map(|p| p.display().to_string());
        let failed = c
            .fates
            .failures
            .iter()
            .map(|f| FailedRobot {
                slot: f.slot,
                program: shown(f.program),
                pid: f.pid,
                ended: sys::describe_status(f.status),
                said_ready: f.ready,
                stderr: path(f.pid),
            })
            .collect();
        let never =
            c.fates
                .never_ready()
                .iter()
                .map(|&p| {
                    // The first of its failed processes that wrote anything.
                    let wrote =
                        c.fates.failures.iter().filter(|f| f.program == p).find_map(|f| {
                            c.stderr.get(&f.pid).filter(|k| k.path.is_some() && !k.first_lines.is_empty())
                        });
                    NeverReady {
                        program: shown(p),
                        processes: c.robots.by_program[p],
                        stderr: wrote.and_then(|k| k.path.as_ref()).map(|p| p.display().to_string()),
                        first_lines: wrote.map(|k| k.first_lines.clone()).unwrap_or_default(),
                    }
                })
                .collect();
        (failed, never)
    }

    /// Each robot program's robots at the start and processes.
    fn program_counts(&self, processes: &[usize], figures: &[swarm_physics::ProgramFigures]) -> Vec<ProgramCount> {
        let a = &self.exp.agents;
        (0..a.programs.len())
            .map(|i| ProgramCount {
                program: self.binaries.agents[i].shown.clone(),
                robots_at_start: a.quotas[i],
                robot_processes: processes[i],
                figures: figures.get(i).copied().unwrap_or_default(),
            })
            .collect()
    }
}
