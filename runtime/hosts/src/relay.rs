//! The relay: one process per remote robot, started by the supervisor in
//! the robot's place, beside physics. To physics it is the robot: it opens
//! the slot's topics, says READY with the slot's token (handed on stdin,
//! like an agent's) and answers each sense. It asks the robot's host to
//! start the robot, forwards each sense's bytes there and publishes the
//! commands that come back. It ends, and so the run counts the robot as
//! gone, when physics says stop, when the host no longer runs the robot
//! (the robot's liveliness token went: the robot died, or its host did)
//! or when its parent dies.

use crate::codec::{self, CmdFrame};
use crate::protocol::{self, StartRequest};
use crate::{Mailbox, SessionError, ZenohError, zenoh_err};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use std::path::PathBuf;
use std::time::Duration;
use swarm_core::Neighbour;
use swarm_transport::admission::ActivationError;
use swarm_transport::agent::{OpenError, SendCmdError};
use swarm_transport::namespace::ConfigError;
use swarm_transport::sys::{DoorbellError, RandomError};
use swarm_transport::{self as transport, Activation, CmdKind, CmdMsg, Namespace, SenseHeader, SenseKind, sys};
use zenoh::Wait;

type Svc = ipc::Service;

/// Longest sleep without looking at the topics (iceoryx2 0.10 can lose a
/// wake-up; the agent does the same).
const IDLE: Duration = Duration::from_millis(200);

/// How the relay was started.
#[derive(Clone, Debug)]
pub struct RelayArgs {
    /// The robot's host (`tcp/HOST:PORT`).
    pub host: String,
    pub run: String,
    pub namespace: Namespace,
    pub parent: u32,
    /// The run's private folder: the relay leaves its figures there.
    pub files: PathBuf,
    pub ready_timeout: Duration,
}

/// What the relay writes when it ends (`relay-<pid>.json`), for the
/// supervisor's `hosts` figures.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct RelayFigures {
    pub slot: usize,
    pub host: String,
    /// Each tick's network time: the sense sent -> its command back, less
    /// the time it spent on the host, ns.
    pub network_ns: Vec<u64>,
    /// Frames from the host refused (malformed or oversized).
    pub rejected: u64,
    /// CLOCK_MONOTONIC when the relay learnt its host no longer runs the
    /// robot (it died, or its host did), ns.
    pub lost_ns: Option<u64>,
}

