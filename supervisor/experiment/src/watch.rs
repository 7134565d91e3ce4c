//! Where the observer runs. On the tick's own thread ([`Watch::Inline`]) when
//! a scenario's conditions read this tick's figures before the next, and in
//! `swarm sim`; else on a thread of its own ([`Watch::Thread`]), fed copies of
//! the state through a bounded queue, so metrics, coverage, the recording and
//! its file writes stay off the tick path, which keeps only what the next
//! tick needs.
//!
//! The queue carries batches of [`BATCH`] frames (one wake-up of the
//! observer's thread per batch, not per tick), at most [`QUEUE`] in flight.
//! A full queue either waits ([`WhenFull::Wait`]: lockstep, where a tick has
//! no deadline and every frame must be seen for the summary to equal
//! `swarm sim`'s) or drops the batch and counts its frames
//! ([`WhenFull::Drop`]: realtime, where the swarm's time never waits for a
//! disk). The frames' buffers go back and forth, so the steady state
//! allocates nothing.

use crate::config::Experiment;
use crate::observer::{Observer, Seen};
use crate::scenario::Live;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use swarm_core::metrics::Groups;
use swarm_core::world::World;
use swarm_core::{Broadcast, Reference};
use swarm_shape::gray::GrayShape;

/// Frames per batch: the observer's thread wakes once per batch.
pub const BATCH: usize = 10;
/// Batches in flight: the queue's bound.
pub const QUEUE: usize = 8;

/// What a full queue does with the tick's batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WhenFull {
    /// Wait until the observer has room (nothing is lost).
    Wait,
    /// Drop the batch and count its frames (the tick never waits).
    Drop,
}

/// One tick's [`Seen`], owned.
#[derive(Default)]
struct Frame {
    tick: u64,
    time: f64,
    world: World,
    broadcasts: Vec<Option<Broadcast>>,
    contacts: Vec<(u32, u32)>,
    nearest: Vec<Option<f64>>,
    groups: Groups,
    target: u32,
    reference: Option<Reference>,
    shapes: Arc<Vec<GrayShape>>,
    last: bool,
}

impl Frame {
    /// Copies `seen` into buffers this frame already has (no allocation once
    /// they are as large as the swarm).
    fn fill(&mut self, seen: &Seen) {
        let w = &mut self.world;
        w.position.clone_from(&seen.world.position);
        w.velocity.clone_from(&seen.world.velocity);
        w.alive.clone_from(&seen.world.alive);
        w.inert.clone_from(&seen.world.inert);
        w.attitude.clone_from(&seen.world.attitude);
        self.broadcasts.clear();
        self.broadcasts.extend_from_slice(seen.broadcasts);
        self.contacts.clear();
        self.contacts.extend_from_slice(seen.contacts);
        self.nearest.clear();
        self.nearest.extend_from_slice(seen.nearest);
        (self.tick, self.time, self.target, self.last) = (seen.tick, seen.time, seen.target, seen.last);
        self.groups = seen.groups;
        self.reference = seen.reference.copied();
        if !Arc::ptr_eq(&self.shapes, seen.shapes) {
            self.shapes = seen.shapes.clone();
        }
    }

    fn seen(&self) -> Seen<'_> {
        Seen {
            tick: self.tick,
            time: self.time,
            world: &self.world,
            broadcasts: &self.broadcasts,
            contacts: &self.contacts,
            nearest: &self.nearest,
            groups: self.groups,
            target: self.target,
            reference: self.reference.as_ref(),
            shapes: &self.shapes,
            last: self.last,
        }
    }
}

/// A batch: its first `len` frames are filled.
struct Batch {
    frames: Vec<Frame>,
    len: usize,
}

/// The tick's end of the observer's thread.
struct Offloaded {
    /// `None` once the thread has been told to end.
    to: Option<SyncSender<Batch>>,
    /// Batches the thread is done with, for reuse.
    back: Receiver<Batch>,
    filling: Batch,
    spares: Vec<Batch>,
    when_full: WhenFull,
    dropped: u64,
    thread: Option<JoinHandle<Observer>>,
}

/// The observer, on the tick's thread or on its own (exactly one of `obs`
/// and `off` is there).
pub struct Watch {
    obs: Option<Observer>,
    off: Option<Offloaded>,
    dropped: u64,
}

