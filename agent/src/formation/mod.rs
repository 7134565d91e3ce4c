//! The identity-less formation shape control of Sun, Xu, Liu and Lü.
//!
//! - [`shape`]: binary grids from ASCII or PNG;
//! - [`gray`]: gray conversion (eq. 6), cell size (eq. 1) and shape placement;
//! - [`negotiation`]: consensus on the shape's position and heading (eqs. 2–5);
//! - [`forces`]: the control law (eqs. 7–10);
//! - [`brain`]: one robot, a [`swarm_runtime::Behaviour`];
//! - [`metrics`]: entering rate, coverage and negotiation error of a swarm.

pub mod brain;
pub mod forces;
pub mod gray;
pub mod metrics;
pub mod negotiation;
pub mod shape;

pub use brain::{FormationBrain, Params};
pub use gray::GrayShape;
pub use shape::{BinaryGrid, ShapeError};
