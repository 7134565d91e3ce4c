//! Time to recover per event and config, side by side: `recovery.png`, one
//! comparison's events with every trial a point, and `study.png`, a study's
//! scenarios with each config's median and min–max. A trial that did not
//! recover has no time: it sits in a strip at the top of the axis marked
//! "not recovered" (never at a number), and above every column its count
//! is written, so a config that never recovers is seen, not missing.

use super::super::figures::{DrawError, FONT, MARGIN, err};
use super::{LegendLine, Out, Swatch, colour, legend, legend_height, seeds, titled};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use swarm_experiment::compare::Comparison;
use swarm_experiment::trials::EventRow;

/// recovery.png and .svg, beside compare.png.
pub const RECOVERY_FIGURE: &str = "recovery";

/// One event's columns: per config (its index, for its colour) its row for
/// the event; a config without that event has no column.
#[derive(Debug)]
pub struct Group<'a> {
    /// `kill 30 % at 10 s`.
    pub label: String,
    pub columns: Vec<(usize, &'a EventRow)>,
}

/// The comparison's events in the order of the first config that has any,
/// each with every config's row for the same event and firing.
pub fn groups(c: &Comparison) -> Vec<Group<'_>> {
    let Some(first) = c.configs.iter().find(|k| !k.events.is_empty()) else { return Vec::new() };
    let marks = super::marks::of_rows(&first.events);
    first
        .events
        .iter()
        .zip(marks)
        .map(|(e, m)| Group {
            label: m.legend(),
            columns: c
                .configs
                .iter()
                .enumerate()
                .filter_map(|(k, cfg)| {
                    cfg.events.iter().find(|r| r.event == e.event && r.firing == e.firing).map(|r| (k, r))
                })
                .collect(),
        })
        .collect()
}

/// Every trial as a point (recovery.png), or the median and min–max
/// (study.png).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Style {
    Trials,
    Summary,
}

/// The share of the axis above the numbers: the "not recovered" strip.
const STRIP: f64 = 0.16;
/// Room above the plot for each column's count, px.
const COUNTS: u32 = 36;
const STRIP_FILL: RGBColor = RGBColor(236, 236, 236);
const TEXT: RGBColor = RGBColor(40, 40, 40);
const FAINT: RGBColor = RGBColor(140, 140, 140);

/// The top of the numeric axis: a tenth above the longest time to recover
/// shown, at least 1 s.
fn axis_top<'a>(groups: impl Iterator<Item = &'a Group<'a>>) -> f64 {
    let longest = groups
        .flat_map(|g| g.columns.iter())
        .flat_map(|(_, r)| r.recovery_each_s.iter().flatten().copied().chain(r.recovery_s.map(|q| q.max)))
        .fold(0.0, f64::max);
    (longest * 1.1).max(1.0)
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Where config `k` of `m` stands in group `g`, and half its width.
fn column_x(g: usize, k: usize, m: usize) -> (f64, f64) {
    let w = 0.8 / m.max(1) as f64;
    (g as f64 + 0.1 + w * (k as f64 + 0.5), w * 0.3)
}

/// The largest of `sizes` at which `text` is at most `room` px wide.
fn fitting<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    room: i32,
    sizes: &[u32],
) -> Result<Option<u32>, DrawError> {
    for &s in sizes {
        if area.estimate_text_size(text, &(FONT, s).into()).map_err(err)?.0 as i32 <= room {
            return Ok(Some(s));
        }
    }
    Ok(None)
}

fn centred(size: u32, colour: RGBColor, v: VPos) -> TextStyle<'static> {
    (FONT, size).into_font().color(&colour).pos(Pos::new(HPos::Center, v))
}

/// One panel: per event a group, per config a column; `top` is the
/// numeric axis' top (shared by a study's panels).
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: Option<&str>,
    groups: &[Group],
    (configs, top): (usize, f64),
    style: Style,
) -> Out {
    let n = groups.len().max(1);
    let full = top * (1.0 + STRIP);
    // Ticks of a few seconds need a decimal to tell them apart.
    let digits = if top >= 10.0 { 0 } else { 1 };
    let margin_top = titled(area, title, COUNTS)?;
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .margin_top(margin_top)
        .x_label_area_size(40)
        .y_label_area_size(108)
        .build_cartesian_2d(0.0..n as f64, 0.0..full)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("time to recover (s)")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .y_label_formatter(&|v| if *v <= top * 1.0001 { format!("{v:.digits$}") } else { String::new() })
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(err)?;
    let strip = Rectangle::new([(0.0, top), (n as f64, full)], STRIP_FILL.filled());
    chart.draw_series(std::iter::once(strip)).map_err(err)?;
    let rules = (1..n).map(|g| PathElement::new(vec![(g as f64, 0.0), (g as f64, full)], BLACK.mix(0.25)));
    chart.draw_series(rules).map_err(err)?;
    for (g, group) in groups.iter().enumerate() {
        for &(k, row) in &group.columns {
            let at = column_x(g, k, configs);
            match style {
                Style::Trials => trial_points(&mut chart, row, k, at, top * (1.0 + STRIP / 2.0))?,
                Style::Summary => summary(&mut chart, row, k, at, top * (1.0 + STRIP / 2.0))?,
            }
        }
    }
    texts(area, &chart, groups, (configs, top), style)
}

