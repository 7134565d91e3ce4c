//! `swarm compare`'s outputs: the Fig. 3(c)-style figure (entering and
//! coverage rate over time, per config the mean over trials as a line and the
//! min–max band shaded), the Fig. 3(b)-style table as Markdown, and the whole
//! comparison as JSON, each written through [`files`] (never through a link).

use super::figures::{FONT, MARGIN, XLAB, YLAB, err};
use super::files::{self, WriteError};
use crate::figure;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use swarm_experiment::compare::{Band, Compared, Comparison};
use swarm_experiment::trials::{EventRow, Spread};

pub const FIGURE: &str = "compare";
pub const MARKDOWN: &str = "compare.md";
pub const JSON: &str = "compare.json";
/// A study's (several scenarios') table, figure and CSV, in the top folder.
pub const STUDY_MARKDOWN: &str = "study.md";
pub const STUDY_FIGURE: &str = "study";
pub const STUDY_CSV: &str = "study.csv";

/// Each config's per-event recovery rows (configs without a scenario left out).
pub fn event_blocks(c: &Comparison) -> Vec<(&str, &[EventRow])> {
    c.configs.iter().filter(|k| !k.events.is_empty()).map(|k| (k.name.as_str(), k.events.as_slice())).collect()
}

/// Writes a study's `study.md` (per scenario, the recovery of every config)
/// and `study.csv` (the same rows with a `scenario` column) into `dir`.
pub fn write_study(dir: &Path, scenarios: &[String], done: &[Comparison]) -> Result<(), StudyError> {
    let mut md = String::from("# Fault study\n\n");
    let first = done.first();
    let _ = writeln!(
        md,
        "{} configs, {} trials each ({}), {} robots, {} s; per event: recovered k/N, then min / median / p90 / max \
         over the trials.\n",
        first.map_or(0, |c| c.configs.len()),
        first.map_or(0, |c| c.trials),
        first.map_or(String::new(), seeds),
        first.map_or(0, |c| c.robots),
        first.map_or(0.0, |c| c.duration_s),
    );
    let mut all: Vec<(String, &[EventRow])> = Vec::new();
    for (stem, c) in scenarios.iter().zip(done) {
        let blocks = event_blocks(c);
        let _ = writeln!(md, "## {stem}\n\n![{stem}]({stem}/{FIGURE}.png)\n");
        md.push_str(&crate::recovery::markdown(&blocks));
        md.push('\n');
        all.extend(blocks.into_iter().map(|(name, rows)| (format!("{stem}/{name}"), rows)));
    }
    files::replace(&dir.join(STUDY_MARKDOWN), md.as_bytes())?;
    let blocks: Vec<(&str, &[EventRow])> = all.iter().map(|(n, r)| (n.as_str(), *r)).collect();
    crate::recovery::write_csv(&dir.join(STUDY_CSV), &blocks)?;
    Ok(())
}

/// Writing a study's outputs failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Csv(#[from] crate::recovery::RecoveryCsvError),
}

/// Writes `compare.png`, `compare.svg`, `compare.md` and `compare.json` into
/// `dir`; returns their names, the PNG first.
pub fn write(dir: &Path, c: &Comparison) -> Result<Vec<String>, WriteError> {
    let mut names = figure!(dir, FIGURE, (1500, 660), draw, c)?;
    files::replace(&dir.join(MARKDOWN), markdown(c).as_bytes())?;
    let json = serde_json::to_string_pretty(c).map_err(|e| WriteError::Failed(format!("{JSON}: {e}")))?;
    files::replace(&dir.join(JSON), (json + "\n").as_bytes())?;
    names.extend([MARKDOWN.to_string(), JSON.to_string()]);
    Ok(names)
}

/// The seeds, in words: `seeds 1–5` (or `seed 1`).
fn seeds(c: &Comparison) -> String {
    match c.trials {
        0 | 1 => format!("seed {}", c.first_seed),
        n => format!("seeds {}–{}", c.first_seed, c.first_seed + n as u64 - 1),
    }
}

fn spread(s: Option<Spread>, scale: f64, digits: usize, with_max: bool) -> String {
    match s {
        Some(s) if with_max => {
            format!("{:.digits$} / {:.digits$} / {:.digits$}", s.min * scale, s.median * scale, s.max * scale)
        }
        Some(s) => format!("{:.digits$} / {:.digits$}", s.min * scale, s.median * scale),
        None => "never".into(),
    }
}

