//! The one loop both executors run: the scenario at each tick boundary, the
//! core's tick through the executor, then the observer.

use crate::config::Experiment;
use crate::driver::{Driver, EventRecord, EventStats, Processes, Stage};
use crate::observer::{Seen, Summary};
use crate::planner::Planner;
use crate::scenario::{Event, Live, Scenario, Trigger};
use crate::watch::Watch;
use swarm_core::latency::HopStats;
use swarm_core::metrics::GroupFinder;
use swarm_core::tick::{Exchange, Swarm, Tick};

/// An executor: how one tick's senses and commands travel (the core's
/// [`Exchange`]) and how a scenario's process side is carried out
/// ([`Processes`]), plus the few moments of a run where the physics process
/// has work of its own. [`drive`] is the one loop both executors run.
pub trait Executor: Exchange + Processes {
    /// The scenario has acted at this tick boundary (`stopping`: it asked
    /// for the run to end). Physics sends its requests and, in lockstep,
    /// waits for robots that are starting. True ends the run here.
    fn prepare(&mut self, _swarm: &mut Swarm, _stopping: bool) -> Result<bool, Self::Error> {
        Ok(false)
    }

    /// Asked to stop already (a signal while the robots started): the run
    /// ends before its first tick.
    fn stopped(&self) -> bool {
        false
    }

    /// The scenario events whose latency window is open this tick (indices
    /// into the driver's stats), of `events` so far.
    fn windows(&mut self, _active: &[usize], _events: usize) {}

    /// Process faults confirmed since the last call: (event stat, seconds
    /// from the fault to the supervisor knowing).
    fn detections(&mut self) -> Vec<(usize, f64)> {
        Vec::new()
    }

    /// The tick loop has ended: last confirmations, robots told to stop.
    fn finish(&mut self, _swarm: &mut Swarm) -> Result<(), Self::Error> {
        Ok(())
    }

    /// The control loop's latency inside scenario event `stat`'s window.
    fn event_loop_us(&self, _stat: usize) -> Option<HopStats> {
        None
    }

    /// The loop has reached `mark` in this tick (physics times its phases
    /// with these; the in-process executor has no use for them).
    fn mark(&mut self, _mark: Mark) {}

    /// The control loop's latency since the last call, for a person
    /// watching (`--serve`): None where there is no loop to time (in
    /// process) or nothing was recorded since.
    fn recent_loop_us(&mut self) -> Option<HopStats> {
        None
    }
}

/// The moments of a tick outside the core's tick that an executor may time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// The core's tick is done: commands applied, the world stepped.
    Ticked,
    /// The observer has seen the tick (metrics, recording).
    Observed,
}

/// How a driven run ended.
pub struct Driven {
    pub summary: Summary,
    /// Whether it was stopped before its duration (a scenario's stop, a
    /// signal, nobody left).
    pub stopped: bool,
    /// The scenario's event history (also in the run directory's events.csv).
    pub records: Vec<EventRecord>,
}

/// A person at the tick boundary (`swarm sim --serve`, `swarm run --serve`): the loop asks it for
/// the events that take effect now, which go through the scenario's
/// [`Driver`] like scripted ones, and shows it each tick's state. It may
/// sleep on its own clock (pacing) but never waits for anyone else.
pub trait Hook {
    /// Before tick `tick` (at `time`): the events to fire now. The loop sets
    /// their `at` to `time`.
    fn boundary(&mut self, tick: u64, time: f64) -> Vec<Event>;
    /// The tick's state, after the observer saw it.
    fn shown(&mut self, shown: Shown<'_>);
}

/// What a [`Hook`] is shown after each tick.
pub struct Shown<'a> {
    pub seen: &'a Seen<'a>,
    /// The observer's figures (inline observer only).
    pub live: Option<&'a Live>,
    /// Per slot: freezes in force (a frozen robot is not asked).
    pub frozen: &'a [u32],
    /// The executor's [`Executor::recent_loop_us`], asked only when wanted.
    pub loop_us: &'a mut dyn FnMut() -> Option<HopStats>,
}

/// Runs `exp` from `swarm` (at tick 0) to its end: the scenario at each tick
/// boundary, the tick through `exec`, then the observer (metrics and the
/// recording; inline or on its thread, [`Watch`]) and the scenario's
/// conditions. The one loop of both executors.
/// `started` is when the run began (for `wall_s`); `progress` gets the share
/// done now and then.
pub fn drive<X: Executor>(
    exp: &Experiment,
    swarm: &mut Swarm,
    exec: &mut X,
    watch: &mut Watch,
    started: std::time::Instant,
    progress: impl FnMut(f64),
) -> Result<Driven, X::Error> {
    drive_with(exp, swarm, exec, watch, None, started, progress)
}

/// The scenario's side of a tick boundary: a person's actions (`hook`),
/// the events due, what the executor learnt; the events in force marked in
/// `active`. True when the run ends here.
fn scenario_boundary<'h, X: Executor>(
    d: &mut Driver,
    hook: Option<&mut (dyn Hook + 'h)>,
    swarm: &mut Swarm,
    exec: &mut X,
    exp: &Experiment,
    live: Option<Live>,
    windows: &mut OpenWindows,
) -> Result<bool, X::Error> {
    let now = swarm.tick;
    if let Some(h) = hook {
        for mut e in h.boundary(now, swarm.time()) {
            e.trigger = Trigger::At(swarm.time());
            d.inject(e);
        }
    }
    d.before_tick(&mut Stage { swarm, procs: exec }, now, exp, live.as_ref());
    let end = exec.prepare(swarm, d.stopped())?;
    for (stat, s) in exec.detections() {
        d.detected(stat, s);
    }
    if d.stopped() || end {
        return Ok(true);
    }
    exec.windows(windows.update(&d.stats, swarm.time()), d.stats.len());
    Ok(false)
}

