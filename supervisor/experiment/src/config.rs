//! Experiment configs: TOML in, a checked [`Experiment`] out.
//!
//! Unknown keys are errors, and every error names the file, line and column.
//! Shape files are resolved relative to the config file.

use crate::bounds;
use crate::error::{InputError, line_col, locate};
use crate::trajectory::{TrajectorySection, build_trajectory};
use agents::{Agents, check_agents};
use behaviour::{AssignmentSection, MeanShiftSection, check_law};
use init::{InitSection, check_init};
pub use init::{InitialHeading, InitialInterpretation};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use swarm_core::reference::ReferencePath;
use swarm_core::world::Limits;
use swarm_shape::params::Protocol;
use swarm_shape::{GrayShape, Params};

pub mod agents;
mod behaviour;
mod formation;
mod init;
mod runtime;
mod sections;
mod world;
pub use formation::load_shape;
use formation::{Formation, FormationSection, check_formation};
pub use runtime::{
    EndpointError, Hosts, Missing, Mode, Priority, RuntimeSettings, Wake, check_endpoint, place, robots_here, slots_of,
};
use runtime::{RuntimeSection, check_hosts, check_runtime};
pub use sections::{
    FormationSettings, InitSettings, Origin, ReferenceSettings, RobotSettings, RunSettings, WorldSettings,
};
pub use world::MAX_LATENCY_S;
use world::{RadioSection, Sections, SensingSection, VehicleSection, WorldSection, check_world};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct File {
    run: RunSection,
    #[serde(default)]
    robot: RobotSection,
    formation: FormationSection,
    #[serde(default)]
    init: InitSection,
    reference: Option<TrajectorySection>,
    #[serde(default)]
    runtime: RuntimeSection,
    /// The mean-shift behaviour's gains (`run.behaviour = "mean-shift"` only).
    mean_shift: Option<MeanShiftSection>,
    /// The assignment baseline's planner and gains (`run.behaviour = "assignment"` only).
    assignment: Option<AssignmentSection>,
    /// How robots move (`dynamics`).
    world: Option<WorldSection>,
    /// A quadrotor's parameters (`world.dynamics = "quadrotor"` only).
    vehicle: Option<VehicleSection>,
    /// The motion-capture system robots see through.
    sensing: Option<SensingSection>,
    /// The radio that carries robots' setpoints.
    radio: Option<RadioSection>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct RunSection {
    robots: i64,
    duration: f64,
    #[serde(default = "d_dt")]
    dt: f64,
    #[serde(default = "d_seed")]
    seed: u64,
    /// Ticks between full metric samples.
    #[serde(default = "d_sample")]
    sample_every: i64,
    /// Ticks between frames of the recording (`recording.bin`).
    #[serde(default = "d_record")]
    record_every: i64,
    /// A scenario file (timeline of membership changes and faults).
    scenario: Option<String>,
    /// Which law the robots run: "identity-less" (default), "mean-shift" or "assignment".
    behaviour: Option<String>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    #[serde(default = "d_r_body")]
    r_body: f64,
    #[serde(default = "d_r_sense")]
    r_sense: f64,
    #[serde(default = "d_max_speed")]
    max_speed: f64,
    max_accel: Option<f64>,
    #[serde(default = "d_max_neighbours")]
    max_neighbours: i64,
}

impl Default for RobotSection {
    fn default() -> Self {
        RobotSection {
            r_body: d_r_body(),
            r_sense: d_r_sense(),
            max_speed: d_max_speed(),
            max_accel: None,
            max_neighbours: d_max_neighbours(),
        }
    }
}

fn d_dt() -> f64 {
    0.01
}
fn d_seed() -> u64 {
    1
}
fn d_sample() -> i64 {
    10
}
fn d_record() -> i64 {
    10
}
fn d_r_body() -> f64 {
    0.2
}
fn d_r_sense() -> f64 {
    2.5
}
fn d_max_speed() -> f64 {
    3.0
}
fn d_max_neighbours() -> i64 {
    48
}
/// Most robots one `swarm run` runs on this machine (physics sizes their
/// services up front, about 9 descriptors each; robots on hosts cost it none).
pub const MAX_ROBOTS: usize = 2000;
/// Most robots of one `swarm run`, over every host.
pub const MAX_RUN_ROBOTS: usize = 20_000;
/// Most robots `swarm sim` takes (start-up grows faster than linearly).
pub const MAX_SIM_ROBOTS: usize = 100_000;
/// Most ticks of one run.
pub const MAX_TICKS: u64 = 100_000_000;
/// Most robot-ticks of one run (robots × ticks).
pub const MAX_ROBOT_TICKS: f64 = 1e11;

/// A checked, resolved experiment: what both executors need to run it. It
/// crosses to the physics process as JSON once ([`Experiment::to_wire`],
/// [`Experiment::from_wire`]); nothing is parsed or read from disk again.
#[derive(Clone, Debug, serde::Serialize, Deserialize)]
pub struct Experiment {
    pub origin: Origin,
    pub run: RunSettings,
    pub robot: RobotSettings,
    /// How robots move, see and are told (`[world]`, `[vehicle]`, `[sensing]`, `[radio]`).
    pub world: WorldSettings,
    pub init: InitSettings,
    pub formation: FormationSettings,
    pub reference: ReferenceSettings,
    pub runtime: RuntimeSettings,
    /// The scenario to play, checked against this experiment.
    pub scenario: Option<crate::scenario::Scenario>,
    /// The program of each robot (`swarm run`; see [`agents`]).
    #[serde(default)]
    pub agents: Agents,
    /// Where robots run besides this machine (`swarm run` only).
    #[serde(default)]
    pub hosts: Hosts,
}

/// Command-line overrides of a config.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub seed: Option<u64>,
    pub robots: Option<u64>,
    pub shape: Option<PathBuf>,
    pub duration: Option<f64>,
    pub mode: Option<Mode>,
    /// `swarm run --wake`, instead of the config's `runtime.wake`.
    pub wake: Option<Wake>,
    /// A scenario file, instead of the config's `run.scenario`.
    pub scenario: Option<PathBuf>,
    /// `swarm run --agent`: every robot runs this program (split into words).
    pub agent: Option<Vec<String>>,
    /// `--hosts` and `--host-key`, instead of the config's.
    pub hosts: Option<Vec<String>>,
    pub host_key: Option<PathBuf>,
}