/// The observer's thread could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start the observer's thread: {0}")]
pub struct ObserverThreadError(#[source] std::io::Error);

impl Watch {
    /// The observer on the tick's thread.
    pub fn inline(obs: Observer) -> Watch {
        Watch { obs: Some(obs), off: None, dropped: 0 }
    }

    /// The observer of a `swarm run`: on its own thread, unless a scenario's
    /// conditions need this tick's figures at the next boundary.
    pub fn for_run(exp: &Experiment, obs: Observer, when_full: WhenFull) -> Result<Watch, ObserverThreadError> {
        if exp.scenario.is_some() {
            return Ok(Watch::inline(obs));
        }
        Watch::thread(exp, obs, when_full)
    }

    /// The observer on a thread of its own.
    pub fn thread(exp: &Experiment, mut obs: Observer, when_full: WhenFull) -> Result<Watch, ObserverThreadError> {
        let (to, from) = sync_channel::<Batch>(QUEUE);
        let (done, back) = sync_channel::<Batch>(QUEUE + 2);
        let exp = exp.clone();
        let thread = std::thread::Builder::new()
            .name("observer".into())
            .spawn(move || {
                while let Ok(batch) = from.recv() {
                    for frame in &batch.frames[..batch.len] {
                        obs.observe(&exp, &frame.seen());
                    }
                    // The tick's end may be gone (it is ending): nothing to hand back.
                    let _ = done.try_send(batch);
                }
                obs
            })
            .map_err(ObserverThreadError)?;
        let off = Offloaded {
            to: Some(to),
            back,
            filling: Batch::new(),
            spares: Vec::new(),
            when_full,
            dropped: 0,
            thread: Some(thread),
        };
        Ok(Watch { obs: None, off: Some(off), dropped: 0 })
    }

    /// Observes the state after a tick (inline), or queues a copy of it.
    pub fn observe(&mut self, exp: &Experiment, seen: &Seen) {
        match (&mut self.off, &mut self.obs) {
            (Some(off), _) => off.push(seen),
            (None, Some(obs)) => obs.observe(exp, seen),
            (None, None) => unreachable!("a watch has its observer or its thread"),
        }
    }

    /// This tick's figures for a scenario's conditions (inline only: a
    /// scenario keeps the observer inline).
    pub fn live(&self) -> Option<Live> {
        self.obs.as_ref().and_then(Observer::live)
    }

    /// Where the observer runs: `thread` or `inline` (the run's `observer`).
    pub fn place(&self) -> &'static str {
        if self.off.is_some() { "thread" } else { "inline" }
    }

    /// Frames dropped at a full queue so far.
    pub fn dropped(&self) -> u64 {
        self.off.as_ref().map_or(self.dropped, |off| off.dropped)
    }

    /// Waits until the observer has seen every queued frame, ends its thread
    /// and hands the observer back (a panic on its thread carries on here).
    pub fn settle(&mut self) -> &mut Observer {
        if let Some(mut off) = self.off.take() {
            self.obs = Some(off.end());
            self.dropped = off.dropped;
        }
        self.obs.as_mut().expect("a watch has its observer or its thread")
    }

    /// The observer, settled ([`Watch::settle`]).
    pub fn into_observer(mut self) -> Observer {
        self.settle();
        self.obs.take().expect("settled")
    }
}

impl Batch {
    fn new() -> Batch {
        Batch { frames: Vec::with_capacity(BATCH), len: 0 }
    }
}

impl Offloaded {
    fn push(&mut self, seen: &Seen) {
        let b = &mut self.filling;
        if b.len == b.frames.len() {
            b.frames.push(Frame::default());
        }
        b.frames[b.len].fill(seen);
        b.len += 1;
        if b.len == BATCH || seen.last {
            self.flush(seen.last);
        }
    }

    /// Hands the batch being filled to the thread (`wait`: whatever the
    /// policy) and starts a spare one; a dropped batch is filled again.
    fn flush(&mut self, wait: bool) {
        let Some(to) = &self.to else { return };
        while let Ok(b) = self.back.try_recv() {
            self.spares.push(b);
        }
        let spare = self.spares.pop().unwrap_or_else(Batch::new);
        let batch = std::mem::replace(&mut self.filling, spare);
        let unsent = if wait || self.when_full == WhenFull::Wait {
            to.send(batch).err().map(|e| e.0)
        } else {
            match to.try_send(batch) {
                Ok(()) => None,
                Err(TrySendError::Full(b)) => {
                    self.dropped += b.len as u64;
                    Some(b)
                }
                Err(TrySendError::Disconnected(b)) => Some(b),
            }
        };
        if let Some(b) = unsent {
            let spare = std::mem::replace(&mut self.filling, b);
            self.spares.push(spare);
        }
        self.filling.len = 0;
    }

