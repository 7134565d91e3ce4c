//! One run's iceoryx2 namespace and the names of its services.
//!
//! Every run of a user lives under that user's private runtime root (see
//! [`runs_root`]): a directory only its owner can enter, checked before
//! use. A run holds an exclusive `flock` on its lock file for as long as it
//! lives; the stale sweep removes a namespace only when it can take that
//! lock, which proves the owner dead in any PID namespace.

use crate::sys::{self, RandomError};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::fs::File;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path as StdPath, PathBuf};

/// One run's private iceoryx2 namespace: a unique prefix for its shared-memory
/// objects and its own root folder, so two runs never meet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Namespace {
    pub prefix: String,
    pub root: PathBuf,
}

/// Overrides where the runtime root is (tests give each their own).
pub const RUNTIME_DIR_VAR: &str = "SWARM_RUNTIME_DIR";

/// Departed publishers whose unread samples a subscriber keeps (see
/// [`Namespace::config`]).
pub const EXPIRED_CONNECTIONS: usize = 4;

/// The runtime root of this user: `$SWARM_RUNTIME_DIR`, else
/// `/dev/shm/swarm-iox-<uid>` (tmpfs: iceoryx2's event sockets and files
/// are cheaper there than on /tmp).
pub fn runs_root() -> PathBuf {
    match std::env::var_os(RUNTIME_DIR_VAR) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => PathBuf::from(format!("/dev/shm/swarm-iox-{}", sys::euid())),
    }
}

/// The longest runtime root: beneath it iceoryx2 makes each event's socket
/// as `ROOT/TAG/TAG_ID.event`, TAG `sw<pid>x<8 hex>` (at most 18 bytes with
/// a 7-digit pid) and ID the decimal of a u128 whose top 32 bits count the
/// ids the process has made (36 digits until about 1.2 million: a host
/// daemon makes some hundred a run), 81 bytes past the root in all; a
/// socket's path has at most 108. The default root fits for uids of up to
/// 8 digits.
pub const MAX_ROOT_BYTES: usize = 108 - 81;

/// What to do about a runtime directory that is refused.
fn fix(dir: &StdPath) -> String {
    format!(
        "remove it (`rm -rf {0}`) if it is not yours, or choose another folder with {RUNTIME_DIR_VAR}",
        dir.display()
    )
}

/// Why a runtime directory cannot be used ([`private_dir`]).
#[derive(Debug, thiserror::Error)]
pub enum PrivateDirError {
    #[error(
        "{}: the runtime directory's path is {long} bytes long, at most {MAX_ROOT_BYTES} fit: iceoryx2 makes \
         sockets beneath it, and a socket's path has at most 108 bytes; choose a shorter one with {RUNTIME_DIR_VAR}",
        .dir.display()
    )]
    TooLong { dir: PathBuf, long: usize },
    #[error("{}: cannot create the runtime directory: {source}", .dir.display())]
    Create { dir: PathBuf, source: std::io::Error },
    #[error("{}: {source}", .dir.display())]
    Stat { dir: PathBuf, source: std::io::Error },
    #[error("{}: the runtime directory is not a directory but a link or a file: {}", .dir.display(), fix(.dir))]
    NotADirectory { dir: PathBuf },
    #[error("{}: the runtime directory belongs to uid {uid}, not to you (uid {euid}): {}", .dir.display(), fix(.dir))]
    NotYours { dir: PathBuf, uid: u32, euid: u32 },
    #[error(
        "{}: the runtime directory is open to other users (mode {mode:04o}; it must be 0700): {}",
        .dir.display(),
        fix(.dir)
    )]
    OpenToOthers { dir: PathBuf, mode: u32 },
}

/// Makes `dir` a directory only this user can use: creates it (mode 0700) if
/// it is missing; refuses it if it is a symlink, not a directory, owned by
/// someone else, or open to group or others. (Its parent must exist.)
pub fn private_dir(dir: &StdPath) -> Result<(), PrivateDirError> {
    let long = dir.as_os_str().len();
    if long > MAX_ROOT_BYTES {
        return Err(PrivateDirError::TooLong { dir: dir.into(), long });
    }
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(source) => return Err(PrivateDirError::Create { dir: dir.into(), source }),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|source| PrivateDirError::Stat { dir: dir.into(), source })?;
    if meta.file_type().is_symlink() || !meta.is_dir() {
        return Err(PrivateDirError::NotADirectory { dir: dir.into() });
    }
    if meta.uid() != sys::euid() {
        return Err(PrivateDirError::NotYours { dir: dir.into(), uid: meta.uid(), euid: sys::euid() });
    }
    if meta.mode() & 0o077 != 0 {
        return Err(PrivateDirError::OpenToOthers { dir: dir.into(), mode: meta.mode() & 0o7777 });
    }
    Ok(())
}

