//! The agent loop: one robot's brain, any [`Behaviour`], behind its own
//! iceoryx2 ports. It sleeps on its sense event, acts on each sense message
//! and answers with a command. It knows its own topics and nothing of any
//! other robot.

use crate::admission::ActivationError;
use crate::namespace::{ConfigError, ServiceNameError};
use crate::ports::{SemSvc, Wake};
use crate::sys::{SleepError, StartError};
use crate::{self as transport, Activation, CmdKind, CmdMsg, Namespace, SenseHeader, SenseKind, sys};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2_bb_posix::signal::SignalHandler;
use swarm_core::Neighbour;
use swarm_core::{Behaviour, Command};

/// Test-only ways to misbehave, so the runtime's defences can be checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Misbehave {
    /// Exit abruptly when this tick arrives.
    Crash(u64),
    /// Send NaN accelerations from this tick on.
    Nan(u64),
    /// Stop answering (but stay alive) from this tick on.
    Hang(u64),
    /// Not a robot of the run: an impostor claiming its slot (started by a
    /// test by hand, with a guessed token). It subscribes to the slot's
    /// sense if it can and answers every tick with NaN; if it cannot, it
    /// publishes NaN commands for ticks 0..T over and over, for T/100 s.
    Forge(u64),
}

impl Misbehave {
    /// Parses `crash@T`, `nan@T` or `hang@T`.
    pub fn parse(s: &str) -> Option<Misbehave> {
        let (kind, tick) = s.split_once('@')?;
        let tick = tick.parse().ok()?;
        match kind {
            "crash" => Some(Misbehave::Crash(tick)),
            "nan" => Some(Misbehave::Nan(tick)),
            "hang" => Some(Misbehave::Hang(tick)),
            "forge" => Some(Misbehave::Forge(tick)),
            _ => None,
        }
    }
}

/// A `--misbehave` that is none of the ways ([`Misbehave::parse`]).
#[derive(Debug, thiserror::Error)]
#[error("takes crash@T, nan@T, hang@T or forge@T")]
pub struct MisbehaveError;

impl std::str::FromStr for Misbehave {
    type Err = MisbehaveError;
    fn from_str(s: &str) -> Result<Misbehave, MisbehaveError> {
        Misbehave::parse(s).ok_or(MisbehaveError)
    }
}

/// How the agent was started.
#[derive(Clone, Debug)]
pub struct AgentArgs {
    /// What the robot is told (its behaviour's parameters; read by the
    /// behaviour's own binary).
    pub spec: std::path::PathBuf,
    pub namespace: Namespace,
    pub parent: u32,
    pub misbehave: Option<Misbehave>,
    /// A standby's likely slot (`--slot`): the next one a join will take.
    /// Its topics are opened before the activation, which may still name
    /// another slot. Only the token proves the robot: the slot is no secret.
    pub slot: Option<usize>,
    /// How its slot wakes it (`--wake`): the kind of event its sense
    /// wake-up is, which physics (or a host's bridge) made.
    pub wake: Wake,
}

type Svc = ipc::Service;

/// Longest sleep without looking at the sense topic (see `run`).
const IDLE: std::time::Duration = std::time::Duration::from_millis(200);

