//! The `[runtime]` section: how `swarm run` keeps time, sizes its services
//! and where its robots run.

use super::{Checker, MAX_ROBOTS, MAX_RUN_ROBOTS, Overrides};
use crate::error::InputError;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RuntimeSection {
    mode: Option<Mode>,
    /// Lockstep: how long physics waits for a tick's commands, ms.
    deadline_ms: Option<f64>,
    missing: Option<Missing>,
    /// Services are sized for this many robots (default: `run.robots`).
    max_robots: Option<i64>,
    /// How long the robots may take to start, s.
    ready_timeout_s: Option<f64>,
    physics_priority: Option<Priority>,
    wake: Option<Wake>,
    /// Hosts that run robots too (`tcp/HOST:PORT`), and the key they share.
    hosts: Option<Vec<String>>,
    host_key: Option<PathBuf>,
    /// The program every robot runs (`swarm run`; default: swarm-agent).
    pub(super) agent: Option<Vec<String>>,
    /// A mix of programs (the `agents` module).
    pub(super) agents: Option<Vec<super::agents::AgentEntry>>,
}

/// How the physics process asks the kernel to schedule it (`swarm run`).
/// Raised, it is not preempted by the robots it has just woken while it
/// sends a tick's senses: in realtime on 2 cores that cuts the send phase at
/// 200 robots from 5.8 to 2.2 ms and deadline misses about tenfold (issue
/// 13). In lockstep it costs: physics wakes on every command and, raised,
/// takes the core from a robot each time (200 robots: 110 ticks/s against
/// 128; 10 robots: 1500 against 1790).
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Priority {
    /// Realtime: SCHED_FIFO (priority 10) where permitted, else nice -10
    /// where permitted, else as started. Lockstep: as started.
    #[default]
    Auto,
    /// SCHED_FIFO or nothing.
    Fifo,
    /// nice -10 or nothing.
    Nice,
    /// As started.
    Normal,
}

/// How `swarm run` wakes a robot for its sense (`[runtime] wake`): only
/// `swarm-agent` (the default program, `Program::argv` `None`) can sleep on
/// a semaphore; every other program is woken by a socket
/// ([`super::agents::Program::wake`]).
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wake {
    /// iceoryx2's default event: a datagram per notify, which the robot polls.
    Socket,
    /// A semaphore in shared memory (`swarm_transport::semaphore`): a notify
    /// costs physics no system call unless the robot sleeps, and then a
    /// futex wake instead of a `sendto`.
    #[default]
    Semaphore,
}

/// How `swarm run` keeps time.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Physics waits for every command (or the deadline) before integrating.
    #[default]
    Lockstep,
    /// Physics ticks on the wall clock every dt.
    Realtime,
}

/// What a robot whose command is late or missing gets.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Missing {
    /// Its last command again.
    #[default]
    Hold,
    /// Zero acceleration.
    Zero,
}

/// The multi-process runtime's settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, Deserialize)]
pub struct RuntimeSettings {
    pub mode: Mode,
    /// Seconds physics waits for a tick's commands (lockstep); realtime waits
    /// until the next tick.
    pub deadline: f64,
    pub missing: Missing,
    pub max_robots: usize,
    pub ready_timeout: f64,
    #[serde(default)]
    pub physics_priority: Priority,
    /// How swarm-agent robots are woken (other programs: by socket).
    #[serde(default)]
    pub wake: Wake,
}

/// The `[runtime]` section, checked.
pub(super) fn check_runtime(
    ck: &Checker,
    rt: &RuntimeSection,
    robots: i64,
    over: &Overrides,
) -> Result<RuntimeSettings, InputError> {
    let max_robots = match rt.max_robots {
        Some(m) if m < robots => {
            return Err(ck.err(
                &["runtime", "max_robots"],
                format!(
                    "`runtime.max_robots` ({m}) is below `run.robots` ({robots}): the services must fit every robot"
                ),
            ));
        }
        Some(m) if m > MAX_RUN_ROBOTS as i64 => {
            let most = format!("`runtime.max_robots` is at most {MAX_RUN_ROBOTS} ({MAX_ROBOTS} on this machine)");
            return Err(ck.err(&["runtime", "max_robots"], most));
        }
        Some(m) => m as usize,
        None => robots as usize,
    };
    let deadline_ms = ck.positive(&["runtime", "deadline_ms"], rt.deadline_ms.unwrap_or(100.0))?;
    if deadline_ms > 3_600_000.0 {
        return Err(ck.err(&["runtime", "deadline_ms"], "`runtime.deadline_ms` is at most an hour (3600000)"));
    }
    let ready_timeout = ck.positive(&["runtime", "ready_timeout_s"], rt.ready_timeout_s.unwrap_or(60.0))?;
    if ready_timeout > 86_400.0 {
        return Err(ck.err(&["runtime", "ready_timeout_s"], "`runtime.ready_timeout_s` is at most a day (86400)"));
    }
    let mode = over.mode.or(rt.mode).unwrap_or_default();
    Ok(RuntimeSettings {
        mode,
        deadline: deadline_ms / 1000.0,
        missing: rt.missing.unwrap_or_default(),
        max_robots,
        ready_timeout,
        physics_priority: rt.physics_priority.unwrap_or_default(),
        wake: over.wake.or(rt.wake).unwrap_or_default(),
    })
}

