//! What leader and followers share: the two message types, the service names of each variant,
//! the service types (`Svc`, and `SemSvc` for `per-sem`'s tick events) and the iceoryx2 config
//! of one run.

use anyhow::{Result, anyhow};
use iceoryx2::prelude::*;

pub type Svc = ipc::Service;
/// The tick events' service type of `per-sem`.
pub type SemSvc = swarm_transport::semaphore::Service;

/// `Tick::kind` values.
pub const KIND_TICK: u32 = 0;
pub const KIND_EXIT: u32 = 1;
/// `Reply::tick` of the "I am ready" message.
pub const READY: u64 = u64::MAX;
/// `Reply::tick` of the "bye, here is my CPU usage" message.
pub const BYE: u64 = u64::MAX - 1;
/// `Tick::target` in the shared variant (the message is for everybody).
pub const ALL: u32 = u32::MAX;

/// Leader -> follower. Small, fixed size, written straight into the loaned sample.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("swarm_fanout::Tick")]
pub struct Tick {
    pub tick: u64,
    pub kind: u32,
    /// Follower index this message is for (`per`/`keyed`) or `ALL` (`shared`).
    pub target: u32,
    pub data: [f64; 4],
}

/// Follower -> leader.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("swarm_fanout::Reply")]
pub struct Reply {
    pub tick: u64,
    pub index: u32,
    /// Open file descriptors of the follower (measured on tick 2 and when ready).
    pub fds: u32,
    /// Times the follower found a tick only after its heal timeout (lost wake-up).
    pub heals: u32,
    pub _pad: u32,
    /// tick reply: `[tick.data[0], index, 2 * tick.data[2], ok]`, ok = 1.0 if the tick was
    /// meant for us; BYE: `[cpu_us, voluntary csw, involuntary csw, measured ticks]`.
    pub data: [f64; 4],
}

impl Reply {
    /// Does this tick reply carry what the leader sent for tick `k`?
    pub fn answers(&self, k: u64) -> bool {
        self.data[0] == k as f64 && self.data[2] == 1.0 && self.data[3] == 1.0
    }
}

/// How the leader reaches the followers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// One tick service with N subscribers, one event service with N listeners.
    Shared,
    /// One tick service and one event service per follower.
    Per,
    /// One tick service per follower, one event service woken per `ListenerKey`.
    Keyed,
    /// As `per`, but each follower's event service is a `semaphore::Service` (a semaphore in
    /// shared memory, no socket), and the follower sleeps in `Listener::blocking_wait`.
    PerSem,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Shared => "shared",
            Variant::Per => "per",
            Variant::Keyed => "keyed",
            Variant::PerSem => "per-sem",
        }
    }
    /// one pub-sub service per follower?
    pub fn per_follower_data(self) -> bool {
        self != Variant::Shared
    }
    /// one event service per follower?
    pub fn per_follower_event(self) -> bool {
        matches!(self, Variant::Per | Variant::PerSem)
    }
    /// are the tick events `semaphore::Service`'s (the rest stays `Svc`)?
    pub fn by_semaphore(self) -> bool {
        self == Variant::PerSem
    }
    pub fn tick_service(self, index: usize) -> String {
        if self.per_follower_data() { format!("sfo/sense/{index}") } else { "sfo/tick".to_string() }
    }
    pub fn tick_event(self, index: usize) -> String {
        if self.by_semaphore() {
            format!("sfo/sense_sem/{index}")
        } else if self.per_follower_event() {
            format!("sfo/sense_ev/{index}")
        } else {
            "sfo/tick_ev".to_string()
        }
    }
}

/// The reply service follower `index` publishes on: its own (`--reply per`) or the shared one.
pub fn reply_service(per: bool, index: usize) -> String {
    if per { format!("sfo/cmd/{index}") } else { "sfo/reply".to_string() }
}

pub const REPLY_EVENT: &str = "sfo/reply_ev";

/// iceoryx2's semantic-string errors are not `std::error::Error`; turn any Debug error into anyhow.
pub fn sem<T, E: std::fmt::Debug>(r: std::result::Result<T, E>, what: &str) -> Result<T> {
    r.map_err(|e| anyhow!("{what}: {e:?}"))
}

pub fn service_name(s: &str) -> Result<ServiceName> {
    sem(ServiceName::new(s), "service name")
}

/// The iceoryx2 config of one run: its own prefix and root path, no automatic dead-node scans
/// (unless `scan`, to measure what they cost).
pub fn make_config(prefix: &str, root: &str, scan: bool) -> Result<Config> {
    let mut config = Config::default();
    config.global.prefix = sem(FileName::new(prefix.as_bytes()), "invalid prefix")?;
    config.global.set_root_path(&sem(Path::new(root.as_bytes()), "invalid root path")?);
    // Every node creation / service open / node drop would otherwise list all nodes of the
    // namespace and probe each one (O(N) per process => O(N^2) at startup).
    config.global.node.cleanup_dead_nodes_on_creation = scan;
    config.global.node.cleanup_dead_nodes_on_destruction = scan;
    config.global.service.cleanup_dead_nodes_on_open = scan;
    Ok(config)
}