/// Every trial as a point (spread sideways by a fixed pattern, so nothing
/// random) over the median's bar, and a cross in the strip for each trial
/// that did not recover.
fn trial_points<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    row: &EventRow,
    k: usize,
    (x, half): (f64, f64),
    unrecovered_y: f64,
) -> Out {
    let n = row.recovery_each_s.len().max(1);
    let dx = |i: usize| x + half * (2.0 * ((i * 7919) % n) as f64 / n as f64 - 1.0) * 0.8;
    let col = colour(k);
    // The bar first, so the dots on it stay whole.
    if let Some(q) = row.recovery_s {
        let bar = PathElement::new(vec![(x - half, q.median), (x + half, q.median)], BLACK.stroke_width(2));
        chart.draw_series(std::iter::once(bar)).map_err(err)?;
    }
    let each = row.recovery_each_s.iter().enumerate();
    chart
        .draw_series(each.clone().filter_map(|(i, v)| v.map(|v| Circle::new((dx(i), v), 4, col.mix(0.85).filled()))))
        .map_err(err)?;
    chart
        .draw_series(
            each.filter(|(_, v)| v.is_none()).map(|(i, _)| Cross::new((dx(i), unrecovered_y), 5, col.stroke_width(2))),
        )
        .map_err(err)?;
    Ok(())
}

/// The median as a dot on a min–max whisker (over the recovered trials),
/// and one cross in the strip when any trial did not recover.
fn summary<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    row: &EventRow,
    k: usize,
    (x, half): (f64, f64),
    unrecovered_y: f64,
) -> Out {
    let col = colour(k);
    if let Some(q) = row.recovery_s {
        let cap = half * 0.5;
        let lines = [
            vec![(x, q.min), (x, q.max)],
            vec![(x - cap, q.min), (x + cap, q.min)],
            vec![(x - cap, q.max), (x + cap, q.max)],
        ];
        chart.draw_series(lines.into_iter().map(|l| PathElement::new(l, col.stroke_width(2)))).map_err(err)?;
        chart.draw_series(std::iter::once(Circle::new((x, q.median), 6, col.filled()))).map_err(err)?;
    }
    if row.recovered < row.trials {
        let size = if row.recovered == 0 { 8 } else { 5 };
        chart.draw_series(std::iter::once(Cross::new((x, unrecovered_y), size, col.stroke_width(3)))).map_err(err)?;
    }
    Ok(())
}

/// The words around the plot: "not recovered" beside the strip, each
/// event's label under its group, each column's count above it.
fn texts<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    chart: &Chart<'_, DB>,
    groups: &[Group],
    (configs, top): (usize, f64),
    style: Style,
) -> Out {
    let base = area.get_base_pixel();
    let px = |x: f64, y: f64| {
        let (a, b) = chart.backend_coord(&(x, y));
        (a - base.0, b - base.1)
    };
    let (left, strip_y) = px(0.0, top * (1.0 + STRIP / 2.0));
    let right = TextStyle::from((FONT, 13).into_font()).color(&TEXT).pos(Pos::new(HPos::Right, VPos::Center));
    area.draw_text("not recovered", &right, (left - 6, strip_y)).map_err(err)?;
    let (_, plot_top) = px(0.0, top * (1.0 + STRIP));
    let (_, plot_bottom) = px(0.0, 0.0);
    let group_w = px(1.0, 0.0).0 - left;
    if groups.is_empty() {
        let (x, y) = px(0.5, top / 2.0);
        return area.draw_text("no scenario events", &centred(15, FAINT, VPos::Center), (x, y)).map_err(err);
    }
    for (g, group) in groups.iter().enumerate() {
        let (x, _) = px(g as f64 + 0.5, 0.0);
        if let Some(s) = fitting(area, &group.label, group_w - 8, &[15, 14, 13, 12, 11, 10])? {
            area.draw_text(&group.label, &centred(s, TEXT, VPos::Top), (x, plot_bottom + 10)).map_err(err)?;
        }
        let col_w = (group_w as f64 * 0.8 / configs.max(1) as f64) as i32 - 4;
        for &(k, row) in &group.columns {
            let (x, _) = px(column_x(g, k, configs).0, 0.0);
            let (count, words) = match style {
                Style::Trials => (row.trials - row.recovered, "not recovered"),
                Style::Summary => (row.recovered, "recovered"),
            };
            let first = format!("{count}/{}", row.trials);
            let shade = if style == Style::Trials && count == 0 { FAINT } else { TEXT };
            let size = fitting(area, words, col_w, &[13, 12, 11, 10])?;
            let y = plot_top - if size.is_some() { 34 } else { 17 };
            area.draw_text(&first, &centred(size.unwrap_or(12), shade, VPos::Top), (x, y)).map_err(err)?;
            if let Some(s) = size {
                area.draw_text(words, &centred(s, shade, VPos::Top), (x, y + 16)).map_err(err)?;
            }
        }
    }
    Ok(())
}

