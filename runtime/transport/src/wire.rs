//! The wire: what the run's processes send each other, as `#[repr(C)]`
//! plain data written straight into shared-memory samples.

use iceoryx2::prelude::*;
use swarm_core::message::{Command, Reference};
use swarm_core::tick::Outgoing;

pub use swarm_core::message::MAX_NEIGHBOURS;

/// A wire enum: sent as its `u32` (a message written by another process may
/// hold any bits, and an enum with a bad discriminant in shared memory would
/// be undefined behaviour), read back with `TryFrom<u32>`, which names a
/// value it does not know.
macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        #[repr(u32)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }

        impl TryFrom<u32> for $name {
            type Error = UnknownKind;
            fn try_from(k: u32) -> Result<$name, UnknownKind> {
                match k {
                    $($n => Ok($name::$v),)+
                    other => Err(UnknownKind { what: stringify!($name), value: other }),
                }
            }
        }

        impl From<$name> for u32 {
            fn from(k: $name) -> u32 {
                k as u32
            }
        }
    };
}

/// A wire message's kind field held a value its type does not define.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownKind {
    pub what: &'static str,
    pub value: u32,
}

impl std::fmt::Display for UnknownKind {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "unknown {} {}", self.what, self.value)
    }
}

impl std::error::Error for UnknownKind {}

wire_enum! {
    /// [`SenseHeader::kind`]: what physics tells a robot.
    SenseKind {
        /// A tick's sense: act on it.
        Tick = 0,
        /// The run is over (or the scenario removed the robot): exit.
        Stop = 1,
    }
}

wire_enum! {
    /// [`CmdMsg::kind`]: what a robot tells physics.
    CmdKind {
        /// A tick's command.
        Tick = 0,
        /// The robot's ports are open: it can be asked.
        Ready = 2,
    }
}

wire_enum! {
    /// [`ControlMsg::kind`]: what the supervisor tells physics.
    ControlKind {
        /// A robot's process ended.
        Gone = 1,
        /// Stop the run in order (SIGINT, SIGTERM).
        Stop = 2,
        /// A freeze was applied (the SIGSTOP went out at `seen_ns`).
        Frozen = 3,
        /// A scenario's host fault on host `slot` has been carried out (or
        /// failed, which the supervisor says on stderr): seen at `seen_ns`.
        HostFault = 4,
        /// Host `slot` no longer holds the run (its daemon or its link
        /// died, seen at `seen_ns`): its robots are gone, and robots placed
        /// there start here until it is back.
        HostDown = 5,
        /// A daemon at host `slot`'s endpoint took the run again, with the
        /// offer tagged `tag`: robots placed there start there again.
        HostBack = 6,
    }
}

/// What physics tells a host's bridge to do with one of its robots (an
/// item of the frame to the host): a scenario's process action, carried
/// out there as the supervisor carries it out here.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HostOrder {
    /// Start the slot's robot, facing `heading`.
    Start { heading: f64 },
    /// SIGKILL its process, then start a new one facing `heading`.
    Restart { heading: f64 },
    /// SIGKILL its process.
    Kill,
    /// Tell it to exit (a removal, or the run's end).
    Stop,
    /// SIGSTOP, and say when it went out.
    Freeze,
    /// SIGCONT.
    Thaw,
}

wire_enum! {
    /// [`ProcRequest::kind`]: a scenario's process action, physics → supervisor.
    RequestKind {
        Spawn = 1,
        Kill = 2,
        Freeze = 3,
        Thaw = 4,
        Restart = 5,
        /// An admitted robot's iceoryx2 node (`pid`, `node`): the supervisor
        /// cleans it alone once the process has been reaped.
        Node = 6,
        /// A scenario's `host` event: `slot` is the host (0 = the first
        /// given), `fault` what it does ([`HostFaultKind`]), `ms` a delay's.
        Host = 7,
    }
}

wire_enum! {
    /// [`ProcRequest::fault`]: what a scenario's `host` event does.
    HostFaultKind {
        /// SIGKILL of the host's daemon and its robots.
        Kill = 1,
        /// Its link drops until a [`HostFaultKind::Heal`].
        Cut = 2,
        Heal = 3,
        /// Its commands leave it `ms` late (0: on time again).
        Delay = 4,
    }
}

