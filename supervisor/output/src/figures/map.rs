//! The arena: snapshots of the swarm (with what a fault did to it: robots
//! gone, joined, frozen or inert, partitions in force) and every robot's
//! trajectory.

use super::{
    Axis, CELL, Chart, DrawError, FONT, MARGIN, Out, REF, ROBOT, TRAIL, XLAB, YLAB, err, placed_cells, shape_name,
};
use crate::marks::{Mark, PartitionSpan};
use crate::recording::{Activity, Frame};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use swarm_core::faults::Partition;
use swarm_experiment::config::Experiment;

const JOINED: RGBColor = RGBColor(23, 170, 190);
const FROZEN: RGBColor = RGBColor(90, 140, 230);
const FROZEN_RING: RGBColor = RGBColor(20, 40, 140);
const INERT: RGBColor = RGBColor(165, 165, 165);
const GONE: RGBColor = RGBColor(214, 39, 40);
const CUT: RGBColor = RGBColor(148, 103, 189);

/// Data ranges around `points` with the aspect ratio `w:h` (equal axes).
fn square_ranges(points: impl Iterator<Item = (f64, f64)>, w: f64, h: f64, pad: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    // Within the plot's limit, so the spans below cannot overflow.
    for (x, y) in points.map(|(x, y)| (super::axis::clamp(x), super::axis::clamp(y))) {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (mut sx, mut sy) = ((x1 - x0) + 2.0 * pad, (y1 - y0) + 2.0 * pad);
    if sx / sy < w / h {
        sx = sy * w / h;
    } else {
        sy = sx * h / w;
    }
    ((cx - sx / 2.0, cx + sx / 2.0), (cy - sy / 2.0, cy + sy / 2.0))
}

/// Per slot, the positions over `frames`.
fn paths(frames: &[Frame], max_points: usize) -> BTreeMap<u32, Vec<(f64, f64)>> {
    let step = frames.len().div_ceil(max_points.max(1)).max(1);
    let mut out: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
    for (k, f) in frames.iter().enumerate() {
        if k % step != 0 && k + 1 != frames.len() {
            continue;
        }
        for r in &f.robots {
            out.entry(r.slot).or_default().push((r.p[0], r.p[1]));
        }
    }
    out
}

/// A map of the arena in metres, equal scales on both axes, fitting `pts`:
/// the chart, its pixels per metre and its ranges. `caption` is (font size,
/// height).
#[allow(clippy::type_complexity)]
fn map_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: String,
    (font, caption): (u32, u32),
    labels: Option<usize>,
    pts: impl Iterator<Item = (f64, f64)>,
) -> Result<(Chart<'a, DB>, f64, ((f64, f64), (f64, f64))), DrawError> {
    let (w, h) = area.dim_in_pixel();
    let pw = w.saturating_sub(2 * MARGIN + YLAB).max(10) as f64;
    let ph = h.saturating_sub(2 * MARGIN + XLAB + caption).max(10) as f64;
    let ((x0, x1), (y0, y1)) = square_ranges(pts, pw, ph, 1.0);
    let (x, y) = (Axis::new(x0, x1), Axis::new(y0, y1));
    let ((x0, x1), (y0, y1)) = (x.ends(), y.ends());
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, font))
        .margin(MARGIN)
        .x_label_area_size(XLAB)
        .y_label_area_size(YLAB)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.disable_mesh();
    if let Some(n) = labels {
        mesh.x_labels(n).y_labels(n);
    }
    mesh.x_desc("x (m)").y_desc("y (m)").label_style((FONT, 13)).draw().map_err(err)?;
    Ok((chart, pw / (x1 - x0), ((x0, x1), (y0, y1))))
}

/// What the snapshots mark besides the robots: who joined after the start,
/// the lasting events and the partitions (with their geometry) in force.
pub struct Fates {
    /// Slots absent from the first frame.
    pub joiners: BTreeSet<u32>,
    /// Lasting events: from, to, action.
    pub bands: Vec<(f64, f64, String)>,
    pub partitions: Vec<PartitionSpan>,
}