impl Experiment {
    pub fn ticks(&self) -> u64 {
        (self.run.duration / self.run.dt).round() as u64
    }

    /// The experiment as the physics process receives it. Every number in
    /// it is finite (the checks see to that, and JSON has no infinity but
    /// `Limits`' own); a file name that is not UTF-8 cannot be written.
    pub fn to_wire(&self) -> Result<String, ToWireError> {
        serde_json::to_string(self).map_err(ToWireError)
    }

    /// Reads [`Experiment::to_wire`]'s text back, with its gray shapes.
    pub fn from_wire(text: &str) -> Result<Experiment, FromWireError> {
        let mut exp: Experiment = serde_json::from_str(text).map_err(FromWireError)?;
        let f = &mut exp.formation;
        f.shapes = Arc::new(f.grids.iter().map(|g| GrayShape::new(g, f.gray_levels)).collect());
        Ok(exp)
    }
}

/// Why [`Experiment::to_wire`] could not write the experiment.
#[derive(Debug, thiserror::Error)]
#[error("the experiment cannot be handed to physics: {0} (swarm run needs UTF-8 file names)")]
pub struct ToWireError(#[source] serde_json::Error);

/// Why [`Experiment::from_wire`] could not read the experiment.
#[derive(Debug, thiserror::Error)]
#[error("the resolved experiment: {0}")]
pub struct FromWireError(#[source] serde_json::Error);

struct Checker<'a> {
    file: &'a Path,
    src: &'a str,
}

impl Checker<'_> {
    fn err(&self, path: &[&str], message: impl Into<String>) -> InputError {
        match locate(self.src, path) {
            Some((l, c)) => InputError::at(self.file, l, c, message),
            None => InputError::new(Some(self.file), message.into()),
        }
    }

    fn positive(&self, path: &[&str], v: f64) -> Result<f64, InputError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(path, format!("`{}` must be a positive number, got {v}", path.join("."))))
        }
    }

    /// A positive length within [`bounds::MAX_COORDINATE_M`].
    fn length(&self, path: &[&str], v: f64) -> Result<f64, InputError> {
        let v = self.positive(path, v)?;
        bounds::length(v).map_err(|e| self.bound(path, e))
    }

    /// A positive speed within [`bounds::MAX_SPEED_MPS`].
    fn speed(&self, path: &[&str], v: f64) -> Result<f64, InputError> {
        let v = self.positive(path, v)?;
        bounds::speed(v).map_err(|e| self.bound(path, e))
    }

    /// A position's coordinates, each within [`bounds::MAX_COORDINATE_M`].
    fn position(&self, path: &[&str], xy: &[f64]) -> Result<(), InputError> {
        bounds::coordinates(xy).map_err(|e| self.bound(path, e))
    }

    fn bound(&self, path: &[&str], e: bounds::OutOfBounds) -> InputError {
        self.err(path, format!("`{}`: {e}", path.join(".")))
    }
}

