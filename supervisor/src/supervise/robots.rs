//! The run's agent processes: how one is started, which is which, and the
//! pools of standby processes joining robots come from (one pool per robot
//! program: a slot's program is fixed, see `config::agents`).

use super::Misbehaviour;
use super::programs::Resolved;
use std::collections::HashMap;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use swarm_transport::{Activation, Secret};

/// Standby processes kept ready while a scenario may add or restart robots.
pub const POOL: usize = 8;

/// How an agent process is started.
pub struct Launcher<'a> {
    /// The run's robot programs, and each slot's (an index into them).
    pub programs: &'a [Resolved],
    pub slot_program: &'a [usize],
    pub spec: &'a Path,
    pub prefix: &'a str,
    pub root: &'a str,
    pub parent: &'a str,
    pub pgid: u32,
    pub misbehave: &'a [Misbehaviour],
    /// The run's secret: each robot is handed its slot's token on stdin.
    pub secret: Secret,
    /// Robots on other hosts: their relays are started here instead.
    pub hosts: Option<&'a super::hosts::HostRun>,
    pub files: &'a Path,
    pub ready_timeout_ms: u64,
}

impl Launcher<'_> {
    /// The program slot `slot` runs.
    pub fn program_of(&self, slot: usize) -> usize {
        self.slot_program.get(slot).copied().unwrap_or(0)
    }

    /// An agent process of `program` (for `slot`, if it is to misbehave):
    /// it opens its ports, then waits for its activation on stdin. Every
    /// program is started alike: its own words, then swarm-agent's flags.
    /// A robot on another host is started here as its relay.
    fn spawn(&self, program: usize, slot: Option<usize>) -> std::io::Result<std::process::Child> {
        if let Some((h, host)) = self.hosts.zip(slot).and_then(|(h, s)| Some((h, h.host_of(s)?))) {
            // A remote robot's stand-in here: its relay.
            return Command::new(&h.relay)
                .args(["--host", host, "--run", &h.run, "--prefix", self.prefix, "--root", self.root])
                .args(["--parent", self.parent, "--ready-timeout-ms", &self.ready_timeout_ms.to_string()])
                .arg("--files")
                .arg(self.files)
                .process_group(self.pgid as i32)
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .spawn();
        }
        let p = &self.programs[program];
        let mut a = Command::new(&p.exe);
        a.arg0(&p.argv0).args(&p.args).arg("--spec").arg(self.spec);
        if let Some(m) = slot.and_then(|slot| self.misbehave.iter().find(|m| m.slot == slot)) {
            a.args(["--misbehave", &m.what]);
        }
        a.args(["--prefix", self.prefix, "--root", self.root, "--parent", self.parent])
            .process_group(self.pgid as i32)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
    }

    /// What robot `slot` is told on stdin: its slot, heading and token.
    fn activation(&self, slot: usize, heading: f64) -> String {
        Activation { slot, heading, token: self.secret.token(slot) }.line()
    }
}

/// What a child process of the run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Proc {
    Physics,
    Robot(usize),
    Standby,
}

/// The run's processes, each robot's current one, and the standby pool.
pub struct Robots {
    pub children: HashMap<u32, Proc>,
    pub pid_of: HashMap<usize, u32>,
    /// Per program: its standby processes, and how many it keeps.
    pub pool: Vec<Vec<(u32, std::process::ChildStdin)>>,
    pub pool_target: Vec<usize>,
    pub spawned: usize,
    pub robot_processes: usize,
    /// Of those, by program.
    pub by_program: Vec<usize>,
    /// By pid: the iceoryx2 node (raw id) an admitted robot process reported.
    pub node_of: HashMap<u32, u128>,
}

impl Robots {
    pub fn new(physics: u32, programs: usize) -> Robots {
        Robots {
            children: HashMap::from([(physics, Proc::Physics)]),
            pid_of: HashMap::new(),
            pool: (0..programs).map(|_| Vec::new()).collect(),
            pool_target: vec![0; programs],
            spawned: 1,
            robot_processes: 0,
            by_program: vec![0; programs],
            node_of: HashMap::new(),
        }
    }

