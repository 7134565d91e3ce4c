//! An experiment, from its config to its summary: what both executors share.
//!
//! - [`config`]: TOML in, a checked [`config::Experiment`] out (file:line:column
//!   errors, [`error::InputError`]); [`scenario`] does the same for timelines;
//!   both bound every coordinate, length and speed they take by [`bounds`];
//! - [`start`]: the swarm at tick 0 from the seed;
//! - [`drive`]: the one run loop: the scenario's [`driver`] at each tick
//!   boundary, the core's tick through an [`drive::Executor`], then the
//!   [`observer`] (metrics, and the recording through a [`observer::Recorder`]),
//!   inline or on a thread of its own fed through a bounded queue ([`watch`]);
//! - [`recovery`]: what each scenario event did (level before, effect, dip,
//!   recovery), judged from the metric samples;
//! - [`planner`]: the assignment baseline's central planner, in that loop;
//! - [`in_process`]: the in-process executor (`swarm sim`), [`trials`], and
//!   [`compare`] (several configs on the same seeds).
//!
//! The multi-process runtime's physics process is another [`drive::Executor`]
//! over the very same loop, so a lockstep run ends with `swarm sim`'s bits.
//!
//! ```
//! use swarm_experiment::config::{Overrides, parse};
//! use swarm_experiment::in_process::simulate;
//!
//! let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
//! let src = "[run]\nrobots = 6\nduration = 0.5\n[formation]\nshape = \"../shapes/triangle.txt\"\n";
//! let exp = parse(&dir, src, &Overrides::default()).unwrap();
//! // The robots: `swarm-formation`'s brains, of the law the config names.
//! let out = simulate::<swarm_formation::Brain>(&exp, |_| {});
//! assert_eq!(out.summary.ticks, 50);
//! ```
#![deny(unsafe_code)]

pub mod bounds;
pub mod compare;
pub mod config;
pub mod drive;
pub mod driver;
pub mod error;
pub mod freezes;
pub mod in_process;
pub mod input;
pub mod observer;
pub mod planner;
pub mod recovery;
pub mod sample;
pub mod scenario;
pub mod start;
pub mod trajectory;
pub mod trials;
pub mod watch;
