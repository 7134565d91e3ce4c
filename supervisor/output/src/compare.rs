//! `swarm compare`'s outputs: the Fig. 3(c)-style figure (entering and
//! coverage rate over time, per config the mean over trials as a line and the
//! min–max band shaded), the Fig. 3(b)-style table as Markdown, and the whole
//! comparison as JSON, each written through [`files`] (never through a link).

use super::figures::{DrawError, FONT, MARGIN, XLAB, YLAB, err};
use super::files::{self, WriteError};
use crate::figure;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::fmt::Write as _;
use std::path::Path;
use swarm_experiment::compare::{Band, Compared, Comparison};
use swarm_experiment::trials::{EventRow, Spread};

mod marks;
mod recover;
pub use marks::{Mark, label_rows};
pub use recover::{Group, RECOVERY_FIGURE, groups};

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
    figure!(dir, STUDY_FIGURE, recover::study_size(done), recover::draw_study, scenarios, done)?;
    let _ = writeln!(
        md,
        "![study]({STUDY_FIGURE}.png)\n\nPer scenario and event, each config's median time to recover (dot) on the \
         min–max of its recovered trials, the share recovered above; a cross in the top strip: trials that did not \
         recover.\n"
    );
    let mut all: Vec<(String, &[EventRow])> = Vec::new();
    for (stem, c) in scenarios.iter().zip(done) {
        let blocks = event_blocks(c);
        let _ = writeln!(md, "## {stem}\n\n![{stem}]({stem}/{FIGURE}.png)\n");
        if !groups(c).is_empty() {
            let _ = writeln!(md, "![{stem}: time to recover]({stem}/{RECOVERY_FIGURE}.png)\n");
        }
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

/// Writes `compare.png`, `compare.svg`, with a scenario `recovery.png` and
/// `recovery.svg`, then `compare.md` and `compare.json` into `dir`; returns
/// their names, compare.png first.
pub fn write(dir: &Path, c: &Comparison) -> Result<Vec<String>, WriteError> {
    let mut names = figure!(dir, FIGURE, (1500, 660), draw, c)?;
    if !groups(c).is_empty() {
        names.extend(figure!(dir, RECOVERY_FIGURE, recover::recovery_size(c), recover::draw_recovery, c)?);
    }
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
        let _ = writeln!(
            md,
            "\n![Time to recover per event and config: each trial a dot, the median a bar, a cross in the top strip \
             for a trial that did not recover]({RECOVERY_FIGURE}.png)"
        );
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

pub(crate) fn colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// What the drawing functions return: [`figures::render`](super::figures::render)
/// takes a plotters error as its text.
pub(crate) type Out = Result<(), DrawError>;

/// The figure: a title, the legend in a strip of its own (so it never covers
/// a curve: a line of configs, then a line of the scenario's events), then
/// the entering and the coverage panel side by side, each with the events
/// marked.
pub fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &Comparison) -> Out {
    let title =
        format!("Entering and coverage rate — {} robots, {} trials per config ({})", c.robots, c.trials, seeds(c));
    let (head, rest) = root.split_vertically(36);
    head.draw_text(&title, &(FONT, 20).into_font().into(), (16, 10)).map_err(err)?;
    let marks = marks::of(c);
    let mut lines = vec![LegendLine {
        note: LEGEND_NOTE.into(),
        entries: c.configs.iter().enumerate().map(|(k, cfg)| (Swatch::Curve(colour(k)), cfg.name.clone())).collect(),
    }];
    if !marks.is_empty() {
        let entries = marks
            .iter()
            .map(|m| (if matches!(m, Mark::Band { .. }) { Swatch::Band } else { Swatch::Line }, m.legend()))
            .collect();
        lines.push(LegendLine { note: "scenario events:".into(), entries });
    }
    let (strip, panels) = rest.split_vertically(legend_height(&rest, &lines)?);
    legend(&strip, &lines)?;
    let halves = panels.split_evenly((1, 2));
    type Pick = fn(&Compared) -> &Band;
    let pick: [(&str, &str, Pick); 2] = [
        ("Entering rate", "entering rate (%)", |k| &k.series.entering),
        ("Coverage rate", "coverage rate (%)", |k| &k.series.coverage),
    ];
    for (area, (title, label, band)) in halves.iter().zip(pick) {
        panel(area, c, (title, label), band, &marks)?;
    }
    Ok(())
}

const SWATCH: i32 = 34;
const LEGEND_FONT: u32 = 15;
const LEGEND_ROW: i32 = 24;

/// What a legend entry shows before its name.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Swatch {
    /// A config's mean (a line) over its min–max (shaded).
    Curve(RGBColor),
    /// A config's points.
    Dot(RGBColor),
    /// A trial that did not recover.
    Cross,
    /// An instantaneous event: a dashed line.
    Line,
    /// A lasting event: a band.
    Band,
}

