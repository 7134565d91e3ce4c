//! The figures of `swarm report` and `swarm trials` (`swarm compare`'s are in the
//! `compare` module), drawn with plotters into
//! PNG and SVG. Text uses DejaVu Sans embedded in the binary (the `dejavu`
//! crate), so no system font is needed.
//!
//! [`map`]: the arena (snapshots, trajectories); [`series`]: the figures over
//! time and the events' marks.

mod axis;
mod map;
mod series;

pub use axis::{Axis, PLOT_LIMIT, beyond};
pub use map::{Fates, snapshots, snapshots_size, trajectories};
pub use series::{Entry, Timeline, entries, metrics, metrics_size};

use super::files::{self, WriteError};
use super::recording::{Frame, RobotState};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use swarm_experiment::config::{Experiment, InitialHeading};
use swarm_experiment::trials::TrialsReport;
use swarm_shape::GrayShape;
use swarm_shape::gray::Placement;

pub(crate) const FONT: &str = "sans-serif";
const CELL: RGBColor = RGBColor(176, 206, 240);
const ROBOT: RGBColor = RGBColor(25, 25, 35);
const TRAIL: RGBColor = RGBColor(150, 150, 158);
const REF: RGBColor = RGBColor(200, 30, 30);

/// Registers the embedded font with plotters (once).
pub fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// A figure that could not be drawn: the plotting backend's error as its
/// text (every backend has an error type of its own, and the figures are
/// drawn by the same code for each).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(String);

pub(crate) fn err(e: impl std::fmt::Display) -> DrawError {
    DrawError(e.to_string())
}

type Out = Result<(), DrawError>;
/// A chart on two [`Axis`]: whatever it is asked to draw, it ends.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Axis, Axis>>;

/// Draws a figure into `dir/name.png` and `dir/name.svg` (one closure per
/// backend: see [`figure!`](crate::figure)); returns their file names.
/// Neither is written through a link: the SVG is drawn into memory, the PNG
/// into a private staging folder, and both are renamed into place.
pub fn render<A, B>(
    dir: &Path,
    name: &str,
    size: (u32, u32),
    png_draw: A,
    svg_draw: B,
) -> Result<Vec<String>, WriteError>
where
    A: Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> Out,
    B: Fn(&DrawingArea<SVGBackend<'_>, Shift>) -> Out,
{
    fonts();
    let (png_name, svg_name) = (format!("{name}.png"), format!("{name}.svg"));
    let (png, svg): (PathBuf, PathBuf) = (dir.join(&png_name), dir.join(&svg_name));
    files::check_target(&png)?;
    files::check_target(&svg)?;
    let failed = |path: &Path, e: DrawError| WriteError::Failed(format!("{}: {e}", path.display()));
    let staging = files::Staging::new(dir)?;
    {
        let staged = staging.path(&png_name);
        let root = BitMapBackend::new(&staged, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| failed(&png, err(e)))?;
        png_draw(&root).map_err(|e| failed(&png, e))?;
        root.present().map_err(|e| failed(&png, err(e)))?;
    }
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| failed(&svg, err(e)))?;
        svg_draw(&root).map_err(|e| failed(&svg, e))?;
        root.present().map_err(|e| failed(&svg, err(e)))?;
    }
    staging.place(&png_name, &png)?;
    files::replace(&svg, text.as_bytes())?;
    Ok(vec![png_name, svg_name])
}

/// `figure!(dir, name, size, draw_fn(args…))`: renders `draw_fn(root, args…)`,
/// generic over the backend, as PNG and SVG.
#[macro_export]
macro_rules! figure {
    ($dir:expr, $name:expr, $size:expr, $f:path, $($arg:expr),* $(,)?) => {
        $crate::figures::render(
            $dir,
            $name,
            $size,
            |root| $f(root, $($arg),*),
            |root| $f(root, $($arg),*),
        )
    };
}

