//! The supervisor's helper threads: each sleeps on its own source and
//! feeds a channel of its own, which the loop (`Serving::serve`) selects
//! over: physics' `ready` line, the reaper (waitpid), the signals, physics'
//! requests, the dead-node cleaner and (`--hosts`) each host's thread.

use crossbeam_channel::{Receiver, Sender, bounded, unbounded};
use iceoryx2::prelude::*;
use signal_hook::iterator::Signals;
use std::io::BufRead;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use swarm_transport::sys::{Doorbell, Ringer};
use swarm_transport::{self as transport, Namespace, ProcRequest, sys};

type Svc = ipc::Service;

/// A child that ended.
#[derive(Clone, Copy, Debug)]
pub struct Exit {
    pub pid: u32,
    /// Its waitpid status.
    pub status: i32,
    /// CLOCK_MONOTONIC when the reaper saw it, ns.
    pub seen_ns: u64,
}

/// What a host's thread tells the loop.
#[derive(Debug)]
pub enum HostEvent {
    /// A scenario's fault of host `host` was carried out, or `error` says
    /// why not.
    Faulted { host: usize, error: Option<String> },
    /// Host `host` no longer holds the run (killed, or its link lost).
    Down { host: usize },
    /// A daemon at host `host`'s endpoint has taken the run again.
    Back { host: usize },
}

/// The sending ends, one per source; the threads take clones. The run
/// keeps these until it has read its last input, so no receiver ever finds
/// its channel closed while the loop selects over it.
#[derive(Clone)]
pub struct Senders {
    pub ready: Sender<bool>,
    pub exits: Sender<Exit>,
    pub signals: Sender<i32>,
    pub requests: Sender<Result<ProcRequest, RequestsError>>,
    pub cleaned: Sender<Result<Cleaned, CleanError>>,
    pub hosts: Sender<HostEvent>,
}

/// The receiving ends: what the supervisor's loop sleeps on.
pub struct Inputs {
    pub ready: Receiver<bool>,
    pub exits: Receiver<Exit>,
    pub signals: Receiver<i32>,
    pub requests: Receiver<Result<ProcRequest, RequestsError>>,
    pub cleaned: Receiver<Result<Cleaned, CleanError>>,
    pub hosts: Receiver<HostEvent>,
}

/// Every channel the loop listens to.
pub fn channels() -> (Senders, Inputs) {
    let (ready_tx, ready) = bounded(1);
    let (exits_tx, exits) = unbounded();
    let (signals_tx, signals) = unbounded();
    let (requests_tx, requests) = unbounded();
    let (cleaned_tx, cleaned) = unbounded();
    let (hosts_tx, hosts) = unbounded();
    let senders = Senders {
        ready: ready_tx,
        exits: exits_tx,
        signals: signals_tx,
        requests: requests_tx,
        cleaned: cleaned_tx,
        hosts: hosts_tx,
    };
    (senders, Inputs { ready, exits, signals, requests, cleaned, hosts })
}

/// Starts the threads that watch the run's processes: physics' `ready`
/// line, the signals, and the reaper (every child that exits comes through
/// it, with the time it was seen).
pub fn watch(to: &Senders, physics_stdout: std::process::ChildStdout, signals: Signals) {
    let t = to.ready.clone();
    std::thread::spawn(move || {
        let mut out = std::io::BufReader::new(physics_stdout);
        let mut line = String::new();
        // `serve URL` (the live page, with `--serve`) or `foxglove URL`
        // (`--foxglove`) comes before `ready`.
        let ok = loop {
            line.clear();
            match out.read_line(&mut line) {
                Ok(n) if n > 0 => match line.trim().split_once(' ') {
                    Some(("serve", url)) => eprintln!("live view: {url}"),
                    Some(("foxglove", url)) => eprintln!("foxglove: {url}"),
                    _ => break line.trim() == "ready",
                },
                _ => break false,
            }
        };
        let _ = t.send(ok);
    });
    let t = to.signals.clone();
    let mut signals = signals;
    std::thread::spawn(move || {
        for sig in signals.forever() {
            if t.send(sig).is_err() {
                break;
            }
        }
    });
    let t = to.exits.clone();
    std::thread::spawn(move || {
        while let Some((pid, status)) = sys::wait_any(true) {
            if t.send(Exit { pid, status, seen_ns: sys::monotonic_ns() }).is_err() {
                break;
            }
        }
    });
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
    /// Its nodes, as it reported them when it was admitted.
    Node { pid: u32, nodes: transport::RobotNodes },
    /// A node it never reported: found by a scan of every node.
    Unknown,
    /// Nothing left to clean (it is only here to keep its place in line).
    Nothing,
}

/// Why the cleaner could not start.
#[derive(Debug, thiserror::Error)]
pub enum CleanError {
    #[error("{0}")]
    Config(String),
}

