//! The scenario's events on compare.png's curves: an instantaneous one (a
//! kill, an add, a shape switch: no end) as a dashed line at its start, a
//! lasting one (a freeze, a partition) as a light band from start to end,
//! each with its label in a strip above the plot, where no curve runs.

use super::super::figures::{DrawError, FONT, err};
use super::Out;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use swarm_experiment::compare::Comparison;
use swarm_experiment::trials::EventRow;

pub use crate::marks::Mark;

/// The dashed line of an instantaneous event, its label's colour.
pub(super) const LINE: RGBColor = RGBColor(70, 70, 70);
/// A lasting event's band (drawn at [`BAND_ALPHA`]).
pub(super) const BAND: RGBColor = RGBColor(250, 170, 90);
pub(super) const BAND_ALPHA: f64 = 0.28;
/// The height of one row of labels above the plot, px.
pub(super) const LABEL_ROW: i32 = 17;
const LABEL_FONT: u32 = 13;
/// At most this many rows of labels; more share the least crowded row.
const MAX_ROWS: usize = 3;

/// The marks of one config's event rows, in their order (by start).
pub fn of_rows(rows: &[EventRow]) -> Vec<Mark> {
    rows.iter()
        .map(|r| match r.end_s {
            None => Mark::Line { t: r.start_s, label: r.label.clone() },
            Some(end) => Mark::Band { from: r.start_s, to: end, label: r.label.clone() },
        })
        .collect()
}

/// The comparison's marks: the events of the first config that has any
/// (every config of one comparison runs the same scenario).
pub fn of(c: &Comparison) -> Vec<Mark> {
    c.configs.iter().find(|k| !k.events.is_empty()).map_or_else(Vec::new, |k| of_rows(&k.events))
}

/// The row (0 = nearest the plot) of each label, given each label's pixel
/// span `(left, right)` in start order: the lowest row whose last label
/// ends left of this one, else (all [`MAX_ROWS`] taken) the row that frees
/// up first.
pub fn label_rows(spans: &[(i32, i32)]) -> Vec<usize> {
    let mut ends: Vec<i32> = Vec::new();
    spans
        .iter()
        .map(|&(left, right)| {
            let row = match ends.iter().position(|&e| e + 6 <= left) {
                Some(r) => r,
                None if ends.len() < MAX_ROWS => {
                    ends.push(i32::MIN);
                    ends.len() - 1
                }
                None => (0..ends.len()).min_by_key(|&r| ends[r]).unwrap_or(0),
            };
            ends[row] = right;
            row
        })
        .collect()
}

fn label_style(colour: RGBColor) -> TextStyle<'static> {
    (FONT, LABEL_FONT).into_font().color(&colour)
}

/// Each mark's label span in pixels from the plot's left edge, for a plot
/// `width` px wide over `0..end` s: left-aligned a little right of its
/// start, or ending left of it where it would run past the right edge.
fn spans<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    marks: &[Mark],
    (width, end): (i32, f64),
) -> Result<Vec<(i32, i32)>, DrawError> {
    marks
        .iter()
        .map(|m| {
            let w = area.estimate_text_size(m.label(), &label_style(LINE)).map_err(err)?.0 as i32;
            let x = (m.start() / end * width as f64).round() as i32;
            Ok(if x + 4 + w > width { (x - 4 - w, x - 4) } else { (x + 4, x + 4 + w) })
        })
        .collect()
}

/// The marks' label layout for a plot `width` px wide: each label's span
/// and row, and how many rows there are.
pub(super) struct Labels {
    spans: Vec<(i32, i32)>,
    rows: Vec<usize>,
    pub count: usize,
}

impl Labels {
    pub fn of<DB: DrawingBackend>(
        area: &DrawingArea<DB, Shift>,
        marks: &[Mark],
        plot: (i32, f64),
    ) -> Result<Labels, DrawError> {
        let spans = spans(area, marks, plot)?;
        let rows = label_rows(&spans);
        let count = rows.iter().max().map_or(0, |r| r + 1);
        Ok(Labels { spans, rows, count })
    }