/// The Fig. 3(b)-style table, one row per config, as Markdown. Its numbers
/// are the [`TrialsReport`](swarm_experiment::trials::TrialsReport)'s, rounded.
pub fn table(c: &Comparison) -> String {
    let mut t = String::from(
        "| config | converged | convergence time s (min / median / max) | final entering % (min / median) \
         | final coverage % (min / median / max) | uniformity (median) | min distance m (min) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for k in &c.configs {
        let _ = writeln!(
            t,
            "| {} | {}/{} | {} | {} | {} | {:.3} | {} |",
            k.name.replace('|', "\\|"),
            k.converged,
            c.trials,
            spread(k.convergence_time_s, 1.0, 2, true),
            spread(Some(k.entering_rate), 100.0, 1, false),
            spread(Some(k.coverage_rate), 100.0, 1, true),
            k.uniformity.median,
            k.min_distance_m.map_or("–".into(), |s| format!("{:.3}", s.min)),
        );
    }
    t
}

/// The header line above the table (stdout and compare.md).
pub fn heading(c: &Comparison) -> String {
    let mut h = format!(
        "{} configs, {} robots, {} s, {} trials each ({})",
        c.configs.len(),
        c.robots,
        c.duration_s,
        c.trials,
        seeds(c)
    );
    if c.resampled {
        let steps: Vec<String> = c.configs.iter().map(|k| format!("{} every {} s", k.name, k.sample_step_s)).collect();
        let _ = write!(h, "; sample times differ ({}), so the curves are resampled linearly", steps.join(", "));
    }
    h
}

/// compare.md: the heading, the table, the figure, and how to replay a trial.
pub fn markdown(c: &Comparison) -> String {
    let mut md =
        format!("# Comparison: {}\n\n", c.configs.iter().map(|k| k.name.as_str()).collect::<Vec<_>>().join(", "));
    let _ = writeln!(md, "{}.\n", heading(c));
    md.push_str(&table(c));
    let blocks = event_blocks(c);
    if !blocks.is_empty() {
        md.push_str("\n## Recovery per event\n\nmin / median / p90 / max over the trials (docs/fault-studies.md defines each figure).\n\n");
        md.push_str(&crate::recovery::markdown(&blocks));
    }
    let _ = writeln!(
        md,
        "\n![Entering and coverage rate over time: mean over trials (line), min–max (shaded)]({FIGURE}.png)\n"
    );
    let _ = writeln!(
        md,
        "Trial i (from 0) of each config ran with seed {} + i; `swarm sim CONFIG --seed S --robots {} --duration {}` \
         replays the trial of seed S:\n",
        c.first_seed, c.robots, c.duration_s
    );
    for k in &c.configs {
        let _ = writeln!(md, "- {}: `{}`", k.name, k.config);
    }
    md
}

/// The configs' colours (matplotlib's tab10), in order, then round again.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

type Out = Result<(), String>;

/// The figure: a title, the legend in a strip of its own (so it never covers
/// a curve), then the entering and the coverage panel side by side.
pub fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &Comparison) -> Out {
    let title =
        format!("Entering and coverage rate — {} robots, {} trials per config ({})", c.robots, c.trials, seeds(c));
    let (head, rest) = root.split_vertically(36);
    head.draw_text(&title, &(FONT, 20).into_font().into(), (16, 10)).map_err(err)?;
    let legend_h = legend_height(&rest, c)?;
    let (strip, panels) = rest.split_vertically(legend_h);
    legend(&strip, c)?;
    let halves = panels.split_evenly((1, 2));
    type Pick = fn(&Compared) -> &Band;
    let pick: [(&str, &str, Pick); 2] = [
        ("Entering rate", "entering rate (%)", |k| &k.series.entering),
        ("Coverage rate", "coverage rate (%)", |k| &k.series.coverage),
    ];
    for (area, (title, label, band)) in halves.iter().zip(pick) {
        panel(area, c, (title, label), band)?;
    }
    Ok(())
}

const SWATCH: i32 = 34;
const LEGEND_FONT: u32 = 15;
const LEGEND_ROW: i32 = 24;

/// Each legend entry's width in pixels: swatch, gap, name, gap.
fn legend_widths<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, c: &Comparison) -> Result<Vec<i32>, String> {
    let style = legend_text(BLACK);
    c.configs
        .iter()
        .map(|k| Ok(SWATCH + 8 + area.estimate_text_size(&k.name, &style).map_err(err)?.0 as i32 + 28))
        .collect()
}

