//! The run's agent processes: how one is started, which is which, and the
//! pools of standby processes joining robots come from (one pool per robot
//! program: a slot's program is fixed, see `config::agents`). Joins take the
//! slots after the last one started, in order, so each standby is told the
//! slot it will most likely take (`--slot`) and opens its topics while it
//! waits: its activation then only hands it the token and heading.

use super::Misbehaviour;
use super::programs::Resolved;
use super::stderr::{Keeper, SlotCell};
use std::collections::HashMap;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use swarm_experiment::config::Wake;
use swarm_transport::{Activation, RobotNodes, Secret, robot_seed};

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
    /// The run's seed: each robot is handed its own (`robot_seed`) on stdin.
    pub seed: u64,
    /// Robots on other hosts (started there, by physics' orders).
    pub hosts: Option<&'a super::hosts::HostRun>,
    /// Keeps each process's stderr in the run directory (`None`: inherited).
    pub stderr: Option<Keeper>,
}

/// A process just started, and the cell its stderr's keeper learns its
/// slot from.
struct Spawned {
    child: std::process::Child,
    slot: SlotCell,
}

impl Launcher<'_> {
    /// The program slot `slot` runs.
    pub fn program_of(&self, slot: usize) -> usize {
        self.slot_program.get(slot).copied().unwrap_or(0)
    }

    /// An agent process of `program` (for `slot`, if it is to misbehave):
    /// it opens its node, then waits for its activation on stdin. Every
    /// program is started alike: its own words, then swarm-agent's flags
    /// (and `--slot` for a standby that prepares `prepared`'s topics).
    fn spawn(&self, program: usize, slot: Option<usize>, prepared: Option<usize>) -> std::io::Result<Spawned> {
        let p = &self.programs[program];
        let mut a = Command::new(&p.exe);
        a.arg0(&p.argv0).args(&p.args).arg("--spec").arg(self.spec);
        if let Some(m) = slot.and_then(|slot| self.misbehave.iter().find(|m| m.slot == slot)) {
            a.args(["--misbehave", &m.what]);
        }
        a.args(["--prefix", self.prefix, "--root", self.root, "--parent", self.parent]);
        if let Some(p) = prepared {
            a.args(["--slot", &p.to_string()]);
        }
        if p.wake == Wake::Semaphore {
            a.args(["--wake", "semaphore"]);
        }
        a.process_group(self.pgid as i32).stdin(Stdio::piped()).stdout(Stdio::null());
        if self.stderr.is_some() {
            a.stderr(Stdio::piped());
        }
        let mut child = a.spawn()?;
        let cell = SlotCell::default();
        if let Some(slot) = slot {
            cell.tell(slot);
        }
        if let (Some(keeper), Some(pipe)) = (&self.stderr, child.stderr.take())
            && let Err(e) = keeper.keep(child.id(), pipe, &cell)
        {
            eprintln!("the stderr of process {} is not kept: {e}", child.id());
        }
        Ok(Spawned { child, slot: cell })
    }

    /// Whether a standby may prepare `slot` for a join: a slot that will run
    /// `program` here, as a well-behaved robot (a misbehaving one is
    /// started for its slot).
    fn preparable(&self, slot: usize, program: usize) -> bool {
        slot < self.slot_program.len()
            && self.program_of(slot) == program
            && !self.misbehave.iter().any(|m| m.slot == slot)
            && self.hosts.is_none_or(|h| h.host_of(slot).is_none())
    }

    /// What robot `slot` is told on stdin: its slot, heading, seed and token.
    fn activation(&self, slot: usize, heading: f64) -> String {
        let seed = robot_seed(self.seed, slot);
        Activation { slot, heading, seed, token: self.secret.token(slot) }.line()
    }
}

/// Which standby (by index) takes `slot`, given the slot each prepared: the
/// one that prepared it, else one that prepared none, else the one whose
/// slot is furthest off (a join is least likely to want that one soon, and
/// the next top-up prepares it again).
fn pick(prepared: impl Iterator<Item = Option<usize>>, slot: usize) -> Option<usize> {
    let rank = |p: Option<usize>| match p {
        Some(p) if p == slot => (2, 0),
        None => (1, 0),
        Some(p) => (0, p),
    };
    prepared.map(rank).enumerate().max_by_key(|&(k, r)| (r, std::cmp::Reverse(k))).map(|(k, _)| k)
}

/// What a child process of the run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Proc {
    Physics,
    Robot(usize),
    /// Of the program (by index).
    Standby(usize),
}

/// A started process waiting for its activation on stdin.
pub struct Standby {
    pid: u32,
    stdin: std::process::ChildStdin,
    /// The slot whose topics it opened, the one a join will likely give it.
    prepared: Option<usize>,
    /// Told the slot it is given, for its stderr's file.
    slot: SlotCell,
}

