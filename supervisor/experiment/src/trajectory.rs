//! Reference trajectories as written: the config's `[reference]` and a
//! scenario's `reference` action read the same table.

use crate::bounds;
use serde::Deserialize;
use swarm_core::reference::{ReferencePath, Trajectory};

/// A reference trajectory as written: the `[reference]` table (with
/// `informed`) or a scenario's `trajectory` (without).
#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct TrajectorySection {
    /// Share of robots that are informed, in (0, 1]: `[reference]` only.
    pub informed: Option<f64>,
    kind: TrajectoryKind,
    #[serde(default)]
    position: [f64; 2],
    #[serde(default)]
    velocity: [f64; 2],
    #[serde(default)]
    drift: [f64; 2],
    #[serde(default)]
    amplitude: [f64; 2],
    period: Option<f64>,
    #[serde(default)]
    phase: f64,
    /// `[[t, x, y], ...]` for waypoints.
    #[serde(default)]
    points: Vec<[f64; 3]>,
    #[serde(default)]
    heading: f64,
    #[serde(default)]
    turn_rate: f64,
}

/// Builds a reference path; an error names the offending key.
pub(crate) fn build_trajectory(r: &TrajectorySection) -> Result<ReferencePath, (&'static str, String)> {
    let numbers: [(&'static str, &[f64]); 9] = [
        ("position", &r.position),
        ("velocity", &r.velocity),
        ("drift", &r.drift),
        ("amplitude", &r.amplitude),
        ("period", r.period.as_slice()),
        ("phase", std::slice::from_ref(&r.phase)),
        ("points", r.points.as_flattened()),
        ("heading", std::slice::from_ref(&r.heading)),
        ("turn_rate", std::slice::from_ref(&r.turn_rate)),
    ];
    if let Some((key, _)) = numbers.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
        return Err((key, format!("`{key}` must hold finite numbers (no nan or inf)")));
    }
    check_bounds(r)?;
    let trajectory = match r.kind {
        TrajectoryKind::Fixed => Trajectory::Fixed { position: r.position },
        TrajectoryKind::Linear => Trajectory::Linear { start: r.position, velocity: r.velocity },
        TrajectoryKind::Sinusoidal => match r.period {
            Some(period) if period.is_finite() && period > 0.0 => Trajectory::Sinusoidal {
                centre: r.position,
                drift: r.drift,
                amplitude: r.amplitude,
                period,
                phase: r.phase,
            },
            Some(p) => return Err(("period", format!("`period` must be a positive number, got {p}"))),
            None => return Err(("kind", "a sinusoidal reference needs `period` (s)".into())),
        },
        TrajectoryKind::Waypoints => {
            if r.points.is_empty() {
                return Err(("kind", "a waypoints reference needs `points = [[t, x, y], ...]`".into()));
            }
            if r.points.windows(2).any(|w| w[1][0] <= w[0][0]) {
                return Err(("points", "waypoint times must increase".into()));
            }
            Trajectory::Waypoints { points: r.points.iter().map(|p| (p[0], [p[1], p[2]])).collect() }
        }
    };
    Ok(ReferencePath { trajectory, heading: r.heading, turn_rate: r.turn_rate })
}