/// A private file could not be created ([`create_private`]).
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", .path.display())]
pub struct CreatePrivateError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

/// Creates a file that must not exist yet (no symlink followed), readable and
/// writable by its owner only.
pub fn create_private(path: &StdPath) -> Result<File, CreatePrivateError> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(NOFOLLOW)
        .open(path)
        .map_err(|source| CreatePrivateError { path: path.into(), source })
}

/// `O_NOFOLLOW`, as `OpenOptions` takes it.
const NOFOLLOW: i32 = rustix::fs::OFlags::NOFOLLOW.bits() as i32;

/// A run's namespace could not be made ([`Namespace::create`]).
#[derive(Debug, thiserror::Error)]
pub enum CreateNamespaceError {
    #[error(transparent)]
    Root(#[from] PrivateDirError),
    #[error(transparent)]
    Random(#[from] RandomError),
    #[error(transparent)]
    LockFile(#[from] CreatePrivateError),
    #[error("{}: flock: {source}", .path.display())]
    Lock { path: PathBuf, source: std::io::Error },
    /// The lock file's rename, or a folder's creation.
    #[error("{}: {source}", .path.display())]
    Make { path: PathBuf, source: std::io::Error },
}

/// A namespace's iceoryx2 config could not be made ([`Namespace::config`]).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("prefix: {0:?}")]
    Prefix(SemanticStringError),
    #[error("root path: {0:?}")]
    Root(SemanticStringError),
}

/// A service name iceoryx2 refuses ([`service`]).
#[derive(Debug, thiserror::Error)]
#[error("service name {name:?}: {source:?}")]
pub struct ServiceNameError {
    pub name: String,
    pub source: iceoryx2::service::service_name::ServiceNameError,
}

/// A run's hold on its namespace: an exclusive `flock` on `<tag>.lock` in the
/// runtime root, released when the owner exits however it exits.
#[derive(Debug)]
pub struct Lease {
    _file: File,
    path: PathBuf,
}

impl Lease {
    /// Ends the hold for good: the lock file goes (after the namespace has).
    pub fn release(self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Namespace {
    /// A fresh namespace of process `pid` in the private runtime root
    /// `runs`, held by the returned lease: its lock file, its iceoryx2 root
    /// folder and its own files' folder ([`Namespace::files`]) are created
    /// here, each new (never an existing one), owner-only.
    pub fn create(runs: &StdPath, pid: u32) -> Result<(Namespace, Lease), CreateNamespaceError> {
        private_dir(runs)?;
        let tag = format!("sw{pid}x{:x}", sys::random_u64()? as u32);
        let ns = Namespace { prefix: format!("{tag}_"), root: runs.join(&tag) };
        // Locked under a temporary name, then renamed: a sweep never sees
        // this run's lock file unlocked.
        let tmp = runs.join(format!("{tag}.lock.new"));
        let file = create_private(&tmp)?;
        file.lock().map_err(|source| CreateNamespaceError::Lock { path: tmp.clone(), source })?;
        let path = runs.join(format!("{tag}.lock"));
        std::fs::rename(&tmp, &path).map_err(|source| CreateNamespaceError::Make { path: path.clone(), source })?;
        let lease = Lease { _file: file, path };
        for dir in [ns.root.clone(), ns.files()] {
            std::fs::DirBuilder::new()
                .mode(0o700)
                .create(&dir)
                .map_err(|source| CreateNamespaceError::Make { path: dir.clone(), source })?;
        }
        Ok((ns, lease))
    }

    pub fn from_parts(prefix: &str, root: &str) -> Namespace {
        Namespace { prefix: prefix.to_string(), root: PathBuf::from(root) }
    }

    /// The run's own files (the robot spec, physics' report), beside its
    /// iceoryx2 root.
    pub fn files(&self) -> PathBuf {
        PathBuf::from(format!("{}.files", self.root.display()))
    }

    /// The iceoryx2 config of this namespace, with the automatic dead-node
    /// scans off (they make every process's start O(N), the swarm's O(N²)):
    /// dead robots are cleaned explicitly when the supervisor reports them.
    /// Every topic has at most two publishers (its robot or physics, and an
    /// impostor or a predecessor not cleaned up yet), so a subscriber keeps
    /// the unread samples of at most [`EXPIRED_CONNECTIONS`] departed ones:
    /// iceoryx2's default of 128 costs each subscriber 464 KiB of
    /// connection slots (93 MiB in physics at 200 robots).
    pub fn config(&self) -> Result<Config, ConfigError> {
        let mut config = Config::default();
        config.defaults.publish_subscribe.subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
        config.global.prefix = FileName::new(self.prefix.as_bytes()).map_err(ConfigError::Prefix)?;
        let root = format!("{}/", self.root.display());
        config.global.set_root_path(&Path::new(root.as_bytes()).map_err(ConfigError::Root)?);
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        Ok(config)
    }

    /// Removes the namespace: this user's shared-memory objects with its
    /// prefix, its iceoryx2 root and its files' folder. Returns how many
    /// shared-memory objects there were.
    pub fn remove(&self) -> usize {
        let mut n = 0;
        for path in self.shm_objects() {
            n += 1;
            let _ = std::fs::remove_file(path);
        }
        let _ = std::fs::remove_dir_all(&self.root);
        let _ = std::fs::remove_dir_all(self.files());
        n
    }

    /// This user's objects in /dev/shm with the namespace's prefix (another
    /// user's are none of ours to touch, whatever their name).
    fn shm_objects(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                let ours = e.metadata().is_ok_and(|m| m.uid() == sys::euid());
                if ours && e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    out.push(e.path());
                }
            }
        }
        out
    }

    /// Takes group and others' access away from the namespace's objects in
    /// /dev/shm: iceoryx2 0.10 makes its global management segment
    /// (`<prefix>…_node.0_10_0.global_mgmt`) 0666; everything else it makes
    /// is 0600, or lives in the private root. Returns how many it changed.
    pub fn tighten(&self) -> usize {
        use std::os::unix::fs::PermissionsExt;
        let mut n = 0;
        for path in self.shm_objects() {
            let Ok(meta) = std::fs::symlink_metadata(&path) else { continue };
            if meta.is_file() && meta.mode() & 0o077 != 0 {
                let mode = std::fs::Permissions::from_mode(meta.mode() & 0o700);
                n += std::fs::set_permissions(&path, mode).is_ok() as usize;
            }
        }
        n
    }

    /// Shared-memory objects and folders of the namespace that still exist.
    pub fn leftovers(&self) -> Vec<String> {
        let mut out: Vec<String> = self.shm_objects().iter().map(|p| p.display().to_string()).collect();
        for dir in [self.root.clone(), self.files()] {
            if dir.exists() {
                out.push(dir.display().to_string());
            }
        }
        out
    }

    /// Namespaces in the runtime root `runs` whose owner is provably gone:
    /// their lock could be taken (it is held until the namespace is removed
    /// and the lease released). A run whose owner lives, in this PID
    /// namespace or another, holds its lock and is never among them.
    pub fn stale(runs: &StdPath) -> Vec<(Namespace, Lease)> {
        let mut out = Vec::new();
        // Nothing to sweep in a root that is missing (not made here) or not private.
        if std::fs::symlink_metadata(runs).is_err() || private_dir(runs).is_err() {
            return out;
        }
        let Ok(rd) = std::fs::read_dir(runs) else { return out };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(tag) = name.strip_suffix(".lock").filter(|t| t.starts_with("sw")) else { continue };
            let path = e.path();
            let Ok(file) = std::fs::OpenOptions::new().read(true).custom_flags(NOFOLLOW).open(&path) else {
                continue;
            };
            let ours = file.metadata().is_ok_and(|m| m.is_file() && m.uid() == sys::euid());
            if ours && file.try_lock().is_ok() {
                let ns = Namespace { prefix: format!("{tag}_"), root: runs.join(tag) };
                out.push((ns, Lease { _file: file, path }));
            }
        }
        out
    }

