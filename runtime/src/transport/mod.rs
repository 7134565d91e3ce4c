//! The transport of the multi-process runtime: iceoryx2 namespaces, service
//! names and the wire messages. This module and [`sys`] are the runtime's I/O
//! edge; everything else in the crate stays pure.
//!
//! Topics (all inside one run's namespace):
//! - `sense/<slot>` (pub-sub, physics → agent) and `sense/<slot>/wake` (event):
//!   each robot's own sense: a [`SenseHeader`] (user header) and a slice of
//!   exactly as many [`Neighbour`](crate::Neighbour)s as it senses, written by the medium straight
//!   into the loaned sample;
//! - `cmd` (pub-sub, every agent → physics) and `cmd/wake` (event): [`CmdMsg`];
//! - `control` (pub-sub, supervisor → physics) and `control/wake` (event):
//!   [`ControlMsg`] (a robot is gone, stop);
//! - `request` (pub-sub, physics → supervisor) and `request/wake` (event):
//!   [`ProcRequest`] (a scenario's process actions: spawn, kill, freeze, thaw,
//!   restart).

pub mod sys;

use crate::message::{Command, Reference};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::path::{Path as StdPath, PathBuf};

/// Upper bound of `robot.max_neighbours`, the capacity of a sense sample.
pub const MAX_NEIGHBOURS: usize = 1024;

/// `SenseMsg::kind` / `CmdMsg::kind` values.
pub const KIND_TICK: u32 = 0;
pub const KIND_STOP: u32 = 1;
pub const KIND_READY: u32 = 2;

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
    pub reference: Reference,
    pub position: [f64; 2],
    pub velocity: [f64; 2],
}

/// What a robot answers.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("swarm::CmdMsg")]
pub struct CmdMsg {
    /// The tick this answers (any value for `KIND_READY`).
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
}

/// `ControlMsg::kind` values.
pub const CONTROL_GONE: u32 = 1;
pub const CONTROL_STOP: u32 = 2;
/// A freeze was applied (the SIGSTOP went out at `seen_ns`).
pub const CONTROL_FROZEN: u32 = 3;

/// Supervisor → physics.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[type_name("swarm::ControlMsg")]
pub struct ControlMsg {
    pub kind: u32,
    pub slot: u32,
    /// `CONTROL_GONE`: CLOCK_MONOTONIC when the supervisor learnt the
    /// process ended, ns.
    pub seen_ns: u64,
    /// `CONTROL_GONE` after a scenario's kill: when the SIGKILL went out, ns
    /// (0 otherwise).
    pub killed_ns: u64,
}

/// `ProcRequest::kind` values.
pub const REQUEST_SPAWN: u32 = 1;
pub const REQUEST_KILL: u32 = 2;
pub const REQUEST_FREEZE: u32 = 3;
pub const REQUEST_THAW: u32 = 4;
pub const REQUEST_RESTART: u32 = 5;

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
}

/// One run's private iceoryx2 namespace: a unique prefix for its shared-memory
/// objects and its own root folder, so two runs never meet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Namespace {
    pub prefix: String,
    pub root: PathBuf,
}

/// Where every run's root folder lives; a folder's name starts with the pid
/// of the supervisor that owns it, so leftovers of dead runs can be found.
pub const RUNS_ROOT: &str = "/dev/shm/swarm-iox";

impl Namespace {
    /// A fresh namespace owned by process `pid`.
    pub fn fresh(pid: u32, nonce: u32) -> Namespace {
        let tag = format!("sw{pid}x{nonce:x}");
        Namespace { prefix: format!("{tag}_"), root: StdPath::new(RUNS_ROOT).join(&tag) }
    }

    pub fn from_parts(prefix: &str, root: &str) -> Namespace {
        Namespace { prefix: prefix.to_string(), root: PathBuf::from(root) }
    }

    /// The supervisor pid encoded in the namespace's name.
    pub fn owner(&self) -> Option<u32> {
        self.prefix.strip_prefix("sw")?.split('x').next()?.parse().ok()
    }

    /// The iceoryx2 config of this namespace, with the automatic dead-node
    /// scans off (they make every process's start O(N), the swarm's O(N²)):
    /// dead robots are cleaned explicitly when the supervisor reports them.
    pub fn config(&self) -> Result<Config, String> {
        self.config_for(0)
    }

    /// [`Namespace::config`] for a process that subscribes to a topic with
    /// up to `publishers` publishers (physics and the command topic): iceoryx2
    /// keeps the unread samples of departed publishers in a buffer of that
    /// size, and drops them beyond it.
    pub fn config_for(&self, publishers: usize) -> Result<Config, String> {
        let mut config = Config::default();
        let expired = &mut config.defaults.publish_subscribe.subscriber_expired_connection_buffer;
        *expired = (*expired).max(publishers + 8);
        config.global.prefix = FileName::new(self.prefix.as_bytes()).map_err(|e| format!("prefix: {e:?}"))?;
        let root = format!("{}/", self.root.display());
        config.global.set_root_path(&Path::new(root.as_bytes()).map_err(|e| format!("root path: {e:?}"))?);
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        Ok(config)
    }

    /// Removes every shared-memory object and file of the namespace. Returns
    /// how many shared-memory objects there were.
    pub fn remove(&self) -> usize {
        let mut n = 0;
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    n += 1;
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&self.root);
        n
    }

    /// Shared-memory objects of the namespace that still exist.
    pub fn leftovers(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(&self.prefix) {
                    out.push(name);
                }
            }
        }
        if self.root.exists() {
            out.push(self.root.display().to_string());
        }
        out
    }

    /// Namespaces under [`RUNS_ROOT`] whose owning supervisor no longer runs.
    pub fn stale() -> Vec<Namespace> {
        let mut out = Vec::new();
        let Ok(rd) = std::fs::read_dir(RUNS_ROOT) else { return out };
        for e in rd.flatten() {
            let tag = e.file_name().to_string_lossy().into_owned();
            let ns = Namespace { prefix: format!("{tag}_"), root: e.path() };
            if let Some(pid) = ns.owner()
                && !sys::process_exists(pid)
            {
                out.push(ns);
            }
        }
        out
    }
}

pub fn service(name: &str) -> Result<ServiceName, String> {
    ServiceName::new(name).map_err(|e| format!("service name {name:?}: {e:?}"))
}

pub fn sense_topic(slot: usize) -> String {
    format!("sense/{slot}")
}

pub fn sense_wake(slot: usize) -> String {
    format!("sense/{slot}/wake")
}

pub const CMD_TOPIC: &str = "cmd";
pub const CMD_WAKE: &str = "cmd/wake";
pub const CONTROL_TOPIC: &str = "control";
pub const CONTROL_WAKE: &str = "control/wake";
pub const REQUEST_TOPIC: &str = "request";
pub const REQUEST_WAKE: &str = "request/wake";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespace_names_its_owner() {
        let ns = Namespace::fresh(4242, 0xbeef);
        assert_eq!(ns.owner(), Some(4242));
        assert!(ns.prefix.ends_with('_'));
        assert!(ns.config().is_ok());
    }

    #[test]
    fn messages_are_small_plain_old_data() {
        // The medium copies one neighbour's 136 bytes per sensed robot.
        assert_eq!(std::mem::size_of::<crate::Neighbour>(), 136);
        assert!(std::mem::size_of::<SenseHeader>() <= 160);
    }
}