/// One line of a legend: a note, then its entries (wrapped to more rows
/// where they do not fit).
pub(crate) struct LegendLine {
    pub note: String,
    pub entries: Vec<(Swatch, String)>,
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

/// One legend line's entries: `(row, x)` of each.
type Places = Vec<(i32, i32)>;

/// Every entry's `(row, x)` over all lines (each line starting a row of its
/// own, every line's entries after the widest note), and the rows in all.
fn legend_places<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lines: &[LegendLine],
) -> Result<(Vec<Places>, i32), DrawError> {
    let style = legend_text(BLACK);
    let size = |t: &str| area.estimate_text_size(t, &style).map(|s| s.0 as i32).map_err(err);
    let mut note = 0;
    for l in lines {
        note = note.max(size(&l.note)? + 16);
    }
    let width = area.dim_in_pixel().0 as i32 - 16;
    let (mut places, mut rows) = (Vec::with_capacity(lines.len()), 0);
    for l in lines {
        let widths: Vec<i32> =
            l.entries.iter().map(|(_, t)| Ok(SWATCH + 8 + size(t)? + 28)).collect::<Result<_, DrawError>>()?;
        let layout: Vec<(i32, i32)> =
            legend_layout(&widths, width, note).into_iter().map(|(r, x)| (rows + r, x)).collect();
        rows = layout.last().map_or(rows + 1, |l| l.0 + 1);
        places.push(layout);
    }
    Ok((places, rows.max(1)))
}

pub(crate) fn legend_height<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lines: &[LegendLine],
) -> Result<u32, DrawError> {
    let (_, rows) = legend_places(area, lines)?;
    Ok((rows * LEGEND_ROW + 10) as u32)
}

pub(crate) fn legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, lines: &[LegendLine]) -> Out {
    let (places, _) = legend_places(area, lines)?;
    for (l, at) in lines.iter().zip(places) {
        let first = at.first().map_or(0, |a| a.0);
        area.draw_text(&l.note, &legend_text(RGBColor(90, 90, 90)), (16, 4 + first * LEGEND_ROW)).map_err(err)?;
        for ((swatch, name), (row, x)) in l.entries.iter().zip(at) {
            let y = 2 + row * LEGEND_ROW;
            draw_swatch(area, *swatch, (x, y))?;
            area.draw_text(name, &legend_text(BLACK), (x + SWATCH + 8, y + 2)).map_err(err)?;
        }
    }
    Ok(())
}

fn draw_swatch<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, swatch: Swatch, (x, y): (i32, i32)) -> Out {
    let mid = (x + SWATCH / 2, y + 9);
    match swatch {
        Swatch::Curve(col) => {
            area.draw(&Rectangle::new([(x, y + 2), (x + SWATCH, y + 16)], col.mix(0.22).filled())).map_err(err)?;
            area.draw(&PathElement::new(vec![(x, y + 9), (x + SWATCH, y + 9)], col.stroke_width(3))).map_err(err)?;
        }
        Swatch::Dot(col) => area.draw(&Circle::new(mid, 5, col.filled())).map_err(err)?,
        Swatch::Cross => area.draw(&Cross::new(mid, 5, RGBColor(90, 90, 90).stroke_width(2))).map_err(err)?,
        Swatch::Line => {
            for (a, b) in [(y, y + 6), (y + 11, y + 18)] {
                let dash = PathElement::new(vec![(mid.0, a), (mid.0, b)], marks::LINE.stroke_width(2));
                area.draw(&dash).map_err(err)?;
            }
        }
        Swatch::Band => {
            let r = [(x + 6, y + 1), (x + SWATCH - 6, y + 17)];
            area.draw(&Rectangle::new(r, marks::BAND.mix(marks::BAND_ALPHA * 1.6).filled())).map_err(err)?;
        }
    }
    Ok(())
}