/// Loads and checks a config file.
pub fn load(path: &Path, over: &Overrides) -> Result<Experiment, InputError> {
    let src = crate::input::read_text(path, "config", crate::input::Follow::Links)?;
    parse(path, &src, over)
}

/// The `[run]` section: robots, duration and tick, with the overrides.
fn check_run(ck: &Checker, run: &RunSection, over: &Overrides) -> Result<(i64, f64, f64), InputError> {
    let robots = match over.robots {
        Some(n) => n as i64,
        None => run.robots,
    };
    if robots <= 0 {
        return Err(ck.err(&["run", "robots"], format!("`run.robots` must be at least 1, got {robots}")));
    }
    if robots > MAX_SIM_ROBOTS as i64 {
        return Err(ck.err(
            &["run", "robots"],
            format!("`run.robots` is at most {MAX_SIM_ROBOTS} (got {robots}; `swarm run` takes at most {MAX_ROBOTS} on one machine)"),
        ));
    }
    let duration = ck.positive(&["run", "duration"], over.duration.unwrap_or(run.duration))?;
    let dt = ck.positive(&["run", "dt"], run.dt)?;
    let ticks = (duration / dt).round();
    if !(1.0..=MAX_TICKS as f64).contains(&ticks) {
        return Err(ck.err(
            &["run", "duration"],
            format!("`run.duration` / `run.dt` makes {ticks} ticks: it must be between 1 and {MAX_TICKS}"),
        ));
    }
    let work = ticks * robots as f64;
    if work > MAX_ROBOT_TICKS {
        return Err(ck.err(
            &["run", "duration"],
            format!(
                "{robots} robots for {ticks} ticks is {work:.1e} robot-ticks, more than the {MAX_ROBOT_TICKS:.0e} one run may take (about a day at 10^6 per second): shorten `run.duration` or raise `run.dt`"
            ),
        ));
    }
    if dt > 10.0 {
        return Err(ck.err(&["run", "dt"], "`run.dt` is at most 10 s"));
    }
    if run.sample_every <= 0 {
        return Err(ck.err(&["run", "sample_every"], "`run.sample_every` must be at least 1 tick"));
    }
    if run.record_every <= 0 {
        return Err(ck.err(&["run", "record_every"], "`run.record_every` must be at least 1 tick"));
    }
    Ok((robots, duration, dt))
}

/// The `[reference]` section: the trajectory and the share of informed robots.
fn check_reference(
    ck: &Checker,
    reference: Option<&TrajectorySection>,
    protocol: Protocol,
    warnings: &mut Vec<String>,
) -> Result<(Option<ReferencePath>, f64), InputError> {
    let (reference, informed_fraction) = match reference {
        None => (None, 0.0),
        Some(r) => {
            let informed = r.informed.unwrap_or(f64::NAN);
            if !(informed > 0.0 && informed <= 1.0) {
                return Err(ck.err(
                    &["reference", "informed"],
                    "`reference.informed` (required) is the share of informed robots, in (0, 1]",
                ));
            }
            if protocol != Protocol::TimeVarying {
                return Err(ck.err(
                    &["reference"],
                    "a reference needs `formation.negotiation = \"time-varying\"`: the stationary protocol ignores it",
                ));
            }
            let path = build_trajectory(r).map_err(|(key, msg)| ck.err(&["reference", key], msg))?;
            (Some(path), informed)
        }
    };
    if protocol == Protocol::TimeVarying && reference.is_none() {
        warnings.push(format!(
            "{}: warning: time-varying negotiation without a [reference]: nobody is informed, so the interpretations only agree with each other",
            ck.file.display()
        ));
    }
    Ok((reference, informed_fraction))
}

