//! The sections of a resolved [`Experiment`](super::Experiment), one per
//! part of the config a reader looks for: where it came from, the run, the
//! robot's body, its dynamics and senses, the start, the formation and the
//! reference. Every value is checked and in its unit; the config's own
//! sections are `*Section`.

use super::init::{InitialHeading, InitialInterpretation};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;
use swarm_core::Dynamics;
use swarm_core::reference::ReferencePath;
use swarm_core::sensing::{MotionCapture, RadioLink};
use swarm_core::world::Limits;
use swarm_shape::{BinaryGrid, GrayShape, Law, Params};

/// Where the experiment came from, and what is worth saying about it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Origin {
    pub config_path: PathBuf,
    /// The config file's text, as read.
    pub source: String,
    /// The scenario's file (`[run] scenario` or `--scenario`), if any.
    pub scenario_path: Option<PathBuf>,
    /// Things worth saying that do not stop the run.
    pub warnings: Vec<String>,
}

/// `[run]`: how many robots, for how long, at which step and seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSettings {
    pub name: String,
    pub robots: usize,
    /// Simulated seconds.
    pub duration: f64,
    /// The tick, simulated seconds.
    pub dt: f64,
    pub seed: u64,
    /// Ticks between metric samples.
    pub sample_every: u64,
    /// Ticks between recorded frames.
    pub record_every: u64,
}

/// `[robot]`: the body every robot has.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RobotSettings {
    /// The body's radius, m.
    pub r_body: f64,
    pub limits: Limits,
    /// Most neighbours a sense carries.
    pub max_neighbours: usize,
}

/// `[world]`, `[vehicle]`, `[sensing]` and `[radio]`: how every robot moves
/// under its command, what it sees of the world and how its commands reach it.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct WorldSettings {
    pub dynamics: Dynamics,
    /// The motion-capture system (`None`: robots sense the world exactly, at once).
    pub sensing: Option<MotionCapture>,
    /// The radio (`None`: setpoints are applied as sent).
    pub radio: Option<RadioLink>,
}

/// `[init]`: where the robots start.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct InitSettings {
    /// The start grid's pitch, m.
    pub pitch: f64,
    /// Jitter around each grid point, m.
    pub jitter: f64,
    pub centre: [f64; 2],
    pub heading: InitialHeading,
    /// Where the position interpretations start; resolved into
    /// `Params::initial_position` by `start::start`.
    pub interpretation: InitialInterpretation,
}

/// `[formation]` and `[run] behaviour`: the law the robots run and the
/// shapes they form.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FormationSettings {
    /// The shared robot settings and the identity-less law's gains.
    pub params: Params,
    /// Which law the robots run (`[run] behaviour`), with its own parameters.
    pub law: Law,
    pub gray_levels: u32,
    /// `formation.cell_scale`: a drawn cell is this many grid cells a side
    /// (a scenario's drawn `grid` is scaled the same as the shape files).
    pub cell_scale: usize,
    pub shape_files: Vec<PathBuf>,
    /// The binary grids the gray shapes were made from (what robots are told).
    pub grids: Vec<BinaryGrid>,
    /// Made from `grids` (and rebuilt from them on the other side of the wire).
    #[serde(skip)]
    pub shapes: Arc<Vec<GrayShape>>,
    /// `(tick, shape index)` switches after the first shape.
    pub targets: Vec<(u64, u32)>,
}

/// `[reference]`: the trajectory informed robots follow, if any.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReferenceSettings {
    pub path: Option<ReferencePath>,
    /// Share of robots that are informed, in (0, 1].
    pub informed_fraction: f64,
}
