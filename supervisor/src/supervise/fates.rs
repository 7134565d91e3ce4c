//! How the robots' processes ended, as the supervisor sees it: which
//! failed (ended while the run went on and did not ask for it: before
//! their READY, or after it with an error or a signal), and the programs that cannot take
//! part: none of whose processes said READY, every one of which ended
//! while the run went on. The run then stops, and fails (`never_ready`). A
//! process that ends unready once the run is stopping was interrupted
//! starting: no failure, and its program is not judged.

use std::collections::HashSet;

/// A robot process that failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Failure {
    /// `None`: a standby, never given a slot.
    pub slot: Option<usize>,
    pub program: usize,
    pub pid: u32,
    /// Its waitpid status.
    pub status: i32,
    /// Whether its slot said READY while it was its process.
    pub ready: bool,
}

/// What the run knows of its robot processes' ends.
#[derive(Debug)]
pub struct Fates {
    /// Processes whose slot said READY while they were its process.
    ready: HashSet<u32>,
    /// Per program: processes that said READY, and processes that served a
    /// robot and ended before they did while the run went on.
    ready_by_program: Vec<usize>,
    unready_ended: Vec<usize>,
    /// Per program: standby processes that ended on their own.
    standby_failed: Vec<usize>,
    pub failures: Vec<Failure>,
    /// The programs found dead, in order.
    dead: Vec<usize>,
}

impl Fates {
    pub fn new(programs: usize) -> Fates {
        Fates {
            ready: HashSet::new(),
            ready_by_program: vec![0; programs],
            unready_ended: vec![0; programs],
            standby_failed: vec![0; programs],
            failures: Vec::new(),
            dead: Vec::new(),
        }
    }

    /// Process `pid` of `program` said READY (physics admitted its slot).
    pub fn ready(&mut self, pid: u32, program: usize) {
        if self.ready.insert(pid) {
            self.ready_by_program[program] += 1;
        }
    }

    /// Robot `slot`'s process `pid` of `program` ended with `status`, as
    /// `how` says. Returns whether `program` is now dead: none of its
    /// processes said READY, and every one of them has ended.
    pub fn robot_ended(&mut self, slot: usize, program: usize, pid: u32, status: i32, how: Ending) -> bool {
        let ready = self.ready.remove(&pid);
        // A ready robot that exits 0 was told to stop (the run's end, a
        // scenario's `remove`): physics' stop reaches robots before the
        // supervisor sees physics end.
        let failed = match how.running {
            true => !(ready && (how.killed || status == 0)),
            false => ready && !how.killed && status != 0,
        };
        if failed {
            self.failures.push(Failure { slot: Some(slot), program, pid, status, ready });
        }
        if ready || !how.running {
            return false;
        }
        self.unready_ended[program] += 1;
        let dead = self.ready_by_program[program] == 0 && self.unready_ended[program] >= how.started;
        if dead && !self.dead.contains(&program) {
            self.dead.push(program);
        }
        dead
    }

    /// A standby process of `program` ended on its own (before it was
    /// given a slot) while the run went on; returns how many of its
    /// standbys have.
    pub fn standby_ended(&mut self, program: usize, pid: u32, status: i32) -> usize {
        self.failures.push(Failure { slot: None, program, pid, status, ready: false });
        self.standby_failed[program] += 1;
        self.standby_failed[program]
    }

    /// The programs found dead: none of their processes said READY, and
    /// every one ended while the run went on.
    pub fn never_ready(&self) -> &[usize] {
        &self.dead
    }
}

/// How a robot process ended, besides its status.
#[derive(Clone, Copy, Debug)]
pub struct Ending {
    /// The supervisor killed it, as physics asked (a scenario's kill, or
    /// no READY within the ready timeout).
    pub killed: bool,
    /// Physics had not ended, nor been asked to stop.
    pub running: bool,
    /// The processes its program has had serve a robot.
    pub started: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUNNING: Ending = Ending { killed: false, running: true, started: 2 };

    /// A program is dead once every process it started ended without a
    /// READY; one READY keeps it alive, and a scenario's kill of a ready
    /// robot is no failure.
    #[test]
    fn a_program_is_dead_when_every_process_ended_unready() {
        let mut f = Fates::new(2);
        assert!(!f.robot_ended(0, 0, 10, 2 << 8, RUNNING), "one of two");
        assert!(f.robot_ended(2, 0, 12, 2 << 8, RUNNING), "both");
        f.ready(11, 1);
        assert!(!f.robot_ended(1, 1, 11, 9, Ending { killed: true, ..RUNNING }), "a scenario's kill");
        assert!(!f.robot_ended(3, 1, 13, 1 << 8, RUNNING), "its program has said READY");
        f.ready(16, 1);
        assert!(!f.robot_ended(6, 1, 16, 0, RUNNING), "told to stop: no failure");
        assert_eq!(f.never_ready(), [0]);
        let failed: Vec<_> = f.failures.iter().map(|x| (x.slot, x.ready)).collect();
        assert_eq!(failed, [(Some(0), false), (Some(2), false), (Some(3), false)]);
        // Once the run stops, a robot still starting was interrupted (no
        // failure, its program not judged); one that had said READY fails
        // only by a non-zero end.
        let stopping = Ending { running: false, ..RUNNING };
        let mut g = Fates::new(1);
        assert!(!g.robot_ended(0, 0, 30, 1 << 8, stopping));
        assert!(!g.robot_ended(1, 0, 31, 0, Ending { started: 2, ..stopping }));
        assert!(g.never_ready().is_empty() && g.failures.is_empty());
        f.ready(14, 1);
        assert!(!f.robot_ended(4, 1, 14, 0, stopping));
        f.ready(15, 1);
        assert!(!f.robot_ended(5, 1, 15, 11, stopping));
        assert_eq!(f.failures.last().map(|x| (x.slot, x.ready)), Some((Some(5), true)));
        assert_eq!(f.standby_ended(0, 20, 2 << 8), 1);
        assert_eq!(f.failures.last().map(|x| x.slot), Some(None));
    }
}
