//! What a robot process is told when it starts: its law, the shapes and the
//! parameters, nothing about any other robot. Serialised by the supervisor,
//! read by `swarm-agent`, which builds the brain its law names.

use crate::params::{Gains, Protocol};
use crate::shape::ShapeError;
use crate::{BinaryGrid, GrayShape, Law, Params};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The robot's knowledge, as a file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RobotSpec {
    /// Which law the robot runs (`[run] behaviour`), with its own parameters.
    #[serde(default)]
    pub law: Law,
    pub r_sense: f64,
    pub r_avoid: f64,
    pub c1: f64,
    pub mu1: f64,
    pub c3: f64,
    pub mu2: f64,
    pub kappa1: f64,
    pub kappa2: f64,
    pub kappa3: f64,
    pub kappa4: f64,
    pub time_varying: bool,
    pub gray_levels: u32,
    /// Where every robot's interpretation of the shape's position starts
    /// (`[init] interpretation = "common"`, resolved by the supervisor), or
    /// `None`: at the robot's own position.
    pub shape_at: Option<[f64; 2]>,
    /// The mean-shift exploration term (`[formation] explore`) and its gain.
    #[serde(default)]
    pub explore: bool,
    #[serde(default = "explore_gain")]
    pub explore_gain: f64,
    /// The shapes in target order, rows top to bottom as `#`/`.` text.
    pub shapes: Vec<Vec<String>>,
}

fn explore_gain() -> f64 {
    crate::params::EXPLORE_GAIN
}

impl RobotSpec {
    pub fn new(params: &Params, law: &Law, gray_levels: u32, grids: &[BinaryGrid]) -> RobotSpec {
        let shapes = grids.iter().map(rows_of).collect();
        RobotSpec {
            law: *law,
            r_sense: params.r_sense,
            r_avoid: params.r_avoid,
            c1: params.gains.c1,
            mu1: params.gains.mu1,
            c3: params.gains.c3,
            mu2: params.gains.mu2,
            kappa1: params.kappa1,
            kappa2: params.kappa2,
            kappa3: params.kappa3,
            kappa4: params.kappa4,
            time_varying: params.protocol == Protocol::TimeVarying,
            gray_levels,
            shape_at: params.initial_position,
            explore: params.explore,
            explore_gain: params.explore_gain,
            shapes,
        }
    }

    /// The parameters, with the robot's own initial heading.
    pub fn params(&self, initial_heading: f64) -> Params {
        Params {
            r_sense: self.r_sense,
            r_avoid: self.r_avoid,
            gains: Gains { c1: self.c1, mu1: self.mu1, c3: self.c3, mu2: self.mu2 },
            kappa1: self.kappa1,
            kappa2: self.kappa2,
            kappa3: self.kappa3,
            kappa4: self.kappa4,
            protocol: if self.time_varying { Protocol::TimeVarying } else { Protocol::Stationary },
            initial_heading,
            initial_position: self.shape_at,
            explore: self.explore,
            explore_gain: self.explore_gain,
        }
    }

    /// Rebuilds the gray shapes, exactly as the supervisor built them.
    pub fn gray_shapes(&self) -> Result<Vec<GrayShape>, SpecShapeError> {
        self.shapes
            .iter()
            .enumerate()
            .map(|(index, rows)| self.gray_shape(&rows.join("\n")).map_err(|source| SpecShapeError { index, source }))
            .collect()
    }

    /// One shape from its rows (`#`/`.` text, top to bottom), as the
    /// supervisor built it.
    pub fn gray_shape(&self, rows: &str) -> Result<GrayShape, ShapeError> {
        let grid = BinaryGrid::parse_ascii(rows)?;
        Ok(GrayShape::new(&grid, self.gray_levels))
    }
}

/// A shape of the spec that does not read as a grid.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("shape {index}: {source}")]
pub struct SpecShapeError {
    /// The shape's index in the spec (the target index).
    pub index: usize,
    pub source: ShapeError,
}

/// A grid as the spec writes shapes: rows top to bottom, `#` black, `.` white.
pub fn rows_of(g: &BinaryGrid) -> Vec<String> {
    (0..g.height).rev().map(|y| (0..g.width).map(|x| if g.get(x, y) { '#' } else { '.' }).collect()).collect()
}

/// Where a shape a person drew during a `swarm run` is written for the
/// robots, beside their spec: target index `index`, as [`rows_of`] lines.
/// Physics writes it before the first sense that names the index.
pub fn drawn_path(spec_dir: &Path, index: usize) -> PathBuf {
    spec_dir.join(format!("shape-{index}.txt"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_round_trips_shapes_and_params() {
        let g = BinaryGrid::parse_ascii("#..\n###\n").unwrap();
        let spec = RobotSpec::new(&Params::default(), &Law::IdentityLess, 4, std::slice::from_ref(&g));
        let text = serde_json::to_string(&spec).unwrap();
        let back: RobotSpec = serde_json::from_str(&text).unwrap();
        assert_eq!(back, spec);
        assert_eq!(back.params(0.0), Params::default());
        let shapes = back.gray_shapes().unwrap();
        assert_eq!(shapes[0].xi, GrayShape::new(&g, 4).xi);

        // A common start crosses to the robot to the bit.
        let at = [0.1 + 0.2, -1.0 / 3.0];
        let prm = Params { initial_position: Some(at), initial_heading: 0.7, ..Params::default() };
        let spec = RobotSpec::new(&prm, &Law::IdentityLess, 4, std::slice::from_ref(&g));
        let back: RobotSpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
        let got = back.params(0.7).initial_position.unwrap();
        assert_eq!(got.map(f64::to_bits), at.map(f64::to_bits));
        assert_eq!(back.params(0.7), prm);

        // So does exploration.
        let prm = Params { explore: true, explore_gain: 0.1 + 0.2, ..Params::default() };
        let spec = RobotSpec::new(&prm, &Law::IdentityLess, 4, std::slice::from_ref(&g));
        let back: RobotSpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
        assert_eq!(back.params(0.0), prm);
    }

    /// The law and its parameters cross to the robot to the bit.
    #[test]
    fn spec_carries_the_law() {
        let g = BinaryGrid::parse_ascii("###\n").unwrap();
        let ms = crate::params::mean_shift::Params { explore_gain: 0.1 + 0.2, max_speed: 2.5, ..Default::default() };
        let prm = Params { initial_position: Some([1.0 / 3.0, 2.0]), ..Params::default() };
        let spec = RobotSpec::new(&prm, &Law::MeanShift(ms), 4, std::slice::from_ref(&g));
        let back: RobotSpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
        assert_eq!(back, spec);
        assert_eq!(back.law, Law::MeanShift(ms));
        assert_eq!(back.gray_shapes().unwrap().len(), 1);
        // A spec written before the law existed means the identity-less law.
        let mut v: serde_json::Value = serde_json::to_value(RobotSpec::new(&prm, &Law::IdentityLess, 4, &[g])).unwrap();
        v.as_object_mut().unwrap().remove("law");
        let old: RobotSpec = serde_json::from_value(v).unwrap();
        assert_eq!(old.law, Law::IdentityLess);
    }
}