impl Fates {
    pub fn of(frames: &[Frame], marks: &[Mark], partitions: Vec<PartitionSpan>) -> Fates {
        let first: BTreeSet<u32> =
            frames.first().map_or_else(BTreeSet::new, |f| f.robots.iter().map(|r| r.slot).collect());
        let joiners =
            frames.iter().flat_map(|f| f.robots.iter().map(|r| r.slot)).filter(|s| !first.contains(s)).collect();
        let bands = marks
            .iter()
            .filter_map(|m| match m {
                Mark::Band { from, to, .. } => Some((*from, *to, m.action().to_string())),
                Mark::Line { .. } => None,
            })
            .collect();
        Fates { joiners, bands, partitions }
    }

    /// The robots recorded before frame `at` and absent from it (killed,
    /// removed, a host's), each at its last recorded position.
    pub fn gone_at(frames: &[Frame], at: usize) -> Vec<(u32, [f64; 2])> {
        Self::gone_since(frames, at).into_iter().map(|(slot, p, _)| (slot, p)).collect()
    }

    /// [`Fates::gone_at`], with the index of the frame each was last in.
    fn gone_since(frames: &[Frame], at: usize) -> Vec<(u32, [f64; 2], usize)> {
        let mut last: BTreeMap<u32, ([f64; 2], usize)> = BTreeMap::new();
        for (k, f) in frames[..at.min(frames.len())].iter().enumerate() {
            last.extend(f.robots.iter().map(|r| (r.slot, (r.p, k))));
        }
        if let Some(f) = frames.get(at) {
            for r in &f.robots {
                last.remove(&r.slot);
            }
        }
        last.into_iter().map(|(slot, (p, k))| (slot, p, k)).collect()
    }

    /// The partitions in force in the frame at `t`. A frame shows the tick
    /// before its time: an event that starts at `t` acts after it, one that
    /// ends at `t` was still in force.
    fn cuts_at(&self, t: f64) -> impl Iterator<Item = &Partition> {
        self.partitions.iter().filter(move |p| p.from < t && t <= p.to).map(|p| &p.geometry)
    }

    /// The lasting events in force in the frame at `t` (as [`Fates::cuts_at`]),
    /// by action, once each.
    fn in_force(&self, t: f64) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for (_, _, a) in self.bands.iter().filter(|b| b.0 < t && t <= b.1) {
            if !out.contains(&a.as_str()) {
                out.push(a);
            }
        }
        out
    }
}

/// The part of the line through `a` and `b` inside the box (Liang–Barsky).
fn clip_line(a: [f64; 2], b: [f64; 2], (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Option<[(f64, f64); 2]> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (p, q0, q1) in [(d[0], x0 - a[0], x1 - a[0]), (d[1], y0 - a[1], y1 - a[1])] {
        if p.abs() < 1e-12 {
            if q0 > 0.0 || q1 < 0.0 {
                return None;
            }
            continue;
        }
        let (s, u) = (q0 / p, q1 / p);
        lo = lo.max(s.min(u));
        hi = hi.min(s.max(u));
    }
    (lo.is_finite() && hi.is_finite() && lo < hi).then(|| {
        let at = |t: f64| (a[0] + t * d[0], a[1] + t * d[1]);
        [at(lo), at(hi)]
    })
}

/// A partition drawn on a map: a dashed line across it, or a dashed box.
fn draw_cut<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    cut: &Partition,
    (xr, yr): ((f64, f64), (f64, f64)),
) -> Out {
    let style = CUT.stroke_width(2);
    match *cut {
        Partition::Line { a, b } => {
            if let Some([p, q]) = clip_line(a, b, xr, yr) {
                chart.draw_series(DashedLineSeries::new([p, q], 8, 5, style)).map_err(err)?;
            }
        }
        Partition::Region { min, max } => {
            let clamp = |v: f64, (lo, hi): (f64, f64)| v.clamp(lo, hi);
            let (x0, x1, y0, y1) = (clamp(min[0], xr), clamp(max[0], xr), clamp(min[1], yr), clamp(max[1], yr));
            chart
                .draw_series(std::iter::once(Rectangle::new([(x0, y0), (x1, y1)], CUT.mix(0.08).filled())))
                .map_err(err)?;
            let ring = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
            chart.draw_series(DashedLineSeries::new(ring, 8, 5, style)).map_err(err)?;
        }
    }
    Ok(())
}

/// The markers a snapshot figure uses, for its legend.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Shown {
    joined: bool,
    frozen: bool,
    inert: bool,
    gone: bool,
    cut: bool,
    reference: bool,
}

