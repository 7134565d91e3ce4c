//! One robot's ports as their creator holds them ([`SlotPorts`]): physics
//! for the robots of this machine, a host's bridge for its own.

use super::{
    EventError, ReceiveCommandError, SemSvc, SendSenseError, SenseWake, SlotPortsError, Svc, service_name, wake_event,
};
use crate::{self as transport, CmdMsg, SenseHeader};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use swarm_core::Neighbour;

/// One robot's three services, as their creator (physics, or a host's
/// bridge for the robots it runs) makes them: the robot's sense topic and
/// wake-up, its command topic (the wake-up for commands is everybody's one
/// [`command_event`]).
pub struct SlotPorts {
    pub sense: Publisher<Svc, [Neighbour], SenseHeader>,
    pub wake: SenseWake,
    pub cmd: Subscriber<Svc, CmdMsg, ()>,
}

impl SlotPorts {
    /// Creates robot `slot`'s services on `node`, its sense samples sized
    /// for `max_neighbours`; its sense wake-up a semaphore on `sem` if
    /// given (the slot wakes by [`Wake::Semaphore`]), else a socket on `node`.
    pub fn create(
        node: &Node<Svc>,
        sem: Option<&Node<SemSvc>>,
        slot: usize,
        max_neighbours: usize,
    ) -> Result<SlotPorts, SlotPortsError> {
        let svc = node
            .service_builder(&service_name(&transport::sense_topic(slot)).map_err(SlotPortsError::Name)?)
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
            .map_err(|source| SlotPortsError::Topic { what: "create sense topic", source })?;
        let sense = svc
            .publisher_builder()
            .max_loaned_samples(1)
            .initial_max_slice_len(max_neighbours.max(1))
            .create()
            .map_err(SlotPortsError::Publisher)?;
        let name = transport::sense_wake(slot);
        let notifier = |source| EventError::Notifier { what: "sense notifier", source };
        let wake = match sem {
            Some(sem) => SenseWake::Semaphore(
                wake_event(sem, &name, "create sense event")?.notifier_builder().create().map_err(notifier)?,
            ),
            None => SenseWake::Socket(
                wake_event(node, &name, "create sense event")?.notifier_builder().create().map_err(notifier)?,
            ),
        };
        let svc = node
            .service_builder(&service_name(&transport::cmd_topic(slot)).map_err(SlotPortsError::Name)?)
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
            .map_err(|source| SlotPortsError::Topic { what: "create command topic", source })?;
        let cmd = svc.subscriber_builder().create().map_err(SlotPortsError::Subscriber)?;
        Ok(SlotPorts { sense, wake, cmd })
    }

    /// Sends the robot its sense: the header, and the `count` neighbour
    /// messages `neighbour(k)` writes straight into the shared-memory sample.
    pub fn send(
        &self,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), SendSenseError> {
        self.send_unwoken(header, count, neighbour)?;
        self.wake()
    }

    /// [`SlotPorts::send`] but for the wake-up: the sample is there for
    /// the robot to read, and it sleeps on until [`SlotPorts::wake`].
    pub fn send_unwoken(
        &self,
        header: SenseHeader,
        count: usize,
        neighbour: impl FnMut(usize) -> Neighbour,
    ) -> Result<(), SendSenseError> {
        let mut sample = self.sense.loan_slice_uninit(count).map_err(SendSenseError::Loan)?;
        *sample.user_header_mut() = header;
        sample.write_from_fn(neighbour).send().map_err(SendSenseError::Send)?;
        Ok(())
    }

    /// Wakes the robot (to read the sense sent last).
    pub fn wake(&self) -> Result<(), SendSenseError> {
        self.wake.notify().map_err(SendSenseError::Notify)?;
        Ok(())
    }

    /// Takes what the command topic holds (the slot is the topic's, whatever
    /// the message says); says how many.
    pub fn receive(&self, slot: usize, into: &mut Vec<Received>) -> Result<usize, ReceiveCommandError> {
        let before = into.len();
        while let Some(s) = self.cmd.receive().map_err(ReceiveCommandError)? {
            into.push(Received { msg: CmdMsg { slot: slot as u32, ..*s.payload() }, from: s.origin() });
        }
        Ok(into.len() - before)
    }
}

/// A command and the publisher it came from.
#[derive(Clone, Copy, Debug)]
pub struct Received {
    pub msg: CmdMsg,
    pub from: UniquePublisherId,
}