/// The initial heading interpretation robots start with (before their first
/// broadcast the recording has none).
fn initial_heading(exp: &Experiment) -> f64 {
    match exp.init.heading {
        InitialHeading::Fixed(a) => a,
        InitialHeading::Random => 0.0,
    }
}

/// The mean interpretation (position, heading) of a frame; a robot that has not
/// broadcast yet interprets its own position and the initial heading.
pub fn mean_interpretation(frame: &Frame, heading0: f64) -> Option<([f64; 2], f64)> {
    let n = frame.robots.len();
    if n == 0 {
        return None;
    }
    let (mut p, mut phi) = ([0.0; 2], 0.0);
    for r in &frame.robots {
        let (q, a) = r.interp.map_or((r.p, heading0), |i| (i.p, i.phi));
        p[0] += q[0] / n as f64;
        p[1] += q[1] / n as f64;
        phi += a / n as f64;
    }
    Some((p, phi))
}

/// The frame's target shape and where it is drawn: at the mean
/// interpretation, with the cell size of eq. (1) for the live robots. `None`
/// with no robot alive.
pub fn placement<'a>(exp: &'a Experiment, frame: &Frame) -> Option<(&'a GrayShape, Placement)> {
    placement_among(exp, &exp.formation.shapes, frame)
}

/// [`placement`] among `shapes` (a live run's, drawn ones included).
pub fn placement_among<'a>(
    exp: &Experiment,
    shapes: &'a [GrayShape],
    frame: &Frame,
) -> Option<(&'a GrayShape, Placement)> {
    let (centre, phi) = mean_interpretation(frame, initial_heading(exp))?;
    let shape: &GrayShape = shapes.get((frame.target as usize).min(shapes.len().saturating_sub(1)))?;
    let cell = shape.cell_size(frame.robots.len(), exp.formation.params.r_avoid);
    Some((shape, Placement::new(shape, centre.into(), phi, cell)))
}

/// The black cells of the frame's target shape, placed at the mean
/// interpretation with the cell size of eq. (1) for the live robots, as
/// world-space quadrilaterals.
pub fn placed_cells(exp: &Experiment, frame: &Frame) -> Vec<[(f64, f64); 4]> {
    let Some((shape, pl)) = placement(exp, frame) else {
        return Vec::new();
    };
    let mut out = Vec::with_capacity(shape.n_cell);
    for y in 0..shape.height {
        for x in 0..shape.width {
            if shape.xi[y * shape.width + x] == 0.0 {
                let (cx, cy) = (x as f64, y as f64);
                let c = |dx: f64, dy: f64| {
                    let w = pl.to_world([cx + dx, cy + dy].into());
                    (w[0], w[1])
                };
                // A hair larger than the cell, so neighbours leave no seam.
                let h = 0.52;
                out.push([c(-h, -h), c(h, -h), c(h, h), c(-h, h)]);
            }
        }
    }
    out
}

fn shape_name(exp: &Experiment, target: u32) -> String {
    let f = &exp.formation.shape_files[(target as usize).min(exp.formation.shape_files.len() - 1)];
    let stem = f.file_stem().map_or_else(|| format!("shape {target}"), |s| s.to_string_lossy().into_owned());
    // The run directory's copies are `i-name`.
    match stem.split_once('-') {
        Some((i, name)) if !name.is_empty() && i.bytes().all(|b| b.is_ascii_digit()) => name.to_string(),
        _ => stem,
    }
}

pub(crate) const MARGIN: u32 = 12;
pub(crate) const XLAB: u32 = 36;
pub(crate) const YLAB: u32 = 52;

fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Out {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(err)
}

/// The top of a y axis over `values`: 5 % above the largest, or 1 when all
/// are (nearly) zero.
fn headroom(values: impl Iterator<Item = f64>) -> f64 {
    let m = values.filter(|v| v.is_finite()).fold(0.0, f64::max);
    if m > 1e-9 { m * 1.05 } else { 1.0 }
}

