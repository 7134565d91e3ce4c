//! The supervisor's helper threads: each sleeps on one source and feeds the
//! main loop's channel (physics' requests, dead-node clean-up).

use iceoryx2::prelude::*;
use signal_hook::iterator::Signals;
use std::io::BufRead;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;
use swarm_transport::{self as transport, Namespace, ProcRequest, sys};

type Svc = ipc::Service;

/// Starts the threads that watch the run's processes: physics' `ready`
/// line, the signals, and the reaper (every child that exits comes through
/// it, with the time it was seen).
pub fn watch(tx: &mpsc::Sender<Event>, physics_stdout: std::process::ChildStdout, signals: Signals) {
    let t = tx.clone();
    std::thread::spawn(move || {
        let mut out = std::io::BufReader::new(physics_stdout);
        let mut line = String::new();
        // `serve URL` (the live page, with `--serve`) comes before `ready`.
        let ok = loop {
            line.clear();
            match out.read_line(&mut line) {
                Ok(n) if n > 0 => match line.trim().strip_prefix("serve ") {
                    Some(url) => eprintln!("live view: {url}"),
                    None => break line.trim() == "ready",
                },
                _ => break false,
            }
        };
        let _ = t.send(Event::PhysicsReady(ok));
    });
    let t = tx.clone();
    let mut signals = signals;
    std::thread::spawn(move || {
        for sig in signals.forever() {
            if t.send(Event::Signal(sig)).is_err() {
                break;
            }
        }
    });
    let t = tx.clone();
    std::thread::spawn(move || {
        while let Some((pid, status)) = sys::wait_any(true) {
            if t.send(Event::Exited(pid, status, sys::monotonic_ns())).is_err() {
                break;
            }
        }
    });
}

pub enum Event {
    PhysicsReady(bool),
    /// A child ended: pid, waitpid status, CLOCK_MONOTONIC when it was seen.
    Exited(u32, i32, u64),
    Request(ProcRequest),
    /// The cleaner removed dead robots' iceoryx2 resources.
    Cleaned(Cleaned),
    RequestsFailed(String),
    Signal(i32),
    /// A scenario's fault of host `host` was carried out, or `error` says
    /// why not.
    HostFaulted {
        host: usize,
        error: Option<String>,
    },
    /// Host `host` no longer holds the run (killed, or its link lost).
    HostDown {
        host: usize,
    },
    /// A daemon at host `host`'s endpoint has taken the run again.
    HostBack {
        host: usize,
    },
}

/// What one clean-up did.
#[derive(Debug)]
pub struct Cleaned {
    pub dead: Vec<Dead>,
    /// CLOCK_MONOTONIC when each one's resources were gone, ns.
    pub done_ns: Vec<u64>,
    /// How long the whole batch took, ns.
    pub took_ns: u64,
    /// Nodes removed by their id, and whether it had to scan every node.
    pub by_id: usize,
    pub scanned: bool,
}

/// A robot process that was reaped, for the cleaner.
#[derive(Clone, Copy, Debug)]
pub struct Dead {
    pub leftover: Leftover,
    /// When the scenario's SIGKILL went out, if it did.
    pub killed_ns: Option<u64>,
    /// A restarted robot (slot, heading): its new process starts once the
    /// old one's node is gone (its sense topic admits one subscriber).
    pub respawn: Option<(usize, f64)>,
}

/// What a dead robot process left in the namespace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Leftover {
    /// Its node, as it reported it when it was admitted.
    Node { pid: u32, raw: u128 },
    /// A node it never reported: found by a scan of every node.
    Unknown,
    /// Nothing left to clean (it is only here to keep its place in line).
    Nothing,
}

/// The cleaner: removes the iceoryx2 resources of dead robots' nodes, a
/// batch at a time, until the supervisor hangs up. A node the robot
/// reported is removed by its id alone; any other takes a scan of every
/// node (which iceoryx2 0.10 makes O(nodes)).
pub fn clean_dead(ns: &Namespace, batches: &mpsc::Receiver<Vec<Dead>>, tx: &mpsc::Sender<Event>) -> Result<(), String> {
    let config = ns.config().map_err(|e| e.to_string())?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("cleaner node: {e:?}"))?;
    while let Ok(mut dead) = batches.recv() {
        while let Ok(more) = batches.try_recv() {
            dead.extend(more);
        }
        let t0 = sys::monotonic_ns();
        // When each one's resources were gone (`None`: at the scan's end).
        let mut done: Vec<Option<u64>> = Vec::with_capacity(dead.len());
        for d in &dead {
            let removed = match d.leftover {
                Leftover::Node { pid, raw } => transport::remove_dead_node(&config, pid, raw),
                Leftover::Unknown => false,
                Leftover::Nothing => true,
            };
            done.push(removed.then(sys::monotonic_ns));
        }
        let by_id =
            dead.iter().zip(&done).filter(|(d, t)| matches!(d.leftover, Leftover::Node { .. }) && t.is_some()).count();
        let scan = done.iter().any(Option::is_none);
        if scan {
            node.try_cleanup_dead_nodes();
        }
        let end = sys::monotonic_ns();
        let done_ns = done.into_iter().map(|t| t.unwrap_or(end)).collect();
        let took_ns = sys::monotonic_ns() - t0;
        if tx.send(Event::Cleaned(Cleaned { dead, done_ns, took_ns, by_id, scanned: scan })).is_err() {
            break;
        }
    }
    Ok(())
}

/// Hands the physics process's requests to the supervisor's loop until
/// `done`. Sleeps on the request event (bounded, then drains: iceoryx2 0.10
/// can lose a wake-up).
pub fn forward_requests(
    ns: &Namespace,
    tx: &mpsc::Sender<Event>,
    done: &AtomicBool,
    subscribed: &mpsc::Sender<()>,
) -> Result<(), String> {
    let node = NodeBuilder::new()
        .config(&ns.config().map_err(|e| e.to_string())?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("request node: {e:?}"))?;
    let sub = node
        .service_builder(&transport::service(transport::REQUEST_TOPIC).map_err(|e| e.to_string())?)
        .publish_subscribe::<ProcRequest>()
        .open()
        .map_err(|e| format!("request topic: {e:?}"))?
        .subscriber_builder()
        .create()
        .map_err(|e| format!("request subscriber: {e:?}"))?;
    let listener = node
        .service_builder(&transport::service(transport::REQUEST_WAKE).map_err(|e| e.to_string())?)
        .event()
        .open()
        .map_err(|e| format!("request event: {e:?}"))?
        .listener_builder()
        .create()
        .map_err(|e| format!("request listener: {e:?}"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("request waitset: {e:?}"))?;
    let _guard = waitset.attach_notification(&listener).map_err(|e| format!("request attach: {e:?}"))?;
    let _ = subscribed.send(());
    while !done.load(Ordering::SeqCst) {
        let _ =
            waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::from_millis(50));
        listener.try_wait(|_| {}).map_err(|e| format!("request listener: {e:?}"))?;
        while let Some(s) = sub.receive().map_err(|e| format!("receive request: {e:?}"))? {
            if tx.send(Event::Request(*s.payload())).is_err() {
                return Ok(());
            }
        }
    }
    Ok(())
}