/// Why the agent stopped short of physics' stop ([`run`]).
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("node: {0:?}")]
    Node(NodeCreationFailure),
    #[error("semaphore node: {0:?}")]
    SemaphoreNode(NodeCreationFailure),
    #[error(transparent)]
    Activation(#[from] ActivationError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Send(#[from] SendCmdError),
    #[error(transparent)]
    Sense(#[from] SenseError),
}

/// A slot's topics could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(transparent)]
    Name(#[from] ServiceNameError),
    #[error("open command topic: {0:?}")]
    CommandTopic(PublishSubscribeOpenError),
    #[error("publisher: {0:?}")]
    Publisher(PublisherCreateError),
    #[error("open command event: {0:?}")]
    CommandEvent(EventOpenError),
    #[error("notifier: {0:?}")]
    Notifier(NotifierCreateError),
    #[error("open sense topic: {0:?}")]
    SenseTopic(PublishSubscribeOpenError),
    #[error("open sense event: {0:?}")]
    SenseEvent(EventOpenError),
    #[error("subscriber: {0:?}")]
    Subscriber(SubscriberCreateError),
    #[error("listener: {0:?}")]
    Listener(ListenerCreateError),
}

/// A command could not be published (or physics not woken).
#[derive(Debug, thiserror::Error)]
pub enum SendCmdError {
    #[error("loan: {0:?}")]
    Loan(LoanError),
    #[error("send: {0:?}")]
    Send(SendError),
    #[error("notify: {0:?}")]
    Notify(NotifierNotifyError),
}

/// The sense topic could not be waited on or read.
#[derive(Debug, thiserror::Error)]
pub enum SenseError {
    #[error(transparent)]
    Sleep(#[from] SleepError),
    #[error("listener: {0:?}")]
    Listener(ListenerWaitError),
    #[error("receive: {0:?}")]
    Receive(ReceiveError),
}

/// What every agent process does first: drop descriptors it inherited and
/// die with the supervisor that started it.
pub fn prepare(args: &AgentArgs) -> Result<(), StartError> {
    sys::close_inherited_fds()?;
    sys::die_with_parent(args.parent)
}

/// Runs the robot until physics says stop, or its parent dies. The process
/// opens its node first, then waits on stdin for its [`Activation`] (at
/// once, or when a standby process is wanted) and opens its slot's topics;
/// a standby told its likely slot ([`AgentArgs::slot`]) opens that slot's
/// topics before it waits, so its activation only hands it the token and
/// heading. `brain` makes its behaviour from the initial heading
/// interpretation.
pub fn run<B: Behaviour>(args: &AgentArgs, brain: impl FnOnce(f64) -> B) -> Result<(), AgentError> {
    let config = args.namespace.config()?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(AgentError::Node)?;
    // Its semaphore wake-up's listener goes on a node of that type (`ports::semaphore_node`).
    let sem = match args.wake {
        Wake::Semaphore => Some(crate::ports::semaphore_node(&config, "robot").map_err(AgentError::SemaphoreNode)?),
        Wake::Socket => None,
    };
    let nodes = Nodes { ipc: &node, sem: sem.as_ref() };
    let forger = match args.misbehave {
        Some(Misbehave::Forge(ticks)) => Some(ticks),
        _ => None,
    };
    // Topics it cannot open yet (a predecessor's subscriber not gone) it
    // opens once activated, as a process that prepared none.
    let opened =
        args.slot.filter(|_| forger.is_none()).and_then(|slot| Some((slot, SlotPorts::open(nodes, slot).ok()?)));
    let Some(me) = Activation::read(std::io::stdin().lock())? else { return Ok(()) };
    if let Some(ticks) = forger {
        return forge(nodes, me, ticks);
    }
    // Wanted for another slot than the one it prepared (a restart): those
    // topics go back first, then it opens its own.
    let ports = match opened {
        Some((slot, ports)) if slot == me.slot => ports,
        other => {
            drop(other);
            SlotPorts::open(nodes, me.slot)?
        }
    };
    let out = Out::new(&ports.publisher, Some(&ports.notifier), me);
    // The process's nodes and pid go with its READY: once it is reaped, the
    // supervisor cleans those nodes alone.
    out.send(0, CmdKind::Ready, [0, 0], Command::default(), nodes.origin(), true)?;
    // Made after the READY: physics admits the robot meanwhile (its first
    // sense waits in the topic).
    let mut brain = brain(me.heading);
    loop {
        let Some(sample) = ports.sense.next()? else { return Ok(()) };
        let woke = sys::monotonic_ns();
        let msg = sample.user_header();
        let sense = msg.sense(sample.payload());
        let before = sys::monotonic_ns();
        let mut command = brain.act(&sense);
        let compute = sys::monotonic_ns() - before;
        match args.misbehave {
            Some(Misbehave::Crash(t)) if msg.tick >= t => std::process::exit(101),
            Some(Misbehave::Hang(t)) if msg.tick >= t => continue,
            Some(Misbehave::Nan(t)) if msg.tick >= t => command.accel = [f64::NAN, f64::INFINITY],
            _ => {}
        }
        out.send(msg.tick, CmdKind::Tick, [woke, compute], command, Origin::default(), msg.wake != 0)?;
    }
}

/// The agent's nodes: its own, and the one its sense wake-up's listener is
/// on if its slot wakes by semaphore.
#[derive(Clone, Copy)]
struct Nodes<'a> {
    ipc: &'a Node<Svc>,
    sem: Option<&'a Node<SemSvc>>,
}

impl Nodes<'_> {
    /// What a READY says of the process, for the clean-up after it.
    fn origin(&self) -> Origin {
        Origin {
            pid: std::process::id(),
            node: self.ipc.id().value(),
            wake_node: self.sem.map_or(0, |n| n.id().value()),
        }
    }
}

/// A READY's sender ([`CmdMsg::pid`], `node`, `wake_node`); zero in a
/// command.
#[derive(Clone, Copy, Default)]
struct Origin {
    pid: u32,
    node: u128,
    wake_node: u128,
}

