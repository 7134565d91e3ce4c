//! The four behaviours of the control law u = f_form + f_stab + f_avoid + f_align
//! (eqs. 7–10).

use super::gray::{GrayShape, Placement, ceil_i, floor_i, round_i};
use std::f64::consts::PI;
use swarm_core::Vec2;

/// ψ(z) = (1 + cos πz) / 2 on [0, 1], 0 beyond: 1 at contact, 0 at r_avoid.
#[inline]
pub fn psi(z: f64) -> f64 {
    if z >= 1.0 { 0.0 } else { (1.0 + (PI * z.max(0.0)).cos()) / 2.0 }
}

/// `d` over its length; zero for zero.
#[inline]
pub(crate) fn unit(d: Vec2) -> Vec2 {
    let n = d.norm();
    if n > 0.0 { d / n } else { Vec2::zeros() }
}

/// Integer cell range covering a disc of `radius` cells around `q`, clipped.
#[inline]
fn span(q: f64, radius: f64, len: usize) -> std::ops::RangeInclusive<i64> {
    let lo = ceil_i(q - radius).max(0);
    let hi = floor_i(q + radius).min(len as i64 - 1);
    lo..=hi
}

/// ξ of the robot's own cell ρ_i.
#[inline]
pub fn own_xi(shape: &GrayShape, pl: &Placement, p: Vec2) -> f64 {
    let c = pl.cell_of(p);
    shape.xi_at(c.0, c.1)
}

/// The local target cell ρ_k in cell coordinates, or `None` when no cell
/// qualifies. Inside the gray shape: among cells whose centres lie within
/// `r_sense` and are strictly darker than ρ_i, the darkest, ties broken by
/// distance. Outside it: the nearest gray cell. Ties left, the first in
/// row-major order. Answered level by level, row by row outwards from the
/// robot ([`crate::gray::Rows::nearest`]), exactly as [`darkest_cell_scan`] answers
/// cell by cell (which it falls back on for a point that is not finite).
pub fn darkest_cell(shape: &GrayShape, pl: &Placement, p: Vec2, xi_i: f64, r_sense: f64) -> Option<(i64, i64)> {
    let q = pl.to_cells(p);
    let r = r_sense / pl.cell;
    if !(q.x.is_finite() && q.y.is_finite() && r.is_finite()) {
        return darkest_cell_scan(shape, pl, p, xi_i, r_sense);
    }
    if xi_i < 1.0 {
        let (ys, xs) = (span(q.y, r, shape.height), span(q.x, r, shape.width));
        shape
            .level_rows
            .iter()
            .take_while(|(xi, _)| *xi < xi_i)
            .find_map(|(_, rows)| rows.nearest(q, ys.clone(), xs.clone(), r * r))
            .map(|b| b.0)
    } else {
        shape.gray_rows.nearest(q, 0..=i64::MAX, i64::MIN..=i64::MAX, f64::INFINITY).map(|b| b.0)
    }
}

/// [`darkest_cell`] by the definition: every cell within `r_sense` (every
/// gray cell, from outside), keeping the first strict minimum.
pub fn darkest_cell_scan(shape: &GrayShape, pl: &Placement, p: Vec2, xi_i: f64, r_sense: f64) -> Option<(i64, i64)> {
    let q = pl.to_cells(p);
    let mut best: Option<((i64, i64), f64, f64)> = None;
    let mut consider = |c: (i64, i64), xi: f64, d2: f64| match best {
        Some((_, bx, bd)) if xi > bx || (xi == bx && d2 >= bd) => {}
        _ => best = Some((c, xi, d2)),
    };
    if xi_i < 1.0 {
        let r = r_sense / pl.cell;
        let r2 = r * r;
        for y in span(q.y, r, shape.height) {
            let dy2 = (y as f64 - q.y).powi(2);
            for x in span(q.x, r, shape.width) {
                let d2 = (x as f64 - q.x).powi(2) + dy2;
                let xi = shape.xi[y as usize * shape.width + x as usize];
                if d2 <= r2 && xi < xi_i {
                    consider((x, y), xi, d2);
                }
            }
        }
    } else {
        for (x, y) in shape.gray_rows.cells() {
            let d2 = (x as f64 - q.x).powi(2) + (y as f64 - q.y).powi(2);
            // Every gray cell counts the same here: nearest wins.
            consider((x, y), 0.0, d2);
        }
    }
    best.map(|b| b.0)
}