    /// Removes every stale namespace in `runs` (see [`Namespace::stale`]);
    /// returns each one's prefix and how many shared-memory objects it had.
    pub fn sweep(runs: &StdPath) -> Vec<(String, usize)> {
        let mut out = Vec::new();
        for (ns, lease) in Namespace::stale(runs) {
            let n = ns.remove();
            lease.release();
            out.push((ns.prefix, n));
        }
        out
    }
}

/// A robot process's nodes, as its READY reports them ([`crate::CmdMsg`]),
/// for the clean-up after it dies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RobotNodes {
    /// Its node (`ipc::Service`'s).
    pub node: u128,
    /// Its semaphore node ([`crate::ports::semaphore_node`]), if its slot
    /// wakes by semaphore.
    pub wake_node: Option<u128>,
}

impl RobotNodes {
    /// As a READY (or a request) carries them: `wake_node` 0 is none.
    pub fn new(node: u128, wake_node: u128) -> RobotNodes {
        RobotNodes { node, wake_node: (wake_node != 0).then_some(wake_node) }
    }
}

/// Removes the nodes of the reaped process `pid` by their ids. Only for
/// nodes whose process is gone (iceoryx2 aborts the caller on a live one):
/// each id must name `pid` as its creator, and `pid` has been reaped. False
/// if it could not remove them all (the caller then scans:
/// [`cleanup_dead_nodes`]).
pub fn remove_dead_node(config: &iceoryx2::config::Config, pid: u32, nodes: RobotNodes) -> bool {
    let node = remove_dead_node_of::<ipc::Service>(config, pid, nodes.node);
    let wake = nodes.wake_node.is_none_or(|raw| remove_dead_node_of::<crate::ports::SemSvc>(config, pid, raw));
    node && wake
}

