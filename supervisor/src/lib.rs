//! The supervisor: configs, executors' set-up, trials and the `swarm` CLI.
//!
//! The binary (`src/main.rs`) is a thin shell over this library so tests can
//! call every piece directly.
#![deny(unsafe_code)]

pub mod bench;
pub mod cli;
pub mod config;
pub mod error;
pub mod experiment;
pub mod output;
pub mod run;
pub mod scenario;
pub mod trials;
