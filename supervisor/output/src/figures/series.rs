//! The figures over time: the run's events (lines and bands, named in a
//! legend), entering rate and coverage, uniformity, live robots and, under
//! `swarm run`, the control loop's latency.

use super::{Axis, Chart, DrawError, FONT, MARGIN, Out, XLAB, YLAB, err, headroom, legend, shape_name};
use crate::marks::{self, Mark};
use crate::rundir::{Event, LatencyRow};
use plotters::coord::Shift;
use plotters::prelude::*;
use swarm_experiment::config::Experiment;
use swarm_experiment::observer::Sample;

/// What the time-series figures share: shape switches and the events.
pub struct Timeline {
    pub end: f64,
    pub switches: Vec<(f64, String)>,
    pub marks: Vec<Mark>,
}

impl Timeline {
    pub fn of(exp: &Experiment, events: &[Event], end: f64) -> Timeline {
        let switches =
            exp.formation.targets.iter().map(|&(tick, i)| (tick as f64 * exp.run.dt, shape_name(exp, i))).collect();
        Timeline { end, switches, marks: marks::marks(events, end) }
    }
}

/// An action's colour: losses red, arrivals cyan, lasting faults each their own.
fn action_colour(action: &str) -> RGBColor {
    match action {
        "kill" => RGBColor(214, 39, 40),
        "remove" => RGBColor(150, 30, 60),
        "host" => RGBColor(227, 119, 194),
        "add" => RGBColor(23, 170, 190),
        "restart" => RGBColor(170, 170, 30),
        "freeze" => RGBColor(90, 140, 230),
        "link" => RGBColor(255, 127, 14),
        "noise" => RGBColor(200, 160, 60),
        "partition" => RGBColor(148, 103, 189),
        "stop" => RGBColor(0, 0, 0),
        _ => RGBColor(120, 120, 120),
    }
}

/// A legend entry: the marks with one label.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub label: String,
    pub band: bool,
    pub colour: RGBColor,
    /// Each mark's start and, for a band, its end.
    pub spans: Vec<(f64, Option<f64>)>,
}

impl Entry {
    /// When: `at 5.0 s`, `12.0–15.0 s`, or `×15, 12.0 … 40.0 s`.
    pub fn when(&self) -> String {
        match (&self.spans[..], self.spans.last()) {
            ([(t, None)], _) => format!("at {t:.1} s"),
            ([(a, Some(b))], _) => format!("{a:.1}–{b:.1} s"),
            ([(a, _), ..], Some((b, _))) => format!("×{}, {a:.1} … {b:.1} s", self.spans.len()),
            _ => String::new(),
        }
    }
}

/// The legend's entries: marks grouped by label, in the order they first
/// start; entries of one action get darker shades of its colour.
pub fn entries(marks: &[Mark]) -> Vec<Entry> {
    let mut out: Vec<Entry> = Vec::new();
    for m in marks {
        let (band, span) = match m {
            Mark::Line { t, .. } => (false, (*t, None)),
            Mark::Band { from, to, .. } => (true, (*from, Some(*to))),
        };
        if let Some(e) = out.iter_mut().find(|e| e.label == m.label() && e.band == band) {
            e.spans.push(span);
            continue;
        }
        let shade = out.iter().filter(|e| e.label.split(' ').next() == Some(m.action())).count() % 3;
        let RGBColor(r, g, b) = action_colour(m.action());
        let dark = |c: u8| (c as f64 * (1.0 - 0.28 * shade as f64)) as u8;
        out.push(Entry {
            label: m.label().to_string(),
            band,
            colour: RGBColor(dark(r), dark(g), dark(b)),
            spans: vec![span],
        });
    }
    out
}

/// The marks (bands behind, lines on top) and shape switches on a chart
/// spanning `y0..y1`.
pub(super) fn draw_marks<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    tl: &Timeline,
    (y0, y1): (f64, f64),
) -> Out {
    let legend = entries(&tl.marks);
    for e in legend.iter().filter(|e| e.band) {
        let fill = e.colour.mix(0.22).filled();
        chart
            .draw_series(e.spans.iter().map(|&(a, b)| Rectangle::new([(a, y0), (b.unwrap_or(a), y1)], fill)))
            .map_err(err)?;
    }
    for (t, name) in &tl.switches {
        chart
            .draw_series(DashedLineSeries::new([(*t, y0), (*t, y1)], 5, 4, BLACK.mix(0.5).stroke_width(1)))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!(" {name}"),
                (*t, y1),
                (FONT, 12).into_font().color(&BLACK.mix(0.7)),
            )))
            .map_err(err)?;
    }
    // Lines at one time side by side, 3 px apart.
    let px = tl.end.max(1e-9) / chart.plotting_area().dim_in_pixel().0.max(1) as f64;
    for (t, k, e) in lines(&legend) {
        let t = t + 3.0 * k as f64 * px;
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(t, y0), (t, y1)], e.colour.stroke_width(2))))
            .map_err(err)?;
    }
    Ok(())
}