/// The run's processes, each robot's current one, and the standby pool.
pub struct Robots {
    pub children: HashMap<u32, Proc>,
    pub pid_of: HashMap<usize, u32>,
    /// Per program: its standby processes, and how many it keeps.
    pub pool: Vec<Vec<Standby>>,
    pub pool_target: Vec<usize>,
    pub spawned: usize,
    pub robot_processes: usize,
    /// Of those, by program.
    pub by_program: Vec<usize>,
    /// By pid: the iceoryx2 node (raw id) an admitted robot process reported.
    pub node_of: HashMap<u32, RobotNodes>,
    /// The slot after the highest one a process was started for: the next
    /// join's (the world's bodies are appended, never reused).
    next_join: usize,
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
            next_join: 0,
        }
    }

    /// Gives `slot` a process: a standby one if there is one (the one that
    /// prepared `slot`, else the one whose prepared slot is furthest off,
    /// which opens `slot`'s topics instead), else a new one.
    pub fn start(&mut self, launcher: &Launcher, slot: usize, heading: f64) -> std::io::Result<()> {
        use std::io::Write;
        let misbehaves = launcher.misbehave.iter().any(|m| m.slot == slot);
        let line = launcher.activation(slot, heading);
        let program = launcher.program_of(slot);
        self.next_join = self.next_join.max(slot + 1);
        let mut standby = None;
        while !misbehaves && standby.is_none() {
            let pool = &mut self.pool[program];
            let Some(k) = pick(pool.iter().map(|s| s.prepared), slot) else { break };
            let mut s = pool.swap_remove(k);
            // A standby that died meanwhile fails the write: take the next.
            let told = s.stdin.write_all(line.as_bytes()).and_then(|_| s.stdin.flush());
            if told.is_ok() {
                s.slot.tell(slot);
            }
            standby = told.is_ok().then_some(s.pid);
        }
        let pid = match standby {
            Some(pid) => pid,
            None => {
                let Spawned { mut child, .. } = launcher.spawn(program, Some(slot), None)?;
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

    /// The first slot from the next join's on that `program` will run here
    /// and no standby has prepared yet.
    fn to_prepare(&self, launcher: &Launcher, program: usize) -> Option<usize> {
        let taken = |slot: usize| self.pool.iter().flatten().any(|s| s.prepared == Some(slot));
        (self.next_join..launcher.slot_program.len()).find(|&slot| launcher.preparable(slot, program) && !taken(slot))
    }

    /// Tops the standby pools up by at most `most` processes.
    pub fn refill(&mut self, launcher: &Launcher, most: usize) {
        for _ in 0..most {
            let Some(program) = self.shortest() else { break };
            let prepared = self.to_prepare(launcher, program);
            match launcher.spawn(program, None, prepared) {
                Ok(Spawned { mut child, slot }) => {
                    self.spawned += 1;
                    self.children.insert(child.id(), Proc::Standby(program));
                    let stdin = child.stdin.take().expect("piped");
                    self.pool[program].push(Standby { pid: child.id(), stdin, prepared, slot });
                }
                Err(e) => {
                    eprintln!("a standby process of {} could not start: {e}", launcher.programs[program].shown);
                    self.pool_target[program] = self.pool[program].len();
                }
            }
        }
    }

    /// Physics admitted robot `slot`, whose process says it is `pid` with
    /// nodes `node`: kept while `pid` is that robot's process. Returns the
    /// slot's process (the one started, whatever pid it reports: a
    /// wrapper's child says its own).
    pub fn admitted(&mut self, slot: usize, pid: u32, node: RobotNodes) -> Option<u32> {
        if self.children.get(&pid) == Some(&Proc::Robot(slot)) {
            self.node_of.insert(pid, node);
        }
        self.pid_of.get(&slot).copied()
    }

    /// A child ended: what it was, and for a standby, whether it had
    /// prepared a slot (its node holds that slot's sense subscriber until
    /// it is cleaned).
    pub fn exited(&mut self, pid: u32) -> Option<(Proc, bool)> {
        let what = self.children.remove(&pid)?;
        let mut prepared = false;
        match what {
            Proc::Robot(slot) if self.pid_of.get(&slot) == Some(&pid) => {
                self.pid_of.remove(&slot);
            }
            Proc::Standby(_) => {
                for pool in &mut self.pool {
                    prepared |= pool.iter().any(|s| s.pid == pid && s.prepared.is_some());
                    pool.retain(|s| s.pid != pid);
                }
            }
            _ => {}
        }
        Some((what, prepared))
    }
}

#[cfg(test)]
mod tests {
    use super::pick;

    /// A join takes the standby that opened its slot's topics; a
    /// restart (an earlier slot) one that opened none, else the one whose
    /// slot a join will want last.
    #[test]
    fn a_join_takes_the_standby_that_prepared_its_slot() {
        let pool = [Some(12), Some(10), None, Some(11)];
        assert_eq!(pick(pool.into_iter(), 10), Some(1));
        assert_eq!(pick(pool.into_iter(), 11), Some(3));
        assert_eq!(pick(pool.into_iter(), 3), Some(2), "a restart: the unprepared one");
        assert_eq!(pick([Some(12), Some(10), Some(11)].into_iter(), 3), Some(0), "else the furthest slot");
        assert_eq!(pick([None, None].into_iter(), 5), Some(0));
        assert_eq!(pick(std::iter::empty(), 5), None);
    }
}