/// f_form = κ1 (1 − cos πξ_i) g_ik: down the gray gradient, strongest outside.
pub fn forming(shape: &GrayShape, pl: &Placement, p: Vec2, r_sense: f64, kappa1: f64) -> Vec2 {
    let xi_i = own_xi(shape, pl, p);
    if xi_i == 0.0 {
        return Vec2::zeros();
    }
    let Some(k) = darkest_cell(shape, pl, p, xi_i, r_sense) else {
        return Vec2::zeros();
    };
    let g = unit(pl.to_world(Vec2::new(k.0 as f64, k.1 as f64)) - p);
    kappa1 * (1.0 - (PI * xi_i).cos()) * g
}

/// f_stab = κ2 (centroid of the black cells within r_avoid − p_i); zero when
/// there are none.
pub fn stabilizing(shape: &GrayShape, pl: &Placement, p: Vec2, r_avoid: f64, kappa2: f64) -> Vec2 {
    let disc = BlackDisc::of(shape, pl.to_cells(p), r_avoid / pl.cell);
    disc.pull(pl, p, kappa2)
}

/// [`stabilizing`] that remembers the last disc: the set of cells within
/// r_avoid of a robot changes only when the robot (in cell coordinates) has
/// moved as far as the nearest cell centre is from the disc's rim, so a robot
/// at rest or creeping is answered from the last sums. Bit for bit the same
/// force as [`stabilizing`]: the sums are the same integers and floats, added
/// in the same order. `shape_id` names the shape `shape` is (the brain's
/// target index).
pub fn stabilizing_memo(
    shape: &GrayShape,
    shape_id: usize,
    pl: &Placement,
    p: Vec2,
    r_avoid: f64,
    kappa2: f64,
    memo: &mut DiscMemo,
) -> Vec2 {
    let (q, r) = (pl.to_cells(p), r_avoid / pl.cell);
    match memo.last {
        Some((id, rb, ref d)) if id == shape_id && rb == r.to_bits() && d.holds_at(q, r) => {}
        _ => {
            memo.last = Some((shape_id, r.to_bits(), BlackDisc::of(shape, q, r)));
            memo.counted += 1;
        }
    }
    memo.last.as_ref().map_or(Vec2::zeros(), |(_, _, d)| d.pull(pl, p, kappa2))
}

/// The last [`BlackDisc`] a robot's f_stab counted, with the shape and radius
/// it was counted for.
#[derive(Clone, Debug, Default)]
pub struct DiscMemo {
    last: Option<(usize, u64, BlackDisc)>,
    counted: u64,
}

impl DiscMemo {
    /// How many times the cells were counted (the calls it could not answer).
    pub fn counted(&self) -> u64 {
        self.counted
    }
}

/// The black cells whose centres lie within `r` cells of `q`: how many, the
/// sums of their coordinates, and how far `q` may move before a cell centre
/// could cross the rim (a lower bound, in cells).
#[derive(Clone, Debug)]
struct BlackDisc {
    q: Vec2,
    m: u32,
    sx: f64,
    sy: f64,
    margin: f64,
}

impl BlackDisc {
    fn of(shape: &GrayShape, q: Vec2, r: f64) -> BlackDisc {
        let r2 = r * r;
        let (mut sx, mut sy, mut m) = (0.0, 0.0, 0u32);
        // The margin: the farthest cell centre inside and the nearest outside
        // (squared distances; the rim lies between them).
        let (mut in_d2, mut out_d2) = (None::<f64>, f64::INFINITY);
        // The shape's nearest rows beyond the disc's on either side: every
        // centre in them is at least the row's distance away.
        let last = shape.height as i64 - 1;
        for y in [ceil_i(q.y - r).saturating_sub(1).min(last), floor_i(q.y + r).saturating_add(1).max(0)] {
            if (0..=last).contains(&y) {
                out_d2 = out_d2.min((y as f64 - q.y).powi(2));
            }
        }
        let rows = span(q.y, r, shape.height);
        // Row by row: the cells of row y within the disc are an x interval.
        for y in rows {
            let dy2 = (y as f64 - q.y).powi(2);
            let half = (r2 - dy2).sqrt();
            let (mut lo, mut hi) = (ceil_i(q.x - half), floor_i(q.x + half));
            // The square root can round across a cell centre: settle the ends by
            // the same test the definition uses, d² ≤ r².
            let d2 = |x: i64| (x as f64 - q.x).powi(2) + dy2;
            let inside = |x: i64| d2(x) <= r2;
            while inside(lo - 1) {
                lo -= 1;
            }
            while lo <= hi && !inside(lo) {
                lo += 1;
            }
            while inside(hi + 1) {
                hi += 1;
            }
            while hi >= lo && !inside(hi) {
                hi -= 1;
            }
            if lo <= hi {
                // Distance along a row is convex: the ends are the centres
                // nearest the rim on either side of it.
                in_d2 = Some(in_d2.unwrap_or(0.0).max(d2(lo)).max(d2(hi)));
                out_d2 = out_d2.min(d2(lo - 1)).min(d2(hi + 1));
            } else {
                out_d2 = out_d2.min(d2(round_i(q.x)));
            }
            let (n, x) = shape.black_in_row(y, lo, hi);
            m += n;
            sx += x;
            sy += n as f64 * y as f64;
        }
        let margin = in_d2.map_or(f64::INFINITY, |d2| r - d2.sqrt()).min(out_d2.sqrt() - r);
        BlackDisc { q, m, sx, sy, margin }
    }

