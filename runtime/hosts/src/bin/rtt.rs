//! `swarm-zenoh-rtt`: the raw Zenoh round trip of the hosts benchmark.
//!
//!   swarm-zenoh-rtt echo ENDPOINT                        # until stdin closes
//!   swarm-zenoh-rtt lead --hosts E1[,E2...] --robots N --ticks T [--bytes B] [--per robot|host]
//!
//! `lead` prints one JSON object. Exit codes: 0 done, 1 the measurement
//! failed, 2 bad arguments.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(name = "swarm-zenoh-rtt", about = "The raw Zenoh round trip of the hosts benchmark")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// A host's stand-in: a router on ENDPOINT that echoes every frame, until stdin closes.
    Echo {
        /// Where it listens (`tcp/HOST:PORT`).
        endpoint: String,
    },
    /// Frames to every remote robot's host each tick, then every echo: prints one JSON object.
    Lead {
        /// The echoes, in placement order.
        #[arg(long, value_name = "E1[,E2...]", required = true, value_delimiter = ',')]
        hosts: Vec<String>,
        /// Robots placed over this machine and the hosts.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
        robots: u64,
        /// Lockstep ticks.
        #[arg(long, value_name = "T", value_parser = clap::value_parser!(u64).range(1..))]
        ticks: u64,
        /// A sense's size (default: the largest sense of 12 neighbours, their messages in the frame's table; at most 1 MiB).
        #[arg(long, value_name = "B")]
        bytes: Option<u64>,
        /// One frame per host (a host frame, what a run sends) or one per remote robot.
        #[arg(long, value_enum, default_value = "host")]
        per: swarm_hosts::rtt::Per,
    },
}

fn main() -> ExitCode {
    let done = match Cli::parse().command {
        Cmd::Echo { endpoint } => swarm_hosts::rtt::echo(&endpoint).map_err(|e| e.to_string()),
        Cmd::Lead { hosts, robots, ticks, bytes, per } => {
            let bytes = bytes.unwrap_or(swarm_hosts::codec::max_sense_bytes(12) as u64).min(1 << 20) as usize;
            swarm_hosts::rtt::lead(&hosts, robots as usize, ticks, bytes, per)
                .map_err(|e| e.to_string())
                .and_then(|f| serde_json::to_string(&f).map_err(|e| e.to_string()))
                .map(|json| println!("{json}"))
        }
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-zenoh-rtt: {e}");
            ExitCode::FAILURE
        }
    }
}
