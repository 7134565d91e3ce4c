//! The `[formation]` section: the law's gains, the negotiation protocol, the
//! shape and the switches to others, each shape file read and checked.

use super::Checker;
use crate::error::InputError;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use swarm_shape::params::{Gains, Protocol};
use swarm_shape::{BinaryGrid, GrayShape};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct FormationSection {
    pub(super) shape: String,
    #[serde(default = "d_png_cell")]
    pub(super) png_cell_px: i64,
    #[serde(default = "d_levels")]
    pub(super) gray_levels: i64,
    /// Each drawn cell becomes `cell_scale`×`cell_scale` grid cells.
    #[serde(default = "d_png_cell")]
    pub(super) cell_scale: i64,
    #[serde(default = "d_r_avoid")]
    pub(super) r_avoid: f64,
    #[serde(default = "d_c1")]
    pub(super) c1: f64,
    #[serde(default = "d_mu1")]
    pub(super) mu1: f64,
    #[serde(default = "d_c3")]
    pub(super) c3: f64,
    #[serde(default = "d_mu2")]
    pub(super) mu2: f64,
    #[serde(default = "d_k1")]
    pub(super) kappa1: f64,
    #[serde(default = "d_k2")]
    pub(super) kappa2: f64,
    #[serde(default = "d_k3")]
    pub(super) kappa3: f64,
    #[serde(default = "d_k4")]
    pub(super) kappa4: f64,
    #[serde(default)]
    negotiation: NegotiationKind,
    /// Adds the mean-shift exploration term (beyond the paper).
    #[serde(default)]
    pub(super) explore: bool,
    #[serde(default = "d_explore_gain")]
    pub(super) explore_gain: f64,
    #[serde(default)]
    switch: Vec<SwitchSection>,
}

fn d_explore_gain() -> f64 {
    swarm_shape::params::EXPLORE_GAIN
}