impl Shown {
    fn or(self, o: Shown) -> Shown {
        Shown {
            joined: self.joined || o.joined,
            frozen: self.frozen || o.frozen,
            inert: self.inert || o.inert,
            gone: self.gone || o.gone,
            cut: self.cut || o.cut,
            reference: self.reference || o.reference,
        }
    }
}

/// The robots of a frame, each as its fate shows: joiners, frozen and inert
/// robots apart from the others.
fn draw_robots<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    f: &Frame,
    fates: &Fates,
    radius: i32,
) -> Result<Shown, DrawError> {
    let mut shown = Shown::default();
    for r in &f.robots {
        let at = (r.p[0], r.p[1]);
        match r.activity {
            Activity::Inert => {
                shown.inert = true;
                chart.draw_series([Circle::new(at, radius, INERT.filled())]).map_err(err)?;
                chart.draw_series([Cross::new(at, radius.max(3), GONE.stroke_width(1))]).map_err(err)?;
            }
            Activity::Frozen => {
                shown.frozen = true;
                chart
                    .draw_series([
                        Circle::new(at, radius + 1, FROZEN.filled()),
                        Circle::new(at, radius + 2, FROZEN_RING.stroke_width(1)),
                    ])
                    .map_err(err)?;
            }
            Activity::Acting if fates.joiners.contains(&r.slot) => {
                shown.joined = true;
                chart.draw_series([Circle::new(at, radius, JOINED.filled())]).map_err(err)?;
            }
            Activity::Acting => {
                chart.draw_series([Circle::new(at, radius, ROBOT.filled())]).map_err(err)?;
            }
        }
    }
    Ok(shown)
}

/// One snapshot panel: the placed shape, the partitions in force, the trails
/// since `from`, robots gone (×, where last seen), the robots.
fn snapshot_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    exp: &Experiment,
    frames: &[Frame],
    (from, at): (usize, usize),
    fates: &Fates,
) -> Result<Shown, DrawError> {
    let f = &frames[at];
    let cells = placed_cells(exp, f);
    let gone = Fates::gone_since(frames, at);
    let pts = f
        .robots
        .iter()
        .map(|r| (r.p[0], r.p[1]))
        // Robots gone before the previous snapshot do not widen the map.
        .chain(gone.iter().filter(|g| g.2 >= from).map(|g| (g.1[0], g.1[1])))
        .chain(cells.iter().flat_map(|c| c.iter().copied()));
    let mut caption = format!("t = {:.1} s · {}", f.time, shape_name(exp, f.target));
    let in_force = fates.in_force(f.time);
    if !in_force.is_empty() {
        caption = format!("{caption} · {}", in_force.join(", "));
    }
    let font = if caption.chars().count() > 34 { 16 } else { 20 };
    let (mut chart, px_per_m, ranges) = map_chart(area, caption, (font, 28), Some(6), pts)?;
    chart.draw_series(cells.iter().map(|c| Polygon::new(c.to_vec(), CELL.filled()))).map_err(err)?;
    let mut shown = Shown { gone: !gone.is_empty(), reference: f.reference.is_some(), ..Shown::default() };
    for cut in fates.cuts_at(f.time) {
        draw_cut(&mut chart, cut, ranges)?;
        shown.cut = true;
    }
    if at > from {
        for (_, path) in paths(&frames[from..=at], 400) {
            chart.draw_series(std::iter::once(PathElement::new(path, TRAIL.stroke_width(1)))).map_err(err)?;
        }
    }
    let radius = ((exp.robot.r_body * px_per_m).round() as i32).max(2);
    // Gone since the previous snapshot: a red ×; gone before it: a faint
    // one, if it is on the map.
    let ((x0, x1), (y0, y1)) = ranges;
    let on_map = |p: [f64; 2]| (x0..=x1).contains(&p[0]) && (y0..=y1).contains(&p[1]);
    chart
        .draw_series(gone.iter().filter(|g| g.2 >= from || on_map(g.1)).map(|&(_, p, last)| {
            let colour = if last >= from { GONE.to_rgba() } else { GONE.mix(0.3) };
            Cross::new((p[0], p[1]), radius.max(3) + 1, colour.stroke_width(2))
        }))
        .map_err(err)?;
    shown = shown.or(draw_robots(&mut chart, f, fates, radius)?);
    if let Some(rf) = f.reference {
        let at = (rf[0], rf[1]);
        chart
            .draw_series([
                Circle::new(at, 9, REF.stroke_width(1)).into_dyn(),
                Cross::new(at, 6, REF.stroke_width(2)).into_dyn(),
            ])
            .map_err(err)?;
    }
    Ok(shown)
}