    /// Gives `slot` a process: a standby one if there is one (it only opens
    /// its own topics), else a new one.
    pub fn start(&mut self, launcher: &Launcher, slot: usize, heading: f64) -> std::io::Result<()> {
        use std::io::Write;
        // A remote robot's relay is started for its slot (a standby process is an agent).
        let misbehaves = launcher.misbehave.iter().any(|m| m.slot == slot)
            || launcher.hosts.is_some_and(|h| h.host_of(slot).is_some());
        let line = launcher.activation(slot, heading);
        let program = launcher.program_of(slot);
        let mut standby = None;
        while !misbehaves
            && standby.is_none()
            && let Some((pid, mut stdin)) = self.pool[program].pop()
        {
            // A standby that died meanwhile fails the write: take the next.
            let told = stdin.write_all(line.as_bytes()).and_then(|_| stdin.flush());
            standby = told.is_ok().then_some(pid);
        }
        let pid = match standby {
            Some(pid) => pid,
            None => {
                let mut child = launcher.spawn(program, Some(slot))?;
                self.spawned += 1;
                // Dropped after the line: the agent reads one line only.
                let mut stdin = child.stdin.take().expect("piped");
                if let Err(e) = stdin.write_all(line.as_bytes()) {
                    // It will not start as the robot: it is reaped as one that ended.
                    eprintln!("robot {slot}: its process did not take its activation: {e}");
                }
                child.id()
            }
        };
        self.children.insert(pid, Proc::Robot(slot));
        self.pid_of.insert(slot, pid);
        self.robot_processes += 1;
        self.by_program[program] += 1;
        Ok(())
    }

    /// Starts a restarted robot's new process; false if it could not.
    pub fn restart(&mut self, launcher: &Launcher, slot: usize, heading: f64) -> bool {
        match self.start(launcher, slot, heading) {
            Ok(()) => true,
            Err(e) => {
                eprintln!("robot {slot} could not restart: {e}");
                false
            }
        }
    }

    /// Keeps `total` standby processes, shared among the programs in
    /// proportion to `quotas` (at least one for each that runs).
    pub fn set_pool(&mut self, total: usize, quotas: &[usize]) {
        let robots: usize = quotas.iter().sum::<usize>().max(1);
        for (t, &q) in self.pool_target.iter_mut().zip(quotas) {
            *t = if total == 0 || q == 0 { 0 } else { (total * q).div_ceil(robots) };
        }
    }

    /// The program whose standby pool is furthest below its size, if any is.
    fn shortest(&self) -> Option<usize> {
        (0..self.pool.len())
            .filter(|&p| self.pool[p].len() < self.pool_target[p])
            .max_by_key(|&p| (self.pool_target[p] - self.pool[p].len(), std::cmp::Reverse(p)))
    }

    /// A standby pool is short of its size.
    pub fn short(&self) -> bool {
        self.shortest().is_some()
    }

    /// Tops the standby pools up by at most `most` processes.
    pub fn refill(&mut self, launcher: &Launcher, most: usize) {
        for _ in 0..most {
            let Some(program) = self.shortest() else { break };
            match launcher.spawn(program, None) {
                Ok(mut child) => {
                    self.spawned += 1;
                    self.children.insert(child.id(), Proc::Standby);
                    let stdin = child.stdin.take().expect("piped");
                    self.pool[program].push((child.id(), stdin));
                }
                Err(e) => {
                    eprintln!("a standby process of {} could not start: {e}", launcher.programs[program].shown);
                    self.pool_target[program] = self.pool[program].len();
                }
            }
        }
    }

    /// Physics admitted robot `slot`'s process `pid`, whose node is `node`:
    /// kept while `pid` is that robot's process.
    pub fn admitted(&mut self, slot: usize, pid: u32, node: u128) {
        if self.children.get(&pid) == Some(&Proc::Robot(slot)) {
            self.node_of.insert(pid, node);
        }
    }

    /// A child ended: what it was.
    pub fn exited(&mut self, pid: u32) -> Option<Proc> {
        let what = self.children.remove(&pid)?;
        match what {
            Proc::Robot(slot) if self.pid_of.get(&slot) == Some(&pid) => {
                self.pid_of.remove(&slot);
            }
            Proc::Standby => self.pool.iter_mut().for_each(|pool| pool.retain(|(p, _)| *p != pid)),
            _ => {}
        }
        Some(what)
    }
}
