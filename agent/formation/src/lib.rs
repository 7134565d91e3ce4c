//! The identity-less formation shape control of Sun, Xu, Liu and Lü, as a
//! [`swarm_core::Behaviour`]: pure code that both executors run unchanged.
//!
//! - [`shape`]: binary grids from ASCII or PNG;
//! - [`gray`]: gray conversion (eq. 6), cell size (eq. 1) and shape placement;
//! - [`negotiation`]: consensus on the shape's position and heading (eqs. 2–5);
//! - [`forces`]: the control law (eqs. 7–10);
//! - [`brain`]: one robot, a [`swarm_core::Behaviour`];
//! - [`metrics`]: entering rate, coverage and negotiation error of a swarm;
//! - [`spec`]: what a robot process is told (shapes and parameters).
//!
//! ```
//! use std::sync::Arc;
//! use swarm_formation::{BinaryGrid, FormationBrain, GrayShape, Params};
//!
//! let grid = BinaryGrid::parse_ascii("###\n###\n").unwrap();
//! let shapes = Arc::new(vec![GrayShape::new(&grid, 5)]);
//! let brain = FormationBrain::new(Params::default(), shapes);
//! assert!(brain.interpretation().is_none());
//! ```
#![deny(unsafe_code)]

pub mod brain;
pub mod forces;
pub mod gray;
pub mod metrics;
pub mod negotiation;
pub mod shape;
pub mod spec;

pub use brain::{FormationBrain, Params};
pub use gray::GrayShape;
pub use shape::{BinaryGrid, ShapeError};
