//! The physics process's iceoryx2 ports: it creates every service of the
//! run, sized for the most robots it may hold, before any robot starts.

use super::err;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;
use swarm_core::Neighbour;
use swarm_transport::{self as transport, CmdMsg, ControlKind, ControlMsg, Namespace, ProcRequest, SenseHeader};

pub type Svc = ipc::Service;

/// A one-to-one wake-up event. It carries no event id worth the name (the
/// default, 0), so it has room for that one: a listener's `try_wait` resets
/// every id the event can carry (iceoryx2's default is 256).
fn wake_event(
    node: &Node<Svc>,
    name: &str,
    what: &'static str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, String> {
    node.service_builder(&transport::service(name).map_err(|e| e.to_string())?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .event_id_max_value(0)
        .create()
        .map_err(err(what))
}

/// The one event every robot wakes its commands' reader on (physics, or a
/// host's bridge), as that reader creates it for `max` robots: room for a
/// restarted robot's notifier beside its old one's. A notify that finds it
/// notified already costs no syscall, so robots answering while the reader
/// has not yet looked add nothing; the reader then reads every command topic
/// it still waits on (shared memory, no syscall each).
pub fn command_event(node: &Node<Svc>, max: usize) -> Result<Listener<Svc>, String> {
    node.service_builder(&transport::service(transport::CMD_WAKE).map_err(|e| e.to_string())?)
        .event()
        .max_notifiers(2 * max + 8)
        .max_listeners(1)
        .max_nodes(2 * max + 8)
        .event_id_max_value(0)
        .create()
        .map_err(err("create command event"))?
        .listener_builder()
        .create()
        .map_err(err("command listener"))
}

pub struct Ports {
    // Owns every port above.
    _node: Node<Svc>,
    sense: Vec<Publisher<Svc, [Neighbour], SenseHeader>>,
    wake: Vec<Notifier<Svc>>,
    /// Robot `slot`'s commands.
    cmd: Vec<Subscriber<Svc, CmdMsg, ()>>,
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

/// What physics sleeps on ([`swarm_transport::sys::sleep_on`]), and which
/// of them is the control event.
pub struct Sleep<'a> {
    pub on: [&'a dyn FileDescriptorBased; 2],
    pub control: usize,
}

/// Creates every service of the run, sized for `max` robots.
pub fn create_ports(ns: &Namespace, max: usize, max_neighbours: usize) -> Result<Ports, String> {
    let config = ns.config().map_err(|e| e.to_string())?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("physics node"))?;
    let mut sense = Vec::with_capacity(max);
    let mut wake = Vec::with_capacity(max);
    let mut cmd = Vec::with_capacity(max);
    for slot in 0..max {
        let p = SlotPorts::create(&node, slot, max_neighbours)?;
        sense.push(p.sense);
        wake.push(p.wake);
        cmd.push(p.cmd);
    }
    let cmd_wake = command_event(&node, max)?;
    let control_svc = node
        .service_builder(&transport::service(transport::CONTROL_TOPIC).map_err(|e| e.to_string())?)
        .publish_subscribe::<ControlMsg>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(max + 8)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(err("create control topic"))?;
    let control_ev = wake_event(&node, transport::CONTROL_WAKE, "create control event")?;
    let request_svc = node
        .service_builder(&transport::service(transport::REQUEST_TOPIC).map_err(|e| e.to_string())?)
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
        .map_err(err("create request topic"))?;
    let request_ev = wake_event(&node, transport::REQUEST_WAKE, "create request event")?;
    Ok(Ports {
        request: request_svc.publisher_builder().max_loaned_samples(4).create().map_err(err("request publisher"))?,
        request_wake: request_ev.notifier_builder().create().map_err(err("request notifier"))?,
        cmd,
        cmd_wake,
        in_use: std::cell::Cell::new(max),
        control_unreset: std::cell::Cell::new(0),
        control: control_svc.subscriber_builder().create().map_err(err("control subscriber"))?,
        control_wake: control_ev.listener_builder().create().map_err(err("control listener"))?,
        _node: node,
        sense,
        wake,
    })
}

/// One robot's three services, as their creator (physics, or a host's
/// bridge for the robots it runs) makes them: the robot's sense topic and
/// wake-up, its command topic (the wake-up for commands is everybody's one
/// [`command_event`]).
pub struct SlotPorts {
    pub sense: Publisher<Svc, [Neighbour], SenseHeader>,
    pub wake: Notifier<Svc>,
    pub cmd: Subscriber<Svc, CmdMsg, ()>,
}

impl SlotPorts {
    /// Creates robot `slot`'s services on `node`, its sense samples sized
    /// for `max_neighbours`.
    pub fn create(node: &Node<Svc>, slot: usize, max_neighbours: usize) -> Result<SlotPorts, String> {
        let svc = node
            .service_builder(&transport::service(&transport::sense_topic(slot)).map_err(|e| e.to_string())?)
            .publish_subscribe::<[Neighbour]>()
            .user_header::<SenseHeader>()
            .max_publishers(1)
            // The robot alone: a restarted robot's new process starts once
            // the supervisor has cleaned up the old one's node.
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(2)
            // The agent holds the newest sample while it looks for a newer one.
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(err("create sense topic"))?;
        let sense = svc
            .publisher_builder()
            .max_loaned_samples(1)
            .initial_max_slice_len(max_neighbours.max(1))
            .create()
            .map_err(err("sense publisher"))?;
        let ev = wake_event(node, &transport::sense_wake(slot), "create sense event")?;
        let wake = ev.notifier_builder().create().map_err(err("sense notifier"))?;
        let svc = node
            .service_builder(&transport::service(&transport::cmd_topic(slot)).map_err(|e| e.to_string())?)
            .publish_subscribe::<CmdMsg>()
            .max_publishers(2)
            .max_subscribers(1)
            .max_nodes(3)
            // A READY and a command, or a late command and the next one.
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(err("create command topic"))?;
        let cmd = svc.subscriber_builder().create().map_err(err("command subscriber"))?;
        Ok(SlotPorts { sense, wake, cmd })
    }

    /// Sends the robot its sense: the header, and the `count` neighbour
    /// messages `neighbour(k)` writes straight into the shared-memory sample.
    pub fn send(
        &self,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), String> {
        send_sense(&self.sense, &self.wake, header, count, neighbour)
    }

    /// Takes what the command topic holds (the slot is the topic's, whatever
    /// the message says); says how many.
    pub fn receive(&self, slot: usize, into: &mut Vec<Received>) -> Result<usize, String> {
        receive_cmd(&self.cmd, slot, into)
    }
}

/// Sends a sense on `publisher` and wakes its robot on `wake`.
pub fn send_sense(
    publisher: &Publisher<Svc, [Neighbour], SenseHeader>,
    wake: &Notifier<Svc>,
    header: SenseHeader,
    count: usize,
    neighbour: impl FnMut(usize) -> Neighbour,
) -> Result<(), String> {
    let mut sample = publisher.loan_slice_uninit(count).map_err(err("loan sense"))?;
    *sample.user_header_mut() = header;
    sample.write_from_fn(neighbour).send().map_err(err("send sense"))?;
    wake.notify().map_err(err("notify"))?;
    Ok(())
}

/// Takes what a command topic holds, as robot `slot`'s.
pub fn receive_cmd(sub: &Subscriber<Svc, CmdMsg, ()>, slot: usize, into: &mut Vec<Received>) -> Result<usize, String> {
    let before = into.len();
    while let Some(s) = sub.receive().map_err(err("receive command"))? {
        into.push(Received { msg: CmdMsg { slot: slot as u32, ..*s.payload() }, from: s.origin() });
    }
    Ok(into.len() - before)
}

/// A command and the publisher it came from.
#[derive(Clone, Copy, Debug)]
pub struct Received {
    pub msg: CmdMsg,
    pub from: UniquePublisherId,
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
    /// (at most 20 ms), then drains what arrived: with `read`, the command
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
    ) -> Result<(), String> {
        let timeout = timeout.min(Duration::from_millis(20));
        let Inbox { commands, .. } = inbox;
        let control_fired =
            swarm_transport::sys::sleep_on(&sleep.on, timeout).map_err(|e| e.to_string())? & (1 << sleep.control) != 0;
        if let Some(wanted) = read {
            // Before the reads: a command sent after it wakes the next wait.
            self.cmd_wake.try_wait(|_| {}).map_err(err("command listener"))?;
            for slot in (0..self.in_use.get().min(self.cmd.len())).filter(|&s| wanted(s)) {
                self.receive(slot, commands)?;
            }
        }
        let unreset = self.control_unreset.get() + 1;
        if control_fired || unreset >= CONTROL_RESET_EVERY {
            self.control_wake.try_wait(|_| {}).map_err(err("control listener"))?;
            self.control_unreset.set(0);
        } else {
            self.control_unreset.set(unreset);
        }
        while let Some(s) = self.control.receive().map_err(err("receive control"))? {
            match ControlKind::try_from(s.payload().kind) {
                Ok(ControlKind::Gone | ControlKind::Frozen | ControlKind::HostFault) => {
                    inbox.control.push(*s.payload())
                }
                Ok(ControlKind::Stop) => inbox.stop = true,
                Err(_) => inbox.unknown += 1,
            }
        }
        Ok(())
    }

    /// Reads the command topics of every slot `wanted` says, whether or not
    /// its robot woke physics. O(1) per slot: each topic has its robot's
    /// publisher alone (or one more, rejected).
    pub fn sweep(&self, into: &mut Vec<Received>, wanted: impl Fn(usize) -> bool) -> Result<(), String> {
        for slot in (0..self.in_use.get().min(self.cmd.len())).filter(|&s| wanted(s)) {
            self.receive(slot, into)?;
        }
        Ok(())
    }

    /// Takes what robot `slot`'s command topic holds; says how many. The
    /// slot is the topic's, whatever the message says.
    fn receive(&self, slot: usize, into: &mut Vec<Received>) -> Result<usize, String> {
        receive_cmd(&self.cmd[slot], slot, into)
    }

    /// Asks the supervisor for a process action.
    pub fn ask(&self, r: ProcRequest) -> Result<(), String> {
        let sample = self.request.loan_uninit().map_err(err("loan request"))?;
        sample.write_payload(r).send().map_err(err("send request"))?;
        self.request_wake.notify().map_err(err("notify request"))?;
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
    ) -> Result<(), String> {
        send_sense(&self.sense[slot], &self.wake[slot], header, count, neighbour)
    }

    /// Tells robot `slot` to exit.
    pub fn stop(&self, slot: usize) -> Result<(), String> {
        self.send(slot, SenseHeader::stop(), 0, |_| Neighbour::default())
    }
}
