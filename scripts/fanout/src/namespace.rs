//! A run's iceoryx2 namespace: cleaning up after dead nodes while it runs, removing it at the
//! end, and `clean` for what crashed runs left behind.

use anyhow::{Result, bail};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::args::CleanArgs;
use crate::wire::{SemSvc, Svc};
use swarm_transport::semaphore;

/// Remove the stale resources of every dead node of the namespace; returns (dead, cleaned).
/// `semaphores`: the run's processes also have a `SemSvc` node each (`per-sem`). A node's
/// resources are removed with the service type that made them (a listener's event is a socket
/// or a semaphore), and every listing shows every node whatever its type: the `SemSvc` nodes,
/// told by their names, are cleaned as `SemSvc` in a second pass, the others as `Svc`.
pub fn cleanup_dead_nodes(config: &Config, semaphores: bool) -> (u64, u64) {
    let (dead, cleaned) = cleanup_dead_nodes_of::<Svc>(config, |name| !semaphores || !semaphore::is_node(name));
    if !semaphores {
        return (dead, cleaned);
    }
    let (sem_dead, sem_cleaned) = cleanup_dead_nodes_of::<SemSvc>(config, semaphore::is_node);
    (dead + sem_dead, cleaned + sem_cleaned)
}

/// One pass of `cleanup_dead_nodes`: the dead nodes `mine` says are of type `S` (by name; a
/// node whose details cannot be read is taken as `Svc`'s).
fn cleanup_dead_nodes_of<S: Service>(config: &Config, mine: impl Fn(&str) -> bool) -> (u64, u64) {
    let (mut dead, mut cleaned) = (0, 0);
    let listed = Node::<S>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            if !mine(view.details().as_ref().map_or("", |d| d.name().as_str())) {
                return CallbackProgression::Continue;
            }
            dead += 1;
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => eprintln!("warning: could not clean a dead node: {e:?}"),
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        eprintln!("warning: Node::list: {e:?}");
    }
    (dead, cleaned)
}

/// Remove the run's namespace: /dev/shm/<prefix>* and the root folder. Returns how many files
/// and shm objects were still there (0 and 0 after a clean run).
pub fn remove_namespace(prefix: &str, root: &str) -> (usize, usize) {
    let mut shm = 0;
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(prefix) {
                // "<prefix><hash>_node.0_10_0.global_mgmt" (the node-id counter) is created
                // without ownership on purpose and outlives every node: remove it, it is no leak
                if !name.ends_with(".global_mgmt") {
                    shm += 1;
                    if shm <= 3 {
                        eprintln!("leftover shm: {}", e.path().display());
                    }
                }
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    if shm > 3 {
        eprintln!("... {shm} leftover shm objects in total");
    }
    fn count_files(p: &std::path::Path, seen: &mut usize) {
        let Ok(rd) = std::fs::read_dir(p) else {
            return;
        };
        for e in rd.flatten() {
            match e.file_type() {
                Ok(t) if t.is_dir() => count_files(&e.path(), seen),
                _ => {
                    *seen += 1;
                    if *seen <= 3 {
                        eprintln!("leftover file: {}", e.path().display());
                    }
                }
            }
        }
    }
    let root = std::path::Path::new(root);
    let mut files = 0;
    count_files(root, &mut files);
    if files > 3 {
        eprintln!("... {files} leftover files in total");
    }
    if std::env::var_os("SFO_KEEP").is_some() {
        eprintln!("SFO_KEEP set: leaving {}", root.display());
    } else {
        let _ = std::fs::remove_dir_all(root);
    }
    (files, shm)
}

/// `swarm-fanout clean --prefix P`: remove what crashed runs with prefix P left behind.
pub fn clean(a: CleanArgs) -> Result<()> {
    let base = a.prefix;
    if base.len() < 4 || base.starts_with("iox2") {
        bail!("refusing to clean such a broad prefix {base:?}");
    }
    let mut removed = 0;
    // /dev/shm holds the shm objects, and the root folders of runs made with --root-base /dev/shm
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if !e.file_name().to_string_lossy().starts_with(&base) {
                continue;
            }
            let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
            let gone = if is_dir { std::fs::remove_dir_all(e.path()) } else { std::fs::remove_file(e.path()) };
            if gone.is_ok() {
                removed += 1;
            }
        }
    }
    if let Ok(rd) = std::fs::read_dir("/tmp") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(&base)
                && e.file_type().map(|t| t.is_dir()).unwrap_or(false)
                && std::fs::remove_dir_all(e.path()).is_ok()
            {
                removed += 1;
            }
        }
    }
    println!("removed {removed} entries with prefix {base}");
    Ok(())
}
