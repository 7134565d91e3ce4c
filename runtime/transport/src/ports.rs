//! The iceoryx2 edge of a run's robots: every service physics creates
//! before any robot starts, sized for the most robots it may hold
//! ([`create_ports`]), and one robot's services as their creator makes them
//! ([`SlotPorts`]: physics, or a host's bridge for the robots it runs).

use crate::{self as transport, ControlKind, ControlMsg, Namespace, ProcRequest, SenseHeader};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;
use std::cell::RefCell;
use std::time::Duration;
use swarm_core::Neighbour;

mod slot;
pub use slot::{Received, SlotPorts};

pub type Svc = ipc::Service;
/// The service type of a sense wake-up that is a semaphore ([`Wake::Semaphore`]).
pub type SemSvc = crate::semaphore::Service;

/// How a slot's robot is woken for its sense (`[runtime] wake`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// iceoryx2's default event: a datagram (one `sendto`) per notify; its
    /// listener has a descriptor the robot polls, with a timeout.
    Socket,
    /// [`crate::semaphore::Service`]'s event: a semaphore in shared memory
    /// (`sem_post`: one futex wake, and only if the robot sleeps). Its
    /// listener has no descriptor: the robot sleeps on it alone.
    Semaphore,
}

impl Wake {
    /// The word the config and a robot's command line (`--wake`) use.
    pub fn word(self) -> &'static str {
        match self {
            Wake::Socket => "socket",
            Wake::Semaphore => "semaphore",
        }
    }
}

/// A `--wake` that is neither [`Wake`].
#[derive(Debug, thiserror::Error)]
#[error("takes socket or semaphore")]
pub struct WakeError;

impl std::str::FromStr for Wake {
    type Err = WakeError;
    fn from_str(s: &str) -> Result<Wake, WakeError> {
        match s {
            "socket" => Ok(Wake::Socket),
            "semaphore" => Ok(Wake::Semaphore),
            _ => Err(WakeError),
        }
    }
}

/// The notifier of a robot's sense wake-up, of the kind its slot wakes by.
pub enum SenseWake {
    Socket(Notifier<Svc>),
    Semaphore(Notifier<SemSvc>),
}

impl SenseWake {
    fn notify(&self) -> Result<usize, NotifierNotifyError> {
        match self {
            SenseWake::Socket(n) => n.notify(),
            SenseWake::Semaphore(n) => n.notify(),
        }
    }
}

/// The second node of a process that makes or opens semaphore wake-ups:
/// a node's resources are removed with the service type that made them, so
/// those events live on a node of their own type, named for it
/// ([`crate::semaphore::node_name`]) so that a scan of dead nodes tells it apart.
pub fn semaphore_node(config: &iceoryx2::config::Config, of: &str) -> Result<Node<SemSvc>, NodeCreationFailure> {
    // The name is ours and short: it always makes a valid node name.
    let name = NodeName::new(&crate::semaphore::node_name(of)).expect("a short node name");
    NodeBuilder::new().name(&name).config(config).signal_handling_mode(SignalHandlingMode::Disabled).create::<SemSvc>()
}

