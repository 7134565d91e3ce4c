//! What a run leaves behind for people and tools: the run directory
//! ([`rundir`]), its recording ([`recording`]), `swarm report`'s figures
//! ([`figures`], [`marks`]: events as lines and bands, [`report`]), `swarm export` ([`export`]: CSV; [`foxglove`]:
//! MCAP for Foxglove), `swarm compare`'s figure and table ([`compare`]), the per-event
//! recovery table ([`recovery`]) and
//! progress bars ([`progress`]).
//!
//! The runtime and the formation code stay pure; the recording is taken from
//! what the observer already sees, through [`swarm_experiment::observer::Recorder`],
//! which [`rundir::RunWriter`] implements.
#![deny(unsafe_code)]

pub mod compare;
pub mod export;
pub mod figures;
pub mod files;
pub mod foxglove;
pub mod marks;
pub mod progress;
pub mod recording;
pub mod recovery;
pub mod report;
pub mod rundir;
