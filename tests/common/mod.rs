//! What the end-to-end tests share.

use std::process::Command;

/// The `swarm` binary, run from a scratch folder so default run directories
/// (`runs/…`) do not pile up in the source tree.
pub fn swarm() -> Command {
    let scratch = std::env::temp_dir().join("swarm-test-runs");
    let _ = std::fs::create_dir_all(&scratch);
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarm"));
    c.current_dir(scratch);
    c
}