    /// Whether the disc of radius `r` around `q` holds the same cells. The
    /// slack covers the rounding (relative 1e-16) of the distances, the
    /// margin and the move, each at most about r + |q| + |q_then| cells.
    fn holds_at(&self, q: Vec2, r: f64) -> bool {
        let moved = (q - self.q).norm();
        let scale = 1.0 + r + q.x.abs() + q.y.abs() + self.q.x.abs() + self.q.y.abs();
        moved + 1e-9 * scale < self.margin
    }

    fn pull(&self, pl: &Placement, p: Vec2, kappa2: f64) -> Vec2 {
        if self.m == 0 {
            return Vec2::zeros();
        }
        let c = pl.to_world(Vec2::new(self.sx / self.m as f64, self.sy / self.m as f64));
        kappa2 * (c - p)
    }
}

/// f_avoid = −κ3 Σ ψ(‖p_j − p_i‖ / r_avoid) g_ij.
pub fn avoiding(p: Vec2, others: impl Iterator<Item = Vec2>, r_avoid: f64, kappa3: f64) -> Vec2 {
    let mut f = Vec2::zeros();
    for q in others {
        let d = q - p;
        let d2 = d.norm_squared();
        if d2 >= r_avoid * r_avoid || d2 == 0.0 {
            continue;
        }
        let dist = d2.sqrt();
        f -= kappa3 * psi(dist / r_avoid) / dist * d;
    }
    f
}

/// f_align = −Σ (v_i − v_j) + κ4 (v̂_c − v_i) + v̂̇_c.
pub fn aligning(v: Vec2, others: impl Iterator<Item = Vec2>, v_hat: Vec2, dv_hat: Vec2, kappa4: f64) -> Vec2 {
    let mut f = Vec2::zeros();
    for w in others {
        f -= v - w;
    }
    f + (kappa4 * (v_hat - v) + dv_hat)
}