/// Rows of legend entries that fit the width: `(row, x)` of each entry.
fn legend_layout(widths: &[i32], width: i32, note: i32) -> Vec<(i32, i32)> {
    let (mut row, mut x) = (0, 16 + note);
    widths
        .iter()
        .map(|&w| {
            if x + w > width && x > 16 + note {
                (row, x) = (row + 1, 16 + note);
            }
            let at = (row, x);
            x += w;
            at
        })
        .collect()
}

fn legend_text(colour: RGBColor) -> TextStyle<'static> {
    (FONT, LEGEND_FONT).into_font().color(&colour)
}

const LEGEND_NOTE: &str = "mean over trials (line), min–max (shaded):";

fn legend_note_width<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> Result<i32, String> {
    Ok(area.estimate_text_size(LEGEND_NOTE, &legend_text(BLACK)).map_err(err)?.0 as i32 + 16)
}

fn legend_height<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, c: &Comparison) -> Result<u32, String> {
    let widths = legend_widths(area, c)?;
    let layout = legend_layout(&widths, area.dim_in_pixel().0 as i32 - 16, legend_note_width(area)?);
    let rows = layout.last().map_or(1, |l| l.0 + 1);
    Ok((rows * LEGEND_ROW + 10) as u32)
}

fn legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, c: &Comparison) -> Out {
    area.draw_text(LEGEND_NOTE, &legend_text(RGBColor(90, 90, 90)), (16, 4)).map_err(err)?;
    let widths = legend_widths(area, c)?;
    let note = legend_note_width(area)?;
    let layout = legend_layout(&widths, area.dim_in_pixel().0 as i32 - 16, note);
    for (k, (cfg, (row, x))) in c.configs.iter().zip(layout).enumerate() {
        let y = 2 + row * LEGEND_ROW;
        let col = colour(k);
        area.draw(&Rectangle::new([(x, y + 2), (x + SWATCH, y + 16)], col.mix(0.22).filled())).map_err(err)?;
        area.draw(&PathElement::new(vec![(x, y + 9), (x + SWATCH, y + 9)], col.stroke_width(3))).map_err(err)?;
        area.draw_text(&cfg.name, &legend_text(BLACK), (x + SWATCH + 8, y + 2)).map_err(err)?;
    }
    Ok(())
}

/// One panel: every config's min–max band first, then every mean on top, so
/// no band hides a line.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    c: &Comparison,
    (title, label): (&str, &str),
    band: fn(&Compared) -> &Band,
) -> Out {
    let end = c.configs.iter().filter_map(|k| k.series.time_s.last().copied()).fold(c.duration_s, f64::max).max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(MARGIN)
        .x_label_area_size(XLAB + 8)
        .y_label_area_size(YLAB + 12)
        .build_cartesian_2d(0.0..end, 0.0..105.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(label)
        .label_style((FONT, 14))
        .x_label_formatter(&|t| format!("{t:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .axis_desc_style((FONT, 16))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(err)?;
    for (k, cfg) in c.configs.iter().enumerate() {
        let (t, b) = (&cfg.series.time_s, band(cfg));
        let upper = t.iter().zip(&b.max).map(|(&t, &v)| (t, 100.0 * v));
        let lower = t.iter().zip(&b.min).rev().map(|(&t, &v)| (t, 100.0 * v));
        let outline: Vec<(f64, f64)> = upper.chain(lower).collect();
        if outline.len() >= 3 {
            chart.draw_series(std::iter::once(Polygon::new(outline, colour(k).mix(0.2).filled()))).map_err(err)?;
        }
    }
    // Earlier configs draw wider, so a later line on the same values (every
    // config at 100 % entering, say) leaves the earlier one's edges showing.
    let n = c.configs.len();
    for (k, cfg) in c.configs.iter().enumerate() {
        let (t, b) = (&cfg.series.time_s, band(cfg));
        let mean = t.iter().zip(&b.mean).map(|(&t, &v)| (t, 100.0 * v));
        let width = 2 + (n - 1 - k).min(3) as u32;
        chart.draw_series(LineSeries::new(mean, colour(k).stroke_width(width))).map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legend_entries_wrap_to_rows_that_fit() {
        // Note 100 px wide, entries of 300 px, 800 px of room: two per row.
        let at = legend_layout(&[300, 300, 300], 800, 100);
        assert_eq!(at, [(0, 116), (0, 416), (1, 116)]);
        // One entry wider than the room still gets a row of its own.
        assert_eq!(legend_layout(&[2000], 800, 100), [(0, 116)]);
    }
}