/// What the physics process sends one robot each tick, besides the
/// neighbours themselves (the sample's payload slice).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[type_name("swarm::SenseHeader")]
pub struct SenseHeader {
    pub tick: u64,
    pub time: f64,
    pub dt: f64,
    /// CLOCK_MONOTONIC when physics published it, ns.
    pub sent_ns: u64,
    pub kind: u32,
    pub robots: u32,
    pub target: u32,
    pub informed: u32,
    /// Non-zero: notify `cmd/wake` after answering (lockstep, where
    /// physics sleeps on it; realtime reads commands at the deadline).
    pub wake: u32,
    /// Non-zero: `goal` holds what a central planner told this robot
    /// (`Sense::goal`). It fills the four bytes that would otherwise pad
    /// the u32s to `reference`'s 8-byte alignment.
    pub has_goal: u32,
    pub reference: Reference,
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub goal: [f64; 2],
}

/// What a robot answers.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("swarm::CmdMsg")]
pub struct CmdMsg {
    /// The tick this answers (any value for [`CmdKind::Ready`]).
    pub tick: u64,
    /// The sender's own slot: which sense topic it listens on. Physics uses it
    /// to route; it never reaches another robot.
    pub slot: u32,
    pub kind: u32,
    /// CLOCK_MONOTONIC when the agent woke and when it published, ns.
    pub woke_ns: u64,
    pub sent_ns: u64,
    /// How long the behaviour step took, ns.
    pub compute_ns: u64,
    pub command: Command,
    /// The sender's proof ([`crate::admission::proof`]: its token never
    /// goes into shared memory): physics drops what does not carry the one
    /// its publisher makes.
    pub proof: u64,
    /// [`CmdKind::Ready`]: the sender's pid and its iceoryx2 node's id
    /// (`UniqueNodeId::value`), for the clean-up after it dies.
    pub pid: u32,
    pub node: u128,
    /// [`CmdKind::Ready`]: the id of its second node, of its sense
    /// wake-up's semaphore ([`crate::ports::semaphore_node`]); 0: it has none.
    pub wake_node: u128,
}

/// Supervisor → physics.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[type_name("swarm::ControlMsg")]
pub struct ControlMsg {
    pub kind: u32,
    pub slot: u32,
    /// [`ControlKind::Gone`], [`ControlKind::Frozen`]: CLOCK_MONOTONIC when
    /// the supervisor learnt the process ended (or sent SIGSTOP), ns.
    pub seen_ns: u64,
    /// [`ControlKind::Gone`] after a scenario's kill: when the SIGKILL went
    /// out, ns (0: not killed by the scenario; see [`ControlMsg::killed_at`]).
    pub killed_ns: u64,
    /// [`ControlKind::HostBack`]: the tag of the offer the host took.
    pub tag: u64,
}

impl ControlMsg {
    pub fn new(kind: ControlKind, slot: usize, seen_ns: u64, killed_ns: Option<u64>) -> ControlMsg {
        ControlMsg { kind: kind.into(), slot: slot as u32, seen_ns, killed_ns: killed_ns.unwrap_or(0), tag: 0 }
    }

    /// Host `host` took the run again with the offer tagged `tag`.
    pub fn host_back(host: usize, tag: u64, seen_ns: u64) -> ControlMsg {
        ControlMsg { tag, ..ControlMsg::new(ControlKind::HostBack, host, seen_ns, None) }
    }

    /// When the scenario's SIGKILL went out, if it did.
    pub fn killed_at(&self) -> Option<u64> {
        (self.killed_ns != 0).then_some(self.killed_ns)
    }
}

impl SenseHeader {
    /// The header of one tick's sense, as physics sends it at `sent_ns`;
    /// `wake`: the robot notifies physics when it has answered.
    pub fn tick(o: &Outgoing, sent_ns: u64, wake: bool) -> SenseHeader {
        SenseHeader {
            tick: o.tick,
            time: o.time,
            dt: o.dt,
            sent_ns,
            kind: SenseKind::Tick.into(),
            robots: o.robots,
            target: o.target,
            informed: o.reference.is_some() as u32,
            wake: wake as u32,
            has_goal: o.goal.is_some() as u32,
            reference: o.reference.unwrap_or_default(),
            position: o.position.into(),
            velocity: o.velocity.into(),
            goal: o.goal.unwrap_or_default().into(),
        }
    }

    /// Tells a robot to exit.
    pub fn stop() -> SenseHeader {
        SenseHeader { kind: SenseKind::Stop.into(), ..Default::default() }
    }

    /// The sense a behaviour gets from this header and its sample's
    /// neighbours: the inverse of [`SenseHeader::tick`].
    pub fn sense<'a>(&self, neighbours: &'a [swarm_core::Neighbour]) -> swarm_core::Sense<'a> {
        swarm_core::Sense {
            tick: self.tick,
            time: self.time,
            dt: self.dt,
            robots: self.robots,
            target: self.target,
            reference: (self.informed != 0).then_some(self.reference),
            goal: (self.has_goal != 0).then_some(self.goal.into()),
            position: self.position.into(),
            velocity: self.velocity.into(),
            neighbours,
        }
    }
}

