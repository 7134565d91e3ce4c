//! `swarm-relay`: stands in for one remote robot beside physics. Started by
//! `swarm run`, not by hand: `swarm-relay --host ENDPOINT --run RUN --prefix P
//! --root DIR --parent PID --files DIR --ready-timeout-ms MS`, with the slot's
//! activation (`SLOT HEADING_BITS TOKEN`) on stdin, as an agent gets it.
//! Exit codes: 0 physics said stop, 1 the relay failed (its robot is gone),
//! 2 bad arguments.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use swarm_hosts::relay::{RelayArgs, run};
use swarm_transport::{Namespace, sys};

/// The command line, as the supervisor writes it.
#[derive(Parser, Debug)]
#[command(name = "swarm-relay", about = "Stands in for one remote robot beside physics: started by `swarm run`")]
struct Cli {
    /// The robot's host (`tcp/HOST:PORT`).
    #[arg(long, value_name = "ENDPOINT")]
    host: String,
    /// The run's id.
    #[arg(long, value_name = "RUN")]
    run: String,
    /// The run's iceoryx2 prefix.
    #[arg(long, value_name = "P")]
    prefix: String,
    /// The run's iceoryx2 root folder.
    #[arg(long, value_name = "DIR")]
    root: String,
    /// The supervisor's pid: the relay dies with it.
    #[arg(long, value_name = "PID")]
    parent: u32,
    /// The run's private folder, where the relay leaves its figures.
    #[arg(long, value_name = "DIR")]
    files: PathBuf,
    /// How long the host may take to start the robot.
    #[arg(long, value_name = "MS")]
    ready_timeout_ms: u64,
}

impl Cli {
    fn resolve(self) -> RelayArgs {
        RelayArgs {
            host: self.host,
            run: self.run,
            namespace: Namespace::from_parts(&self.prefix, &self.root),
            parent: self.parent,
            files: self.files,
            ready_timeout: Duration::from_millis(self.ready_timeout_ms),
        }
    }
}

fn main() -> ExitCode {
    let args = Cli::parse().resolve();
    let fail = |e: &dyn std::fmt::Display| {
        eprintln!("swarm-relay {}: {e}", std::process::id());
        ExitCode::FAILURE
    };
    if let Err(e) = sys::close_inherited_fds().and_then(|()| sys::die_with_parent(args.parent)) {
        return fail(&e);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => fail(&e),
    }
}