/// What went wrong in the transport beneath a port (a service name, the
/// namespace's config, a poll): kept whole, its message as it was.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Creating a one-to-one wake-up event or the command event.
#[derive(Debug, thiserror::Error)]
pub enum EventError {
    #[error(transparent)]
    Name(Cause),
    #[error("{what}: {source:?}")]
    Create { what: &'static str, source: EventCreateError },
    #[error("{what}: {source:?}")]
    Listener { what: &'static str, source: ListenerCreateError },
    #[error("{what}: {source:?}")]
    Notifier { what: &'static str, source: NotifierCreateError },
}

/// Creating one robot's services ([`SlotPorts::create`]).
#[derive(Debug, thiserror::Error)]
pub enum SlotPortsError {
    #[error(transparent)]
    Name(Cause),
    #[error("{what}: {source:?}")]
    Topic { what: &'static str, source: PublishSubscribeCreateError },
    #[error("sense publisher: {0:?}")]
    Publisher(#[source] PublisherCreateError),
    #[error("command subscriber: {0:?}")]
    Subscriber(#[source] SubscriberCreateError),
    #[error(transparent)]
    Event(#[from] EventError),
}

/// Creating every service of the run ([`create_ports`]).
#[derive(Debug, thiserror::Error)]
pub enum CreatePortsError {
    /// The namespace's iceoryx2 config, or a service's name.
    #[error(transparent)]
    Namespace(Cause),
    #[error("physics node: {0:?}")]
    Node(#[source] NodeCreationFailure),
    #[error("physics' semaphore node: {0:?}")]
    SemaphoreNode(#[source] NodeCreationFailure),
    #[error(transparent)]
    Slot(#[from] SlotPortsError),
    #[error(transparent)]
    Event(#[from] EventError),
    #[error("{what}: {source:?}")]
    Topic { what: &'static str, source: PublishSubscribeCreateError },
    #[error("request publisher: {0:?}")]
    Publisher(#[source] PublisherCreateError),
    #[error("control subscriber: {0:?}")]
    Subscriber(#[source] SubscriberCreateError),
}

/// Sending a robot its sense ([`SlotPorts::send`]).
#[derive(Debug, thiserror::Error)]
pub enum SendSenseError {
    #[error("loan sense: {0:?}")]
    Loan(#[source] LoanError),
    #[error("send sense: {0:?}")]
    Send(#[source] SendError),
    #[error("notify: {0:?}")]
    Notify(#[source] NotifierNotifyError),
    /// Slot `0` has no ports here (its robot runs on another host).
    #[error("robot {0} has no ports on this machine")]
    NoPorts(usize),
}

/// Reading a command topic ([`SlotPorts::receive`]).
#[derive(Debug, thiserror::Error)]
#[error("receive command: {0:?}")]
pub struct ReceiveCommandError(#[source] pub ReceiveError);

/// Sleeping on physics' events and draining what arrived ([`Ports::pump`]).
#[derive(Debug, thiserror::Error)]
pub enum PumpError {
    #[error(transparent)]
    Sleep(Cause),
    #[error("{what}: {source:?}")]
    Listener { what: &'static str, source: ListenerWaitError },
    #[error(transparent)]
    Command(#[from] ReceiveCommandError),
    #[error("receive control: {0:?}")]
    Control(#[source] ReceiveError),
}

/// Asking the supervisor for a process action ([`Ports::ask`]).
#[derive(Debug, thiserror::Error)]
pub enum AskError {
    #[error("loan request: {0:?}")]
    Loan(#[source] LoanError),
    #[error("send request: {0:?}")]
    Send(#[source] SendError),
    #[error("notify request: {0:?}")]
    Notify(#[source] NotifierNotifyError),
}

/// `transport::service(name)`, its error kept as the cause.
fn service_name(name: &str) -> Result<ServiceName, Cause> {
    transport::service(name).map_err(Cause::from)
}

/// A one-to-one wake-up event. It carries no event id worth the name (the
/// default, 0), so it has room for that one: a listener's `try_wait` resets
/// every id the event can carry (iceoryx2's default is 256).
fn wake_event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    what: &'static str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, EventError> {
    node.service_builder(&service_name(name).map_err(EventError::Name)?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .event_id_max_value(0)
        .create()
        .map_err(|source| EventError::Create { what, source })
}

/// The one event every robot wakes its commands' reader on (physics, or a
/// host's bridge), as that reader creates it for `max` robots: room for a
/// restarted robot's notifier beside its old one's. A notify that finds it
/// notified already costs no syscall, so robots answering while the reader
/// has not yet looked add nothing; the reader then reads every command topic
/// it still waits on (shared memory, no syscall each).
pub fn command_event(node: &Node<Svc>, max: usize) -> Result<Listener<Svc>, EventError> {
    node.service_builder(&service_name(transport::CMD_WAKE).map_err(EventError::Name)?)
        .event()
        .max_notifiers(2 * max + 8)
        .max_listeners(1)
        .max_nodes(2 * max + 8)
        .event_id_max_value(0)
        .create()
        .map_err(|source| EventError::Create { what: "create command event", source })?
        .listener_builder()
        .create()
        .map_err(|source| EventError::Listener { what: "command listener", source })
}

pub struct Ports {
    // Owns every port above.
    node: Node<Svc>,
    /// The node of the semaphore wake-ups, if any slot wakes by one.
    sem_node: Option<Node<SemSvc>>,
    /// How each slot's robot is woken.
    wakes: Vec<Wake>,
    max_neighbours: usize,
    /// Each slot's ports, for the slots whose robot runs on this machine
    /// (a robot on another host has none here: its host's bridge holds
    /// them). A slot gets its ports when a robot of it first starts here
    /// ([`Ports::open_slot`]), or a little before ([`Ports::open_ahead`]).
    slots: RefCell<Vec<Option<SlotPorts>>>,
    /// Which slots are placed on this machine.
    placed_here: Vec<bool>,
    /// Slots below this have been given their ports once (ahead of use).
    opened_to: std::cell::Cell<usize>,
    /// The latest join's slot, whose next slots are still to be opened
    /// ahead ([`Ports::open_ahead_due`]).
    ahead_due: std::cell::Cell<Option<usize>>,
    /// Every robot wakes physics on this one event.
    pub cmd_wake: Listener<Svc>,
    /// Slots below this may hold commands (the world's size), swept when
    /// `cmd_wake` fires.
    pub in_use: std::cell::Cell<usize>,
    control: Subscriber<Svc, ControlMsg, ()>,
    pub control_wake: Listener<Svc>,
    /// Passes of [`Ports::pump`] since the control listener was last reset.
    control_unreset: std::cell::Cell<u32>,
    request: Publisher<Svc, ProcRequest, ()>,
    request_wake: Notifier<Svc>,
}

/// Idle passes of [`Ports::pump`] between two resets of the control
/// listener (a lost wake-up of it is healed within this many).
pub const CONTROL_RESET_EVERY: u32 = 64;

/// What physics sleeps on ([`crate::sys::sleep_on`]), and which
/// of them is the control event.
#[derive(Clone, Copy)]
pub struct Sleep<'a> {
    on: [&'a dyn FileDescriptorBased; 3],
    len: usize,
    pub control: usize,
}

impl<'a> Sleep<'a> {
    /// Sleeps on `on` (at most three), `on[control]` the control event.
    pub fn new(on: &[&'a dyn FileDescriptorBased], control: usize) -> Sleep<'a> {
        let len = on.len().min(3);
        let last = on[len - 1];
        Sleep { on: std::array::from_fn(|k| on.get(k).copied().unwrap_or(last)), len, control }
    }

    fn fds(&self) -> &[&'a dyn FileDescriptorBased] {
        &self.on[..self.len]
    }
}

/// Slots given their ports ahead of the next join: the standby processes
/// (a pool of 8 per robot program) open the slots they will most likely
/// take while they wait, which needs those slots' services to exist. A
/// standby that finds none opens them once activated instead, a little later.
pub const OPEN_AHEAD: usize = 32;

/// Which of a [`Sleep`]'s descriptors were ready when [`Ports::pump`]
/// woke (none: its timeout passed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fired(u32);

impl Fired {
    /// Whether the sleep's `index`-th descriptor was ready.
    pub fn has(self, index: usize) -> bool {
        index < 32 && self.0 & (1 << index) != 0
    }
}

/// Creates every service of the run, sized for `max` robots, and the
/// ports of each of the first `robots` slots (and [`OPEN_AHEAD`] more) that
/// `here` says runs on this machine. Later slots get theirs as joins come
/// near them, and an ended robot's go ([`Ports::close_slot`]): under churn
/// physics holds the ports of what runs and what is about to, not one set
/// per slot of `max`. `wake` says how each slot's robot is woken.
pub fn create_ports(
    ns: &Namespace,
    max: usize,
    robots: usize,
    max_neighbours: usize,
    here: impl Fn(usize) -> bool,
    wake: impl Fn(usize) -> Wake,
) -> Result<Ports, CreatePortsError> {
    let config = ns.config().map_err(|e| CreatePortsError::Namespace(e.into()))?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(CreatePortsError::Node)?;
    let placed_here: Vec<bool> = (0..max).map(here).collect();
    let wakes: Vec<Wake> = (0..max).map(wake).collect();
    // Also for slots placed on hosts: one whose host goes starts here.
    let sem_node = match wakes.contains(&Wake::Semaphore) {
        true => Some(semaphore_node(&config, "physics").map_err(CreatePortsError::SemaphoreNode)?),
        false => None,
    };
    let opened_to = max.min(robots + OPEN_AHEAD);
    let mut slots = Vec::with_capacity(max);
    for slot in 0..max {
        let open = slot < opened_to && placed_here[slot];
        let sem = sem_node.as_ref().filter(|_| wakes[slot] == Wake::Semaphore);
        slots.push(if open { Some(SlotPorts::create(&node, sem, slot, max_neighbours)?) } else { None });
    }
    let cmd_wake = command_event(&node, max)?;
    let control_svc = node
        .service_builder(&service_name(transport::CONTROL_TOPIC).map_err(CreatePortsError::Namespace)?)
        .publish_subscribe::<ControlMsg>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(|source| CreatePortsError::Topic { what: "create control topic", source })?;
    let control_ev = wake_event(&node, transport::CONTROL_WAKE, "create control event")?;
    let request_svc = node
        .service_builder(&service_name(transport::REQUEST_TOPIC).map_err(CreatePortsError::Namespace)?)
        .publish_subscribe::<ProcRequest>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        // Never drop a request: a scenario's event asks for at most
        // max_robots processes at once.
        .subscriber_max_buffer_size(2 * max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(false)
        .create()
        .map_err(|source| CreatePortsError::Topic { what: "create request topic", source })?;
    let request_ev = wake_event(&node, transport::REQUEST_WAKE, "create request event")?;
    Ok(Ports {
        request: request_svc.publisher_builder().max_loaned_samples(4).create().map_err(CreatePortsError::Publisher)?,
        request_wake: request_ev
            .notifier_builder()
            .create()
            .map_err(|source| EventError::Notifier { what: "request notifier", source })?,
        slots: RefCell::new(slots),
        placed_here,
        opened_to: std::cell::Cell::new(opened_to),
        ahead_due: std::cell::Cell::new(None),
        max_neighbours,
        cmd_wake,
        in_use: std::cell::Cell::new(max),
        control_unreset: std::cell::Cell::new(0),
        control: control_svc.subscriber_builder().create().map_err(CreatePortsError::Subscriber)?,
        control_wake: control_ev
            .listener_builder()
            .create()
            .map_err(|source| EventError::Listener { what: "control listener", source })?,
        node,
        sem_node,
        wakes,
    })
}

/// What arrived while physics slept.
#[derive(Default)]
pub struct Inbox {
    pub commands: Vec<Received>,
    /// Robots gone and freezes applied.
    pub control: Vec<ControlMsg>,
    pub stop: bool,
    /// Control messages of a kind physics does not know (dropped).
    pub unknown: u64,
}

impl Ports {
    /// Sleeps until a command or control message arrives or `timeout` passes
    /// (at most 20 ms; returns which descriptors woke it), then drains what arrived: with `read`, the command
    /// topics of the slots it wants (below `in_use`), whatever woke it, and
    /// every control message. The command listener is reset on every pass
    /// that reads, fired or not: iceoryx2 0.10 can lose a wake-up for good
    /// (a notify during the listener's `try_wait` leaves the event marked
    /// notified with no datagram, and every later notify is then a no-op
    /// until the next `try_wait`), and with one event for every robot a
    /// listener reset only when it fires would leave each later tick to its
    /// timeout. The control topic is read on every pass too, but its
    /// listener is reset only when it fired and on every
    /// [`CONTROL_RESET_EVERY`]th pass: resetting an idle listener costs two
    /// reads of its socket (at 10 robots two of a tick's 15 system calls),
    /// and a control message never waits for its wake-up (every tick passes
    /// here). Realtime sleeps
    /// on the control event and its timer alone and reads the commands by
    /// [`Ports::sweep`] instead (`read` None).
    pub fn pump(
        &self,
        sleep: &Sleep<'_>,
        timeout: Duration,
        inbox: &mut Inbox,
        read: Option<&dyn Fn(usize) -> bool>,
    ) -> Result<Fired, PumpError> {
        let timeout = timeout.min(Duration::from_millis(20));
        let Inbox { commands, .. } = inbox;
        let fired = transport::sys::sleep_on(sleep.fds(), timeout).map_err(|e| PumpError::Sleep(e.into()))?;
        let control_fired = fired & (1 << sleep.control) != 0;
        if let Some(wanted) = read {
            // Before the reads: a command sent after it wakes the next wait.
            self.cmd_wake
                .try_wait(|_| {})
                .map_err(|source| PumpError::Listener { what: "command listener", source })?;
            self.sweep(commands, wanted)?;
        }
        let unreset = self.control_unreset.get() + 1;
        if control_fired || unreset >= CONTROL_RESET_EVERY {
            self.control_wake
                .try_wait(|_| {})
                .map_err(|source| PumpError::Listener { what: "control listener", source })?;
            self.control_unreset.set(0);
        } else {
            self.control_unreset.set(unreset);
        }
        while let Some(s) = self.control.receive().map_err(PumpError::Control)? {
            match ControlKind::try_from(s.payload().kind) {
                Ok(
                    ControlKind::Gone
                    | ControlKind::Frozen
                    | ControlKind::HostFault
                    | ControlKind::HostDown
                    | ControlKind::HostBack,
                ) => inbox.control.push(*s.payload()),
                Ok(ControlKind::Stop) => inbox.stop = true,
                Err(_) => inbox.unknown += 1,
            }
        }
        Ok(Fired(fired))
    }

    /// Reads the command topics of every slot `wanted` says, whether or not
    /// its robot woke physics. O(1) per slot: each topic has its robot's
    /// publisher alone (or one more, rejected).
    pub fn sweep(&self, into: &mut Vec<Received>, wanted: impl Fn(usize) -> bool) -> Result<(), ReceiveCommandError> {
        let slots = self.slots.borrow();
        for (slot, p) in slots.iter().enumerate().take(self.in_use.get()) {
            if let Some(p) = p
                && wanted(slot)
            {
                p.receive(slot, into)?;
            }
        }
        Ok(())
    }

    /// The semaphore node slot `slot`'s wake-up goes on, if it wakes by one.
    fn sem_of(&self, slot: usize) -> Option<&Node<SemSvc>> {
        self.sem_node.as_ref().filter(|_| self.wakes.get(slot) == Some(&Wake::Semaphore))
    }

    /// Whether slot `slot` has its ports here.
    pub fn has_slot(&self, slot: usize) -> bool {
        self.slots.borrow().get(slot).is_some_and(Option::is_some)
    }

    /// Creates slot `slot`'s ports, if it has none yet (a join's slot not
    /// opened ahead, or a slot placed on a host whose robot starts here
    /// instead, its host being gone).
    pub fn open_slot(&self, slot: usize) -> Result<(), SlotPortsError> {
        let mut slots = self.slots.borrow_mut();
        if let Some(p @ None) = slots.get_mut(slot) {
            *p = Some(SlotPorts::create(&self.node, self.sem_of(slot), slot, self.max_neighbours)?);
        }
        Ok(())
    }

    /// A join has taken `slot`: the slots after it are to get their ports
    /// the next time physics waits ([`Ports::open_ahead_due`]), not now. A
    /// slot's services take about 0.8 ms to make, which on the join's path
    /// would delay its READY and first command by as much.
    pub fn want_ahead(&self, slot: usize) {
        self.ahead_due.set(Some(self.ahead_due.get().map_or(slot, |s| s.max(slot))));
    }

    /// Gives the slots after the latest join's (up to [`OPEN_AHEAD`] of
    /// them) placed here their ports, so the standbys that will take them
    /// can open them while they wait. Physics calls it where it would
    /// otherwise sleep: realtime once the tick's senses are out, lockstep
    /// while it waits for a join's READY. Best effort: a slot that cannot
    /// have them now (its descriptors run out) gets them when its robot
    /// starts, or says why.
    pub fn open_ahead_due(&self) {
        if let Some(slot) = self.ahead_due.take() {
            self.open_ahead(slot);
        }
    }

    fn open_ahead(&self, slot: usize) {
        let to = self.placed_here.len().min(slot + 1 + OPEN_AHEAD);
        let mut slots = self.slots.borrow_mut();
        for s in self.opened_to.get()..to {
            if self.placed_here[s] && slots[s].is_none() {
                match SlotPorts::create(&self.node, self.sem_of(s), s, self.max_neighbours) {
                    Ok(p) => slots[s] = Some(p),
                    Err(_) => return,
                }
            }
            self.opened_to.set(s + 1);
        }
    }

    /// Drops slot `slot`'s ports: its robot has ended for good (killed,
    /// removed or lost; a restart keeps them). Its services go with them,
    /// and with them every mapping of the dead robot's segments and every
    /// descriptor this process held for it, which would otherwise stay
    /// until the run's end (a join takes a new slot, so a run with churn
    /// grew by about 3 descriptors a join).
    pub fn close_slot(&self, slot: usize) {
        if let Some(p) = self.slots.borrow_mut().get_mut(slot) {
            *p = None;
        }
    }

    /// Asks the supervisor for a process action.
    pub fn ask(&self, r: ProcRequest) -> Result<(), AskError> {
        let sample = self.request.loan_uninit().map_err(AskError::Loan)?;
        sample.write_payload(r).send().map_err(AskError::Send)?;
        self.request_wake.notify().map_err(AskError::Notify)?;
        Ok(())
    }

    /// Sends robot `slot` its sense: the header, and the `count` neighbour
    /// messages `neighbour(k)` writes straight into the shared-memory sample.
    pub fn send(
        &self,
        slot: usize,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), SendSenseError> {
        self.with_slot(slot, |p| p.send(header, count, neighbour))
    }

    /// [`Ports::send`] but for the wake-up, which [`Ports::wake`] gives.
    pub fn send_unwoken(
        &self,
        slot: usize,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), SendSenseError> {
        self.with_slot(slot, |p| p.send_unwoken(header, count, neighbour))
    }

    /// Wakes robot `slot` to read the sense sent last.
    pub fn wake(&self, slot: usize) -> Result<(), SendSenseError> {
        self.with_slot(slot, SlotPorts::wake)
    }

    /// `f` on robot `slot`'s ports, if it has them here.
    fn with_slot(
        &self,
        slot: usize,
        f: impl FnOnce(&SlotPorts) -> Result<(), SendSenseError>,
    ) -> Result<(), SendSenseError> {
        match self.slots.borrow().get(slot) {
            Some(Some(p)) => f(p),
            _ => Err(SendSenseError::NoPorts(slot)),
        }
    }

    /// Tells robot `slot` to exit.
    pub fn stop(&self, slot: usize) -> Result<(), SendSenseError> {
        self.send(slot, SenseHeader::stop(), 0, |_| Neighbour::default())
    }
}