/// The mean-shift exploration term (Sun et al., Nat. Commun. 2023, beyond this
/// paper's law): `gain` (m − p_i), m the mean of the *unoccupied* black cells
/// whose centres lie within `r_sense`, each weighted by ψ(d / r_sense). A cell
/// is occupied when it lies within `occupy` cells (Chebyshev) of a
/// neighbour's cell, as the authors mark it; the robot's own body does not
/// count. Zero when no cell qualifies. `scratch` is the occupancy window,
/// reused across calls.
#[allow(clippy::too_many_arguments)]
pub fn exploring(
    shape: &GrayShape,
    pl: &Placement,
    p: Vec2,
    others: impl Iterator<Item = Vec2>,
    r_sense: f64,
    occupy: i64,
    gain: f64,
    scratch: &mut Vec<bool>,
) -> Vec2 {
    let q = pl.to_cells(p);
    let r = r_sense / pl.cell;
    let (xs, ys) = (span(q.x, r, shape.width), span(q.y, r, shape.height));
    if xs.is_empty() || ys.is_empty() {
        return Vec2::zeros();
    }
    let (x0, y0) = (*xs.start(), *ys.start());
    let w = (xs.end() - x0 + 1) as usize;
    let h = (ys.end() - y0 + 1) as usize;
    scratch.clear();
    scratch.resize(w * h, false);
    for o in others {
        let (cx, cy) = pl.cell_of(o);
        let lx = (cx - occupy).max(x0);
        let hx = (cx + occupy).min(*xs.end());
        let ly = (cy - occupy).max(y0);
        let hy = (cy + occupy).min(*ys.end());
        for y in ly..=hy {
            for x in lx..=hx {
                scratch[(y - y0) as usize * w + (x - x0) as usize] = true;
            }
        }
    }
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for y in ys {
        let dy2 = (y as f64 - q.y).powi(2);
        for x in xs.clone() {
            if scratch[(y - y0) as usize * w + (x - x0) as usize]
                || shape.xi[y as usize * shape.width + x as usize] != 0.0
            {
                continue;
            }
            let d = ((x as f64 - q.x).powi(2) + dy2).sqrt();
            let k = psi(d / r);
            if k > 0.0 {
                sx += k * x as f64;
                sy += k * y as f64;
                sw += k;
            }
        }
    }
    if sw == 0.0 {
        return Vec2::zeros();
    }
    gain * (pl.to_world(Vec2::new(sx / sw, sy / sw)) - p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;

    fn shape(ascii: &str, h: u32) -> GrayShape {
        GrayShape::new(&BinaryGrid::parse_ascii(ascii).unwrap(), h)
    }

    /// Uniform draws in [0, 1) from a xorshift of `seed` (the tests' own, fixed).
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn psi_is_monotone_from_one_to_zero() {
        assert_eq!(psi(0.0), 1.0);
        assert!((psi(0.5) - 0.5).abs() < 1e-12);
        assert!(psi(1.0).abs() < 1e-12);
        assert_eq!(psi(1.5), 0.0);
        let mut last = 1.0;
        for i in 1..=100 {
            let v = psi(i as f64 / 100.0);
            assert!(v <= last);
            last = v;
        }
    }

    #[test]
    fn forming_points_into_the_shape_and_vanishes_on_black() {
        // A 3x3 black block; pose: ρ_cen at the origin, unit cells.
        let g = shape("###\n###\n###\n", 5);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        // Inside the gray ring to the right: pushed left (towards black).
        let f = forming(&g, &pl, Vec2::new(3.0, 0.0), 2.5, 30.0);
        assert!(f[0] < 0.0 && f[1].abs() < 1e-9, "{f:?}");
        // Outside the gray grid far up: pushed down at full strength 2κ1.
        let f = forming(&g, &pl, Vec2::new(0.0, 30.0), 2.5, 30.0);
        assert!(f[1] < 0.0 && (f[1] + 60.0).abs() < 1e-9, "{f:?}");
        // On a black cell: no force.
        assert_eq!(forming(&g, &pl, Vec2::new(0.4, 0.4), 2.5, 30.0), Vec2::zeros());
        // Rotated by 90°: the same gray field turns with the shape.
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), std::f64::consts::FRAC_PI_2, 1.0);
        let f = forming(&g, &pl, Vec2::new(0.0, 3.0), 2.5, 30.0);
        assert!(f[1] < 0.0 && f[0].abs() < 1e-9, "{f:?}");
    }

    #[test]
    fn darkest_cell_prefers_darker_then_nearer() {
        let g = shape("#####\n", 4);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        // Two cells below row: ξ = 2/4; darker cells within 2.5 are ξ=1/4 and 0.
        let xi = own_xi(&g, &pl, Vec2::new(0.0, -2.0));
        assert_eq!(xi, 0.5);
        let k = darkest_cell(&g, &pl, Vec2::new(0.0, -2.0), xi, 2.5).unwrap();
        assert_eq!(g.xi_at(k.0, k.1), 0.0);
        assert_eq!(k, g.centre, "straight up is the nearest black cell");
    }

    #[test]
    fn stabilizing_pulls_towards_black_cells_only_when_near() {
        let g = shape("###\n", 3);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        // Just above the bar: pulled down, the centroid of cells within 1.5.
        let f = stabilizing(&g, &pl, Vec2::new(0.0, 1.0), 1.5, 100.0);
        assert!(f[1] < 0.0 && f[0].abs() < 1e-9, "{f:?}");
        assert_eq!(stabilizing(&g, &pl, Vec2::new(0.0, 5.0), 1.5, 100.0), Vec2::zeros());
    }

    /// The row-interval sum equals the plain cell-by-cell definition.
    #[test]
    fn stabilizing_matches_the_cell_by_cell_sum() {
        let g = shape("..####..\n.######.\n########\n###..###\n##....##\n", 2);
        let pl = Placement::new(&g, Vec2::new(0.3, -0.2), 0.4, 0.45);
        for i in 0..200 {
            let p = Vec2::new(-3.0 + 0.031 * i as f64, -2.0 + 0.023 * i as f64);
            let q = pl.to_cells(p);
            let r = 1.5 / pl.cell;
            let (mut sx, mut sy, mut m) = (0.0, 0.0, 0);
            for y in 0..g.height as i64 {
                for x in 0..g.width as i64 {
                    if g.xi_at(x, y) == 0.0 && (x as f64 - q.x).powi(2) + (y as f64 - q.y).powi(2) <= r * r {
                        sx += x as f64;
                        sy += y as f64;
                        m += 1;
                    }
                }
            }
            let expect = if m == 0 {
                Vec2::zeros()
            } else {
                let c = pl.to_world(Vec2::new(sx / m as f64, sy / m as f64));
                Vec2::new(100.0 * (c.x - p.x), 100.0 * (c.y - p.y))
            };
            assert_eq!(stabilizing(&g, &pl, p, 1.5, 100.0), expect, "at {p:?}");
        }
    }

    /// The memo answers as the full count does, bit for bit, along walks of
    /// every step size (creeping, crossing the rim, jumping), over a change
    /// of radius and of shape; and it does skip the count when creeping.
    #[test]
    fn stabilizing_memo_is_the_full_count_bit_for_bit() {
        let shapes =
            [shape("..####..\n.######.\n########\n###..###\n##....##\n", 2), shape("#.#.#\n.#.#.\n#.#.#\n", 1)];
        let mut rng = uniform(0x9e37_79b9_7f4a_7c15u64);
        let mut memo = DiscMemo::default();
        let (mut calls, mut p) = (0u64, Vec2::new(0.1, 0.2));
        for walk in 0..60 {
            let id = walk % 2;
            let g = &shapes[id];
            let cell = [0.45, 0.2, 1.0, 2.2, 3.1][walk % 5];
            let pl = Placement::new(g, Vec2::new(0.3, -0.2), 0.4 + walk as f64, cell);
            let step = 10f64.powi(-(walk as i32 % 16));
            for _ in 0..400 {
                p = Vec2::new(p.x + step * (rng() - 0.5), p.y + step * (rng() - 0.5));
                if p.x.abs() > 6.0 || p.y.abs() > 6.0 {
                    p = Vec2::new(rng() * 4.0 - 2.0, rng() * 4.0 - 2.0);
                }
                if rng() < 0.01 {
                    // A jump far away (and the next step back near the shape).
                    p = Vec2::new((rng() - 0.5) * 1e7, (rng() - 0.5) * 1e7);
                }
                let want = stabilizing(g, &pl, p, 1.5, 100.0);
                let got = stabilizing_memo(g, id, &pl, p, 1.5, 100.0, &mut memo);
                assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "walk {walk} at {p:?}");
                calls += 1;
            }
        }
        assert!(memo.counted() < calls / 2, "counted {} of {calls}", memo.counted());
        assert!(memo.counted() > 60, "every change of shape or radius counts again: {}", memo.counted());
    }

    /// Far from the shape the margin is huge, and so is the rounding of
    /// the move: a jump back next to the shape must count again (found in
    /// review: the slack once scaled with r alone).
    #[test]
    fn stabilizing_memo_counts_again_after_a_jump_from_far_away() {
        let g = shape("#\n#\n#\n#\n#\n#\n", 1);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        let to = |q: [f64; 2]| pl.to_world(q.into());
        let mut memo = DiscMemo::default();
        for (far, near) in [(2f64.powi(56) + 16.0, 12.5), (1e6, 12.5), (-1e12, -5.5)] {
            let (pf, pn) = (to([1.0, far]), to([1.0, near]));
            assert_eq!(stabilizing_memo(&g, 0, &pl, pf, 7.0, 1.0, &mut memo), stabilizing(&g, &pl, pf, 7.0, 1.0));
            let want = stabilizing(&g, &pl, pn, 7.0, 1.0);
            assert_ne!(want, Vec2::zeros(), "the near point sees black cells");
            assert_eq!(stabilizing_memo(&g, 0, &pl, pn, 7.0, 1.0, &mut memo), want, "after {far}");
        }
    }

    /// The row search answers as the cell-by-cell scan does, ties included:
    /// random shapes and gray levels, points inside, on exact half cells
    /// (where distances tie), just outside and far away.
    #[test]
    fn darkest_cell_is_the_scan_cell_for_cell() {
        let mut rng = uniform(0x2545_f491_4f6c_dd1du64);
        let mut answered = 0;
        for case in 0..300 {
            let (w, h) = (2 + (rng() * 12.0) as usize, 2 + (rng() * 12.0) as usize);
            let ascii: String = (0..h)
                .map(|_| (0..w).map(|_| if rng() < 0.45 { '#' } else { '.' }).collect::<String>() + "\n")
                .collect();
            let Ok(grid) = BinaryGrid::parse_ascii(&ascii) else { continue };
            let g = GrayShape::new(&grid, 1 + (rng() * 4.0) as u32);
            let exact = case % 3 == 0;
            let (heading, cell) = if exact { (0.0, 1.0) } else { (rng() * 6.3, 0.2 + rng()) };
            let pl = Placement::new(&g, Vec2::new(rng() - 0.5, rng() - 0.5), heading, cell);
            for _ in 0..40 {
                let spread = [2.0, 10.0, 60.0, 1e9][(rng() * 4.0) as usize];
                let mut p = Vec2::new((rng() - 0.5) * spread, (rng() - 0.5) * spread);
                if exact {
                    p = p.map(|x| (x * 2.0).round() / 2.0) + pl.centre;
                }
                if rng() < 0.1 {
                    // Far above or below: every cell of a row rounds to the same distance.
                    p.y = if rng() < 0.5 { 1e9 } else { -1e9 };
                }
                let r_sense = 0.3 + rng() * 4.0;
                let own = own_xi(&g, &pl, p);
                for xi_i in [own, 1.0, (rng() * 4.0).floor() / 4.0] {
                    let want = darkest_cell_scan(&g, &pl, p, xi_i, r_sense);
                    assert_eq!(
                        darkest_cell(&g, &pl, p, xi_i, r_sense),
                        want,
                        "case {case} at {p:?}, xi {xi_i}\n{ascii}"
                    );
                    answered += want.is_some() as usize;
                }
            }
        }
        assert!(answered > 10_000, "{answered} answers");
    }

    #[test]
    fn avoiding_pushes_away_within_r_avoid() {
        let f = avoiding(Vec2::zeros(), [Vec2::new(1.0, 0.0), Vec2::new(0.0, 2.0)].into_iter(), 1.5, 80.0);
        assert!(f[0] < 0.0 && f[1] == 0.0, "{f:?}");
        assert!((f[0] + 80.0 * psi(1.0 / 1.5)).abs() < 1e-12);
    }

    #[test]
    fn aligning_matches_neighbours_and_the_formation() {
        let f = aligning(Vec2::new(1.0, 0.0), [Vec2::zeros()].into_iter(), Vec2::zeros(), Vec2::zeros(), 1.0);
        assert_eq!(f, Vec2::new(-2.0, 0.0));
        let f = aligning(Vec2::zeros(), std::iter::empty(), Vec2::new(0.5, 0.0), Vec2::new(0.0, 0.1), 2.0);
        assert_eq!(f, Vec2::new(1.0, 0.1));
    }

    #[test]
    fn exploring_pulls_towards_unoccupied_black_cells() {
        let g = shape("#########\n#########\n#########\n", 2);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        let mut scratch = Vec::new();
        // Nobody around, in the middle of a symmetric bar: no pull.
        let f = exploring(&g, &pl, Vec2::new(0.0, 0.0), std::iter::empty(), 2.5, 1, 5.0, &mut scratch);
        assert!(f[0].abs() < 1e-9 && f[1].abs() < 1e-9, "{f:?}");
        // A neighbour on the left occupies cells there: pulled right.
        let left = || std::iter::once(Vec2::new(-2.0, 0.0));
        let f = exploring(&g, &pl, Vec2::new(0.0, 0.0), left(), 2.5, 1, 5.0, &mut scratch);
        assert!(f[0] > 0.0 && f[1].abs() < 1e-9, "{f:?}");
        // Every cell in range occupied: nothing to explore.
        let all = (-3..=3).map(|x| Vec2::new(x as f64, 0.0));
        assert_eq!(exploring(&g, &pl, Vec2::new(0.0, 0.0), all, 2.5, 1, 5.0, &mut scratch), Vec2::zeros());
        // Zero gain: zero term.
        assert_eq!(exploring(&g, &pl, Vec2::new(0.0, 0.0), left(), 2.5, 1, 0.0, &mut scratch), Vec2::zeros());
    }
}
