//! The `swarm` binary's library: the CLI, the supervision of `swarm run`
//! (spawning, reaping, the standby pool, signals), `swarm sim --serve` and
//! `swarm bench`.
//!
//! The binary (`src/main.rs`) is a thin shell over this library. What an
//! experiment is and how it runs lives in `swarm-experiment`; what a run
//! leaves behind in `swarm-output`; the physics process in `swarm-physics`.
#![deny(unsafe_code)]

pub mod bench;
pub mod cli;
pub mod serve;
pub mod supervise;
