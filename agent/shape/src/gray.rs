//! Gray conversion (eq. 6) and the geometry of a shape placed in the world.

use super::shape::BinaryGrid;
use std::ops::RangeInclusive;
use swarm_core::Vec2;

/// A shape after gray conversion: the binary grid padded by `levels` cells on
/// every side, each cell holding ξ = min(1, D8 / h), D8 the chessboard distance
/// to the nearest black cell (so black stays 0).
#[derive(Clone, Debug)]
pub struct GrayShape {
    pub width: usize,
    pub height: usize,
    /// Gray levels h.
    pub levels: u32,
    pub xi: Vec<f64>,
    /// Number of black cells, n_cell.
    pub n_cell: usize,
    /// ρ_cen: the black cell nearest the black cells' centroid (padded coords).
    pub centre: (i64, i64),
    /// Cells with ξ < 1 row by row, for the nearest-gray-cell search from
    /// outside (a search that skips the rows too far).
    pub gray_rows: Rows,
    /// Each gray level below 1, darkest first: its ξ and its cells.
    pub level_rows: Vec<(f64, Rows)>,
    /// Per row, prefix counts of black cells and prefix sums of their x:
    /// `black_prefix[y * (width + 1) + x]` covers cells `0..x` of row `y`.
    /// Lets f_stab sum a disc row by row instead of cell by cell.
    pub black_prefix: Vec<(u32, f64)>,
}

impl GrayShape {
    /// Runs the 3×3 iteration of eq. (6) to its fixed point.
    pub fn new(grid: &BinaryGrid, levels: u32) -> GrayShape {
        let levels = levels.max(1);
        let pad = levels as usize;
        let (w, h) = (grid.width + 2 * pad, grid.height + 2 * pad);
        // Work in integer steps D8 (ξ = D8/h) so the fixed point is exact.
        let far = levels;
        let mut d = vec![far; w * h];
        for y in 0..grid.height {
            for x in 0..grid.width {
                if grid.get(x, y) {
                    d[(y + pad) * w + x + pad] = 0;
                }
            }
        }
        loop {
            let prev = d.clone();
            let mut changed = false;
            for y in 0..h {
                for x in 0..w {
                    if prev[y * w + x] == 0 {
                        continue; // black stays 0: the centre is not incremented
                    }
                    let mut m = prev[y * w + x];
                    for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                        for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                            if (nx, ny) != (x, y) {
                                m = m.min(prev[ny * w + nx] + 1);
                            }
                        }
                    }
                    if m < d[y * w + x] {
                        d[y * w + x] = m;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let xi: Vec<f64> = d.iter().map(|&k| (k as f64 / levels as f64).min(1.0)).collect();

        let mut sum = (0.0, 0.0);
        let mut n_cell = 0;
        for y in 0..h {
            for x in 0..w {
                if xi[y * w + x] == 0.0 {
                    sum.0 += x as f64;
                    sum.1 += y as f64;
                    n_cell += 1;
                }
            }
        }
        let c = (sum.0 / n_cell.max(1) as f64, sum.1 / n_cell.max(1) as f64);
        let mut centre = (0, 0);
        let mut best = f64::INFINITY;
        for y in 0..h {
            for x in 0..w {
                let v = xi[y * w + x];
                if v == 0.0 {
                    let dist = (x as f64 - c.0).powi(2) + (y as f64 - c.1).powi(2);
                    if dist < best {
                        best = dist;
                        centre = (x as i64, y as i64);
                    }
                }
            }
        }
        let mut black_prefix = Vec::with_capacity(h * (w + 1));
        for y in 0..h {
            let (mut n, mut sx) = (0u32, 0.0f64);
            black_prefix.push((0, 0.0));
            for x in 0..w {
                if xi[y * w + x] == 0.0 {
                    n += 1;
                    sx += x as f64;
                }
                black_prefix.push((n, sx));
            }
        }
        let gray_rows = Rows::of(w, h, |x, y| xi[y * w + x] < 1.0);
        let level_rows = (0..levels)
            .map(|k| (k as f64 / levels as f64).min(1.0))
            .filter(|v| *v < 1.0)
            .map(|v| (v, Rows::of(w, h, |x, y| xi[y * w + x] == v)))
            .collect();
        GrayShape { width: w, height: h, levels, xi, n_cell, centre, gray_rows, level_rows, black_prefix }
    }

    /// ξ of a cell, 1 outside the padded grid.
    #[inline]
    pub fn xi_at(&self, x: i64, y: i64) -> f64 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            1.0
        } else {
            self.xi[y as usize * self.width + x as usize]
        }
    }