/// Panels per row of the snapshot figure, its legend's height, a panel's size.
const PER_ROW: usize = 4;
const LEGEND_H: u32 = 34;
const PANEL: (u32, u32) = (430, 480);

/// The snapshot figure's size for `n` panels: up to four a row, and the legend.
pub fn snapshots_size(n: usize) -> (u32, u32) {
    let cols = n.clamp(1, PER_ROW);
    let rows = n.max(1).div_ceil(cols);
    (PANEL.0 * cols as u32, PANEL.1 * rows as u32 + LEGEND_H)
}

/// The markers' legend in one row.
fn markers_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, shown: Shown) -> Out {
    type Draw<DB> = fn(&DrawingArea<DB, Shift>, (i32, i32)) -> Out;
    let mut items: Vec<(&str, Draw<DB>)> = vec![
        ("robot", |a, (x, y)| a.draw(&Circle::new((x, y), 4, ROBOT.filled())).map_err(err)),
        ("target shape", |a, (x, y)| {
            a.draw(&Rectangle::new([(x - 5, y - 5), (x + 5, y + 5)], CELL.filled())).map_err(err)
        }),
        ("path since the last snapshot", |a, (x, y)| {
            a.draw(&PathElement::new(vec![(x - 8, y), (x + 8, y)], TRAIL.stroke_width(1))).map_err(err)
        }),
    ];
    let extra: [(bool, &str, Draw<DB>); 6] = [
        (shown.joined, "joined after the start", |a, (x, y)| {
            a.draw(&Circle::new((x, y), 4, JOINED.filled())).map_err(err)
        }),
        (shown.frozen, "frozen", |a, (x, y)| {
            a.draw(&Circle::new((x, y), 5, FROZEN.filled())).map_err(err)?;
            a.draw(&Circle::new((x, y), 6, FROZEN_RING.stroke_width(1))).map_err(err)
        }),
        (shown.inert, "inert body (killed, left in place)", |a, (x, y)| {
            a.draw(&Circle::new((x, y), 4, INERT.filled())).map_err(err)?;
            a.draw(&Cross::new((x, y), 4, GONE.stroke_width(1))).map_err(err)
        }),
        (shown.gone, "killed or removed, where last seen (faint: before the previous snapshot)", |a, (x, y)| {
            a.draw(&Cross::new((x, y), 5, GONE.stroke_width(2))).map_err(err)
        }),
        (shown.cut, "partition in force", |a, (x, y)| {
            a.draw(&PathElement::new(vec![(x - 9, y), (x - 3, y)], CUT.stroke_width(2))).map_err(err)?;
            a.draw(&PathElement::new(vec![(x + 2, y), (x + 9, y)], CUT.stroke_width(2))).map_err(err)
        }),
        (shown.reference, "reference", |a, (x, y)| {
            a.draw(&Circle::new((x, y), 7, REF.stroke_width(1))).map_err(err)?;
            a.draw(&Cross::new((x, y), 5, REF.stroke_width(2))).map_err(err)
        }),
    ];
    items.extend(extra.into_iter().filter(|e| e.0).map(|e| (e.1, e.2)));
    let mut x = 24;
    let y = (LEGEND_H / 2) as i32;
    let font: TextStyle = (FONT, 14).into();
    for (label, draw) in items {
        draw(area, (x, y))?;
        area.draw(&Text::new(label, (x + 14, y - 8), font.clone())).map_err(err)?;
        let w = area.estimate_text_size(label, &font).map_or(label.len() as u32 * 8, |(w, _)| w);
        x += 14 + w as i32 + 28;
    }
    Ok(())
}

/// Snapshots at the frames `at` (indices), up to four a row, and a legend of
/// the markers they use.
pub fn snapshots<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    exp: &Experiment,
    frames: &[Frame],
    at: &[usize],
    fates: &Fates,
) -> Out {
    let h = root.dim_in_pixel().1;
    let (grid, legend) = root.split_vertically(h.saturating_sub(LEGEND_H));
    let cols = at.len().clamp(1, PER_ROW);
    let panels = grid.split_evenly((at.len().max(1).div_ceil(cols), cols));
    let (mut from, mut shown) = (0, Shown::default());
    for (area, &k) in panels.iter().zip(at) {
        shown = shown.or(snapshot_panel(area, exp, frames, (from, k), fates)?);
        from = k;
    }
    markers_legend(&legend, shown)
}