/// Hosts that run some of the robots (`swarm host` daemons), and the key
/// file the run signs its offer with. Empty: every robot runs here.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, Deserialize)]
pub struct Hosts {
    pub endpoints: Vec<String>,
    pub key: Option<PathBuf>,
}

/// Where robot `slot` runs among this machine and `hosts` others: `None`
/// here, `Some(k)` on host `k` (0 = the first given). Slot `s` goes to place
/// `s mod (1 + hosts)` of this machine followed by the hosts in order, so
/// three places split 32 robots 11/11/10, and a robot a scenario adds goes
/// by the same rule.
pub fn place(slot: usize, hosts: usize) -> Option<usize> {
    match slot % (1 + hosts) {
        0 => None,
        k => Some(k - 1),
    }
}

/// Of slots `0..n`, those that run on this machine.
pub fn robots_here(n: usize, hosts: usize) -> usize {
    n.div_ceil(1 + hosts)
}

/// Slots `0..n` that go to host `k`.
pub fn slots_of(k: usize, hosts: usize, n: usize) -> Vec<usize> {
    (0..n).filter(|&s| place(s, hosts) == Some(k)).collect()
}

/// `[runtime] hosts` and `host_key` (the command line's `--hosts` and
/// `--host-key` replace them). The key file is resolved relative to the
/// config; with hosts it is required.
pub(super) fn check_hosts(
    ck: &Checker,
    rt: &RuntimeSection,
    base: &Path,
    over: &Overrides,
) -> Result<Hosts, InputError> {
    if let Some(list) = &rt.hosts {
        for (i, e) in list.iter().enumerate() {
            check_endpoint(e)
                .map_err(|why| ck.err(&["runtime", "hosts", &i.to_string()], format!("`runtime.hosts`: {why}")))?;
        }
    }
    let endpoints = match &over.hosts {
        Some(h) => h.clone(),
        None => rt.hosts.clone().unwrap_or_default(),
    };
    let key = match (&over.host_key, &rt.host_key) {
        (Some(k), _) => Some(k.clone()),
        (None, Some(k)) => Some(base.join(k)),
        (None, None) => None,
    };
    if !endpoints.is_empty() && key.is_none() {
        let why = "robots on other hosts need the hosts' key: `[runtime] host_key = \"FILE\"` or `--host-key FILE` (the file `swarm host --key FILE` made)";
        return Err(match rt.hosts {
            Some(_) => ck.err(&["runtime", "hosts"], why),
            None => InputError::new(Some(ck.file), why),
        });
    }
    Ok(Hosts { endpoints, key })
}

/// An endpoint this build does not speak (not `tcp/HOST:PORT`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{endpoint:?} is not an endpoint: write tcp/HOST:PORT, like tcp/127.0.0.1:7447")]
pub struct EndpointError {
    pub endpoint: String,
}

/// Whether `s` is an endpoint this build speaks: `tcp/HOST:PORT`.
pub fn check_endpoint(s: &str) -> Result<(), EndpointError> {
    let bad = || EndpointError { endpoint: s.to_string() };
    let addr = s.strip_prefix("tcp/").ok_or_else(bad)?;
    let port = addr.rsplit_once(':').map(|(h, p)| (h, p.parse::<u16>()));
    match port {
        Some((h, Ok(p))) if !h.is_empty() && p > 0 && !addr.contains(['/', '#', '?', ' ']) => Ok(()),
        _ => Err(bad()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_tcp_host_port() {
        assert!(check_endpoint("tcp/127.0.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/robot-7.lab:9000").is_ok());
        for bad in ["127.0.0.1:7447", "udp/1.2.3.4:5", "tcp/1.2.3.4", "tcp/:80", "tcp/h:0", "tcp/h:99999", "tcp/a/b:1"]
        {
            assert!(check_endpoint(bad).unwrap_err().to_string().contains("tcp/HOST:PORT"), "{bad}");
        }
    }
}