/// Every line (instantaneous mark) as (time, how many lines come before it
/// at that very time, its entry), in legend order.
fn lines(legend: &[Entry]) -> Vec<(f64, usize, &Entry)> {
    let mut out: Vec<(f64, usize, &Entry)> = Vec::new();
    for e in legend.iter().filter(|e| !e.band) {
        for &(t, _) in &e.spans {
            let k = out.iter().filter(|l| l.0 == t).count();
            out.push((t, k, e));
        }
    }
    out
}

/// Rows of labels above the charts.
const LABEL_ROWS: u32 = 3;
const LABEL_ROW_PX: u32 = 16;

/// Each entry's label above the first of its lines or bands that has room,
/// in the first of [`LABEL_ROWS`] rows where it overlaps no other (a label
/// with no room is left to the legend). `x_of` maps a time to its pixel
/// column.
fn draw_labels<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, tl: &Timeline, x_of: impl Fn(f64) -> i32) -> Out {
    let legend = entries(&tl.marks);
    let mut placed: Vec<Vec<(i32, i32)>> = vec![Vec::new(); LABEL_ROWS as usize];
    let bands = legend.iter().filter(|e| e.band).flat_map(|e| e.spans.iter().map(move |s| (s.0, 0, e)));
    let mut starts: Vec<(f64, usize, &Entry)> = lines(&legend).into_iter().chain(bands).collect();
    starts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let font: TextStyle = (FONT, 12).into();
    // Each name once, at the first of its marks with room.
    let mut named: Vec<&str> = Vec::new();
    for (t, k, e) in starts {
        if named.contains(&e.label.as_str()) {
            continue;
        }
        let x = x_of(t) + 3 * k as i32;
        let text = area.estimate_text_size(&e.label, &font).map_or(e.label.len() as u32 * 7, |(w, _)| w);
        let w = text as i32 + 10;
        // Near the right edge the label goes left of its mark.
        let (from, to) = if x + w > area.dim_in_pixel().0 as i32 { (x - w, x) } else { (x, x + w) };
        let row = placed.iter().position(|row| row.iter().all(|&(a, b)| to < a || from > b));
        let Some(row) = row else { continue };
        placed[row].push((from, to));
        named.push(&e.label);
        let y = (LABEL_ROWS - 1 - row as u32) as i32 * LABEL_ROW_PX as i32 + 2;
        area.draw(&PathElement::new(vec![(x, y), (x, y + LABEL_ROW_PX as i32 - 2)], e.colour.stroke_width(2)))
            .map_err(err)?;
        let tx = if from < x { x - text as i32 - 4 } else { x + 3 };
        area.draw(&Text::new(e.label.clone(), (tx, y + 1), (FONT, 12).into_font().color(&e.colour))).map_err(err)?;
    }
    Ok(())
}

/// The legend of the marks, in a column of its own.
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, tl: &Timeline) -> Out {
    let legend = entries(&tl.marks);
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new("Events (events.csv)", (10, MARGIN as i32 + 4), (FONT, 15).into_font())).map_err(err)?;
    let row = 36;
    let fits = ((h as i32 - 40) / row).max(1) as usize;
    let shown = if legend.len() > fits { fits - 1 } else { legend.len() };
    for (k, e) in legend.iter().take(shown).enumerate() {
        let y = 40 + MARGIN as i32 + k as i32 * row;
        if e.band {
            area.draw(&Rectangle::new([(10, y - 2), (34, y + 12)], e.colour.mix(0.35).filled())).map_err(err)?;
        } else {
            area.draw(&PathElement::new(vec![(22, y - 3), (22, y + 13)], e.colour.stroke_width(2))).map_err(err)?;
        }
        let room = (w as usize).saturating_sub(50) / 7;
        let label: String = e.label.chars().take(room).collect();
        area.draw(&Text::new(label, (42, y - 3), (FONT, 13).into_font())).map_err(err)?;
        area.draw(&Text::new(e.when(), (42, y + 13), (FONT, 11).into_font().color(&BLACK.mix(0.6)))).map_err(err)?;
    }
    if shown < legend.len() {
        let y = 40 + MARGIN as i32 + shown as i32 * row;
        let more = format!("… and {} more (see events.csv)", legend.len() - shown);
        area.draw(&Text::new(more, (10, y), (FONT, 12).into_font())).map_err(err)?;
    }
    Ok(())
}