#[derive(Deserialize, Debug, Clone, Copy, Default, PartialEq)]
#[serde(rename_all = "kebab-case")]
enum NegotiationKind {
    #[default]
    Stationary,
    TimeVarying,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct SwitchSection {
    at: f64,
    shape: String,
}

fn d_png_cell() -> i64 {
    1
}
fn d_levels() -> i64 {
    5
}
fn d_r_avoid() -> f64 {
    1.5
}
fn d_c1() -> f64 {
    1.5
}
fn d_mu1() -> f64 {
    3.0
}
fn d_c3() -> f64 {
    0.8
}
fn d_mu2() -> f64 {
    1.5
}
fn d_k1() -> f64 {
    30.0
}
fn d_k2() -> f64 {
    100.0
}
fn d_k3() -> f64 {
    80.0
}
fn d_k4() -> f64 {
    1.0
}

/// What `[formation]` is checked against: the swarm and its robots.
pub(super) struct Swarm {
    pub robots: usize,
    /// The tick, s.
    pub dt: f64,
    pub r_body: f64,
    pub r_sense: f64,
}

/// `[formation]` checked, with its shapes read.
pub(super) struct Formation {
    pub r_avoid: f64,
    pub gains: Gains,
    pub protocol: Protocol,
    /// The first shape's file, then one per switch.
    pub shape_files: Vec<PathBuf>,
    /// (tick, shape index) of each switch.
    pub targets: Vec<(u64, u32)>,
    pub shapes: Vec<GrayShape>,
    pub grids: Vec<BinaryGrid>,
}

/// Checks `[formation]` for `swarm` and reads its shapes (relative to
/// `base`; the first is `shape` if the command line gives one).
pub(super) fn check_formation(
    ck: &Checker,
    fm: &FormationSection,
    swarm: &Swarm,
    base: &Path,
    shape: Option<&PathBuf>,
    warnings: &mut Vec<String>,
) -> Result<Formation, InputError> {
    let (path, &Swarm { robots, dt, r_body, r_sense }) = (ck.file, swarm);
    let r_avoid = ck.length(&["formation", "r_avoid"], fm.r_avoid)?;
    if r_avoid >= r_sense {
        return Err(ck.err(
            &["formation", "r_avoid"],
            format!("`formation.r_avoid` ({r_avoid}) must be smaller than `robot.r_sense` ({r_sense}): robots must sense who they avoid"),
        ));
    }
    if r_avoid <= 2.0 * r_body {
        warnings.push(format!(
            "{}: warning: r_avoid ({r_avoid}) is not above 2·r_body ({}): robots may touch in formation",
            path.display(),
            2.0 * r_body
        ));
    }
    let gains = check_gains(ck, fm)?;
    let protocol = match fm.negotiation {
        NegotiationKind::Stationary => Protocol::Stationary,
        NegotiationKind::TimeVarying => Protocol::TimeVarying,
    };

    // Shapes: the first, then one per switch.
    let first = match shape {
        Some(p) => p.clone(),
        None => base.join(&fm.shape),
    };
    let mut shape_files = vec![first];
    let mut targets = Vec::new();
    let mut last_at = 0.0;
    for (i, sw) in fm.switch.iter().enumerate() {
        let idx = i.to_string();
        if !(sw.at.is_finite() && sw.at > last_at) {
            return Err(ck.err(
                &["formation", "switch", &idx, "at"],
                format!("switch times must be positive and increasing, got {} after {last_at}", sw.at),
            ));
        }
        last_at = sw.at;
        shape_files.push(base.join(&sw.shape));
        targets.push(((sw.at / dt).round() as u64, (i + 1) as u32));
    }
    let (shapes, grids) = load_shapes(ck, fm, &shape_files, shape.is_some(), warnings)?;
    implausible(ck, robots, dt, r_sense, r_avoid, &shapes, warnings);
    Ok(Formation { r_avoid, gains, protocol, shape_files, targets, shapes, grids })
}

/// The formation's gains and grid settings, checked.
fn check_gains(ck: &Checker, fm: &FormationSection) -> Result<Gains, InputError> {
    let gains = Gains {
        c1: ck.positive(&["formation", "c1"], fm.c1)?,
        mu1: ck.positive(&["formation", "mu1"], fm.mu1)?,
        c3: ck.positive(&["formation", "c3"], fm.c3)?,
        mu2: ck.positive(&["formation", "mu2"], fm.mu2)?,
    };
    for (k, v) in [("kappa1", fm.kappa1), ("kappa2", fm.kappa2), ("kappa3", fm.kappa3), ("kappa4", fm.kappa4)] {
        ck.positive(&["formation", k], v)?;
    }
    if !(fm.explore_gain.is_finite() && fm.explore_gain >= 0.0) {
        return Err(ck.err(
            &["formation", "explore_gain"],
            format!("`formation.explore_gain` must be a finite number >= 0, got {}", fm.explore_gain),
        ));
    }
    if !(1..=1000).contains(&fm.gray_levels) {
        return Err(ck.err(&["formation", "gray_levels"], "`formation.gray_levels` must be between 1 and 1000"));
    }
    if !(1..=16).contains(&fm.cell_scale) {
        return Err(ck.err(&["formation", "cell_scale"], "`formation.cell_scale` must be between 1 and 16"));
    }
    if !(1..=4096).contains(&fm.png_cell_px) {
        return Err(ck.err(&["formation", "png_cell_px"], "`formation.png_cell_px` must be between 1 and 4096"));
    }
    Ok(gains)
}

/// Reads every shape file and makes its gray shape.
fn load_shapes(
    ck: &Checker,
    fm: &FormationSection,
    shape_files: &[PathBuf],
    from_cli: bool,
    warnings: &mut Vec<String>,
) -> Result<(Vec<GrayShape>, Vec<BinaryGrid>), InputError> {
    let mut shapes = Vec::new();
    let mut grids = Vec::new();
    for (i, f) in shape_files.iter().enumerate() {
        // A file that cannot be opened is named with the key that gave it
        // (the config's line and column) and the path tried.
        if let Err(e) = std::fs::metadata(f).map_err(|e| (e, i == 0 && from_cli)) {
            let (e, from_cli) = e;
            if from_cli {
                return Err(InputError::new(Some(f), format!("cannot read shape file (--shape): {e}")));
            }
            let idx = i.saturating_sub(1).to_string();
            let key: &[&str] = if i == 0 { &["formation", "shape"] } else { &["formation", "switch", &idx, "shape"] };
            return Err(ck.err(key, format!("cannot read shape file {}: {e}", f.display())));
        }
        let grid = load_shape(f, fm.png_cell_px as usize)?;
        let cells = (grid.width + 2 * fm.gray_levels as usize) * (grid.height + 2 * fm.gray_levels as usize);
        if cells * (fm.cell_scale * fm.cell_scale) as usize > 4_000_000 {
            return Err(ck.err(
                &["formation", "cell_scale"],
                format!(
                    "{}: the gray grid would have over 4 million cells: draw it smaller or lower `formation.cell_scale`",
                    f.display()
                ),
            ));
        }
        let grid = grid.upscale(fm.cell_scale as usize);
        if grid.components() > 1 {
            warnings.push(format!(
                "{}: warning: the shape has {} separate parts; the algorithm needs one connected shape (robots cannot sense cells across a gap)",
                f.display(),
                grid.components()
            ));
        }
        shapes.push(GrayShape::new(&grid, fm.gray_levels as u32));
        grids.push(grid);
    }
    Ok((shapes, grids))
}

/// Reads a shape file (ASCII grid, or PNG by extension).
pub fn load_shape(path: &Path, png_cell_px: usize) -> Result<BinaryGrid, InputError> {
    let is_png = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let bytes = crate::input::read(path, "shape file", crate::input::Follow::Links)?;
    let parsed = if is_png {
        BinaryGrid::parse_png(&bytes, png_cell_px)
    } else {
        let text = String::from_utf8(bytes)
            .map_err(|_| InputError::new(Some(path), "shape file is not UTF-8 text (PNG files need a .png name)"))?;
        BinaryGrid::parse_ascii(&text)
    };
    parsed.map_err(|e| InputError {
        file: Some(path.to_path_buf()),
        line: e.line,
        column: e.column,
        message: e.message,
    })
}

/// Warnings for values that run but are unlikely to be meant: a tick above
/// 0.1 s, sensing far beyond the avoidance range, more robots than a shape
/// has black cells. Each names its key, `file:line:column: warning: ...`.
fn implausible(
    ck: &Checker,
    robots: usize,
    dt: f64,
    r_sense: f64,
    r_avoid: f64,
    shapes: &[GrayShape],
    warnings: &mut Vec<String>,
) {
    let mut warn = |key: &[&str], msg: String| warnings.push(format!("{}", ck.err(key, format!("warning: {msg}"))));
    if dt > 0.1 {
        warn(
            &["run", "dt"],
            format!(
                "`run.dt` is {dt} s: the robots' control loop runs at 10 Hz or faster (the paper's 0.01 s); a coarse tick makes the law overshoot"
            ),
        );
    }
    if r_sense > 20.0 * r_avoid {
        warn(
            &["robot", "r_sense"],
            format!(
                "`robot.r_sense` ({r_sense} m) is over 20 × `formation.r_avoid` ({r_avoid} m): each robot senses most of the swarm, and the law is meant for local sensing"
            ),
        );
    }
    for (k, sh) in shapes.iter().enumerate() {
        if robots > sh.n_cell {
            let key: &[&str] = if k == 0 { &["formation", "shape"] } else { &["formation", "switch"] };
            warn(
                key,
                format!(
                    "shape {k} has {} black cells for {robots} robots: at `formation.r_avoid` they cannot each hold a cell (raise `formation.cell_scale` or draw it larger)",
                    sh.n_cell
                ),
            );
        }
    }
}