/// recovery.png's size: wide enough for a readable column per config and
/// event.
pub(super) fn recovery_size(c: &Comparison) -> (u32, u32) {
    let columns = groups(c).len() * c.configs.len();
    ((300 + 150 * columns as u32).clamp(1000, 2400), 640)
}

/// A figure's title and its legend (a dot per config, then a cross for the
/// unrecovered trials) across the top of `root`, then `below` draws the rest.
fn header<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    c: &Comparison,
    (note, cross): (&str, &str),
    below: impl FnOnce(&DrawingArea<DB, Shift>) -> Out,
) -> Out {
    let (head, rest) = root.split_vertically(36);
    head.draw_text(title, &(FONT, 20).into_font().into(), (16, 10)).map_err(err)?;
    let mut entries: Vec<(Swatch, String)> =
        c.configs.iter().enumerate().map(|(k, cfg)| (Swatch::Dot(colour(k)), cfg.name.clone())).collect();
    entries.push((Swatch::Cross, cross.into()));
    let lines = [LegendLine { note: note.into(), entries }];
    let (strip, rest) = rest.split_vertically(legend_height(&rest, &lines)?);
    legend(&strip, &lines)?;
    below(&rest)
}

/// recovery.png: one comparison's time to recover, per event a group, per
/// config a column of its trials.
pub fn draw_recovery<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &Comparison) -> Out {
    let title =
        format!("Time to recover per event — {} robots, {} trials per config ({})", c.robots, c.trials, seeds(c));
    let words = ("each trial a dot, the median a bar:", "a trial that did not recover");
    header(root, &title, c, words, |plot| {
        let groups = groups(c);
        panel(plot, None, &groups, (c.configs.len(), axis_top(groups.iter())), Style::Trials)
    })
}

/// A study panel's share of its row: room for the y axis and for a
/// readable column per config and event.
fn panel_weight(c: &Comparison) -> u32 {
    180 + 110 * (groups(c).len() * c.configs.len()) as u32
}

/// study.png's size: up to three scenario panels a row, each as wide as
/// its columns need (so one busy scenario does not squeeze the others).
pub(super) fn study_size(done: &[Comparison]) -> (u32, u32) {
    let rows = done.len().div_ceil(3).max(1) as u32;
    let widest = done.chunks(3).map(|row| row.iter().map(panel_weight).sum::<u32>()).max().unwrap_or(0);
    (widest.clamp(1500, 3600), 110 + 540 * rows)
}