/// The legend column's width, and the height of the rows of labels.
pub const LEGEND_W: u32 = 300;
pub const LABELS_H: u32 = LABEL_ROWS * LABEL_ROW_PX + 4;

/// The metrics figure's size: wider with events (the legend), taller with
/// the latency panel.
pub fn metrics_size(tl: &Timeline, latency: bool) -> (u32, u32) {
    let w = if tl.marks.is_empty() { 1000 } else { 1000 + LEGEND_W };
    (w, LABELS_H + 300 + 210 * (2 + latency as u32))
}

/// A chart over the run's time on `area`, with its mesh.
fn time_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    end: f64,
    (y0, y1): (f64, f64),
    ydesc: &str,
    whole: bool,
) -> Result<Chart<'a, DB>, DrawError> {
    let mut c = ChartBuilder::on(area)
        .caption(caption, (FONT, 17))
        .margin(MARGIN)
        .margin_top(4)
        .x_label_area_size(XLAB)
        .y_label_area_size(YLAB + 8)
        .build_cartesian_2d(Axis::new(0.0, end), Axis::new(y0, y1))
        .map_err(err)?;
    let whole_numbers = |v: &f64| format!("{v:.0}");
    let mut mesh = c.configure_mesh();
    mesh.x_desc("t (s)").y_desc(ydesc).label_style((FONT, 13)).light_line_style(WHITE.mix(0.0));
    if whole {
        mesh.y_label_formatter(&whole_numbers);
    }
    mesh.draw().map_err(err)?;
    Ok(c)
}

