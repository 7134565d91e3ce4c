//! The transport of the multi-process runtime: iceoryx2 namespaces, service
//! names, the wire messages, the system calls ([`sys`]), the services of a
//! run and of each robot's slot ([`ports`]) and the agent loop ([`agent`]). This crate is the runtime's I/O edge; `swarm-core` stays pure.
//!
//! Topics (all inside one run's namespace):
//! - `sense/<slot>` (pub-sub, physics → agent) and `sense/<slot>/wake` (event):
//!   each robot's own sense: a [`SenseHeader`] (user header) and a slice of
//!   exactly as many [`Neighbour`](swarm_core::Neighbour)s as it senses, written by the medium straight
//!   into the loaned sample;
//! - `cmd/<slot>` (pub-sub, the slot's agent → physics): [`CmdMsg`], and
//!   `cmd/wake` (event, every robot's; notified only when the sense asked
//!   for it: lockstep);
//! - `control` (pub-sub, supervisor → physics) and `control/wake` (event):
//!   [`ControlMsg`] (a robot is gone, stop);
//! - `request` (pub-sub, physics → supervisor) and `request/wake` (event):
//!   [`ProcRequest`] (a scenario's process actions: spawn, kill, freeze, thaw,
//!   restart).

#![deny(unsafe_code)]

pub mod admission;
pub mod agent;
pub mod namespace;
pub mod ports;
pub mod semaphore;
pub mod sys;
pub mod wire;

pub use admission::{Activation, Secret, robot_seed};
pub use namespace::*;
pub use wire::*;
