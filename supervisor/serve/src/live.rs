//! The tick's side of the live interface: the loop's [`Hook`].

use crate::state::{Applied, Cells, Queued, Shared};
use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Weak};
use swarm_experiment::config::Experiment;
use swarm_experiment::drive::{Hook, Shown};
use swarm_experiment::observer::Seen;
use swarm_experiment::scenario::{Action, Event, Live as Figures, Trigger, write};
use swarm_shape::gray::GrayShape;
use swarm_shape::interpretation::read;

/// The file a live session is written to, in the run directory.
pub const LIVE_SCENARIO: &str = "live-scenario.toml";

/// Frames a second the page is sent, at most.
const FPS: f64 = 30.0;

/// The loop latency the page shows is over this much simulated time.
const LATENCY_WINDOW_S: f64 = 1.0;

/// The loop's [`Hook`] under `--serve`: paces the run, applies queued
/// actions at the boundary, records them, publishes frames.
pub struct Live {
    shared: Arc<Shared>,
    actions: Receiver<Queued>,
    pacer: crate::Pacer,
    /// Scripted events, then every action in the order it took effect.
    seed: Option<u64>,
    log: Vec<Event>,
    path: PathBuf,
    write_error: Option<String>,
    every: u64,
    /// The observer measures coverage only every `sample_every` ticks: the
    /// page is shown the last measured value.
    sample_every: u64,
    coverage: Option<f64>,
    r_avoid: f64,
    shapes: Weak<Vec<GrayShape>>,
    stop: Option<Arc<AtomicBool>>,
    stopping: bool,
    /// The control loop's latency over the last window (`swarm run`): p50,
    /// p99 µs, and the robot-ticks it covers; when the window began.
    loop_us: Option<[f64; 3]>,
    window_from: f64,
}

/// One frame for the page.
#[derive(Serialize)]
struct Frame {
    tick: u64,
    time: f64,
    /// Per live robot: x, y, 1 if it is an inert body, its slot (the page
    /// draws each slot's path), 1 if it is frozen, and the horizontal part of
    /// its thrust axis (x, y: where and how far a quadrotor leans; 0, 0 level).
    robots: Vec<[f64; 7]>,
    /// The target shape placed at the mean interpretation.
    shape: Option<Placed>,
    shapes: usize,
    entering: Option<f64>,
    coverage: Option<f64>,
    reference: Option<[f64; 3]>,
    frames_lost: u64,
    rejected: u64,
    /// `swarm run`: loop latency p50, p99 (µs) and robot-ticks over the
    /// last [`LATENCY_WINDOW_S`] of simulated time.
    loop_us: Option<[f64; 3]>,
}

#[derive(Serialize)]
struct Placed {
    index: u32,
    centre: [f64; 2],
    heading: f64,
    cell: f64,
}

impl Live {
    pub(crate) fn new(exp: &Experiment, opts: &crate::Options, shared: Arc<Shared>, actions: Receiver<Queued>) -> Live {
        let sc = exp.scenario.as_ref();
        Live {
            shared,
            actions,
            pacer: crate::Pacer::new(opts.paced),
            seed: sc.and_then(|s| s.seed),
            log: sc.map(|s| s.events.clone()).unwrap_or_default(),
            path: opts.run_dir.join(LIVE_SCENARIO),
            write_error: None,
            every: ((1.0 / FPS / exp.run.dt).round() as u64).max(1),
            sample_every: exp.run.sample_every.max(1),
            coverage: None,
            r_avoid: exp.formation.params.r_avoid,
            shapes: Weak::new(),
            stop: None,
            stopping: false,
            loop_us: None,
            window_from: 0.0,
        }
    }

    /// Ends the run at the next boundary once `flag` is set (SIGINT), as a
    /// recorded `stop`, so the session's file replays to its end.
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    /// The run has ended at `time`: a stop that did not come through the
    /// page (the supervisor's, on a signal) is recorded too, so the session
    /// replays to the same tick.
    pub fn finish(&mut self, time: f64, stopped: bool) {
        if stopped && !self.stopping {
            self.stopping = true;
            self.log.push(Event::at(time, Action::Stop));
            self.record();
        }
    }

    /// The first error writing `live-scenario.toml`, if any.
    pub fn write_error(&self) -> Option<&str> {
        self.write_error.as_deref()
    }

    /// The page's counters: (accepted, rejected, frames lost).
    pub fn counters(&self) -> (u64, u64, u64) {
        let c = &self.shared.counters;
        (c.accepted.load(Relaxed), c.rejected.load(Relaxed), c.frames_lost.load(Relaxed))
    }

