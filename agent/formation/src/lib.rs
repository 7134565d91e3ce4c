//! Shape assembly for robot swarms as [`swarm_core::Behaviour`]s: the
//! identity-less formation shape control of Sun, Xu, Liu and Lü, and the
//! mean-shift method of Sun et al. (Nat. Commun. 2023) as its baseline. Pure
//! code that both executors run unchanged.
//!
//! Shared by every law, from `swarm-shape` (the task without a law, which the
//! runtime reaches alone) and re-exported here: [`shape`], [`gray`],
//! [`metrics`], [`spec`], the laws' parameters and the payload layout. Here:
//! - [`robot`]: the [`Brain`] of the law a robot runs ([`Law`]), and
//!   [`Brain::from_spec`].
//!
//! The identity-less law:
//! - [`negotiation`]: consensus on the shape's position and heading (eqs. 2–5);
//! - [`forces`]: the control law (eqs. 7–10);
//! - [`brain`]: one robot, a [`swarm_core::Behaviour`].
//!
//! The baselines: [`mean_shift`] (its law, term by term, and its brain). It
//! uses the shared modules, ψ and the nearest-gray-cell search of [`forces`]
//! and the payload layout of [`brain`], nothing of the negotiation. And
//! [`assignment`], identity-based: a central planner's goals ([`assignment::plan`])
//! and a robot that goes to its own ([`AssignmentBrain`]), with f_avoid.
//!
//! ```
//! use std::sync::Arc;
//! use swarm_formation::{BinaryGrid, Brain, FormationBrain, GrayShape, Law, Params};
//!
//! let grid = BinaryGrid::parse_ascii("###\n###\n").unwrap();
//! let shapes = Arc::new(vec![GrayShape::new(&grid, 5)]);
//! let brain = FormationBrain::new(Params::default(), shapes.clone());
//! assert!(brain.interpretation().is_none());
//!
//! // The baseline, told where the shape is (its law's gains: the authors').
//! let known = Params { initial_position: Some([0.0, 0.0]), ..Params::default() };
//! let baseline = Brain::new(&Law::MeanShift(Default::default()), known, shapes);
//! assert!(matches!(baseline, Brain::MeanShift(_)));
//! ```
#![deny(unsafe_code)]

pub mod assignment;
pub mod brain;
pub mod forces;
pub mod mean_shift;
pub mod negotiation;
pub mod robot;

pub use swarm_shape::{gray, metrics, shape, spec};

pub use assignment::AssignmentBrain;
pub use brain::FormationBrain;
pub use mean_shift::MeanShiftBrain;
pub use robot::{Brain, Law};
pub use swarm_shape::{BinaryGrid, ShapeError};
pub use swarm_shape::{GrayShape, Params};
