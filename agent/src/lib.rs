//! The robot: the behaviour it runs and (for `swarm run`) the agent process.
//!
//! The formation algorithm lives in [`formation`] as pure code; it implements
//! [`swarm_runtime::Behaviour`] so both executors run it unchanged.
//!
//! ```
//! use std::sync::Arc;
//! use swarm_agent::formation::{BinaryGrid, FormationBrain, GrayShape, Params};
//!
//! let grid = BinaryGrid::parse_ascii("###\n###\n").unwrap();
//! let shapes = Arc::new(vec![GrayShape::new(&grid, 5)]);
//! let brain = FormationBrain::new(Params::default(), shapes);
//! assert!(brain.interpretation().is_none());
//! ```
#![deny(unsafe_code)]

pub mod formation;
pub mod process;
pub mod spec;