    /// Sends what is left, closes the queue and joins the thread.
    fn end(&mut self) -> Observer {
        if self.filling.len > 0 {
            self.flush(true);
        }
        self.to = None;
        let thread = self.thread.take().expect("the observer's thread is joined once");
        match thread.join() {
            Ok(obs) => obs,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

/// A run that ends by an error never calls `end`: the queue still closes
/// and the thread is waited for, so the observer (and the run directory's
/// buffered files, flushed as it drops) is done before the process exits.
impl Drop for Offloaded {
    fn drop(&mut self) {
        self.to = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, parse};
    use crate::drive::drive;
    use crate::driver::EventRecord;
    use crate::in_process::Emulated;
    use crate::observer::{Observed, RecordError, Recorder, Sample};
    use crate::start::{Initial, initial_swarm, robot};
    use std::sync::{Arc, Mutex, mpsc};
    use swarm_core::tick::InProcess;
    use swarm_formation::Brain;

    fn experiment(seconds: f64) -> Experiment {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = format!("[run]\nrobots = 8\nduration = {seconds}\n[formation]\nshape = \"../shapes/triangle.txt\"\n");
        parse(&dir, &src, &Overrides::default()).unwrap()
    }

    fn run(exp: &Experiment, mut watch: Watch) -> (String, Vec<String>) {
        let Initial { mut swarm, headings, shape_at } = initial_swarm(exp);
        let brains: Vec<Brain> = headings.iter().map(|&h| robot(exp, shape_at, h)).collect();
        let mut exec = Emulated::new(InProcess::new(brains), exp, shape_at);
        let Ok(d) = drive(exp, &mut swarm, &mut exec, &mut watch, std::time::Instant::now(), |_| {});
        let obs = watch.into_observer();
        let summary = serde_json::to_value(d.summary).unwrap();
        let mut summary = summary.as_object().unwrap().clone();
        summary.remove("wall_s");
        (serde_json::to_string(&summary).unwrap(), obs.samples.iter().map(|s| format!("{s:?}")).collect())
    }

    #[test]
    fn the_observer_thread_sees_what_the_inline_observer_sees() {
        // 153 ticks: not a whole number of batches, so the last flush is partial.
        let exp = experiment(1.53);
        let inline = run(&exp, Watch::inline(Observer::new(&exp)));
        let thread = run(&exp, Watch::thread(&exp, Observer::new(&exp), WhenFull::Wait).unwrap());
        assert_eq!(inline.0, thread.0);
        assert_eq!(inline.1, thread.1);
        assert!(inline.1.len() > 10, "the run sampled its metrics");
    }

    /// Counts the frames it is shown; holds the observer's thread at the
    /// first one until `release` says go.
    struct Slow {
        seen: Arc<Mutex<u64>>,
        release: Option<mpsc::Receiver<()>>,
    }

    impl Recorder for Slow {
        fn observe(&mut self, _: &Observed) -> Result<(), RecordError> {
            if let Some(r) = self.release.take() {
                r.recv().unwrap();
            }
            *self.seen.lock().unwrap() += 1;
            Ok(())
        }
        fn sample(&mut self, _: &Sample) -> Result<(), RecordError> {
            Ok(())
        }
        fn events(&mut self, _: &[EventRecord]) -> Result<(), RecordError> {
            Ok(())
        }
        fn finish(&mut self, _: Option<&str>) -> Result<(), RecordError> {
            Ok(())
        }
    }

    fn held(when_full: WhenFull) -> (Watch, Arc<Mutex<u64>>, mpsc::Sender<()>) {
        let exp = experiment(1.0);
        let seen = Arc::new(Mutex::new(0));
        let (go, release) = mpsc::channel();
        let obs = Observer::new(&exp).recording(Box::new(Slow { seen: seen.clone(), release: Some(release) }));
        (Watch::thread(&exp, obs, when_full).unwrap(), seen, go)
    }

    /// Frames of ticks `from..=to`; the last of them the run's last if `last`.
    fn push(watch: &mut Watch, exp: &Experiment, from: u64, to: u64, last: bool) {
        let world = World::new(vec![[0.0, 0.0].into(), [1.0, 0.0].into()]);
        for tick in from..=to {
            let seen = Seen {
                tick,
                time: tick as f64 * 0.01,
                world: &world,
                broadcasts: &[None, None],
                contacts: &[],
                nearest: &[None, None],
                groups: Default::default(),
                target: 0,
                reference: None,
                shapes: &exp.formation.shapes,
                last: last && tick == to,
            };
            watch.observe(exp, &seen);
        }
    }

    #[test]
    fn a_full_queue_drops_whole_batches_and_counts_their_frames() {
        let exp = experiment(1.0);
        let (mut watch, seen, go) = held(WhenFull::Drop);
        // The thread holds one batch, the queue QUEUE more: the rest go.
        let ticks = (BATCH * (QUEUE + 6)) as u64;
        push(&mut watch, &exp, 1, ticks - 1, false);
        let dropped = watch.dropped();
        assert!(dropped >= (BATCH * 4) as u64, "dropped {dropped}");
        assert_eq!(dropped % BATCH as u64, 0, "whole batches");
        go.send(()).unwrap();
        // The last frame is never dropped: it waits for room.
        push(&mut watch, &exp, ticks, ticks, true);
        watch.settle();
        assert_eq!(*seen.lock().unwrap() + watch.dropped(), ticks, "every frame seen or counted");
    }

    #[test]
    fn lockstep_waits_for_room_and_loses_nothing() {
        let exp = experiment(1.0);
        let (mut watch, seen, go) = held(WhenFull::Wait);
        let ticks = (BATCH * (QUEUE + 6)) as u64;
        let pusher = std::thread::spawn(move || {
            push(&mut watch, &exp, 1, ticks, true);
            watch
        });
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(!pusher.is_finished(), "the tick waits while the queue is full");
        go.send(()).unwrap();
        let mut watch = pusher.join().unwrap();
        watch.settle();
        assert_eq!((*seen.lock().unwrap(), watch.dropped()), (ticks, 0));
    }
}