/// Every robot's whole trajectory, start (hollow) to end (filled), over the
/// final shape.
pub fn trajectories<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, exp: &Experiment, frames: &[Frame]) -> Out {
    let last = &frames[frames.len() - 1];
    let cells = placed_cells(exp, last);
    let all = paths(frames, 600);
    let pts = all.values().flatten().copied().chain(cells.iter().flat_map(|c| c.iter().copied()));
    let caption = format!("Trajectories, t = 0 – {:.1} s ({} robots)", last.time, all.len());
    let (mut chart, _, _) = map_chart(root, caption, (22, 30), None, pts)?;
    chart.draw_series(cells.iter().map(|c| Polygon::new(c.to_vec(), CELL.mix(0.6).filled()))).map_err(err)?;
    let n = all.len().max(1) as f64;
    for (k, (_, path)) in all.iter().enumerate() {
        let colour = HSLColor(k as f64 / n * 0.85, 0.65, 0.42);
        chart.draw_series(std::iter::once(PathElement::new(path.clone(), colour.stroke_width(1)))).map_err(err)?;
        if let (Some(a), Some(b)) = (path.first(), path.last()) {
            chart
                .draw_series([Circle::new(*a, 3, colour.stroke_width(1)), Circle::new(*b, 3, colour.filled())])
                .map_err(err)?;
        }
    }
    // Robots that left before the end: a cross where they were last.
    let gone = Fates::gone_at(frames, frames.len() - 1);
    chart.draw_series(gone.iter().map(|(_, p)| Cross::new((p[0], p[1]), 5, GONE.stroke_width(2)))).map_err(err)?;
    let reference: Vec<(f64, f64)> = frames.iter().filter_map(|f| f.reference.map(|r| (r[0], r[1]))).collect();
    if reference.len() > 1 {
        chart
            .draw_series(DashedLineSeries::new(reference, 6, 4, REF.stroke_width(2)))
            .map_err(err)?
            .label("reference")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], REF.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::RobotState;

    fn frame(tick: u64, robots: &[(u32, f64)]) -> Frame {
        let robots = robots
            .iter()
            .map(|&(slot, x)| RobotState {
                slot,
                p: [x, 0.0],
                v: [0.0; 2],
                interp: None,
                activity: Activity::Acting,
                attitude: None,
            })
            .collect();
        Frame { tick, time: tick as f64 * 0.1, target: 0, reference: None, robots }
    }

    #[test]
    fn killed_robots_are_found_at_their_last_position() {
        // Slot 1 is killed after frame 1 (last at x = 1.5); slot 3 joins at frame 2.
        let frames = [
            frame(0, &[(0, 0.0), (1, 1.0), (2, 2.0)]),
            frame(1, &[(0, 0.1), (1, 1.5), (2, 2.1)]),
            frame(2, &[(0, 0.2), (2, 2.2), (3, 9.0)]),
            frame(3, &[(0, 0.3), (3, 9.1)]),
        ];
        assert!(Fates::gone_at(&frames, 1).is_empty());
        assert_eq!(Fates::gone_at(&frames, 2), vec![(1, [1.5, 0.0])]);
        assert_eq!(Fates::gone_at(&frames, 3), vec![(1, [1.5, 0.0]), (2, [2.2, 0.0])]);
        let fates = Fates::of(&frames, &[], Vec::new());
        assert_eq!(fates.joiners.into_iter().collect::<Vec<_>>(), vec![3]);
    }

    #[test]
    fn a_partition_line_is_clipped_to_the_map() {
        let seg = clip_line([0.0, -100.0], [0.0, 100.0], (-5.0, 5.0), (-3.0, 3.0)).unwrap();
        assert_eq!(seg, [(0.0, -3.0), (0.0, 3.0)]);
        let diag = clip_line([0.0, 0.0], [1.0, 1.0], (-2.0, 2.0), (-1.0, 1.0)).unwrap();
        assert_eq!(diag, [(-1.0, -1.0), (1.0, 1.0)]);
        assert_eq!(clip_line([9.0, -1.0], [9.0, 1.0], (-2.0, 2.0), (-1.0, 1.0)), None, "outside the map");
    }
}
