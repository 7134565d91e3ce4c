//! The axes the figures of a run are drawn on. A run directory is untrusted
//! data: a hand-edited recording, or a robot program that broadcasts
//! nonsense, may hold any finite number (the reader refuses the others),
//! and plotters does not survive all of them. Its search for an axis' key
//! points loops for ever on an infinite span (±1e308: their difference
//! overflows) and on a span only a few floats wide at its magnitude, and
//! it draws a line to a point far outside its range pixel by pixel, up to
//! billions of them. So every axis is an [`Axis`]: its ends within
//! ±[`PLOT_LIMIT`] and at least a billionth of their magnitude apart, and
//! every value drawn on it clamped to its ends (a robot beyond the view is
//! drawn at its edge). The report says when the recording held such values.

use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use std::ops::Range;

/// The largest |value| a figure's axis reaches, in its unit (m, s, m², µs):
/// beyond what a run reaches from its bounded inputs (robots start within
/// 1e6 m and fly at most 1e3 m/s for at most 1e9 s), and far from
/// overflow.
pub const PLOT_LIMIT: f64 = 1e13;

/// `v` within ±[`PLOT_LIMIT`] (NaN, which nothing should hold, as 0).
pub fn clamp(v: f64) -> f64 {
    if v.is_nan() { 0.0 } else { v.clamp(-PLOT_LIMIT, PLOT_LIMIT) }
}

/// An axis plotters can label and draw on, whatever its ends were asked to
/// be: see the module's words.
#[derive(Clone)]
pub struct Axis {
    coord: RangedCoordf64,
    lo: f64,
    hi: f64,
}

impl Axis {
    /// From `lo` to `hi` (in either order), each clamped, widened around
    /// their middle to at least a billionth of their magnitude (and 1e-9).
    pub fn new(lo: f64, hi: f64) -> Axis {
        let (mut lo, mut hi) = (clamp(lo.min(hi)), clamp(lo.max(hi)));
        let least = (lo.abs().max(hi.abs()) * 1e-9).max(1e-9);
        if hi - lo < least {
            // Around the middle, kept within the limit.
            let mid = (lo / 2.0 + hi / 2.0).clamp(least / 2.0 - PLOT_LIMIT, PLOT_LIMIT - least / 2.0);
            (lo, hi) = (mid - least / 2.0, mid + least / 2.0);
        }
        Axis { coord: (lo..hi).into(), lo, hi }
    }

    /// Its ends.
    pub fn ends(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }
}

impl Ranged for Axis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let v = if v.is_nan() { self.lo } else { v.clamp(self.lo, self.hi) };
        self.coord.map(&v, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        self.coord.key_points(hint)
    }

    fn range(&self) -> Range<f64> {
        self.coord.range()
    }
}

impl ValueFormatter<f64> for Axis {
    /// As plotters labels an `f64` axis, but past a million in powers of ten
    /// (its own labels would be thirteen digits each, run into each other).
    fn format(value: &f64) -> String {
        if value.abs() >= 1e6 { format!("{value:.1e}") } else { RangedCoordf64::format(value) }
    }
}

/// The largest |value| of `values` beyond [`PLOT_LIMIT`], if any: what a
/// figure shows at its edge.
pub fn beyond(values: impl Iterator<Item = f64>) -> Option<f64> {
    values.map(f64::abs).filter(|v| *v > PLOT_LIMIT).fold(None, |m, v| Some(m.map_or(v, |m: f64| m.max(v))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    /// Draws a chart on `x` and `y` with a mesh and a line through `points`
    /// into an SVG string: plotters' key-point search and its line drawing
    /// run as they would in a report.
    fn draw(x: Axis, y: Axis, points: &[(f64, f64)]) -> String {
        let mut text = String::new();
        {
            let root = SVGBackend::with_string(&mut text, (300, 200)).into_drawing_area();
            let mut c =
                ChartBuilder::on(&root).x_label_area_size(20).y_label_area_size(40).build_cartesian_2d(x, y).unwrap();
            c.configure_mesh().draw().unwrap();
            c.draw_series(LineSeries::new(points.iter().copied(), &BLACK)).unwrap();
            root.present().unwrap();
        }
        text
    }

    /// Each of these once hung plotters (an infinite span, a span a few
    /// floats wide) or drew a line of billions of pixels; now each ends.
    #[test]
    fn extreme_axes_and_points_are_drawn_and_end() {
        let huge = 1e308;
        type Ends = (f64, f64);
        type Case = (Ends, Ends, Vec<Ends>);
        let cases: [Case; 6] = [
            ((-huge, huge), (-huge, huge), vec![(-huge, -huge), (huge, huge)]),
            ((huge, huge), (0.0, 1.0), vec![(huge, 0.5)]),
            ((1e15, 1e15 + 0.125), (f64::NAN, f64::INFINITY), vec![(1e15, 1.0)]),
            ((0.0, 1.0), (0.0, 1.0), vec![(0.5, 0.5), (0.5, 1e300), (-1e300, 0.5)]),
            ((0.0, 0.0), (5.0, 5.0), vec![(0.0, 5.0)]),
            ((0.0, f64::MAX), (0.0, f64::MAX * 1.05), vec![(1.0, f64::MAX)]),
        ];
        for ((x0, x1), (y0, y1), points) in cases {
            let (x, y) = (Axis::new(x0, x1), Axis::new(y0, y1));
            for (lo, hi) in [x.ends(), y.ends()] {
                assert!(lo.is_finite() && hi.is_finite() && lo < hi && lo >= -PLOT_LIMIT && hi <= PLOT_LIMIT);
            }
            assert!(draw(x, y, &points).contains("<polyline"), "{x0}..{x1}, {y0}..{y1}");
        }
    }

    #[test]
    fn ordinary_axes_are_left_as_they_are() {
        assert_eq!(Axis::new(-3.5, 12.0).ends(), (-3.5, 12.0));
        assert_eq!(Axis::new(0.0, 105.0).ends(), (0.0, 105.0));
        assert_eq!(Axis::new(0.0, 1e-9).ends(), (0.0, 1e-9));
        assert_eq!(beyond([1.0, -2e13, 5e13, 3.0].into_iter()), Some(5e13));
        assert_eq!(beyond([1.0, PLOT_LIMIT].into_iter()), None);
    }
}