/// A line with a legend entry.
fn curve<'a, DB: DrawingBackend + 'a>(
    c: &mut Chart<'a, DB>,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    label: &str,
) -> Out {
    c.draw_series(LineSeries::new(points, colour.stroke_width(2)))
        .map_err(err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    Ok(())
}

/// Loop latency p50 and p99 on a log scale (drawn as log10, labelled in µs);
/// rows without latencies break the lines.
fn latency_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, rows: &[LatencyRow], tl: &Timeline) -> Out {
    let known: Vec<(f64, f64, f64)> =
        rows.iter().filter_map(|r| r.loop_us.map(|p| (r.time, p.p50.max(0.01), p.p99.max(0.01)))).collect();
    let lo = known.iter().map(|k| k.1).fold(f64::INFINITY, f64::min);
    let hi = known.iter().map(|k| k.2).fold(0.0, f64::max);
    let (y0, y1) =
        if known.is_empty() { (0.0, 2.0) } else { (lo.log10() - 0.15, hi.log10().max(lo.log10() + 0.5) + 0.15) };
    let mut c = ChartBuilder::on(area)
        .caption("Control loop latency (latency.csv): p50 (blue) and p99 (orange) since the sample before", (FONT, 17))
        .margin(MARGIN)
        .margin_top(4)
        .x_label_area_size(XLAB)
        .y_label_area_size(YLAB + 8)
        .build_cartesian_2d(Axis::new(0.0, tl.end.max(1e-9)), Axis::new(y0, y1))
        .map_err(err)?;
    let us = |v: &f64| two_digits(10f64.powf(*v));
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc("µs (log)")
        .y_label_formatter(&us)
        .label_style((FONT, 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    draw_marks(&mut c, tl, (y0, y1))?;
    // Runs of rows with latencies, each its own line.
    let mut runs: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new()];
    for r in rows {
        match r.loop_us {
            Some(p) => runs.last_mut().expect("one").push((r.time, p.p50.max(0.01).log10(), p.p99.max(0.01).log10())),
            None if runs.last().is_some_and(|l| !l.is_empty()) => runs.push(Vec::new()),
            None => {}
        }
    }
    let (p50c, p99c) = (RGBColor(31, 119, 180), RGBColor(214, 96, 39));
    for run in &runs {
        let (a, b): (Vec<_>, Vec<_>) = run.iter().map(|&(t, a, b)| ((t, a), (t, b))).unzip();
        c.draw_series(LineSeries::new(b, p99c.stroke_width(2))).map_err(err)?;
        c.draw_series(LineSeries::new(a, p50c.stroke_width(2))).map_err(err)?;
    }
    Ok(())
}

/// `x` to two significant digits (an axis label in µs: 3162 -> 3200).
fn two_digits(x: f64) -> String {
    if !(x.is_finite() && x > 0.0) {
        return "0".into();
    }
    let p = 10f64.powf(x.log10().floor() - 1.0);
    let v = (x / p).round() * p;
    if v >= 10.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}").trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Entering rate and coverage (%), uniformity, live robots and (`swarm run`)
/// the loop latency over time, with the events marked and named.
pub fn metrics<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    samples: &[Sample],
    latency: Option<&[LatencyRow]>,
    tl: &Timeline,
) -> Out {
    let (w, _) = root.dim_in_pixel();
    let side = if tl.marks.is_empty() { 0 } else { LEGEND_W };
    let (charts, column) = root.split_horizontally(w - side);
    let (labels, charts) = charts.split_vertically(LABELS_H);
    let (top, rest) = charts.split_vertically(300);
    let panels = rest.split_evenly((2 + latency.is_some() as usize, 1));
    let end = tl.end.max(1e-9);

    let mut c = time_chart(&top, "Entering rate and coverage", end, (0.0, 105.0), "%", true)?;
    draw_marks(&mut c, tl, (0.0, 105.0))?;
    curve(
        &mut c,
        samples.iter().map(|s| (s.time, 100.0 * s.entering)).collect(),
        RGBColor(31, 119, 180),
        "entering rate",
    )?;
    curve(&mut c, samples.iter().map(|s| (s.time, 100.0 * s.coverage)).collect(), RGBColor(44, 160, 44), "coverage")?;
    legend(&mut c)?;
    let (x0, _) = c.backend_coord(&(0.0, 0.0));
    let (x1, _) = c.backend_coord(&(end, 0.0));
    let x_of = |t: f64| x0 + ((t / end) * (x1 - x0) as f64).round() as i32;

    let umax = headroom(samples.iter().map(|s| s.uniformity));
    let mut c = time_chart(&panels[0], "Uniformity (Σ (d_i − mean d)²)", end, (0.0, umax), "uniformity (m²)", false)?;
    draw_marks(&mut c, tl, (0.0, umax))?;
    let orange = RGBColor(214, 96, 39);
    c.draw_series(LineSeries::new(samples.iter().map(|s| (s.time, s.uniformity)), orange.stroke_width(2)))
        .map_err(err)?;

    let rmax = samples.iter().map(|s| s.robots).max().unwrap_or(1).max(1) as f64 * 1.12;
    let mut c = time_chart(&panels[1], "Live robots (metrics.csv `robots`)", end, (0.0, rmax), "robots", true)?;
    draw_marks(&mut c, tl, (0.0, rmax))?;
    c.draw_series(LineSeries::new(samples.iter().map(|s| (s.time, s.robots as f64)), BLACK.stroke_width(2)))
        .map_err(err)?;

    if let (Some(rows), Some(area)) = (latency, panels.get(2)) {
        latency_panel(area, rows, tl)?;
    }
    if side > 0 {
        draw_labels(&labels, tl, |t| x_of(t) - labels.get_base_pixel().0)?;
        draw_legend(&column, tl)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_events_share_one_legend_entry() {
        let m = [
            Mark::Line { t: 2.0, label: "kill 10 of 200 (5 %)".into() },
            Mark::Band { from: 3.0, to: 5.0, label: "freeze".into() },
            Mark::Line { t: 4.0, label: "kill 10 of 200 (5 %)".into() },
            Mark::Line { t: 6.0, label: "kill 20 of 190 (11 %)".into() },
        ];
        let e = entries(&m);
        assert_eq!(e.len(), 3);
        assert_eq!(e[0].when(), "×2, 2.0 … 4.0 s");
        assert_eq!(e[1].when(), "3.0–5.0 s");
        assert!(e[1].band && !e[0].band);
        assert_eq!(e[2].when(), "at 6.0 s");
        assert_ne!(e[0].colour, e[2].colour, "two kills, two shades");
    }

    #[test]
    fn latency_axis_labels_have_two_digits() {
        assert_eq!(two_digits(3162.3), "3200");
        assert_eq!(two_digits(316.2), "320");
        assert_eq!(two_digits(100.0), "100");
        assert_eq!(two_digits(3.162), "3.2");
        assert_eq!(two_digits(0.5), "0.5");
    }
}