    /// The strip above the plot the labels need, px.
    pub fn height(&self) -> u32 {
        if self.count == 0 { 0 } else { (self.count as i32 * LABEL_ROW + 6) as u32 }
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The lasting events' bands, under everything else.
pub(super) fn draw_bands<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, marks: &[Mark], (y0, y1): (f64, f64)) -> Out {
    let end = chart.x_range().end;
    let bands = marks.iter().filter_map(|m| match *m {
        Mark::Band { from, to, .. } => {
            Some(Rectangle::new([(from, y0), (to.min(end), y1)], BAND.mix(BAND_ALPHA).filled()))
        }
        Mark::Line { .. } => None,
    });
    chart.draw_series(bands).map_err(err)?;
    Ok(())
}

/// The instantaneous events' dashed lines, over the bands.
pub(super) fn draw_lines<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, marks: &[Mark], (y0, y1): (f64, f64)) -> Out {
    for m in marks {
        if let Mark::Line { t: at_s, .. } = *m {
            chart
                .draw_series(DashedLineSeries::new([(at_s, y0), (at_s, y1)], 6, 4, LINE.stroke_width(2)))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// The labels in the strip above the plot (`area` is the panel the chart
/// was built on), each joined to its mark by a tick; the ticks go first and
/// every label sits on white, so a tick that passes a lower label never
/// runs through its words.
pub(super) fn draw_labels<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    chart: &Chart<'_, DB>,
    marks: &[Mark],
    labels: &Labels,
    y1: f64,
) -> Out {
    let base = area.get_base_pixel();
    let (left, top) = chart.backend_coord(&(0.0, y1));
    let (left, top) = (left - base.0, top - base.1);
    let row_y = |row: usize| top - 4 - (row as i32 + 1) * LABEL_ROW;
    for (m, &row) in marks.iter().zip(&labels.rows) {
        let x = chart.backend_coord(&(m.start(), y1)).0 - base.0;
        let tick = vec![(x, row_y(row) + LABEL_ROW / 2), (x, top)];
        area.draw(&PathElement::new(tick, LINE.mix(0.6).stroke_width(1))).map_err(err)?;
    }
    for ((m, &(l, r)), &row) in marks.iter().zip(&labels.spans).zip(&labels.rows) {
        let y = row_y(row);
        let backing = Rectangle::new([(left + l - 2, y + 1), (left + r + 2, y + LABEL_ROW - 1)], WHITE.filled());
        area.draw(&backing).map_err(err)?;
        area.draw_text(m.label(), &label_style(LINE), (left + l, y + 2)).map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_experiment::recovery::Quantiles;

    fn row(label: &str, start_s: f64, end_s: Option<f64>) -> EventRow {
        EventRow {
            event: 0,
            firing: 0,
            label: label.into(),
            action: if end_s.is_some() { "freeze" } else { "kill" }.into(),
            start_s,
            end_s,
            trials: 2,
            recovered: 1,
            recovery_s: Quantiles::of(&[3.0]),
            recovery_each_s: vec![Some(3.0), None],
            dip_entering: None,
            dip_coverage: None,
            detection_s: None,
        }
    }

    #[test]
    fn a_lasting_event_is_a_band_with_its_end_and_an_instantaneous_one_a_line() {
        let marks = of_rows(&[row("kill 30 %", 10.0, None), row("freeze", 12.0, Some(15.5))]);
        assert_eq!(marks[0], Mark::Line { t: 10.0, label: "kill 30 %".into() });
        assert_eq!(marks[1], Mark::Band { from: 12.0, to: 15.5, label: "freeze".into() });
        assert_eq!(marks[0].legend(), "kill 30 % at 10 s");
        assert_eq!(marks[1].legend(), "freeze 12–15.5 s");
    }

    #[test]
    fn labels_that_would_overlap_go_up_a_row_and_apart_ones_share_one() {
        // Two close together, one far right: rows 0, 1, 0.
        assert_eq!(label_rows(&[(10, 90), (40, 120), (200, 260)]), [0, 1, 0]);
        // Four on top of each other: three rows, the fourth reuses the one
        // that ends first.
        assert_eq!(label_rows(&[(0, 50), (0, 60), (0, 40), (0, 70)]), [0, 1, 2, 2]);
        assert_eq!(label_rows(&[]), Vec::<usize>::new());
    }
}