/// The trajectory's places within [`bounds::MAX_COORDINATE_M`] and its
/// speeds within [`bounds::MAX_SPEED_MPS`]: its velocity and drift, the
/// sinusoid's peak (|drift| + |amplitude| · 2π / period) and each waypoint
/// leg's (the numbers are finite, checked before).
fn check_bounds(r: &TrajectorySection) -> Result<(), (&'static str, String)> {
    let bound = |key: &'static str, e: bounds::OutOfBounds| (key, format!("`{key}`: {e}"));
    for (key, xy) in [("position", r.position), ("amplitude", r.amplitude)] {
        bounds::coordinates(&xy).map_err(|e| bound(key, e))?;
    }
    for (key, v) in [("velocity", r.velocity), ("drift", r.drift)] {
        bounds::velocity(v).map_err(|e| bound(key, e))?;
    }
    for p in &r.points {
        bounds::coordinates(&p[1..]).map_err(|e| bound("points", e))?;
    }
    if let (TrajectoryKind::Sinusoidal, Some(period)) = (r.kind, r.period.filter(|p| *p > 0.0)) {
        let peak = r.drift[0].hypot(r.drift[1]) + r.amplitude[0].hypot(r.amplitude[1]) * std::f64::consts::TAU / period;
        bounds::speed(peak)
            .map_err(|e| ("period", format!("the sinusoid's peak speed (|drift| + |amplitude| · 2π / period): {e}")))?;
    }
    if r.kind == TrajectoryKind::Waypoints {
        for w in r.points.windows(2).filter(|w| w[1][0] > w[0][0]) {
            let leg = (w[1][1] - w[0][1]).hypot(w[1][2] - w[0][2]) / (w[1][0] - w[0][0]);
            bounds::speed(leg)
                .map_err(|e| ("points", format!("the leg from t = {} s to t = {} s: {e}", w[0][0], w[1][0])))?;
        }
    }
    Ok(())
}

/// Why a scenario's `trajectory` table is not a reference path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// Not a trajectory table (toml's words: an unknown key, a wrong type).
    #[error("{0}")]
    Table(String),
    #[error("`informed` belongs in the config's [reference], not in a scenario's trajectory")]
    Informed,
    /// A key's value is wrong (`message` names it).
    #[error("{message}")]
    Key { key: &'static str, message: String },
}

/// A reference trajectory from a TOML table (a scenario's `trajectory`).
pub fn parse_trajectory(value: &toml::Value) -> Result<ReferencePath, TrajectoryError> {
    let section: TrajectorySection =
        value.clone().try_into().map_err(|e: toml::de::Error| TrajectoryError::Table(e.message().to_string()))?;
    if section.informed.is_some() {
        return Err(TrajectoryError::Informed);
    }
    build_trajectory(&section).map_err(|(key, message)| TrajectoryError::Key { key, message })
}

/// A reference path as a scenario's `trajectory` table: the keys its kind
/// reads, so [`parse_trajectory`] gives the same path back.
pub fn written(path: &ReferencePath) -> toml::Value {
    let pair = |p: [f64; 2]| toml::Value::Array(p.iter().map(|&x| toml::Value::Float(x)).collect());
    let mut t = toml::Table::new();
    let mut put = |k: &str, v: toml::Value| {
        t.insert(k.into(), v);
    };
    match &path.trajectory {
        Trajectory::Fixed { position } => {
            put("kind", "fixed".into());
            put("position", pair(*position));
        }
        Trajectory::Linear { start, velocity } => {
            put("kind", "linear".into());
            put("position", pair(*start));
            put("velocity", pair(*velocity));
        }
        Trajectory::Sinusoidal { centre, drift, amplitude, period, phase } => {
            put("kind", "sinusoidal".into());
            put("position", pair(*centre));
            put("drift", pair(*drift));
            put("amplitude", pair(*amplitude));
            put("period", toml::Value::Float(*period));
            put("phase", toml::Value::Float(*phase));
        }
        Trajectory::Waypoints { points } => {
            put("kind", "waypoints".into());
            let rows = points.iter().map(|&(s, [x, y])| {
                toml::Value::Array(vec![toml::Value::Float(s), toml::Value::Float(x), toml::Value::Float(y)])
            });
            put("points", toml::Value::Array(rows.collect()));
        }
    }
    put("heading", toml::Value::Float(path.heading));
    put("turn_rate", toml::Value::Float(path.turn_rate));
    toml::Value::Table(t)
}

#[derive(Deserialize, Debug, Clone, Copy, PartialEq)]
#[serde(rename_all = "kebab-case")]
enum TrajectoryKind {
    Fixed,
    Linear,
    Sinusoidal,
    Waypoints,
}
