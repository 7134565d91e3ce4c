//! What a run leaves behind for people and tools: the run directory
//! ([`rundir`]), its recording ([`recording`]), `swarm report`'s figures
//! ([`figures`], [`report`]), `swarm export` ([`export`]) and progress bars
//! ([`progress`]).
//!
//! Only the supervisor does I/O: the runtime and the formation code stay pure,
//! and the recording is taken from what the observer already sees.

pub mod export;
pub mod figures;
pub mod progress;
pub mod recording;
pub mod report;
pub mod rundir;