/// Why a relay ended before physics said stop ([`run`]).
#[derive(Debug, thiserror::Error)]
pub enum RelayError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("node: {0:?}")]
    Node(NodeCreationFailure),
    #[error(transparent)]
    Activation(#[from] ActivationError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Doorbell(#[from] DoorbellError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error(transparent)]
    Random(#[from] RandomError),
    #[error(transparent)]
    Start(#[from] RobotStartError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Send(#[from] SendCmdError),
    #[error("waitset: {0:?}")]
    WaitSet(WaitSetCreateError),
    #[error("attach: {0:?}")]
    Attach(WaitSetAttachmentError),
    #[error("waitset: {0:?}")]
    Wait(WaitSetRunError),
    #[error("listener: {0:?}")]
    Listener(ListenerWaitError),
    #[error("receive: {0:?}")]
    Receive(ReceiveError),
    #[error("its host no longer runs the robot")]
    HostLost,
}

/// The robot's host did not start it ([`start`]).
#[derive(Debug, thiserror::Error)]
pub enum RobotStartError {
    #[error("{0}")]
    Encode(serde_json::Error),
    #[error(transparent)]
    Query(#[from] ZenohError),
    #[error("{host} refused robot {slot}: {why}")]
    Refused { host: String, slot: usize, why: String },
    #[error("{host} did not start robot {slot} within {timeout:?}")]
    NoAnswer { host: String, slot: usize, timeout: Duration },
}

enum FromHost {
    Cmd(Vec<u8>),
    /// The robot's liveliness token went.
    Gone,
}

/// Runs the relay of one remote robot until physics says stop, or the host
/// loses the robot.
pub fn run(args: &RelayArgs) -> Result<(), RelayError> {
    let config = args.namespace.config()?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(RelayError::Node)?;
    let Some(me) = Activation::read(std::io::stdin().lock())? else { return Ok(()) };
    let session = crate::open_client(&args.host)?;
    let bell = sys::Doorbell::new()?;
    let inbox = Mailbox::<FromHost>::new(&bell)?;
    let (run, slot) = (args.run.as_str(), me.slot);
    let posted = inbox.clone();
    let _cmd = session
        .declare_subscriber(protocol::cmd_key(run, slot))
        .callback(move |s| posted.post(FromHost::Cmd(s.payload().to_bytes().into_owned())))
        .wait()
        .map_err(zenoh_err("command subscriber"))?;
    let posted = inbox.clone();
    let _robot = session
        .liveliness()
        .declare_subscriber(protocol::robot_key(run, slot))
        .history(true)
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Delete {
                posted.post(FromHost::Gone)
            }
        })
        .wait()
        .map_err(zenoh_err("robot liveliness"))?;
    let nonce = sys::random_u64()?;
    let _alive = session
        .liveliness()
        .declare_token(protocol::relay_key(run, slot, nonce))
        .wait()
        .map_err(zenoh_err("relay liveliness"))?;
    start(&session, args, &me, nonce)?;
    let ports = Ports::open(&node, slot)?;
    let sense_out = session
        .declare_publisher(protocol::sense_key(run, slot))
        .express(true)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(zenoh_err("sense publisher"))?;
    let origin = (std::process::id(), node.id().value());
    ports.send(&me, CmdKind::Ready, &CmdFrame::ready(), [0, 0], origin, true)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(RelayError::WaitSet)?;
    let _g1 = waitset.attach_notification(&ports.listener).map_err(RelayError::Attach)?;
    let _g2 = waitset.attach_notification(&bell).map_err(RelayError::Attach)?;
    let mut relay = Relay { figures: RelayFigures { slot, host: args.host.clone(), ..Default::default() }, last: None };
    let ended = relay.serve(&waitset, &ports, &bell, &inbox, &me, |bytes| {
        sense_out.put(bytes).wait().map_err(zenoh_err("send sense")).map_err(RelayError::from)
    });
    if ended.is_err() {
        relay.figures.lost_ns = Some(sys::monotonic_ns());
    }
    let file = args.files.join(format!("relay-{}.json", std::process::id()));
    if let Ok(text) = serde_json::to_string(&relay.figures)
        && let Ok(mut f) = transport::create_private(&file)
    {
        let _ = std::io::Write::write_all(&mut f, text.as_bytes());
    }
    drop(sense_out);
    let _ = session.close().wait();
    ended
}

/// Asks the host to start the robot and waits until it runs.
fn start(session: &zenoh::Session, args: &RelayArgs, me: &Activation, nonce: u64) -> Result<(), RobotStartError> {
    let req = StartRequest { token: me.token, heading_bits: me.heading.to_bits(), relay: nonce };
    let body = serde_json::to_vec(&req).map_err(RobotStartError::Encode)?;
    let replies = session
        .get(protocol::start_key(&args.run, me.slot))
        .payload(body)
        .timeout(args.ready_timeout)
        .wait()
        .map_err(zenoh_err("start"))?;
    let (host, slot) = (args.host.clone(), me.slot);
    match replies.recv() {
        Ok(reply) => match reply.result() {
            Ok(_) => Ok(()),
            Err(e) => Err(RobotStartError::Refused {
                host,
                slot,
                why: String::from_utf8_lossy(&e.payload().to_bytes()).into(),
            }),
        },
        Err(_) => Err(RobotStartError::NoAnswer { host, slot, timeout: args.ready_timeout }),
    }
}

/// The slot's iceoryx2 ports, as the robot's own would be.
struct Ports {
    sub: Subscriber<Svc, [Neighbour], SenseHeader>,
    listener: Listener<Svc>,
    publisher: Publisher<Svc, CmdMsg, ()>,
    notifier: Notifier<Svc>,
}

impl Ports {
    fn open(node: &Node<Svc>, slot: usize) -> Result<Ports, OpenError> {
        let open = |name: String| transport::service(&name);
        let sub = node
            .service_builder(&open(transport::sense_topic(slot))?)
            .publish_subscribe::<[Neighbour]>()
            .user_header::<SenseHeader>()
            .open()
            .map_err(OpenError::SenseTopic)?
            .subscriber_builder()
            .create()
            .map_err(OpenError::Subscriber)?;
        let listener = node
            .service_builder(&open(transport::sense_wake(slot))?)
            .event()
            .open()
            .map_err(OpenError::SenseEvent)?
            .listener_builder()
            .create()
            .map_err(OpenError::Listener)?;
        let publisher = node
            .service_builder(&open(transport::cmd_topic(slot))?)
            .publish_subscribe::<CmdMsg>()
            .open()
            .map_err(OpenError::CommandTopic)?
            .publisher_builder()
            .create()
            .map_err(OpenError::Publisher)?;
        let notifier = node
            .service_builder(&open(transport::CMD_WAKE.to_string())?)
            .event()
            .open()
            .map_err(OpenError::CommandEvent)?
            .notifier_builder()
            .create()
            .map_err(OpenError::Notifier)?;
        Ok(Ports { sub, listener, publisher, notifier })
    }

    /// Publishes one command to physics (`[woke_ns, sent_ns]` on this
    /// host's clock), and wakes it if `wake`.
    fn send(
        &self,
        me: &Activation,
        kind: CmdKind,
        c: &CmdFrame,
        times: [u64; 2],
        origin: (u32, u128),
        wake: bool,
    ) -> Result<(), SendCmdError> {
        let sample = self.publisher.loan_uninit().map_err(SendCmdError::Loan)?;
        let msg = CmdMsg {
            tick: c.tick,
            slot: me.slot as u32,
            kind: kind.into(),
            woke_ns: times[0],
            sent_ns: times[1],
            compute_ns: c.compute_ns,
            command: c.command,
            token: me.token,
            pid: origin.0,
            node: origin.1,
        };
        sample.write_payload(msg).send().map_err(SendCmdError::Send)?;
        if wake {
            self.notifier.notify().map_err(SendCmdError::Notify)?;
        }
        Ok(())
    }
}

impl CmdFrame {
    fn ready() -> CmdFrame {
        CmdFrame {
            tick: 0,
            kind: CmdKind::Ready.into(),
            command: Default::default(),
            compute_ns: 0,
            residence_ns: 0,
            since_woke_ns: 0,
        }
    }
}

/// The last sense forwarded: its tick, when, and whether physics wants a wake-up.
#[derive(Clone, Copy)]
struct Sent {
    tick: u64,
    at_ns: u64,
    wake: bool,
}

struct Relay {
    figures: RelayFigures,
    last: Option<Sent>,
}

impl Relay {
    fn serve(
        &mut self,
        waitset: &WaitSet<Svc>,
        ports: &Ports,
        bell: &sys::Doorbell,
        inbox: &Mailbox<FromHost>,
        me: &Activation,
        forward: impl Fn(Vec<u8>) -> Result<(), RelayError>,
    ) -> Result<(), RelayError> {
        let mut from_host = Vec::new();
        loop {
            waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, IDLE)
                .map_err(RelayError::Wait)?;
            ports.listener.try_wait(|_| {}).map_err(RelayError::Listener)?;
            while let Some(sample) = ports.sub.receive().map_err(RelayError::Receive)? {
                let h = *sample.user_header();
                let stop = SenseKind::try_from(h.kind) == Ok(SenseKind::Stop);
                forward(codec::encode_sense(&h, sample.payload()))?;
                if stop {
                    return Ok(());
                }
                self.last = Some(Sent { tick: h.tick, at_ns: sys::monotonic_ns(), wake: h.wake != 0 });
            }
            bell.clear();
            inbox.drain(&mut from_host);
            for m in from_host.drain(..) {
                match m {
                    FromHost::Cmd(bytes) => self.command(&bytes, ports, me)?,
                    FromHost::Gone => return Err(RelayError::HostLost),
                }
            }
        }
    }

    /// A command from the host: to physics, stamped on this host's clock
    /// (the host's own clock is another machine's).
    fn command(&mut self, bytes: &[u8], ports: &Ports, me: &Activation) -> Result<(), SendCmdError> {
        let c = match codec::decode_cmd(bytes) {
            Ok(c) if CmdKind::try_from(c.kind) == Ok(CmdKind::Tick) => c,
            _ => {
                self.figures.rejected += 1;
                return Ok(());
            }
        };
        let now = sys::monotonic_ns();
        let wake = self.last.is_none_or(|s| s.wake);
        if let Some(s) = self.last.filter(|s| s.tick == c.tick)
            && self.figures.network_ns.len() < 1 << 20
        {
            self.figures.network_ns.push(now.saturating_sub(s.at_ns).saturating_sub(c.residence_ns));
        }
        let woke = now.saturating_sub(c.since_woke_ns);
        ports.send(me, CmdKind::Tick, &c, [woke, now], (0, 0), wake)
    }
}