/// Per robot, the distance of its interpretation from the reference (or, with
/// none, from the mean interpretation) and its heading error, over time.
pub struct Negotiation {
    pub against_reference: bool,
    pub position: BTreeMap<u32, Vec<(f64, f64)>>,
    pub heading: BTreeMap<u32, Vec<(f64, f64)>>,
}

impl Negotiation {
    pub fn of(frames: &[Frame], heading0: f64) -> Negotiation {
        let against_reference = frames.iter().any(|f| f.reference.is_some());
        let mut position: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
        let mut heading: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
        for f in frames {
            let Some((mean, mphi)) = mean_interpretation(f, heading0) else { continue };
            let (target, tphi) = match f.reference {
                Some(r) => ([r[0], r[1]], r[2]),
                None => (mean, mphi),
            };
            for r in &f.robots {
                let RobotState { slot, p, interp, .. } = *r;
                let (q, a) = interp.map_or((p, heading0), |i| (i.p, i.phi));
                position.entry(slot).or_default().push((f.time, (q[0] - target[0]).hypot(q[1] - target[1])));
                heading.entry(slot).or_default().push((f.time, (a - tphi).abs()));
            }
        }
        Negotiation { against_reference, position, heading }
    }
}

fn mean_series(series: &BTreeMap<u32, Vec<(f64, f64)>>) -> Vec<(f64, f64)> {
    let mut acc: BTreeMap<u64, (f64, f64, usize)> = BTreeMap::new();
    for s in series.values() {
        for &(t, v) in s {
            let e = acc.entry(t.to_bits()).or_insert((t, 0.0, 0));
            e.1 += v;
            e.2 += 1;
        }
    }
    let mut out: Vec<(f64, f64)> = acc.into_values().map(|(t, s, n)| (t, s / n as f64)).collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Fig. 3(e): the negotiation error of every robot, and their mean.
pub fn negotiation<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, neg: &Negotiation, tl: &Timeline) -> Out {
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    let end = tl.end.max(1e-9);
    let what = if neg.against_reference { "the reference" } else { "the mean interpretation" };
    let panels = [
        (&top, &neg.position, format!("Position error: |p_c,i − p| to {what}"), "error (m)"),
        (&bottom, &neg.heading, format!("Heading error: |φ_c,i − φ| to {what}"), "error (rad)"),
    ];
    for (area, series, title, ylab) in panels {
        let ymax = headroom(series.values().flatten().map(|p| p.1));
        let mut c = ChartBuilder::on(area)
            .caption(title, (FONT, 18))
            .margin(MARGIN)
            .x_label_area_size(XLAB)
            .y_label_area_size(YLAB + 8)
            .build_cartesian_2d(Axis::new(0.0, end), Axis::new(0.0, ymax))
            .map_err(err)?;
        c.configure_mesh()
            .x_desc("t (s)")
            .y_desc(ylab)
            .label_style((FONT, 13))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        series::draw_marks(&mut c, tl, (0.0, ymax))?;
        let faint = RGBColor(70, 110, 180).mix(0.25);
        for s in series.values() {
            c.draw_series(std::iter::once(PathElement::new(s.clone(), faint.stroke_width(1)))).map_err(err)?;
        }
        c.draw_series(std::iter::once(PathElement::new(vec![], faint.stroke_width(1))))
            .map_err(err)?
            .label("each robot")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], faint.stroke_width(2)));
        c.draw_series(LineSeries::new(mean_series(series), BLACK.stroke_width(2)))
            .map_err(err)?
            .label("mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        legend(&mut c)?;
    }
    Ok(())
}

/// Per robot, the angle its thrust axis leans from vertical, degrees, over
/// time (quadrotors; a double integrator stays level).
pub struct Tilt {
    pub per_robot: BTreeMap<u32, Vec<(f64, f64)>>,
    /// The vehicle's limit, degrees.
    pub limit: f64,
}

