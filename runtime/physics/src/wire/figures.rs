//! What the exchange measures while the run goes: its counters, the control
//! loop's latency (per hop, inside and outside scenario events, per metric
//! sample, since a person last looked), joins, the realtime schedule's slips
//! and where each tick's time goes. Read once the run has ended.

use crate::EventWindows;
use crate::phases::Phases;
use crate::series::LoopSeries;
use std::time::Instant;
use swarm_core::latency::{Durations, Hop, HopStats, Latency};
use swarm_experiment::config::Experiment;

/// Counters of the exchange.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tally {
    /// Commands that came after their tick's deadline.
    pub late: u64,
    /// Robots whose process ended that the scenario did not end.
    pub lost: u64,
    /// Control messages of an unknown kind, and commands that said neither
    /// tick nor ready.
    pub malformed: u64,
    /// Commands and READYs from processes that are not the slot's robot.
    pub rejected: u64,
}

/// What the exchange's own work for each kind of robot costs physics, on
/// the loop's thread's CPU clock: a robot of this machine (its sense written
/// into its iceoryx2 sample, its wake-up, its command read) and one on a
/// host (its sense written into its host's frame, the frames sealed, sent,
/// opened), ns. The senses' neighbours are built inside either. The CPU
/// clock is a system call, read at the phases' edges only: each send is
/// timed on the monotonic clock (vDSO, no system call), and the send
/// phase's CPU is split between the kinds by their sends' share of its
/// time (a clock read around every send cost it a system call each way,
/// and each made the work after it slower than it is).
#[derive(Clone, Copy, Debug, Default)]
pub struct ExchangeCost {
    /// Sends of each kind.
    pub local: Sends,
    pub remote: Sends,
    /// The send phases (a tick's start -> its gather's), their thread CPU
    /// (less [`ExchangeCost::clock_ns`] each) and wall time.
    pub send_cpu_ns: u64,
    pub send_wall_ns: u64,
    /// The frames sealed and handed to Zenoh (each tick's flush timed,
    /// less [`ExchangeCost::clock_ns`]).
    pub remote_flush_ns: u64,
    /// The hosts' frames opened and their commands taken, within gathers
    /// (each pass that opened frames timed, less [`ExchangeCost::clock_ns`]).
    pub remote_gather_ns: u64,
    /// The gathers' thread CPU: the local reads, wake-ups and the remote part.
    pub gather_cpu_ns: u64,
    /// What an empty timed interval reads on the CPU clock (a system call
    /// on this kind of machine, about 1 µs): taken off each timed interval.
    pub clock_ns: u64,
}

/// The sends of one kind of robot: how many, and their wall time, ns.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sends {
    pub sent: u64,
    pub wall_ns: u64,
}

impl Sends {
    /// A send that took `wall_ns`.
    pub fn count(&mut self, wall_ns: u64) {
        self.sent += 1;
        self.wall_ns += wall_ns;
    }
}

impl ExchangeCost {
    /// The CPU of `kind`'s sends: the send phases' CPU in the share of
    /// their time those sends took, ns.
    pub fn send_ns(&self, kind: &Sends) -> f64 {
        if self.send_wall_ns == 0 {
            return 0.0;
        }
        self.send_cpu_ns as f64 * (kind.wall_ns as f64 / self.send_wall_ns as f64).min(1.0)
    }

    /// Calibrates [`ExchangeCost::clock_ns`]: the median of 65 empty intervals.
    pub fn calibrate(&mut self) {
        let mut d: Vec<u64> = (0..65)
            .map(|_| {
                let a = swarm_transport::sys::thread_cpu_ns();
                swarm_transport::sys::thread_cpu_ns() - a
            })
            .collect();
        d.sort_unstable();
        self.clock_ns = d[32];
    }
}

/// Loop latency while scenario events act and while none do.
#[derive(Default)]
struct Windows {
    scenario: bool,
    active: Vec<usize>,
    per_event: Vec<EventWindow>,
    during: Durations,
    outside: Durations,
}