    /// Number of black cells and the sum of their x in row `y`, columns
    /// `lo..=hi` (clipped to the grid).
    #[inline]
    pub fn black_in_row(&self, y: i64, lo: i64, hi: i64) -> (u32, f64) {
        if y < 0 || y >= self.height as i64 {
            return (0, 0.0);
        }
        let (lo, hi) = (lo.max(0), hi.min(self.width as i64 - 1));
        if lo > hi {
            return (0, 0.0);
        }
        let row = y as usize * (self.width + 1);
        let (a, b) = (self.black_prefix[row + lo as usize], self.black_prefix[row + hi as usize + 1]);
        (b.0 - a.0, b.1 - a.1)
    }

    /// Cell size of eq. (1): the black cells' area equals the hexagonal area
    /// `n_robot` robots at spacing `r_avoid` occupy.
    pub fn cell_size(&self, n_robot: usize, r_avoid: f64) -> f64 {
        cell_size(n_robot, self.n_cell, r_avoid)
    }
}

/// Some cells of a grid, row by row: row `y`'s x coordinates, ascending, are
/// `xs[starts[y]..starts[y + 1]]`.
#[derive(Clone, Debug, Default)]
pub struct Rows {
    xs: Vec<i64>,
    starts: Vec<usize>,
}

impl Rows {
    fn of(w: usize, h: usize, keep: impl Fn(usize, usize) -> bool) -> Rows {
        let mut rows = Rows { xs: Vec::new(), starts: vec![0] };
        for y in 0..h {
            rows.xs.extend((0..w).filter(|&x| keep(x, y)).map(|x| x as i64));
            rows.starts.push(rows.xs.len());
        }
        rows
    }

    /// Every cell, in row-major order.
    pub fn cells(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        self.starts.windows(2).enumerate().flat_map(|(y, w)| self.xs[w[0]..w[1]].iter().map(move |&x| (x, y as i64)))
    }

    /// The cell nearest `q` among these, with its squared distance
    /// `(x − q₀)² + (y − q₁)²` as a row-major scan computes it: rows within
    /// `ys`, columns within `xs`, `d² ≤ limit`; of equal distances the first
    /// in row-major order, as that scan keeping the first strict minimum
    /// would answer. `q` must be finite. The rows are visited outwards from
    /// `q`, and a row whose own distance exceeds the best so far ends its
    /// side: the rounded squared distance grows with |x − q₀| and |y − q₁|.
    pub fn nearest(
        &self,
        q: Vec2,
        ys: RangeInclusive<i64>,
        xs: RangeInclusive<i64>,
        limit: f64,
    ) -> Option<((i64, i64), f64)> {
        let last = self.starts.len() as i64 - 2;
        let (lo, hi) = ((*ys.start()).max(0), (*ys.end()).min(last));
        if lo > hi {
            return None;
        }
        let mut best: Option<((i64, i64), f64)> = None;
        // Visits row y; false once it and every row beyond it on its side
        // are too far.
        let mut visit = |y: i64| {
            let dy2 = (y as f64 - q.y).powi(2);
            if dy2 > best.map_or(limit, |(_, bd): ((i64, i64), f64)| bd.min(limit)) {
                return false;
            }
            if let Some((x, d2)) = self.nearest_in_row(y, q.x, dy2, &xs) {
                let wins = match best {
                    _ if d2 > limit => false,
                    Some(((bx, by), bd)) => d2 < bd || (d2 == bd && (y, x) < (by, bx)),
                    None => true,
                };
                if wins {
                    best = Some(((x, y), d2));
                }
            }
            true
        };
        // Downwards from the row below q, then upwards from the row at or above it.
        let up = ceil_i(q.y).clamp(lo, hi + 1);
        for y in (lo..up).rev() {
            if !visit(y) {
                break;
            }
        }
        for y in up..=hi {
            if !visit(y) {
                break;
            }
        }
        best
    }

