//! One run's iceoryx2 namespace and the names of its services.

use crate::sys;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::path::{Path as StdPath, PathBuf};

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
}