/// Robot `slot`'s ports: its command topic, everybody's command wake-up
/// event and its sense topic.
struct SlotPorts {
    publisher: Publisher<Svc, CmdMsg, ()>,
    notifier: Notifier<Svc>,
    sense: Sense,
}

impl SlotPorts {
    fn open(nodes: Nodes, slot: usize) -> Result<SlotPorts, OpenError> {
        Ok(SlotPorts {
            publisher: command_publisher(nodes.ipc, slot)?,
            notifier: command_notifier(nodes.ipc)?,
            sense: Sense::open(nodes, slot)?,
        })
    }
}

fn command_publisher(node: &Node<Svc>, slot: usize) -> Result<Publisher<Svc, CmdMsg, ()>, OpenError> {
    node.service_builder(&transport::service(&transport::cmd_topic(slot))?)
        .publish_subscribe::<CmdMsg>()
        .open()
        .map_err(OpenError::CommandTopic)?
        .publisher_builder()
        .create()
        .map_err(OpenError::Publisher)
}

fn command_notifier(node: &Node<Svc>) -> Result<Notifier<Svc>, OpenError> {
    node.service_builder(&transport::service(transport::CMD_WAKE)?)
        .event()
        .open()
        .map_err(OpenError::CommandEvent)?
        .notifier_builder()
        .create()
        .map_err(OpenError::Notifier)
}

/// The robot's command port and who it is.
struct Out<'a> {
    publisher: &'a Publisher<Svc, CmdMsg, ()>,
    notifier: Option<&'a Notifier<Svc>>,
    me: Activation,
    /// What every message carries instead of the token.
    proof: u64,
}

impl<'a> Out<'a> {
    fn new(publisher: &'a Publisher<Svc, CmdMsg, ()>, notifier: Option<&'a Notifier<Svc>>, me: Activation) -> Out<'a> {
        let proof = crate::admission::proof(me.token, me.slot, publisher.id().value());
        Out { publisher, notifier, me, proof }
    }
}

impl Out<'_> {
    /// Publishes one command (`[woke_ns, compute_ns]`, its sender for
    /// READY), and wakes physics if `wake`.
    fn send(
        &self,
        tick: u64,
        kind: CmdKind,
        times: [u64; 2],
        command: Command,
        origin: Origin,
        wake: bool,
    ) -> Result<(), SendCmdError> {
        let sample = self.publisher.loan_uninit().map_err(SendCmdError::Loan)?;
        let msg = CmdMsg {
            tick,
            slot: self.me.slot as u32,
            kind: kind.into(),
            woke_ns: times[0],
            sent_ns: sys::monotonic_ns(),
            compute_ns: times[1],
            command,
            proof: self.proof,
            pid: origin.pid,
            node: origin.node,
            wake_node: origin.wake_node,
        };
        sample.write_payload(msg).send().map_err(SendCmdError::Send)?;
        if wake && let Some(n) = self.notifier {
            n.notify().map_err(SendCmdError::Notify)?;
        }
        Ok(())
    }
}

/// The robot's sense topic: its subscriber and the wake-up it sleeps on.
struct Sense {
    sub: Subscriber<Svc, [Neighbour], SenseHeader>,
    listener: SenseListener,
}

/// The listener of a sense wake-up, of the kind its slot wakes by.
enum SenseListener {
    Socket(Listener<Svc>),
    Semaphore(Listener<SemSvc>),
}

impl SenseListener {
    /// Sleeps until physics has woken it, or (a socket) until [`IDLE`]
    /// has passed, and consumes the notification. A timeout, or
    /// SIGSTOP/SIGCONT (freeze) interrupting the wait: it returns all the
    /// same. `false`: SIGINT or SIGTERM, stop.
    fn sleep(&self) -> Result<bool, SenseError> {
        match self {
            SenseListener::Socket(l) => {
                // A bounded wait, then always drain: iceoryx2 0.10 can lose a
                // wake-up for good (a poll sees no datagram while the event
                // is marked notified), and draining re-arms the listener.
                sys::sleep_on(&[l], IDLE)?;
                l.try_wait(|_| {}).map_err(SenseError::Listener)?;
            }
            SenseListener::Semaphore(l) => {
                // No descriptor to poll, so no timeout: `timed_wait` spins
                // (see `semaphore`). `blocking_wait` looks at the event's
                // notified state before it sleeps, so it loses no wake-up.
                // The first look at the flag installs iceoryx2's SIGINT and
                // SIGTERM handler: such a signal during the wait interrupts
                // sem_wait, one caught while the robot acts is seen here.
                // Its parent's death needs no wake: it is a SIGKILL
                // (`sys::die_with_parent`).
                if SignalHandler::termination_requested() {
                    return Ok(false);
                }
                match l.blocking_wait(|_| {}) {
                    Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                    Err(e) => return Err(SenseError::Listener(e)),
                }
            }
        }
        Ok(true)
    }
}