/// Draws a panel's `title` centred at its top; returns the margin above the
/// plot that leaves room for it and for `strip` px of text under it (a
/// caption of plotters' own would leave none between it and the plot, and
/// a top label area would draw an axis there).
pub(crate) fn titled<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: Option<&str>,
    strip: u32,
) -> Result<u32, DrawError> {
    let Some(title) = title else { return Ok(MARGIN + strip) };
    let style = TextStyle::from((FONT, 18).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    area.draw_text(title, &style, (area.dim_in_pixel().0 as i32 / 2, MARGIN as i32)).map_err(err)?;
    Ok(MARGIN + 26 + strip)
}

/// One panel: the lasting events' bands, every config's min–max band, the
/// instantaneous events' lines, then every mean on top, so nothing hides a
/// line; the events' labels in a strip above the plot.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    c: &Comparison,
    (title, label): (&str, &str),
    band: fn(&Compared) -> &Band,
    marks: &[Mark],
) -> Out {
    let end = c.configs.iter().filter_map(|k| k.series.time_s.last().copied()).fold(c.duration_s, f64::max).max(1e-9);
    let ylab = YLAB + 12;
    let plot_w = area.dim_in_pixel().0 as i32 - 2 * MARGIN as i32 - ylab as i32;
    let labels = marks::Labels::of(area, marks, (plot_w, end))?;
    let top = titled(area, Some(title), labels.height())?;
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .margin_top(top)
        .x_label_area_size(XLAB + 8)
        .y_label_area_size(ylab)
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
    marks::draw_bands(&mut chart, marks, (0.0, 105.0))?;
    for (k, cfg) in c.configs.iter().enumerate() {
        let (t, b) = (&cfg.series.time_s, band(cfg));
        let upper = t.iter().zip(&b.max).map(|(&t, &v)| (t, 100.0 * v));
        let lower = t.iter().zip(&b.min).rev().map(|(&t, &v)| (t, 100.0 * v));
        let outline: Vec<(f64, f64)> = upper.chain(lower).collect();
        if outline.len() >= 3 {
            chart.draw_series(std::iter::once(Polygon::new(outline, colour(k).mix(0.2).filled()))).map_err(err)?;
        }
    }
    marks::draw_lines(&mut chart, marks, (0.0, 105.0))?;
    // Earlier configs draw wider, so a later line on the same values (every
    // config at 100 % entering, say) leaves the earlier one's edges showing.
    let n = c.configs.len();
    for (k, cfg) in c.configs.iter().enumerate() {
        let (t, b) = (&cfg.series.time_s, band(cfg));
        let mean = t.iter().zip(&b.mean).map(|(&t, &v)| (t, 100.0 * v));
        let width = 2 + (n - 1 - k).min(3) as u32;
        chart.draw_series(LineSeries::new(mean, colour(k).stroke_width(width))).map_err(err)?;
    }
    marks::draw_labels(area, &chart, marks, &labels, 105.0)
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

#[cfg(test)]
mod written {
    use super::recover::tests::comparison;
    use super::*;

    /// The PNG's size, read from its header; its bytes must be more than a
    /// header.
    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.len() > 10_000 && bytes.starts_with(b"\x89PNG"), "{}: {} bytes", path.display(), bytes.len());
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }

    #[test]
    fn a_comparison_with_a_scenario_writes_the_recovery_figure_and_links_it() {
        let dir = tempfile::tempdir().unwrap();
        let names = write(dir.path(), &comparison()).unwrap();
        assert_eq!(names[..4], ["compare.png", "compare.svg", "recovery.png", "recovery.svg"]);
        assert_eq!(png_size(&dir.path().join("compare.png")), (1500, 660));
        assert_eq!(png_size(&dir.path().join("recovery.png")), (1200, 640), "two events of three configs");
        let svg = std::fs::read_to_string(dir.path().join("recovery.svg")).unwrap();
        assert!(svg.contains("not recovered") && svg.contains("kill 30 % at 1 s"), "the strip and the group named");
        assert!(svg.contains("3/3"), "the config that never recovers says so above its column");
        let md = std::fs::read_to_string(dir.path().join(MARKDOWN)).unwrap();
        assert!(md.contains("](recovery.png)"), "{md}");
        let curves = std::fs::read_to_string(dir.path().join("compare.svg")).unwrap();
        assert!(curves.contains("kill 30 % at 1 s") && curves.contains("freeze 2–3.5 s"), "events in the legend");
    }

    #[test]
    fn a_comparison_without_a_scenario_writes_no_recovery_figure() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = comparison();
        c.configs.iter_mut().for_each(|k| k.events.clear());
        let names = write(dir.path(), &c).unwrap();
        assert!(!names.iter().any(|n| n.starts_with("recovery")), "{names:?}");
        assert!(!dir.path().join("recovery.png").exists());
        assert!(!std::fs::read_to_string(dir.path().join(MARKDOWN)).unwrap().contains("recovery.png"));
    }

    #[test]
    fn a_study_writes_its_figure_and_study_md_links_it() {
        let dir = tempfile::tempdir().unwrap();
        let stems = ["kill-30".to_string(), "add-20".to_string()];
        write_study(dir.path(), &stems, &[comparison(), comparison()]).unwrap();
        let (w, h) = png_size(&dir.path().join("study.png"));
        assert_eq!((w, h), (1680, 650), "two panels of six columns");
        let svg = std::fs::read_to_string(dir.path().join("study.svg")).unwrap();
        assert!(svg.contains("kill-30") && svg.contains("add-20") && svg.contains("not recovered"));
        let md = std::fs::read_to_string(dir.path().join(STUDY_MARKDOWN)).unwrap();
        assert!(md.contains("![study](study.png)"), "{md}");
        assert!(md.contains("](kill-30/recovery.png)"), "{md}");
    }
}