impl Tilt {
    pub fn of(frames: &[Frame], limit_rad: f64) -> Tilt {
        let mut per_robot: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
        for f in frames {
            for r in &f.robots {
                per_robot.entry(r.slot).or_default().push((f.time, r.tilt().to_degrees()));
            }
        }
        Tilt { per_robot, limit: limit_rad.to_degrees() }
    }
}

/// Every robot's tilt over time, their mean and the vehicle's limit.
pub fn tilt<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, t: &Tilt, tl: &Timeline) -> Out {
    let end = tl.end.max(1e-9);
    let ymax = headroom(t.per_robot.values().flatten().map(|p| p.1).chain(std::iter::once(t.limit)));
    let mut c = ChartBuilder::on(root)
        .caption("Tilt: each robot's thrust axis from vertical", (FONT, 18))
        .margin(MARGIN)
        .x_label_area_size(XLAB)
        .y_label_area_size(YLAB + 8)
        .build_cartesian_2d(Axis::new(0.0, end), Axis::new(0.0, ymax))
        .map_err(err)?;
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc("tilt (°)")
        .label_style((FONT, 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    series::draw_marks(&mut c, tl, (0.0, ymax))?;
    let faint = RGBColor(70, 110, 180).mix(0.3);
    for s in t.per_robot.values() {
        c.draw_series(std::iter::once(PathElement::new(s.clone(), faint.stroke_width(1)))).map_err(err)?;
    }
    c.draw_series(std::iter::once(PathElement::new(vec![], faint.stroke_width(1))))
        .map_err(err)?
        .label("each robot")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], faint.stroke_width(2)));
    c.draw_series(LineSeries::new(mean_series(&t.per_robot), BLACK.stroke_width(2)))
        .map_err(err)?
        .label("mean")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    let limit = t.limit;
    c.draw_series(DashedLineSeries::new(vec![(0.0, limit), (end, limit)], 6, 4, RED.stroke_width(2)))
        .map_err(err)?
        .label(format!("limit {limit:.0}°"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    legend(&mut c)
}

/// One hop's latency histogram: `(bucket low µs, bucket high µs, count)`.
pub struct HopHistogram {
    pub name: String,
    pub count: u64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub buckets: Vec<(f64, f64, u64)>,
}

/// The loop-latency histograms, one panel per hop, log-scaled time.
pub fn latency<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, hops: &[HopHistogram]) -> Out {
    let panels = root.split_evenly((hops.len().max(1), 1));
    for (area, h) in panels.iter().zip(hops) {
        let lo = h.buckets.iter().map(|b| b.0).fold(f64::INFINITY, f64::min).max(0.01);
        let hi = h.buckets.iter().map(|b| b.1).fold(0.0, f64::max).max(lo * 10.0);
        let top = h.buckets.iter().map(|b| b.2).max().unwrap_or(1).max(1) as f64 * 1.1;
        let mut c = ChartBuilder::on(area)
            .caption(
                format!(
                    "{}: {} samples, p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                    h.name, h.count, h.p50, h.p99, h.max
                ),
                (FONT, 16),
            )
            .margin(MARGIN)
            .x_label_area_size(XLAB)
            .y_label_area_size(YLAB + 8)
            .build_cartesian_2d((lo * 0.9..hi * 1.1).log_scale(), 0.0..top)
            .map_err(err)?;
        c.configure_mesh()
            .x_desc("µs")
            .y_desc("count")
            .label_style((FONT, 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        let bar = RGBColor(60, 110, 170);
        c.draw_series(h.buckets.iter().map(|&(a, b, n)| Rectangle::new([(a, 0.0), (b, n as f64)], bar.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// Fig. 3(b) style: each figure's spread over the trials, as a box (quartiles),
/// whiskers (min, max), the median, and every trial as a dot.
pub fn trials<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, r: &TrialsReport) -> Out {
    let (title, rest) = root.split_vertically(40);
    title
        .draw_text(
            &format!(
                "{} — {} robots, {} trials (seeds {}–{}), {} converged",
                r.config.rsplit('/').next().unwrap_or(&r.config),
                r.robots,
                r.trials,
                r.first_seed,
                r.first_seed + r.trials as u64 - 1,
                r.converged
            ),
            &(FONT, 20).into_font().into(),
            (16, 10),
        )
        .map_err(err)?;
    type Pick = fn(&swarm_experiment::observer::Summary) -> Option<f64>;
    let figures: [(&str, &str, Pick); 6] = [
        ("convergence time", "s", |s| s.convergence_time_s),
        ("entering rate", "%", |s| Some(100.0 * s.entering_rate)),
        ("coverage rate", "%", |s| Some(100.0 * s.coverage_rate)),
        ("uniformity", "m²", |s| Some(s.uniformity)),
        ("min distance", "m", |s| s.min_distance_m),
        ("negotiation error", "m", |s| Some(s.negotiation_error_m)),
    ];
    let panels = rest.split_evenly((2, 3));
    for (area, (name, unit, pick)) in panels.iter().zip(figures) {
        let mut v: Vec<f64> = r.runs.iter().filter_map(pick).filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let caption = if v.len() < r.runs.len() {
            format!("{name} ({}/{} trials)", v.len(), r.runs.len())
        } else {
            name.to_string()
        };
        let (lo, hi) = match (v.first(), v.last()) {
            (Some(a), Some(b)) => (*a, *b),
            _ => (0.0, 1.0),
        };
        let pad = ((hi - lo) * 0.15).max(hi.abs() * 0.02).max(1e-3);
        let mut c = ChartBuilder::on(area)
            .caption(caption, (FONT, 16))
            .margin(MARGIN)
            .x_label_area_size(10)
            .y_label_area_size(YLAB + 8)
            .build_cartesian_2d(Axis::new(-1.0, 1.0), Axis::new(lo - pad, hi + pad))
            .map_err(err)?;
        c.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_desc(unit)
            .label_style((FONT, 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        if v.is_empty() {
            continue;
        }
        let q = |p: f64| {
            let x = p * (v.len() - 1) as f64;
            let (i, f) = (x.floor() as usize, x - x.floor());
            v[i] + (v[(i + 1).min(v.len() - 1)] - v[i]) * f
        };
        let (q1, med, q3) = (q(0.25), q(0.5), q(0.75));
        let boxc = RGBColor(70, 120, 190);
        c.draw_series([
            Rectangle::new([(-0.35, q1), (0.35, q3)], boxc.mix(0.25).filled()),
            Rectangle::new([(-0.35, q1), (0.35, q3)], boxc.stroke_width(1)),
        ])
        .map_err(err)?;
        c.draw_series([
            PathElement::new(vec![(-0.35, med), (0.35, med)], BLACK.stroke_width(2)),
            PathElement::new(vec![(0.0, lo), (0.0, q1)], boxc.stroke_width(1)),
            PathElement::new(vec![(0.0, q3), (0.0, hi)], boxc.stroke_width(1)),
            PathElement::new(vec![(-0.15, lo), (0.15, lo)], boxc.stroke_width(1)),
            PathElement::new(vec![(-0.15, hi), (0.15, hi)], boxc.stroke_width(1)),
        ])
        .map_err(err)?;
        // Trials as dots, spread sideways by a fixed pattern (no randomness).
        let n = v.len().max(1);
        c.draw_series(r.runs.iter().filter_map(pick).filter(|x| x.is_finite()).enumerate().map(|(i, y)| {
            let x = 0.55 + 0.3 * ((i * 7919) % n) as f64 / n as f64;
            Circle::new((x, y), 3, RGBColor(200, 80, 40).filled())
        }))
        .map_err(err)?;
    }
    Ok(())
}