impl Sense {
    fn open(nodes: Nodes, slot: usize) -> Result<Sense, OpenError> {
        let node = nodes.ipc;
        let sense_svc = node
            .service_builder(&transport::service(&transport::sense_topic(slot))?)
            .publish_subscribe::<[Neighbour]>()
            .user_header::<SenseHeader>()
            .open()
            .map_err(OpenError::SenseTopic)?;
        let sub = sense_svc.subscriber_builder().create().map_err(OpenError::Subscriber)?;
        let name = transport::service(&transport::sense_wake(slot))?;
        let listener = match nodes.sem {
            Some(sem) => SenseListener::Semaphore(sense_listener(sem, &name)?),
            None => SenseListener::Socket(sense_listener(node, &name)?),
        };
        Ok(Sense { sub, listener })
    }

    /// Sleeps until the next tick's sense (`None`: physics said stop). Only
    /// the newest sense counts: after a stall (a freeze, a missed deadline)
    /// older ones are stale, and acting on each would integrate the
    /// negotiation twice.
    fn next(&self) -> Result<Option<Sample<Svc, [Neighbour], SenseHeader>>, SenseError> {
        loop {
            // Consume the notification, then every sample (data is sent before the notify).
            if !self.listener.sleep()? {
                return Ok(None);
            }
            let mut newest = None;
            while let Some(sample) = self.sub.receive().map_err(SenseError::Receive)? {
                match SenseKind::try_from(sample.user_header().kind) {
                    Ok(SenseKind::Stop) => return Ok(None),
                    Ok(SenseKind::Tick) => newest = Some(sample),
                    // Only physics publishes here; a kind it never sends is
                    // nothing to act on.
                    Err(_) => {}
                }
            }
            if newest.is_some() {
                return Ok(newest);
            }
        }
    }
}

/// A listener on the sense wake-up `name`, which physics made on a node of
/// `S`'s type (a socket's or a semaphore's).
fn sense_listener<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &iceoryx2::service::service_name::ServiceName,
) -> Result<Listener<S>, OpenError> {
    node.service_builder(name)
        .event()
        .open()
        .map_err(OpenError::SenseEvent)?
        .listener_builder()
        .create()
        .map_err(OpenError::Listener)
}

/// [`Misbehave::Forge`]: what an impostor can do, for the admission tests.
/// It goes on without a command wake-up if it cannot have one (the event
/// holds a notifier per robot and restart).
fn forge(nodes: Nodes, me: Activation, ticks: u64) -> Result<(), AgentError> {
    let publisher = command_publisher(nodes.ipc, me.slot)?;
    let notifier = command_notifier(nodes.ipc).ok();
    let out = Out::new(&publisher, notifier.as_ref(), me);
    let nan = Command { accel: [f64::NAN, f64::INFINITY], ..Command::default() };
    out.send(0, CmdKind::Ready, [0, 0], Command::default(), nodes.origin(), true)?;
    match Sense::open(nodes, me.slot) {
        Ok(sense) => {
            while let Some(sample) = sense.next()? {
                out.send(sample.user_header().tick, CmdKind::Tick, [0, 0], nan, Origin::default(), true)?;
            }
        }
        Err(_) => {
            let until = std::time::Instant::now() + std::time::Duration::from_millis(10 * ticks.max(1));
            while std::time::Instant::now() < until {
                for tick in 0..ticks.max(1) {
                    out.send(tick, CmdKind::Tick, [0, 0], nan, Origin::default(), false)?;
                    std::thread::sleep(std::time::Duration::from_micros(500));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misbehaviour_flags_parse() {
        assert_eq!(Misbehave::parse("crash@30"), Some(Misbehave::Crash(30)));
        assert_eq!(Misbehave::parse("nan@0"), Some(Misbehave::Nan(0)));
        assert_eq!(Misbehave::parse("hang@5"), Some(Misbehave::Hang(5)));
        assert_eq!(Misbehave::parse("forge@300"), Some(Misbehave::Forge(300)));
        assert_eq!(Misbehave::parse("dance@5"), None);
        assert_eq!(Misbehave::parse("crash"), None);
    }
}