/// The cleaner: removes the iceoryx2 resources of dead robots' nodes, a
/// batch at a time, until the supervisor hangs up. A node the robot
/// reported is removed by its id alone; any other takes a scan of every
/// node (which iceoryx2 0.10 makes O(nodes)).
pub fn clean_dead(
    ns: &Namespace,
    batches: &Receiver<Vec<Dead>>,
    tx: &Sender<Result<Cleaned, CleanError>>,
) -> Result<(), CleanError> {
    let config = ns.config().map_err(|e| CleanError::Config(e.to_string()))?;
    while let Ok(mut dead) = batches.recv() {
        dead.extend(batches.try_iter().flatten());
        let t0 = sys::monotonic_ns();
        // When each one's resources were gone (`None`: at the scan's end).
        let mut done: Vec<Option<u64>> = Vec::with_capacity(dead.len());
        for d in &dead {
            let removed = match d.leftover {
                Leftover::Node { pid, nodes } => transport::remove_dead_node(&config, pid, nodes),
                Leftover::Unknown => false,
                Leftover::Nothing => true,
            };
            done.push(removed.then(sys::monotonic_ns));
        }
        let by_id =
            dead.iter().zip(&done).filter(|(d, t)| matches!(d.leftover, Leftover::Node { .. }) && t.is_some()).count();
        let scan = done.iter().any(Option::is_none);
        if scan {
            transport::cleanup_dead_nodes(&config);
        }
        let end = sys::monotonic_ns();
        let done_ns = done.into_iter().map(|t| t.unwrap_or(end)).collect();
        let took_ns = sys::monotonic_ns() - t0;
        if tx.send(Ok(Cleaned { dead, done_ns, took_ns, by_id, scanned: scan })).is_err() {
            break;
        }
    }
    Ok(())
}

/// Tells the request thread to end: it sleeps on this beside its event.
pub struct StopRequests {
    stopped: Arc<AtomicBool>,
    ringer: Ringer,
}

impl StopRequests {
    pub fn stop(&self) {
        self.stopped.store(true, Ordering::SeqCst);
        self.ringer.ring();
    }
}

/// What the request thread sleeps on to hear it must end.
pub struct StopBell {
    stopped: Arc<AtomicBool>,
    bell: Doorbell,
}

/// A stop for the request thread: the ringing end and the bell.
pub fn stop_bell() -> Result<(StopRequests, StopBell), RequestsError> {
    let bell = Doorbell::new().map_err(|e| RequestsError::Bell(e.to_string()))?;
    let ringer = bell.ringer().map_err(|e| RequestsError::Bell(e.to_string()))?;
    let stopped = Arc::new(AtomicBool::new(false));
    Ok((StopRequests { stopped: stopped.clone(), ringer }, StopBell { stopped, bell }))
}

/// Why the request thread stopped forwarding physics' requests.
#[derive(Debug, thiserror::Error)]
pub enum RequestsError {
    #[error("{0}")]
    Config(String),
    #[error("request stop bell: {0}")]
    Bell(String),
    #[error("request node: {0:?}")]
    Node(iceoryx2::node::NodeCreationFailure),
    #[error("request topic: {0:?}")]
    Topic(iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError),
    #[error("request subscriber: {0:?}")]
    Subscriber(iceoryx2::port::subscriber::SubscriberCreateError),
    #[error("request event: {0:?}")]
    Event(iceoryx2::service::builder::event::EventOpenError),
    #[error("request listener: {0:?}")]
    Listener(iceoryx2::port::listener::ListenerCreateError),
    #[error("request waitset: {0:?}")]
    WaitSet(iceoryx2::waitset::WaitSetCreateError),
    #[error("request attach: {0:?}")]
    Attach(iceoryx2::waitset::WaitSetAttachmentError),
    #[error("request wait: {0:?}")]
    Wait(iceoryx2::waitset::WaitSetRunError),
    #[error("request listener: {0:?}")]
    Drain(iceoryx2::port::listener::ListenerWaitError),
    #[error("receive request: {0:?}")]
    Receive(iceoryx2::port::ReceiveError),
}

/// Hands the physics process's requests to the supervisor's loop until it
/// is stopped. Sleeps on the request event and the stop bell, no timeout.
///
/// iceoryx2 0.10 can lose a wake-up: a notify that lands while the
/// listener's `try_wait` drains leaves the event marked notified with no
/// datagram, and later notifies then send none. That notify counts its
/// activation before it sends, so the same `try_wait` reports it: the
/// thread drains (event, then topic) until a `try_wait` reports nothing,
/// which leaves the event re-armed before it sleeps again.
pub fn forward_requests(
    ns: &Namespace,
    tx: &Sender<Result<ProcRequest, RequestsError>>,
    stop: &StopBell,
    subscribed: &Sender<()>,
) -> Result<(), RequestsError> {
    let node = NodeBuilder::new()
        .config(&ns.config().map_err(|e| RequestsError::Config(e.to_string()))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(RequestsError::Node)?;
    let service = |name| transport::service(name).map_err(|e| RequestsError::Config(e.to_string()));
    let sub = node
        .service_builder(&service(transport::REQUEST_TOPIC)?)
        .publish_subscribe::<ProcRequest>()
        .open()
        .map_err(RequestsError::Topic)?
        .subscriber_builder()
        .create()
        .map_err(RequestsError::Subscriber)?;
    let listener = node
        .service_builder(&service(transport::REQUEST_WAKE)?)
        .event()
        .open()
        .map_err(RequestsError::Event)?
        .listener_builder()
        .create()
        .map_err(RequestsError::Listener)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(RequestsError::WaitSet)?;
    let _requests = waitset.attach_notification(&listener).map_err(RequestsError::Attach)?;
    let _stop = waitset.attach_notification(&stop.bell).map_err(RequestsError::Attach)?;
    let _ = subscribed.send(());
    loop {
        // Requests sent before the subscriber existed are not kept; any
        // sent since are read before the first sleep.
        loop {
            let notified = listener.try_wait(|_| {}).map_err(RequestsError::Drain)?;
            while let Some(s) = sub.receive().map_err(RequestsError::Receive)? {
                if tx.send(Ok(*s.payload())).is_err() {
                    return Ok(());
                }
            }
            if notified == 0 {
                break;
            }
        }
        if stop.stopped.load(Ordering::SeqCst) {
            return Ok(());
        }
        // An interrupted wait (a signal) only comes round again.
        waitset.wait_and_process_once(|_| CallbackProgression::Continue).map_err(RequestsError::Wait)?;
    }
}