/// The `[robot]` section, checked (`max_neighbours` is read from it as is).
struct Body {
    r_body: f64,
    r_sense: f64,
    max_speed: f64,
    max_accel: f64,
}

fn check_robot(ck: &Checker, rb: &RobotSection) -> Result<Body, InputError> {
    let body = Body {
        r_body: ck.length(&["robot", "r_body"], rb.r_body)?,
        r_sense: ck.length(&["robot", "r_sense"], rb.r_sense)?,
        max_speed: ck.speed(&["robot", "max_speed"], rb.max_speed)?,
        max_accel: match rb.max_accel {
            Some(a) => ck.positive(&["robot", "max_accel"], a)?,
            None => f64::INFINITY,
        },
    };
    if rb.max_neighbours <= 0 {
        return Err(ck.err(&["robot", "max_neighbours"], "`robot.max_neighbours` must be at least 1"));
    }
    if (rb.max_neighbours as usize) > swarm_core::message::MAX_NEIGHBOURS {
        return Err(ck.err(
            &["robot", "max_neighbours"],
            format!(
                "`robot.max_neighbours` is at most {} (the sense message's capacity)",
                swarm_core::message::MAX_NEIGHBOURS
            ),
        ));
    }
    Ok(body)
}

/// Reads and checks the scenario at `p` for a run of `hosts` hosts; its
/// warnings join the config's.
fn load_scenario(
    p: &Path,
    bounds: &crate::scenario::Bounds,
    hosts: usize,
    warnings: &mut Vec<String>,
) -> Result<crate::scenario::Scenario, InputError> {
    let sc = crate::scenario::load(p, bounds)?;
    sc.check_hosts(p, hosts)?;
    warnings.extend(sc.warnings.iter().cloned());
    Ok(sc)
}

/// The config's tables as written, or where TOML or a key is wrong.
fn read_file(path: &Path, src: &str) -> Result<File, InputError> {
    toml::from_str(src).map_err(|e| {
        let msg = crate::error::toml_message(src, &e);
        match e.span() {
            Some(s) => {
                let (l, c) = line_col(src, s.start);
                InputError::at(path, l, c, msg)
            }
            None => InputError::new(Some(path), msg),
        }
    })
}