/// The scenario events whose latency window is open. A window is fixed when
/// its event fires (`[start, end)`, the start that tick), so one that has
/// closed never opens again: each boundary looks at the open ones and the
/// new ones alone, not at every event so far.
#[derive(Default)]
struct OpenWindows {
    /// Events looked at so far (`stats[..seen]`).
    seen: usize,
    /// Those of them whose window is open, in order.
    open: Vec<usize>,
}

impl OpenWindows {
    fn update(&mut self, stats: &[EventStats], t: f64) -> &[usize] {
        self.open.extend(self.seen..stats.len());
        self.seen = stats.len();
        self.open.retain(|&i| stats[i].in_window(t));
        &self.open
    }
}

/// [`drive`], with a person at the tick boundary ([`Hook`]); a run with one
/// has a scenario driver even without a scenario.
pub fn drive_with<X: Executor>(
    exp: &Experiment,
    swarm: &mut Swarm,
    exec: &mut X,
    watch: &mut Watch,
    mut hook: Option<&mut dyn Hook>,
    started: std::time::Instant,
    mut progress: impl FnMut(f64),
) -> Result<Driven, X::Error> {
    let mut tick = Tick::new(&swarm.setup);
    let scenario = match (&exp.scenario, &hook) {
        (Some(sc), _) => Some(sc.clone()),
        (None, Some(_)) => Some(Scenario::empty()),
        (None, None) => None,
    };
    let mut driver = scenario.map(|sc| Driver::new(sc, exp));
    // The assignment baseline's central planner (no other law has one).
    let mut planner = Planner::new(exp);
    if let Some(p) = &mut planner {
        p.start(swarm, &exp.formation.shapes);
    }
    let ticks = exp.ticks();
    let every = (ticks / 100).max(1);
    let mut windows = OpenWindows::default();
    let mut group_finder = GroupFinder::default();
    let mut stopped = exec.stopped();
    while swarm.tick < ticks && !stopped {
        if let Some(d) = &mut driver
            && scenario_boundary(d, hook.as_deref_mut(), swarm, exec, exp, watch.live(), &mut windows)?
        {
            stopped = true;
            break;
        }
        if let Some(p) = &mut planner {
            p.boundary(swarm, driver.as_ref().map_or(&exp.formation.shapes, |d| &d.shapes));
        }
        let target = swarm.setup.target_at(swarm.tick);
        stopped |= tick.run(swarm, exec)?;
        exec.mark(Mark::Ticked);
        // Nobody left to run (and no scenario to bring anyone): end here
        // rather than tick an empty world.
        stopped |= driver.is_none() && swarm.world.live_count() == 0;
        let time = swarm.time();
        let reference = swarm.setup.reference.as_ref().map(|r| r.sample(time));
        let last = swarm.tick == ticks || stopped;
        let hoods = tick.hoods();
        let groups = group_finder.groups(&swarm.world, hoods, &swarm.faults);
        let seen = Seen {
            tick: swarm.tick,
            time,
            world: &swarm.world,
            broadcasts: &swarm.broadcasts,
            contacts: &hoods.contacts,
            nearest: &hoods.nearest,
            groups,
            target,
            reference: reference.as_ref(),
            shapes: driver.as_ref().map_or(&exp.formation.shapes, |d| &d.shapes),
            last,
        };
        watch.observe(exp, &seen);
        if let Some(h) = hook.as_deref_mut() {
            let live = watch.live();
            h.shown(Shown {
                seen: &seen,
                live: live.as_ref(),
                frozen: &swarm.frozen,
                loop_us: &mut || exec.recent_loop_us(),
            });
        }
        exec.mark(Mark::Observed);
        if let Some(d) = &mut driver {
            for (stat, s) in exec.detections() {
                d.detected(stat, s);
            }
        }
        if swarm.tick.is_multiple_of(every) {
            progress(swarm.tick as f64 / ticks as f64);
        }
    }
    exec.finish(swarm)?;
    let c = &swarm.counters;
    let counters = (c.invalid_commands, c.neighbour_overflow);
    let wall = started.elapsed().as_secs_f64();
    let obs = watch.settle();
    obs.close();
    let mut summary = obs.summary(exp, swarm.tick, swarm.time(), &swarm.world, counters, wall);
    summary.planner = planner.map(|p| p.stats());
    let mut records = Vec::new();
    if let Some(mut d) = driver {
        for (stat, s) in exec.detections() {
            d.detected(stat, s);
        }
        obs.write_events(&d.records);
        let study = *d.study();
        for s in &mut d.stats {
            s.judge(&obs.samples, &study);
        }
        summary.events = d.stats;
        for (i, e) in summary.events.iter_mut().enumerate() {
            e.loop_us = exec.event_loop_us(i);
        }
        summary.robots_added = d.added;
        summary.robots_killed = d.killed;
        records = d.records;
    }
    Ok(Driven { summary, stopped, records })
}
