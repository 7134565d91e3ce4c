//! What the end-to-end tests share.

#![allow(dead_code)] // each test crate uses some of these

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `swarm` binary, run from a scratch folder so default run directories
/// (`runs/…`) do not pile up in the source tree.
pub fn swarm() -> Command {
    let scratch = std::env::temp_dir().join("swarm-test-runs");
    let _ = std::fs::create_dir_all(&scratch);
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarm"));
    c.current_dir(scratch);
    c
}

/// The repository (the tests are the supervisor crate's).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `swarm ARGS`, run to the end.
pub fn run(args: &[&str]) -> Output {
    swarm().args(args).output().expect("swarm runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2, no panic, nothing on stdout, a message naming `place` and saying `what`.
pub fn rejects(args: &[&str], place: &str, what: &str) {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(place) && err.contains(what), "{args:?}: expected {place:?} and {what:?} in {err}");
    assert!(o.stdout.is_empty());
}

/// Removes whatever a run of the swarm process `pid` left in shared memory
/// (its namespace is named after it), for a test that killed it.
pub fn remove_namespace(pid: u32) {
    let tag = format!("sw{pid}x");
    for dir in [PathBuf::from("/dev/shm"), swarm_transport::runs_root()] {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if e.file_name().to_string_lossy().starts_with(&tag) {
                let _ = std::fs::remove_file(e.path());
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}