/// Parses and checks config text that came from `path`.
pub fn parse(path: &Path, src: &str, over: &Overrides) -> Result<Experiment, InputError> {
    let file = read_file(path, src)?;
    let ck = Checker { file: path, src };
    let base = path.parent().unwrap_or(Path::new("."));
    let mut warnings = Vec::new();

    let (robots, duration, dt) = check_run(&ck, &file.run, over)?;
    let rb = &file.robot;
    let Body { r_body, r_sense, max_speed, max_accel } = check_robot(&ck, rb)?;
    let sections = Sections {
        world: file.world.as_ref(),
        vehicle: file.vehicle.as_ref(),
        sensing: file.sensing.as_ref(),
        radio: file.radio.as_ref(),
    };
    let world = check_world(&ck, &sections, dt)?;
    let fm = &file.formation;
    let swarm = formation::Swarm { robots: robots as usize, dt, r_body, r_sense };
    let Formation { r_avoid, gains, protocol, shape_files, targets, shapes, grids } =
        check_formation(&ck, fm, &swarm, base, over.shape.as_ref(), &mut warnings)?;

    let init = check_init(&ck, &file.init, r_sense)?;
    // Before the reference: with mean-shift, a [reference] is the error.
    let law = check_law(
        &ck,
        file.run.behaviour.as_deref(),
        file.mean_shift.as_ref(),
        file.assignment.as_ref(),
        &behaviour::Context {
            init: &init,
            robots: robots as usize,
            shapes: &shapes,
            shape_files: &shape_files,
            has_reference: file.reference.is_some(),
            dt,
            r_body,
            max_speed,
        },
    )?;
    let (reference, informed_fraction) = check_reference(&ck, file.reference.as_ref(), protocol, &mut warnings)?;
    let params = Params {
        r_sense,
        r_avoid,
        gains,
        kappa1: fm.kappa1,
        kappa2: fm.kappa2,
        kappa3: fm.kappa3,
        kappa4: fm.kappa4,
        protocol,
        initial_heading: 0.0,
        initial_position: None,
        explore: fm.explore,
        explore_gain: fm.explore_gain,
    };
    let runtime = check_runtime(&ck, &file.runtime, robots, over)?;
    let rt = &file.runtime;
    let agents = check_agents(&ck, rt.agent.as_ref(), rt.agents.as_ref(), robots as usize, over.agent.as_ref())?;
    let hosts = check_hosts(&ck, &file.runtime, base, over)?;
    let max_robots = runtime.max_robots;
    let scenario_path = match (&over.scenario, &file.run.scenario) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(p)) => Some(base.join(p)),
        (None, None) => None,
    };
    let bounds = crate::scenario::Bounds { robots: robots as usize, max_robots, shapes: shape_files.len(), duration };
    let scenario = match &scenario_path {
        Some(p) => Some(load_scenario(p, &bounds, hosts.endpoints.len(), &mut warnings)?),
        None => None,
    };
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    Ok(Experiment {
        origin: Origin { config_path: path.to_path_buf(), source: src.to_string(), scenario_path, warnings },
        run: RunSettings {
            name,
            robots: robots as usize,
            duration,
            dt,
            seed: over.seed.unwrap_or(file.run.seed),
            sample_every: file.run.sample_every as u64,
            record_every: file.run.record_every as u64,
        },
        robot: RobotSettings {
            r_body,
            limits: Limits { max_speed, max_accel },
            max_neighbours: rb.max_neighbours as usize,
        },
        world,
        init: InitSettings {
            pitch: init.pitch,
            jitter: init.jitter,
            centre: file.init.centre,
            heading: init.heading,
            interpretation: init.interpretation,
        },
        formation: FormationSettings {
            params,
            law,
            gray_levels: fm.gray_levels as u32,
            cell_scale: fm.cell_scale as usize,
            shape_files,
            grids,
            shapes: Arc::new(shapes),
            targets,
        },
        reference: ReferenceSettings { path: reference, informed_fraction },
        runtime,
        scenario,
        agents,
        hosts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::Dynamics;

    /// The experiment crosses to the physics process as JSON: everything,
    /// to the bit, with its gray shapes rebuilt the same.
    #[test]
    fn the_resolved_experiment_round_trips() {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/tie.toml");
        let mut exp = load(&cfg, &Overrides::default()).unwrap();
        exp.robot.limits.max_accel = f64::INFINITY;
        let sc =
            "[[event]]\nat = 1.0\naction = \"reference\"\ntrajectory = { kind = \"linear\", velocity = [0.1, 0.0] }\n";
        let bounds = crate::scenario::Bounds {
            robots: exp.run.robots,
            max_robots: exp.run.robots,
            shapes: exp.formation.shapes.len(),
            duration: exp.run.duration,
        };
        exp.scenario = Some(crate::scenario::parse(Path::new("s.toml"), sc, &bounds).unwrap());
        exp.run.dt = 0.1 + 0.2; // not a short decimal
        let text = exp.to_wire().unwrap();
        let back = Experiment::from_wire(&text).unwrap();
        assert_eq!(back.to_wire().unwrap(), text);
        assert_eq!(back.run.dt.to_bits(), exp.run.dt.to_bits());
        assert_eq!(back.robot.limits.max_accel, f64::INFINITY);
        assert_eq!(format!("{:?}", back.formation.shapes), format!("{:?}", exp.formation.shapes));
        assert_eq!(format!("{:?}", back.scenario), format!("{:?}", exp.scenario));
        assert_eq!(back.reference.path, exp.reference.path);
    }

    fn shapes_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml")
    }

    fn parse_str(src: &str) -> Result<Experiment, InputError> {
        parse(&shapes_dir(), src, &Overrides::default())
    }

    const OK: &str = "[run]\nrobots = 32\nduration = 10.0\n\n[formation]\nshape = \"../shapes/triangle.txt\"\n";

    #[test]
    fn defaults_are_the_papers() {
        let e = parse_str(OK).unwrap();
        assert_eq!(e.formation.params, Params::default());
        assert_eq!(e.robot.r_body, 0.2);
        assert_eq!(e.robot.limits.max_speed, 3.0);
        assert_eq!(e.ticks(), 1000);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = parse_str(&format!("{OK}bogus = 1\n")).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.message.contains("unknown field"), "{e}");

        let e = parse_str(&OK.replace("robots = 32", "robots = 0")).unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(10)), "{e}");

        let e = parse_str(&format!("{OK}r_avoid = 3.0\n")).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.message.contains("smaller than"), "{e}");

        let e = parse_str(&format!("{OK}\n[robot]\nr_sense = -1.0\n")).unwrap_err();
        assert_eq!((e.line, e.column), (Some(9), Some(11)), "{e}");

        let e = parse_str(&format!("{OK}[[switch]]\n")).unwrap_err();
        assert!(e.line.is_some(), "{e}");
    }

    #[test]
    fn interpretations_start_own_or_common() {
        assert_eq!(parse_str(OK).unwrap().init.interpretation, InitialInterpretation::Own);
        let own = parse_str(&format!("{OK}[init]\ninterpretation = \"own\"\n")).unwrap();
        assert_eq!(own.init.interpretation, InitialInterpretation::Own);
        let common = parse_str(&format!("{OK}[init]\ninterpretation = \"common\"\n")).unwrap();
        assert_eq!(common.init.interpretation, InitialInterpretation::Common(None));
        let at = parse_str(&format!("{OK}[init]\ninterpretation = \"common\"\nshape_at = [1.5, -2]\n")).unwrap();
        assert_eq!(at.init.interpretation, InitialInterpretation::Common(Some([1.5, -2.0])));
        // The resolved start is left to `start`: the parameters say "own".
        assert_eq!(at.formation.params.initial_position, None);
    }

    #[test]
    fn bad_interpretations_are_located() {
        let cases = [
            ("interpretation = \"mine\"\n", (8, 18), "`init.interpretation` is \"own\""),
            ("interpretation = \"Common\"\n", (8, 18), "got \"Common\""),
            ("interpretation = \"common\"\nshape_at = [1.0]\n", (9, 12), "two finite numbers, got [1.0]"),
            ("interpretation = \"common\"\nshape_at = [1.0, 2.0, 3.0]\n", (9, 12), "two finite numbers"),
            ("interpretation = \"common\"\nshape_at = [nan, 0.0]\n", (9, 12), "two finite numbers"),
            ("interpretation = \"common\"\nshape_at = [0.0, -inf]\n", (9, 12), "two finite numbers"),
            ("interpretation = \"common\"\nshape_at = [\"a\", 0.0]\n", (9, 12), "two finite numbers"),
            ("interpretation = \"common\"\nshape_at = 3.0\n", (9, 12), "two finite numbers"),
            ("interpretation = \"own\"\nshape_at = [1.0, 2.0]\n", (9, 12), "needs `init.interpretation = \"common\"`"),
            ("shape_at = [1.0, 2.0]\n", (8, 12), "needs `init.interpretation = \"common\"`"),
        ];
        for (init, (line, column), what) in cases {
            let e = parse_str(&format!("{OK}[init]\n{init}")).unwrap_err();
            assert_eq!((e.line, e.column), (Some(line), Some(column)), "{init}: {e}");
            assert!(e.message.contains(what), "{init}: {e}");
        }
        // Not a string at all: toml's type error, located.
        let e = parse_str(&format!("{OK}[init]\ninterpretation = 1\n")).unwrap_err();
        assert_eq!(e.line, Some(8), "{e}");
    }

    /// Whatever places robots or sets their speed is bounded where the config
    /// gives it (bounds.rs), so no run starts from 1e308.
    #[test]
    fn places_lengths_and_speeds_beyond_the_bounds_are_located() {
        let tv = "negotiation = \"time-varying\"\n[reference]\ninformed = 0.5\n";
        let cases = [
            ("[init]\ncentre = [1e308, 1e308]\n".to_string(), (8, 10), "`init.centre`: 1e308 m is beyond the arena"),
            (
                "[init]\ninterpretation = \"common\"\nshape_at = [0.0, -2e6]\n".into(),
                (9, 12),
                "`init.shape_at`: -2000000 m is beyond the arena",
            ),
            ("[init]\npitch = 1e300\n".into(), (8, 9), "`init.pitch`: 1e300 m is longer than any arena"),
            ("[robot]\nr_sense = 1e7\n".into(), (8, 11), "`robot.r_sense`: 10000000 m is longer"),
            ("[robot]\nmax_speed = 1e5\n".into(), (8, 13), "`robot.max_speed`: 100000 m/s is faster than any robot"),
            (format!("{tv}kind = \"fixed\"\nposition = [1e308, 0.0]\n"), (11, 12), "`position`: 1e308 m is beyond"),
            (format!("{tv}kind = \"linear\"\nvelocity = [2e3, 0.0]\n"), (11, 12), "`velocity`: 2000 m/s is faster"),
            (
                format!("{tv}kind = \"sinusoidal\"\namplitude = [1.0, 0.0]\nperiod = 1e-6\n"),
                (12, 10),
                "the sinusoid's peak speed",
            ),
            (
                format!("{tv}kind = \"waypoints\"\npoints = [[0.0, 0.0, 0.0], [1e-9, 1.0, 0.0]]\n"),
                (11, 10),
                "the leg from t = 0 s to t = 0.000000001 s",
            ),
        ];
        for (extra, (line, column), what) in cases {
            let e = parse_str(&format!("{OK}{extra}")).unwrap_err();
            assert_eq!((e.line, e.column), (Some(line), Some(column)), "{extra}: {e}");
            assert!(e.message.contains(what), "{extra}: {e}");
        }
        // At the bound itself: fine.
        let edge = format!("{OK}[init]\ncentre = [1e6, -1e6]\n[robot]\nmax_speed = 1e3\n");
        assert_eq!(parse_str(&edge).unwrap().init.centre, [1e6, -1e6]);
    }

    /// The double integrator is the default and has no vehicle; a quadrotor
    /// without `[vehicle]` is the Crazyflie; sensing and radio resolve to ticks.
    #[test]
    fn dynamics_sensing_and_radio_resolve() {
        let w = parse_str(OK).unwrap().world;
        assert_eq!((w.dynamics, w.sensing, w.radio), (Dynamics::DoubleIntegrator, None, None));
        let q = parse_str(&format!("{OK}[world]\ndynamics = \"quadrotor\"\n")).unwrap().world;
        assert_eq!(q.dynamics, Dynamics::Quadrotor(swarm_core::Vehicle::CRAZYFLIE));
        let tilted =
            parse_str(&format!("{OK}[world]\ndynamics = \"quadrotor\"\n[vehicle]\nmax_tilt = 30.0\n")).unwrap();
        let Dynamics::Quadrotor(v) = tilted.world.dynamics else { panic!("a quadrotor") };
        assert!((v.max_tilt - std::f64::consts::FRAC_PI_6).abs() < 1e-15, "degrees in, radians out");
        // dt = 0.01 s: 40 Hz is a fix every 2.5 -> 3 ticks (rounded), 1 kHz every tick.
        let s = parse_str(&format!("{OK}[sensing]\nrate = 40.0\nlatency = 0.05\nposition_noise = 0.01\n")).unwrap();
        let m = s.world.sensing.unwrap();
        assert_eq!((m.period, m.latency, m.position_noise, m.velocity_noise), (3, 5, 0.01, 0.0));
        assert_eq!(parse_str(&format!("{OK}[sensing]\nrate = 1000.0\n")).unwrap().world.sensing.unwrap().period, 1);
        let r = parse_str(&format!("{OK}[radio]\nlatency = 0.02\nloss = 0.25\n")).unwrap().world.radio.unwrap();
        assert_eq!((r.latency, r.loss), (2, 0.25));
        // It crosses to physics whole.
        let back = Experiment::from_wire(&s.to_wire().unwrap()).unwrap();
        assert_eq!(back.world.sensing, s.world.sensing);
        let back = Experiment::from_wire(&tilted.to_wire().unwrap()).unwrap();
        assert_eq!(back.world.dynamics, tilted.world.dynamics);
    }

    #[test]
    fn overrides_apply() {
        let over = Overrides { seed: Some(9), robots: Some(5), duration: Some(2.0), ..Default::default() };
        let e = parse(&shapes_dir(), OK, &over).unwrap();
        assert_eq!((e.run.seed, e.run.robots, e.run.duration), (9, 5, 2.0));
    }

    #[test]
    fn toml_syntax_errors_have_words() {
        // toml's own message is empty for both (fuzz case config-240).
        let e = parse_str("[run]\nrobots = ").unwrap_err();
        assert_eq!(e.to_string(), format!("{}:2:10: a value is missing after `robots =`", shapes_dir().display()));
        let e = parse_str(&format!("# \x7f\n{OK}")).unwrap_err();
        assert_eq!((e.line, e.column), (Some(1), Some(3)));
        assert_eq!(e.message, "a control character (0x7f) is not allowed in a comment");
    }
}