/// One scenario event's loop latency. A histogram is some 250 KB, so only
/// an open window holds one: a closed window (it never opens again) keeps
/// its figures alone, and a churn of events costs what is open at once, not
/// every event so far.
enum EventWindow {
    /// Not open yet.
    Waiting,
    Open(Box<Durations>),
    Closed(HopStats),
}

impl EventWindow {
    fn stats(&self) -> HopStats {
        match self {
            EventWindow::Waiting => HopStats::default(),
            EventWindow::Open(d) => d.stats(),
            EventWindow::Closed(s) => *s,
        }
    }
}

impl Windows {
    fn record(&mut self, ns: u64) {
        if !self.scenario {
            return;
        }
        if self.active.is_empty() {
            self.outside.record(ns);
        } else {
            self.during.record(ns);
        }
        for &i in &self.active {
            if let EventWindow::Open(d) = &mut self.per_event[i] {
                d.record(ns);
            }
        }
    }

    /// Events `active` (in order) are open now, of `events` so far: those
    /// that were open and are not any more are closed.
    fn open(&mut self, active: &[usize], events: usize) {
        self.per_event.resize_with(events.max(self.per_event.len()), || EventWindow::Waiting);
        for &i in &self.active {
            if active.binary_search(&i).is_err()
                && let EventWindow::Open(d) = &self.per_event[i]
            {
                self.per_event[i] = EventWindow::Closed(d.stats());
            }
        }
        for &i in active {
            if let Some(w @ EventWindow::Waiting) = self.per_event.get_mut(i) {
                *w = EventWindow::Open(Box::default());
            }
        }
        self.active.clear();
        self.active.extend(active.iter().copied().filter(|&i| i < self.per_event.len()));
    }
}

/// One robot program's figures: its robots' behaviour step and control
/// loop, µs, its robots lost and its invalid commands.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct ProgramFigures {
    pub compute_us: HopStats,
    pub loop_us: HopStats,
    pub robots_lost: u64,
    pub invalid_commands: u64,
}

/// The figures of each robot program (`[runtime] agents`; a slot's
/// program is `Agents::assign`'s, as the supervisor starts it): for the
/// operator comparing programs. Physics treats every slot alike otherwise.
/// With one program its compute and loop latencies are the swarm's
/// (`Figures::computed`, `Figures::looped` record both), so they are not
/// recorded twice: [`ByProgram::report`] takes the swarm's.
pub struct ByProgram {
    program_of: Vec<usize>,
    /// Per program, if there are several.
    latencies: Option<Vec<ProgramLatency>>,
    lost: Vec<u64>,
}

/// One program's compute and loop latency.
#[derive(Default)]
struct ProgramLatency {
    compute: Durations,
    looped: Durations,
}

impl ByProgram {
    fn new(exp: &Experiment) -> ByProgram {
        let n = exp.agents.programs.len().max(1);
        ByProgram {
            program_of: exp.agents.assign(exp.run.robots.max(exp.runtime.max_robots)),
            latencies: (n > 1).then(|| (0..n).map(|_| ProgramLatency::default()).collect()),
            lost: vec![0; n],
        }
    }

    /// The latencies of `slot`'s program, if they are its own (several programs).
    fn latency(&mut self, slot: usize) -> Option<&mut ProgramLatency> {
        let p = self.of(slot);
        self.latencies.as_mut().map(|l| &mut l[p])
    }

    /// The program of `slot` (past the slots assigned: the first, as the
    /// supervisor has it).
    fn of(&self, slot: usize) -> usize {
        self.program_of.get(slot).copied().filter(|&p| p < self.lost.len()).unwrap_or(0)
    }