/// [`remove_dead_node`]'s removal of one node, made with service type `S`
/// (a node's resources go with the type that made them: a listener's event
/// is a socket or a semaphore).
fn remove_dead_node_of<S: iceoryx2::service::Service>(config: &iceoryx2::config::Config, pid: u32, raw: u128) -> bool {
    use iceoryx2::node::{DeadNodeView, NodeCleanupFailure, NodeDetails};
    let Some(id) = crate::node_id(raw) else { return false };
    if id.pid::<S>().ok().map(|p| p.value() as u32) != Some(pid) {
        return false;
    }
    let details = NodeDetails::__internal_new(&None, config);
    matches!(
        DeadNodeView::<S>::__internal_try_remove_stale_resources(id, details),
        Ok(()) | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp)
    )
}

/// Removes the resources of every dead node of the namespace (a scan of
/// every node, O(nodes)), each with the service type that made it: a
/// listing shows every node whatever its type, so the semaphore nodes, told
/// by their names ([`crate::semaphore::is_node`]), go as
/// [`crate::ports::SemSvc`]'s, the others as `ipc::Service`'s. Returns how
/// many it removed.
pub fn cleanup_dead_nodes(config: &iceoryx2::config::Config) -> usize {
    use crate::semaphore::is_node;
    cleanup_dead_nodes_of::<ipc::Service>(config, |name| !is_node(name))
        + cleanup_dead_nodes_of::<crate::ports::SemSvc>(config, is_node)
}