    /// Row `y`'s nearest cell within `xs` to `q0` (its squared distance with
    /// the row's `dy2` added), the leftmost of equal distances.
    fn nearest_in_row(&self, y: i64, q0: f64, dy2: f64, xs: &RangeInclusive<i64>) -> Option<(i64, f64)> {
        let row = &self.xs[self.starts[y as usize]..self.starts[y as usize + 1]];
        let row = &row[row.partition_point(|&x| x < *xs.start())..row.partition_point(|&x| x <= *xs.end())];
        let d2 = |x: i64| (x as f64 - q0).powi(2) + dy2;
        let i = row.partition_point(|&x| (x as f64) < q0);
        let left = i.checked_sub(1).map(|j| d2(row[j]));
        let right = row.get(i).map(|&x| d2(x));
        match (left, right) {
            (Some(l), r) if r.is_none_or(|r| l <= r) => {
                // Equal rounded distances further left come first in the row.
                let mut j = i - 1;
                while j > 0 && d2(row[j - 1]) == l {
                    j -= 1;
                }
                Some((row[j], l))
            }
            (_, Some(r)) => Some((row[i], r)),
            _ => None,
        }
    }
}

/// l_cell = sqrt(√3/2 · n_robot / n_cell) · r_avoid (eq. 1).
pub fn cell_size(n_robot: usize, n_cell: usize, r_avoid: f64) -> f64 {
    (3f64.sqrt() / 2.0 * n_robot.max(1) as f64 / n_cell.max(1) as f64).sqrt() * r_avoid
}

/// ⌊x⌋ for |x| < 2⁶³ without a libm call (x86-64 without SSE4.1 has no
/// rounding instruction, and these run for every cell a robot looks at);
/// beyond, the nearest i64.
#[inline]
pub fn floor_i(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_sub(((t as f64) > x) as i64)
}

/// ⌈x⌉, likewise.
#[inline]
pub fn ceil_i(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_add(((t as f64) < x) as i64)
}

/// Nearest integer, halves away from zero like `f64::round`.
#[inline]
pub fn round_i(x: f64) -> i64 {
    let f = floor_i(x);
    let d = x - f as f64;
    if d > 0.5 || (d == 0.5 && x > 0.0) { f.saturating_add(1) } else { f }
}

/// A shape's pose in the world: where ρ_cen is, its heading and its cell size.
/// Maps between world positions and continuous cell coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    pub centre: Vec2,
    pub heading: f64,
    pub cell: f64,
    cos: f64,
    sin: f64,
    rho_cen: Vec2,
}

impl Placement {
    pub fn new(shape: &GrayShape, centre: Vec2, heading: f64, cell: f64) -> Placement {
        let (sin, cos) = heading.sin_cos();
        let rho_cen = Vec2::new(shape.centre.0 as f64, shape.centre.1 as f64);
        Placement { centre, heading, cell, cos, sin, rho_cen }
    }

    /// Continuous cell coordinates of a world point: R(φ)⁻¹ (p − p_c) / l + ρ_cen.
    #[inline]
    pub fn to_cells(&self, p: Vec2) -> Vec2 {
        let d = p - self.centre;
        Vec2::new(self.cos * d.x + self.sin * d.y, -self.sin * d.x + self.cos * d.y) / self.cell + self.rho_cen
    }

    /// World position of a point in cell coordinates: R(φ) (ρ − ρ_cen) l + p_c.
    #[inline]
    pub fn to_world(&self, q: Vec2) -> Vec2 {
        let r = (q - self.rho_cen) * self.cell;
        Vec2::new(self.cos * r.x - self.sin * r.y, self.sin * r.x + self.cos * r.y) + self.centre
    }