    /// Each program's figures; `invalid_by_slot`: each slot's invalid
    /// commands; `swarm`: the swarm's latencies (one program's).
    pub fn report(&self, invalid_by_slot: &[u64], swarm: &Latency) -> Vec<ProgramFigures> {
        let mut invalid = vec![0; self.lost.len()];
        for (slot, n) in invalid_by_slot.iter().enumerate() {
            invalid[self.of(slot)] += n;
        }
        (0..self.lost.len())
            .map(|p| {
                let (compute_us, loop_us) = match &self.latencies {
                    Some(l) => (l[p].compute.stats(), l[p].looped.stats()),
                    None => (swarm.stats(Hop::Compute), swarm.stats(Hop::Loop)),
                };
                ProgramFigures { compute_us, loop_us, robots_lost: self.lost[p], invalid_commands: invalid[p] }
            })
            .collect()
    }
}

/// The exchange's figures.
pub struct Figures {
    pub tally: Tally,
    pub latency: Latency,
    /// Of a scenario's `add`: asking for the process -> its first command.
    pub joins: Durations,
    /// Of a join: asking -> its READY read.
    pub joins_ready: Durations,
    windows: Windows,
    /// Where each tick's time goes, and where its misses fall.
    pub phases: Phases,
    /// Loop latency since a person watching last asked (`--serve` only).
    recent: Option<Durations>,
    /// Loop latency per metric sample (`latency.csv`).
    pub series: LoopSeries,
    /// Realtime: ticks whose start slipped the schedule, and by how much
    /// in all, ns.
    pub overruns: u64,
    pub slip_ns: u64,
    /// When the tick loop ended.
    pub loop_end: Option<Instant>,
    /// Senses sent (robot-ticks), and the tick thread's CPU over the loop:
    /// at its start, then its length once it ended, ns.
    pub sent: u64,
    pub loop_cpu_start_ns: u64,
    pub loop_cpu_ns: Option<u64>,
    pub cost: ExchangeCost,
    /// Each thread's CPU when the loop started, s (the Zenoh threads' share
    /// of a remote robot is what they use over the loop).
    pub threads_at_start: std::collections::BTreeMap<String, f64>,
    pub by_program: ByProgram,
}

impl Figures {
    /// Nothing measured yet; `watched`: a person watches (`--serve`), who is
    /// shown the loop's recent latency.
    pub(super) fn new(exp: &Experiment, watched: bool) -> Figures {
        Figures {
            tally: Tally::default(),
            // Every slot the run may have: a join past the table's room would copy it mid-tick.
            latency: Latency::new(exp.run.robots.max(exp.runtime.max_robots)),
            joins: Durations::default(),
            joins_ready: Durations::default(),
            windows: Windows { scenario: exp.scenario.is_some(), ..Windows::default() },
            phases: Phases::default(),
            recent: watched.then(Durations::default),
            series: LoopSeries::new(exp.run.sample_every, exp.run.dt),
            overruns: 0,
            slip_ns: 0,
            loop_end: None,
            sent: 0,
            loop_cpu_start_ns: 0,
            loop_cpu_ns: None,
            cost: ExchangeCost::default(),
            threads_at_start: Default::default(),
            by_program: ByProgram::new(exp),
        }
    }

    /// Robot `slot`'s behaviour step took `ns`.
    pub(super) fn computed(&mut self, slot: usize, ns: u64) {
        self.latency.record(Hop::Compute, ns);
        if let Some(l) = self.by_program.latency(slot) {
            l.compute.record(ns);
        }
    }

    /// Robot `slot` is lost: its process ended without the scenario asking.
    pub(super) fn lost(&mut self, slot: usize) {
        self.tally.lost += 1;
        let p = self.by_program.of(slot);
        self.by_program.lost[p] += 1;
    }

    /// Robot `slot`'s control loop closed after `ns`.
    pub(super) fn looped(&mut self, slot: usize, ns: u64) {
        self.latency.record_loop(slot, ns);
        if let Some(l) = self.by_program.latency(slot) {
            l.looped.record(ns);
        }
        self.windows.record(ns);
        self.series.record(ns);
        if let Some(r) = &mut self.recent {
            r.record(ns);
        }
    }

    /// Whether the run has a scenario (its events have latency windows).
    pub(super) fn scenario(&self) -> bool {
        self.windows.scenario
    }

    /// The scenario events whose window is open (of `events` so far).
    pub(super) fn open_windows(&mut self, active: &[usize], events: usize) {
        self.windows.open(active, events);
    }