/// Physics → supervisor: a scenario's process action on robot `slot`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[type_name("swarm::ProcRequest")]
pub struct ProcRequest {
    pub kind: u32,
    pub slot: u32,
    /// The new brain's initial heading interpretation (spawn, restart).
    pub heading: f64,
    /// CLOCK_MONOTONIC when physics asked, ns.
    pub sent_ns: u64,
    /// [`RequestKind::Node`]: the robot process and its node's id.
    pub pid: u32,
    /// [`RequestKind::Host`]: a [`HostFaultKind`], and a delay's ms.
    pub fault: u32,
    pub ms: u32,
    pub node: u128,
    /// [`RequestKind::Node`]: its semaphore node's id (0: none).
    pub wake_node: u128,
}

/// A node id as iceoryx2 makes it from its raw value (it has no public
/// constructor but its serde form, `{payload_value, unique_value}`).
pub fn node_id(raw: u128) -> Option<iceoryx2::identifiers::UniqueNodeId> {
    let v = serde_json::json!({ "payload_value": raw as u64, "unique_value": (raw >> 64) as u64 });
    serde_json::from_value(v).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_kinds_round_trip_and_unknown_ones_are_named() {
        let kinds =
            [RequestKind::Spawn, RequestKind::Kill, RequestKind::Freeze, RequestKind::Thaw, RequestKind::Restart];
        for k in kinds.into_iter().chain([RequestKind::Node, RequestKind::Host]) {
            assert_eq!(RequestKind::try_from(u32::from(k)), Ok(k));
        }
        assert_eq!(CmdKind::try_from(2), Ok(CmdKind::Ready));
        let e = ControlKind::try_from(7).unwrap_err();
        assert_eq!(e.to_string(), "unknown ControlKind 7");
        assert!(SenseKind::try_from(u32::MAX).is_err());
    }

    #[test]
    fn a_sense_header_carries_what_the_tick_sent() {
        let world = swarm_core::World::new(vec![[1.0, 2.0].into()]);
        let o = swarm_core::tick::Outgoing {
            tick: 7,
            time: 0.07,
            dt: 0.01,
            robots: 1,
            target: 2,
            reference: Some(swarm_core::Reference { position: [3.0, 4.0], ..Default::default() }),
            goal: Some([-5.0, 0.25].into()),
            position: [1.0, 2.0].into(),
            velocity: [0.5, 0.0].into(),
            neighbours: swarm_core::tick::Neighbours::Medium { world: &world, broadcasts: &[None], slots: &[] },
        };
        let s = SenseHeader::tick(&o, 99, true).sense(&[]);
        assert_eq!((s.tick, s.time, s.dt, s.robots, s.target), (7, 0.07, 0.01, 1, 2));
        assert_eq!((s.position, s.velocity), ([1.0, 2.0].into(), [0.5, 0.0].into()));
        assert_eq!(s.reference.map(|r| r.position), Some([3.0, 4.0]));
        assert_eq!(s.goal, Some([-5.0, 0.25].into()));
        let bare = SenseHeader::tick(&swarm_core::tick::Outgoing { reference: None, goal: None, ..o }, 0, true);
        assert_eq!(bare.sense(&[]).reference.map(|_| ()), None);
        assert_eq!((bare.has_goal, bare.sense(&[]).goal), (0, None));
    }

    #[test]
    fn a_node_id_survives_its_raw_value() {
        let runs = std::env::temp_dir().join(format!("swarm-wire-test-{}", std::process::id()));
        let (ns, lease) = crate::Namespace::create(&runs, std::process::id()).unwrap();
        let node = NodeBuilder::new()
            .config(&ns.config().unwrap())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        assert_eq!(node_id(node.id().value()), Some(*node.id()));
        assert_eq!(
            node_id(node.id().value()).unwrap().pid::<ipc::Service>().unwrap().value() as u32,
            std::process::id()
        );
        drop(node);
        ns.remove();
        lease.release();
        let _ = std::fs::remove_dir_all(&runs);
    }

    #[test]
    fn messages_are_small_plain_old_data() {
        // The medium copies one neighbour's 136 bytes per sensed robot.
        assert_eq!(std::mem::size_of::<swarm_core::Neighbour>(), 136);
        assert!(std::mem::size_of::<SenseHeader>() <= 176);
        // No implicit padding: the u32s fill the bytes before `reference`,
        // and the header is a whole number of its 8-byte words.
        assert_eq!(std::mem::offset_of!(SenseHeader, reference), std::mem::offset_of!(SenseHeader, has_goal) + 4);
        assert_eq!(std::mem::size_of::<SenseHeader>(), std::mem::offset_of!(SenseHeader, goal) + 16);
    }
}