/// study.png: per scenario a panel, in it per event a group and per config
/// its median time to recover on a min–max whisker, with the share
/// recovered above; one time axis for all panels.
pub fn draw_study<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, scenarios: &[String], done: &[Comparison]) -> Out {
    let Some(first) = done.first() else { return Ok(()) };
    let title = format!(
        "Fault study — time to recover per scenario, {} robots, {} trials per config ({})",
        first.robots,
        first.trials,
        seeds(first)
    );
    let words = ("median (dot), min–max of the recovered trials:", "some or all trials did not recover");
    header(root, &title, first, words, |plots| {
        let all: Vec<Vec<Group>> = done.iter().map(groups).collect();
        let top = axis_top(all.iter().flatten());
        let rows = plots.split_evenly((done.len().div_ceil(3).max(1), 1));
        let mut areas = Vec::with_capacity(done.len());
        for (row, chunk) in rows.iter().zip(done.chunks(3)) {
            let weights: Vec<u32> = chunk.iter().map(panel_weight).collect();
            let (total, width) = (weights.iter().sum::<u32>().max(1), row.dim_in_pixel().0);
            let breaks: Vec<i32> = weights[..weights.len() - 1]
                .iter()
                .scan(0, |acc, w| {
                    *acc += w;
                    Some((*acc as u64 * width as u64 / total as u64) as i32)
                })
                .collect();
            areas.extend(row.split_by_breakpoints(breaks, Vec::<i32>::new()));
        }
        for ((area, stem), (g, c)) in areas.iter().zip(scenarios).zip(all.iter().zip(done)) {
            panel(area, Some(stem), g, (c.configs.len(), top), Style::Summary)?;
        }
        Ok(())
    })
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use swarm_experiment::compare::{Bands, Compared};
    use swarm_experiment::recovery::Quantiles;
    use swarm_experiment::trials::Spread;

    /// An event row over `each` (one time per trial, `None`: not recovered).
    pub(crate) fn row(event: usize, label: &str, end_s: Option<f64>, each: &[Option<f64>]) -> EventRow {
        let times: Vec<f64> = each.iter().flatten().copied().collect();
        EventRow {
            event,
            firing: 0,
            label: label.into(),
            action: if end_s.is_some() { "freeze" } else { "kill" }.into(),
            start_s: 1.0 + event as f64,
            end_s,
            trials: each.len(),
            recovered: times.len(),
            recovery_s: Quantiles::of(&times),
            recovery_each_s: each.to_vec(),
            dip_entering: None,
            dip_coverage: None,
            detection_s: None,
        }
    }

    pub(crate) fn config(name: &str, events: Vec<EventRow>) -> Compared {
        let s = Spread { min: 0.9, median: 0.95, max: 1.0 };
        let mut series = Bands { time_s: vec![0.0, 2.0, 4.0], ..Bands::default() };
        for b in [&mut series.entering, &mut series.coverage] {
            (b.mean, b.min, b.max) = (vec![0.5, 0.9, 1.0], vec![0.4, 0.8, 1.0], vec![0.6, 1.0, 1.0]);
        }
        Compared {
            name: name.into(),
            config: format!("{name}.toml"),
            sample_step_s: 0.1,
            converged: 3,
            convergence_time_s: Some(s),
            entering_rate: s,
            coverage_rate: s,
            uniformity: s,
            min_distance_m: None,
            checksums: vec!["0".into(); 3],
            wall_s: 0.1,
            series,
            events,
        }
    }

    /// Three configs, three trials: a kill and a freeze; `never` never
    /// recovers, `none` ran no scenario.
    pub(crate) fn comparison() -> Comparison {
        let events = |a: Option<f64>| {
            vec![row(0, "kill 30 %", None, &[Some(1.5), a, Some(2.5)]), row(1, "freeze", Some(3.5), &[Some(1.0); 3])]
        };
        let never = vec![row(0, "kill 30 %", None, &[None; 3]), row(1, "freeze", Some(3.5), &[None; 3])];
        Comparison {
            trials: 3,
            first_seed: 1,
            robots: 20,
            duration_s: 4.0,
            resampled: false,
            configs: vec![config("none", Vec::new()), config("fast", events(None)), config("never", never)],
            dir: None,
        }
    }

    #[test]
    fn each_event_is_a_group_with_a_column_per_config_that_ran_it() {
        let c = comparison();
        let g = groups(&c);
        assert_eq!(g.iter().map(|g| g.label.as_str()).collect::<Vec<_>>(), ["kill 30 % at 1 s", "freeze 2–3.5 s"]);
        // The config without a scenario has no column; the one that never
        // recovers has one, with every trial unrecovered.
        assert_eq!(g[0].columns.iter().map(|(k, _)| *k).collect::<Vec<_>>(), [1, 2]);
        let (_, never) = g[0].columns[1];
        assert_eq!((never.trials - never.recovered, never.recovery_each_s.as_slice()), (3, [None; 3].as_slice()));
        assert!(groups(&Comparison { configs: vec![config("a", Vec::new())], ..comparison() }).is_empty());
    }

    #[test]
    fn the_axis_tops_the_longest_time_shown_and_never_falls_under_a_second() {
        let c = comparison();
        assert!((axis_top(groups(&c).iter()) - 2.75).abs() < 1e-12, "2.5 s and a tenth");
        let never = Comparison { configs: vec![c.configs[2].clone()], ..comparison() };
        assert_eq!(axis_top(groups(&never).iter()), 1.0, "nothing recovered: a 1 s axis, not 0");
    }

    #[test]
    fn a_study_panel_widens_with_its_columns() {
        let c = comparison();
        assert_eq!(panel_weight(&c), 180 + 110 * 2 * 3);
        let (w, h) = study_size(&[c.clone(), c.clone(), c.clone(), c]);
        assert_eq!((w, h), (3 * (180 + 660), 110 + 2 * 540), "three a row, a second row for the fourth");
    }
}