    /// The cell a world point lies in (rounding to the nearest cell centre).
    #[inline]
    pub fn cell_of(&self, p: Vec2) -> (i64, i64) {
        let q = self.to_cells(p);
        (round_i(q.x), round_i(q.y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gray(ascii: &str, h: u32) -> GrayShape {
        GrayShape::new(&BinaryGrid::parse_ascii(ascii).unwrap(), h)
    }

    #[test]
    fn single_black_cell_gives_chessboard_rings() {
        let g = gray("#\n", 3);
        assert_eq!((g.width, g.height), (7, 7));
        // Row y = 3 through the centre: 1, 2/3, 1/3, 0, 1/3, 2/3, 1.
        let row: Vec<f64> = (0..7).map(|x| g.xi_at(x, 3)).collect();
        let expect = [1.0, 2.0 / 3.0, 1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0];
        for (a, b) in row.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{row:?}");
        }
        // Chessboard: the diagonal neighbour is one step too.
        assert!((g.xi_at(4, 4) - 1.0 / 3.0).abs() < 1e-12);
        assert!((g.xi_at(5, 4) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(g.xi_at(-1, 0), 1.0);
        assert_eq!(g.centre, (3, 3));
        assert_eq!(g.n_cell, 1);
    }

    #[test]
    fn black_stays_zero_and_values_are_capped() {
        let g = gray("##.\n...\n", 2);
        assert_eq!(g.n_cell, 2);
        assert_eq!(g.xi_at(2, 3), 0.0);
        assert_eq!(g.xi_at(3, 3), 0.0);
        assert_eq!(g.xi_at(4, 3), 0.5);
        assert_eq!(g.xi_at(5, 3), 1.0);
        assert_eq!(g.xi_at(0, 0), 1.0);
        assert!(g.xi.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(g.gray_rows.cells().count(), g.xi.iter().filter(|v| **v < 1.0).count());
    }

    #[test]
    fn rho_cen_is_the_black_cell_nearest_the_centroid() {
        // An L: the centroid (0.6, 0.6) falls on a white cell; ρ_cen must be
        // black. (1, 0) and (0, 1) tie; the scan from the bottom row keeps (1, 0).
        let g = gray("#..\n#..\n###\n", 1);
        assert_eq!(g.xi_at(g.centre.0, g.centre.1), 0.0);
        assert_eq!(g.centre, (1 + 1, 1)); // padded by 1
    }

    #[test]
    fn cell_size_matches_eq_1() {
        // √3/2 · 32/132 · 1.5² → l = 0.6865...
        let l = cell_size(32, 132, 1.5);
        assert!((l * l - 3f64.sqrt() / 2.0 * 32.0 / 132.0 * 2.25).abs() < 1e-12);
        // Areas agree: n_cell l² = √3/2 r² n.
        assert!((132.0 * l * l - 3f64.sqrt() / 2.0 * 2.25 * 32.0).abs() < 1e-9);
    }

    #[test]
    fn integer_rounding_matches_std() {
        for i in -400..=400 {
            let x = i as f64 * 0.125 + if i % 3 == 0 { 1e-9 } else { 0.0 };
            assert_eq!(floor_i(x), x.floor() as i64, "{x}");
            assert_eq!(ceil_i(x), x.ceil() as i64, "{x}");
            assert_eq!(round_i(x), x.round() as i64, "{x}");
        }
    }

    #[test]
    fn placement_round_trips() {
        let g = gray("###\n###\n", 1);
        let pl = Placement::new(&g, Vec2::new(3.0, -2.0), 0.7, 0.5);
        let q = pl.to_cells(Vec2::new(4.0, 1.0));
        let p = pl.to_world(q);
        assert!((p.x - 4.0).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
        assert_eq!(pl.cell_of(Vec2::new(3.0, -2.0)), g.centre);
    }
}