    /// The control loop's latency inside event `stat`'s window.
    pub(super) fn event_loop_us(&self, stat: usize) -> Option<HopStats> {
        self.windows.per_event.get(stat).map(EventWindow::stats)
    }

    /// The control loop's latency since the last call (`--serve` only).
    pub(super) fn recent_loop_us(&mut self) -> Option<HopStats> {
        self.recent.as_mut().and_then(Durations::drain)
    }

    /// The figures of the event windows, if the run has a scenario.
    pub fn event_windows(&self) -> Option<EventWindows> {
        let w = &self.windows;
        w.scenario.then(|| EventWindows { during_us: w.during.stats(), outside_us: w.outside.stats() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn experiment(extra: &str) -> Experiment {
        let at = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = format!("[run]\nrobots = 4\nduration = 1\n[formation]\nshape = \"../shapes/triangle.txt\"\n{extra}");
        swarm_experiment::config::parse(&at, &src, &Default::default()).unwrap()
    }

    /// Records compute and loop latencies of every slot, each its own.
    fn recorded(exp: &Experiment) -> Figures {
        let mut f = Figures::new(exp, false);
        for slot in 0..4 {
            f.computed(slot, 1_000 * (slot as u64 + 1));
            f.looped(slot, 10_000 * (slot as u64 + 1));
        }
        f
    }

    /// With one program its latencies are the swarm's (recorded once);
    /// with several, each program's are its own robots', which add up to
    /// the swarm's.
    #[test]
    fn one_programs_latencies_are_the_swarms_and_several_keep_their_own() {
        let one = recorded(&experiment(""));
        let report = one.by_program.report(&[], &one.latency);
        assert_eq!(report.len(), 1);
        assert_eq!(report[0].compute_us, one.latency.stats(Hop::Compute));
        assert_eq!(report[0].loop_us, one.latency.stats(Hop::Loop));
        assert_eq!(report[0].loop_us.count, 4);
        let exp = experiment("[[runtime.agents]]\nprogram = [\"./other\"]\ncount = 1\n");
        let two = recorded(&exp);
        let report = two.by_program.report(&[], &two.latency);
        assert_eq!(report.len(), 2);
        let counts: Vec<u64> = report.iter().map(|p| p.loop_us.count).collect();
        assert_eq!(counts.iter().sum::<u64>(), 4);
        assert_eq!(counts.iter().filter(|&&c| c == 1).count(), 1, "the other program's one robot: {counts:?}");
        assert_eq!(report.iter().map(|p| p.compute_us.count).sum::<u64>(), 4);
        let other = exp.agents.assign(4).iter().position(|&p| p == 0).unwrap();
        let p = report.iter().position(|p| p.loop_us.count == 1).unwrap();
        let want = 10.0 * (other as f64 + 1.0);
        assert!((report[p].loop_us.max - want).abs() < want * 0.01, "its own robot's loop, µs: {:?}", report[p]);
    }

    /// The send phases' CPU goes to each kind in the share of the phases'
    /// time its sends took; what is neither's (the tick's own work between
    /// sends) goes to neither, and no phase timed gives nothing.
    #[test]
    fn the_send_phases_cpu_is_split_by_each_kinds_share_of_their_time() {
        let mut c = ExchangeCost { send_cpu_ns: 10_000, send_wall_ns: 20_000, ..Default::default() };
        for _ in 0..3 {
            c.local.count(4_000);
        }
        c.remote.count(2_000);
        c.remote.count(2_000);
        assert_eq!((c.local.sent, c.remote.sent), (3, 2));
        assert_eq!(c.send_ns(&c.local), 6_000.0);
        assert_eq!(c.send_ns(&c.remote), 2_000.0);
        // A kind's share is at most the whole phase.
        let long = Sends { sent: 1, wall_ns: 50_000 };
        assert_eq!(c.send_ns(&long), 10_000.0);
        assert_eq!(ExchangeCost::default().send_ns(&long), 0.0);
    }
}