/// One pass of [`cleanup_dead_nodes`]: the dead nodes `mine` says are of
/// type `S` (by name; one whose details cannot be read is taken as
/// `ipc::Service`'s, whose nodes are unnamed).
fn cleanup_dead_nodes_of<S: iceoryx2::service::Service>(
    config: &iceoryx2::config::Config,
    mine: impl Fn(&str) -> bool,
) -> usize {
    use iceoryx2::node::NodeView;
    let mut cleaned = 0;
    let _ = iceoryx2::node::Node::<S>::list(config, |state| {
        if let iceoryx2::node::NodeState::Dead(view) = state
            && mine(view.details().as_ref().map_or("", |d| d.name().as_str()))
            && view.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}

pub fn service(name: &str) -> Result<ServiceName, ServiceNameError> {
    ServiceName::new(name).map_err(|source| ServiceNameError { name: name.to_string(), source })
}

pub fn sense_topic(slot: usize) -> String {
    format!("sense/{slot}")
}

pub fn sense_wake(slot: usize) -> String {
    format!("sense/{slot}/wake")
}

/// Robot `slot`'s commands: one service per slot, so physics reads each
/// robot's command in O(1) (one subscriber among all robots' publishers
/// walks every connection per `receive`: O(N²) per tick).
pub fn cmd_topic(slot: usize) -> String {
    format!("cmd/{slot}")
}

/// Every robot wakes physics on this one event: a notify finds it already
/// notified (no syscall) while physics has not yet looked, and physics waits
/// on one listener, not one per robot.
pub const CMD_WAKE: &str = "cmd/wake";

pub const CONTROL_TOPIC: &str = "control";
pub const CONTROL_WAKE: &str = "control/wake";
pub const REQUEST_TOPIC: &str = "request";
pub const REQUEST_WAKE: &str = "request/wake";

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("swns-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn namespace_names_its_owner() {
        let runs = scratch("owner");
        let (ns, lease) = Namespace::create(&runs, 4242).unwrap();
        assert!(ns.prefix.starts_with("sw4242x"), "the tag names its supervisor: {}", ns.prefix);
        assert!(ns.prefix.ends_with('_'));
        assert!(ns.config().is_ok());
        for dir in [&runs, &ns.root, &ns.files()] {
            assert_eq!(std::fs::metadata(dir).unwrap().mode() & 0o777, 0o700, "{}", dir.display());
        }
        ns.remove();
        lease.release();
        assert!(ns.leftovers().is_empty());
        std::fs::remove_dir_all(&runs).unwrap();
    }

    /// A runtime root that others can write, a link, or a file is refused
    /// with what to do; an own 0700 one is used.
    #[test]
    fn a_runtime_root_others_can_use_is_refused() {
        let runs = scratch("open");
        std::fs::create_dir(&runs).unwrap();
        std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = Namespace::create(&runs, 1).unwrap_err().to_string();
        assert!(e.contains("open to other users (mode 0777") && e.contains(RUNTIME_DIR_VAR), "{e}");
        std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o700)).unwrap();
        assert!(private_dir(&runs).is_ok());
        let long = std::env::temp_dir().join("a-runtime-root-past-the-sockets-limit");
        let e = private_dir(&long).unwrap_err().to_string();
        assert!(e.contains("at most 27 fit") && e.contains(RUNTIME_DIR_VAR), "{e}");
        assert!(!long.exists(), "refused before it is made");
        let link = scratch("link");
        std::os::unix::fs::symlink(&runs, &link).unwrap();
        let e = private_dir(&link).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{0}: the runtime directory is not a directory but a link or a file: remove it (`rm -rf {0}`) if it \
                 is not yours, or choose another folder with {RUNTIME_DIR_VAR}",
                link.display()
            )
        );
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir_all(&runs).unwrap();
    }

    /// The sweep takes "its lock is held" as "alive", whatever the pid in
    /// its name says (pid 999999999 does not exist here, but its owner may
    /// run in another PID namespace).
    #[test]
    fn the_sweep_removes_only_namespaces_whose_lock_is_free() {
        let runs = scratch("sweep");
        let (alive, lease) = Namespace::create(&runs, 999_999_999).unwrap();
        let (dead, dead_lease) = Namespace::create(&runs, 999_999_998).unwrap();
        // The owner of `dead` exits: its lock goes with its descriptor.
        drop(dead_lease);
        let swept = Namespace::sweep(&runs);
        assert_eq!(swept.iter().map(|s| s.0.clone()).collect::<Vec<_>>(), vec![dead.prefix.clone()]);
        assert!(dead.leftovers().is_empty(), "{:?}", dead.leftovers());
        assert!(!runs.join(format!("{}.lock", dead.prefix.trim_end_matches('_'))).exists(), "its lock file went last");
        assert!(alive.root.is_dir() && alive.files().is_dir(), "a held namespace survives the sweep");
        assert!(Namespace::sweep(&runs).is_empty());
        alive.remove();
        lease.release();
        std::fs::remove_dir_all(&runs).unwrap();
    }

    #[test]
    fn private_files_are_new_and_owner_only() {
        let runs = scratch("files");
        private_dir(&runs).unwrap();
        let f = runs.join("x.json");
        create_private(&f).unwrap();
        assert_eq!(std::fs::metadata(&f).unwrap().mode() & 0o777, 0o600);
        assert!(create_private(&f).is_err(), "never an existing file");
        let link = runs.join("link");
        std::os::unix::fs::symlink("/etc/hostname", &link).unwrap();
        assert!(create_private(&link).is_err(), "never through a link");
        std::fs::remove_dir_all(&runs).unwrap();
    }
}
