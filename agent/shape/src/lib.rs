//! The shape-assembly task as every law shares it and the runtime measures
//! it, with no law in it: binary grids from ASCII or PNG ([`shape`]), their
//! gray conversion, cell size and placement ([`gray`]), the formation's
//! metrics ([`metrics`]), the interpretation every robot broadcasts in one
//! payload layout ([`interpretation`]), the laws' parameters ([`params`]),
//! what a robot process is told ([`spec`]) and the identity-based
//! baseline's central plan ([`plan`]), and the [`Robot`] an in-process
//! executor makes without naming its law. Pure code: no I/O, no clock, no
//! thread. The laws are `swarm-formation`'s; the physics process and the
//! supervisor reach this crate and never that one.
//!
//! ```
//! use swarm_shape::{BinaryGrid, GrayShape};
//!
//! let grid = BinaryGrid::parse_ascii("###\n###\n").unwrap();
//! assert_eq!((grid.width, grid.height), (3, 2));
//! let shape = GrayShape::new(&grid, 5);
//! assert!(shape.cell_size(6, 1.5) > 0.0);
//! ```
#![deny(unsafe_code)]

pub mod gray;
pub mod interpretation;
pub mod metrics;
pub mod params;
pub mod plan;
pub mod robot;
pub mod shape;
pub mod spec;

pub use gray::GrayShape;
pub use interpretation::Interpretation;
pub use params::{Law, Params};
pub use robot::Robot;
pub use shape::{BinaryGrid, ShapeError};