    /// Writes the session so far (a new file renamed into place, so a crash
    /// leaves the last whole one).
    fn record(&mut self) {
        let text = write(self.seed, &self.log);
        let tmp = self.path.with_extension("toml.new");
        let written = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, &self.path));
        if let Err(e) = written {
            self.write_error.get_or_insert(format!("{}: {e}", self.path.display()));
        }
    }

    fn frame(&self, seen: &Seen, live: Option<&Figures>, frozen: &[u32]) -> Frame {
        let w = seen.world;
        let (mut p, mut c, mut s, mut n) = ([0.0, 0.0], 0.0, 0.0, 0usize);
        let mut robots = Vec::with_capacity(w.len());
        for i in 0..w.len() {
            if !w.alive[i] {
                continue;
            }
            let still = frozen.get(i).is_some_and(|&f| f > 0) as u8 as f64;
            let (lx, ly) = w.attitude.get(i).map_or((0.0, 0.0), |a| {
                let axis = a.thrust_axis();
                (axis.x, axis.y)
            });
            robots.push([w.position[i][0], w.position[i][1], w.inert[i] as u8 as f64, i as f64, still, lx, ly]);
            if let (true, Some(it)) = (w.acts(i), seen.broadcasts[i].as_ref().and_then(read)) {
                (p[0], p[1], c, s, n) = (p[0] + it.p[0], p[1] + it.p[1], c + it.phi.cos(), s + it.phi.sin(), n + 1);
            }
        }
        let shapes = seen.shapes;
        let index = (seen.target as usize).min(shapes.len() - 1);
        let shape = (n > 0).then(|| Placed {
            index: index as u32,
            centre: [p[0] / n as f64, p[1] / n as f64],
            heading: s.atan2(c),
            cell: shapes[index].cell_size(w.live_count(), self.r_avoid),
        });
        let counters = &self.shared.counters;
        Frame {
            tick: seen.tick,
            time: seen.time,
            robots,
            shape,
            shapes: shapes.len(),
            entering: live.map(|l| l.entering),
            coverage: self.coverage,
            reference: seen.reference.map(|r| [r.position[0], r.position[1], r.heading]),
            frames_lost: counters.frames_lost.load(Relaxed),
            rejected: counters.rejected.load(Relaxed),
            loop_us: self.loop_us,
        }
    }
}

/// A shape's black cells for the page to draw (it places them as
/// `Placement::to_world` does).
fn cells(shape: &GrayShape) -> Cells {
    let mut black = Vec::new();
    for y in 0..shape.height {
        for x in 0..shape.width {
            if shape.xi[y * shape.width + x] == 0.0 {
                black.push([x as u16, y as u16]);
            }
        }
    }
    Cells { width: shape.width, height: shape.height, centre: [shape.centre.0, shape.centre.1], black }
}

impl Hook for Live {
    fn boundary(&mut self, tick: u64, time: f64) -> Vec<Event> {
        self.pacer.pace(time);
        let mut due: Vec<Event> = Vec::new();
        let mut applied = Vec::new();
        while let Ok(Queued { id, event }) = self.actions.try_recv() {
            applied.push(Applied { id, action: event.action.name(), tick, time });
            due.push(event);
        }
        if !self.stopping && self.stop.as_ref().is_some_and(|f| f.load(Relaxed)) {
            self.stopping = true;
            let stop = Event::at(time, Action::Stop);
            applied.push(Applied { id: 0, action: "stop", tick, time });
            due.push(stop);
        }
        if due.is_empty() {
            return due;
        }
        for e in &due {
            self.stopping |= e.action == Action::Stop;
            self.log.push(Event { trigger: Trigger::At(time), ..e.clone() });
        }
        self.record();
        self.shared.status().applied.extend(applied);
        due
    }

    fn shown(&mut self, shown: Shown<'_>) {
        let Shown { seen, live, frozen, loop_us } = shown;
        let known = self.shapes.upgrade().is_some_and(|s| Arc::ptr_eq(&s, seen.shapes));
        if !known {
            let cells: Vec<Cells> = seen.shapes.iter().map(cells).collect();
            self.shapes = Arc::downgrade(seen.shapes);
            self.shared.status().shapes = cells;
        }
        if seen.last || seen.tick.is_multiple_of(self.sample_every) {
            self.coverage = live.map(|l| l.coverage);
        }
        if seen.time - self.window_from >= LATENCY_WINDOW_S - 1e-9 {
            self.window_from = seen.time;
            self.loop_us = loop_us().map(|h| [h.p50, h.p99, h.count as f64]);
        }
        {
            let mut st = self.shared.status();
            st.tick = seen.tick;
            st.ended = seen.last;
        }
        if !(seen.tick.is_multiple_of(self.every) || seen.last) || self.shared.frames.receiver_count() == 0 {
            return;
        }
        let json = serde_json::to_string(&self.frame(seen, live, frozen)).expect("a frame serialises");
        // Never waits: a full queue drops the oldest frame for a lagging client.
        if self.shared.frames.send(Utf8Bytes::from(json)).is_ok() {
            self.shared.counters.frames_sent.fetch_add(1, Relaxed);
        }
    }
}
