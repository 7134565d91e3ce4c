//! The swarm runtime's pure core: message types, the world (bodies and their
//! dynamics: double integrators or quadrotors), the medium (who senses whom), generic metrics and
//! the tick every executor runs.
//!
//! Nothing here does I/O, reads a clock or starts a thread: every function takes
//! its state, time and random numbers as arguments. The in-process executor
//! (`swarm sim`) and the multi-process runtime (`swarm run`) run this very code,
//! which is what makes them bit-identical in lockstep.
//!
//! The runtime knows nothing about formations. A robot's brain is anything that
//! implements [`Behaviour`]: it gets a [`Sense`] (its own state and an unordered
//! set of anonymous [`Neighbour`] messages) and returns a [`Command`] (an
//! acceleration and a fixed-size [`Payload`] broadcast to whoever senses it next,
//! under the [`Kind`] that says what its words mean: a law reads only payloads
//! of its own kind).
//!
//! ```
//! use swarm_core::{Behaviour, Broadcast, Command, Kind, Payload, Sense, Vec2};
//!
//! const GATHER: Kind = Kind::named("example/gather");
//!
//! /// Moves towards the centroid of what it senses, and tells how many that is.
//! struct Gather;
//! impl Behaviour for Gather {
//!     fn act(&mut self, sense: &Sense) -> Command {
//!         let k = sense.neighbours.len().max(1) as f64;
//!         let mut u = Vec2::zeros();
//!         for n in sense.neighbours {
//!             u += (Vec2::from(n.position) - sense.position) / k;
//!         }
//!         let mut told = Payload::default();
//!         told.0[0] = sense.neighbours.len() as f64;
//!         Command::new(u.into(), Some(Broadcast { kind: GATHER, payload: told }))
//!     }
//! }
//! ```
#![deny(unsafe_code)]

pub mod dynamics;
pub mod faults;
pub mod latency;
pub mod medium;
pub mod message;
pub mod metrics;
pub mod reference;
pub mod rng;
pub mod sensing;
pub mod tick;
pub mod world;

pub use dynamics::{Dynamics, Vehicle};
pub use message::{Broadcast, Command, Kind, Neighbour, PAYLOAD_WORDS, Payload, Reference, Sense};
pub use reference::Trajectory;
pub use tick::{Exchange, SimSetup, Swarm, Tick};
pub use world::{Limits, World};

/// A vector of the plane: a position (m), a velocity (m/s), an acceleration
/// or a force (m/s²). The `#[repr(C)]` messages keep `[f64; 2]`: they convert
/// at the edge (`Vec2::from`, `.into()`), with the same bits.
pub type Vec2 = nalgebra::Vector2<f64>;

/// A robot's brain: what it does with what it senses.
///
/// Implementations must be deterministic functions of their own state and the
/// sense they are given, so that every executor produces the same result.
pub trait Behaviour {
    /// One control step: read the sense of tick `sense.tick`, return the command
    /// (applied from this tick to the next) and the payload to broadcast.
    fn act(&mut self, sense: &Sense) -> Command;
}
