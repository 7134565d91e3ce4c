//! The mean-shift law's terms, each a velocity command (m/s), as the authors'
//! Matlab code (WindyLab/Shape-assembly-code) computes them; the brain sums
//! them and turns the sum into an acceleration.
//!
//! Distances between a robot and cells are measured in cell units from the
//! robot's continuous cell coordinates to cell centres: the same order as the
//! authors' world distances, which are these times l_cell.

use crate::forces::{darkest_cell, psi, unit};
use crate::gray::{GrayShape, Placement};
use std::ops::RangeInclusive;
use swarm_core::Vec2;

/// The square window of `radius` cells (Chebyshev) around cell `c`, clipped to
/// the grid; `None` when it misses the grid. Saturating: a robot placed
/// absurdly far away has a saturated cell, not an overflow.
fn window(shape: &GrayShape, c: (i64, i64), radius: i64) -> Option<(RangeInclusive<i64>, RangeInclusive<i64>)> {
    let span = |c: i64, len: usize| c.saturating_sub(radius).max(0)..=c.saturating_add(radius).min(len as i64 - 1);
    let (xs, ys) = (span(c.0, shape.width), span(c.1, shape.height));
    if xs.is_empty() || ys.is_empty() { None } else { Some((xs, ys)) }
}

/// Where shape-entering heads (`Fcn_CalEnteringCmd.m`), in cell coordinates.
/// On a gray cell (0 < ξ_i < 1): the *nearest* cell strictly darker than the
/// robot's own within `reach` cells (Chebyshev) of it; the authors take
/// reach = ⌈v_max Δt / l_cell⌉ + 3, a step's travel and a margin. On a white
/// cell or outside the grid (ξ_i = 1): the nearest gray cell, as
/// [`darkest_cell`] finds it from outside. `None` on black or when nothing
/// qualifies.
pub fn entering_target(shape: &GrayShape, pl: &Placement, p: Vec2, reach: i64) -> Option<(i64, i64)> {
    let c = pl.cell_of(p);
    let xi_i = shape.xi_at(c.0, c.1);
    if xi_i == 0.0 {
        return None;
    }
    if xi_i >= 1.0 {
        return darkest_cell(shape, pl, p, 1.0, 0.0);
    }
    let q = pl.to_cells(p);
    let (xs, ys) = window(shape, c, reach)?;
    let mut best: Option<((i64, i64), f64)> = None;
    for y in ys {
        let dy2 = (y as f64 - q.y).powi(2);
        for x in xs.clone() {
            if shape.xi[y as usize * shape.width + x as usize] >= xi_i {
                continue;
            }
            let d2 = (x as f64 - q.x).powi(2) + dy2;
            if best.is_none_or(|(_, bd)| d2 < bd) {
                best = Some(((x, y), d2));
            }
        }
    }
    best.map(|b| b.0)
}

/// Shape-entering: `gain` ξ_i towards [`entering_target`], full strength from
/// outside, fading to zero on black. The authors add the formation's
/// velocity; the shape here stands still, so that is zero.
pub fn entering(shape: &GrayShape, pl: &Placement, p: Vec2, reach: i64, gain: f64) -> Vec2 {
    let Some(k) = entering_target(shape, pl, p, reach) else {
        return Vec2::zeros();
    };
    let c = pl.cell_of(p);
    let g = unit(pl.to_world(Vec2::new(k.0 as f64, k.1 as f64)) - p);
    gain * shape.xi_at(c.0, c.1) * g
}

/// The two mean points of exploration (`Fcn_CalExplorationCmd.m`), world
/// positions; `None` where no cell carries weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanPoints {
    /// Of every black cell in the window (`GetMeanPointFill`).
    pub fill: Option<Vec2>,
    /// Of the black cells no neighbour occupies (`GetMeanPointExpl`): the
    /// mean shift towards free space.
    pub explore: Option<Vec2>,
}

/// The ψ-weighted means of the black cells in the square window of `sense`
/// cells around the robot's cell, weight ψ(d / sense), d the distance to the
/// cell centre (so the window's corners weigh nothing); the authors take
/// sense = ⌈r_sense / l_cell⌉. A cell is occupied when it lies within
/// `occupy` cells (Chebyshev) of a neighbour's cell; the robot's own body
/// occupies nothing. `scratch` holds the window's occupancy, reused.
pub fn mean_points(
    shape: &GrayShape,
    pl: &Placement,
    p: Vec2,
    others: impl Iterator<Item = Vec2>,
    sense: i64,
    occupy: i64,
    scratch: &mut Vec<bool>,
) -> MeanPoints {
    let none = MeanPoints { fill: None, explore: None };
    let Some((xs, ys)) = window(shape, pl.cell_of(p), sense) else {
        return none;
    };
    let (x0, y0) = (*xs.start(), *ys.start());
    let w = (xs.end() - x0 + 1) as usize;
    scratch.clear();
    scratch.resize(w * (ys.end() - y0 + 1) as usize, false);
    for o in others {
        let (cx, cy) = pl.cell_of(o);
        for y in cy.saturating_sub(occupy).max(y0)..=cy.saturating_add(occupy).min(*ys.end()) {
            for x in cx.saturating_sub(occupy).max(x0)..=cx.saturating_add(occupy).min(*xs.end()) {
                scratch[(y - y0) as usize * w + (x - x0) as usize] = true;
            }
        }
    }
    let q = pl.to_cells(p);
    let r2 = (sense * sense) as f64;
    let (mut fill, mut free) = ([0.0; 3], [0.0; 3]);
    for y in ys {
        let dy2 = (y as f64 - q.y).powi(2);
        for x in xs.clone() {
            let d2 = (x as f64 - q.x).powi(2) + dy2;
            // Beyond the disc ψ is 0: skip its cosine (a fifth of the window).
            if d2 >= r2 || shape.xi[y as usize * shape.width + x as usize] != 0.0 {
                continue;
            }
            let k = psi(d2.sqrt() / sense as f64);
            if k == 0.0 {
                continue;
            }
            let add = |s: &mut [f64; 3]| {
                s[0] += k * x as f64;
                s[1] += k * y as f64;
                s[2] += k;
            };
            add(&mut fill);
            if !scratch[(y - y0) as usize * w + (x - x0) as usize] {
                add(&mut free);
            }
        }
    }
    let mean = |s: [f64; 3]| (s[2] > 0.0).then(|| pl.to_world(Vec2::new(s[0] / s[2], s[1] / s[2])));
    MeanPoints { fill: mean(fill), explore: mean(free) }
}

/// `gain` (m − p): a proportional pull towards a mean point; zero without one.
pub fn towards(m: Option<Vec2>, p: Vec2, gain: f64) -> Vec2 {
    m.map_or(Vec2::zeros(), |m| gain * (m - p))
}

/// Repulsion (`CalAvoidanceCmd`): `gain` Σ (r_avoid − d)/d along the unit
/// vector away from each neighbour closer than r_avoid (a coincident one has
/// no direction and is skipped).
pub fn repelling(p: Vec2, others: impl Iterator<Item = Vec2>, r_avoid: f64, gain: f64) -> Vec2 {
    let mut f = Vec2::zeros();
    for o in others {
        let d = p - o;
        let dist = d.norm();
        if dist >= r_avoid || dist == 0.0 {
            continue;
        }
        f += gain * (r_avoid - dist) / (dist * dist) * d;
    }
    f
}

/// Velocity consensus (`CalConsensusCmd`): `gain` (mean of the neighbours'
/// velocities − v_i); zero without neighbours.
pub fn consensus(v: Vec2, others: impl Iterator<Item = Vec2>, gain: f64) -> Vec2 {
    let (mut s, mut n) = (Vec2::zeros(), 0usize);
    for w in others {
        s += w - v;
        n += 1;
    }
    if n == 0 {
        return Vec2::zeros();
    }
    gain * s / n as f64
}

/// The command's speed limited to `max_speed`, direction kept
/// (`UpdateRobotMotion`'s clamp at v_max).
pub fn clamp_speed(u: Vec2, max_speed: f64) -> Vec2 {
    let n = u.norm();
    if n > max_speed { u * max_speed / n } else { u }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;

    fn shape(ascii: &str, h: u32) -> GrayShape {
        GrayShape::new(&BinaryGrid::parse_ascii(ascii).unwrap(), h)
    }

    /// A 5-cell bar padded by 2 gray levels; ρ_cen at the origin, unit cells,
    /// so world and cell coordinates differ by ρ_cen only.
    fn bar() -> (GrayShape, Placement) {
        let g = shape("#####\n", 2);
        let pl = Placement::new(&g, Vec2::new(0.0, 0.0), 0.0, 1.0);
        (g, pl)
    }

    #[test]
    fn entering_heads_for_the_nearest_darker_cell_at_strength_xi() {
        let (g, pl) = bar();
        // One cell above the bar's middle: ξ = 1/2; the nearest darker cell
        // is straight below, so the command is 10 · 1/2 straight down.
        assert_eq!(entering_target(&g, &pl, Vec2::new(0.0, 1.0), 4), Some((g.centre.0, g.centre.1)));
        let u = entering(&g, &pl, Vec2::new(0.0, 1.0), 4, 10.0);
        assert!(u[0].abs() < 1e-12 && (u[1] + 5.0).abs() < 1e-12, "{u:?}");
        // Just left of that cell's centre: still that cell (nearest), so
        // the direction tilts right: (0.2, -1) normalised.
        let u = entering(&g, &pl, Vec2::new(-0.2, 1.0), 4, 10.0);
        let n = (0.04f64 + 1.0).sqrt();
        assert!((u[0] - 5.0 * 0.2 / n).abs() < 1e-12 && (u[1] + 5.0 / n).abs() < 1e-12, "{u:?}");
        // Beyond the padding (ξ = 1): the nearest gray cell, at full gain.
        let u = entering(&g, &pl, Vec2::new(0.0, 6.0), 4, 10.0);
        assert!(u[0].abs() < 1e-12 && (u[1] + 10.0).abs() < 1e-12, "{u:?}");
        // On black: nothing, whatever the gain.
        assert_eq!(entering(&g, &pl, Vec2::new(1.0, 0.0), 4, 10.0), Vec2::zeros());
        // A reach of 0 sees only the robot's own cell: nothing darker.
        assert_eq!(entering_target(&g, &pl, Vec2::new(0.0, 1.0), 0), None);
    }

    #[test]
    fn the_fill_point_is_the_weighted_mean_of_the_black_cells() {
        let (g, pl) = bar();
        let mut scratch = Vec::new();
        // On the bar's middle cell with a window of 2 cells: black cells at
        // x = -2..=2 (world), weights ψ(|x|/2) = 0, 1/2, 1, 1/2, 0: mean 0.
        let m = mean_points(&g, &pl, Vec2::new(0.0, 0.0), std::iter::empty(), 2, 1, &mut scratch);
        let f = m.fill.unwrap();
        assert!(f[0].abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
        assert_eq!(m.fill, m.explore, "nobody near: every black cell is free");
        // On the second cell (x = 1): cells x = 0, 1, 2 weigh 1/2, 1, 1/2
        // (x = -1 and 3 at distance 2 weigh 0; x = 3 is gray anyway).
        let f = mean_points(&g, &pl, Vec2::new(1.0, 0.0), std::iter::empty(), 2, 1, &mut scratch).fill.unwrap();
        assert!((f[0] - 1.0).abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
        // One cell above the end (x = 2, y = 1): cells x = 1, 2 of the bar
        // at distances √2 and 1: ψ(√2/2) = (1 + cos(π/√2))/2, ψ(1/2) = 1/2.
        let f = mean_points(&g, &pl, Vec2::new(2.0, 1.0), std::iter::empty(), 2, 1, &mut scratch).fill.unwrap();
        let a = (1.0 + (std::f64::consts::PI / 2f64.sqrt()).cos()) / 2.0;
        assert!((f[0] - (a * 1.0 + 0.5 * 2.0) / (a + 0.5)).abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
        assert!((towards(Some(f), Vec2::new(2.0, 1.0), 5.0).y + 5.0).abs() < 1e-12);
        assert_eq!(towards(None, Vec2::new(2.0, 1.0), 5.0), Vec2::zeros());
    }

    #[test]
    fn the_explore_point_leaves_out_what_neighbours_occupy() {
        let (g, pl) = bar();
        let mut scratch = Vec::new();
        // A neighbour on the left end occupies x = -2..=-1 (±1 cell): of the
        // window around x = 0 only x = 0 (weight 1) and x = 1 (1/2) are free.
        let m = mean_points(&g, &pl, Vec2::new(0.0, 0.0), std::iter::once(Vec2::new(-2.0, 0.0)), 2, 1, &mut scratch);
        let e = m.explore.unwrap();
        assert!((e[0] - 0.5 / 1.5).abs() < 1e-12 && e[1].abs() < 1e-12, "{e:?}");
        assert!(m.fill.unwrap()[0].abs() < 1e-12, "occupancy does not move the fill point");
        // Neighbours on both sides occupy everything: no explore point.
        let both = [Vec2::new(-1.0, 0.0), Vec2::new(1.0, 0.0)];
        let m = mean_points(&g, &pl, Vec2::new(0.0, 0.0), both.into_iter(), 2, 1, &mut scratch);
        assert_eq!(m.explore, None);
        assert!(m.fill.is_some());
        // Far from the grid: neither.
        let m = mean_points(&g, &pl, Vec2::new(40.0, 40.0), std::iter::empty(), 2, 1, &mut scratch);
        assert_eq!(m, MeanPoints { fill: None, explore: None });
    }

    #[test]
    fn repulsion_and_consensus_as_the_authors_write_them() {
        // A neighbour 0.5 m to the right, r_avoid 1.5: (1.5 − 0.5)/0.5 = 2,
        // times 25, pointing left; one at 2 m is out of range.
        let v = |x: f64, y: f64| Vec2::new(x, y);
        let u = repelling(Vec2::zeros(), [v(0.5, 0.0), v(0.0, 2.0)].into_iter(), 1.5, 25.0);
        assert_eq!(u, v(-50.0, 0.0));
        assert_eq!(repelling(Vec2::zeros(), std::iter::once(Vec2::zeros()), 1.5, 25.0), Vec2::zeros());
        // Neighbours at (1, 0) and (0, 1) m/s, own (1, 1): mean − own = (-0.5, -0.5).
        assert_eq!(consensus(v(1.0, 1.0), [v(1.0, 0.0), v(0.0, 1.0)].into_iter(), 2.0), v(-1.0, -1.0));
        assert_eq!(consensus(v(1.0, 1.0), std::iter::empty(), 2.0), Vec2::zeros());
        assert_eq!(clamp_speed(v(3.0, 4.0), 2.5), v(1.5, 2.0));
        assert_eq!(clamp_speed(v(0.3, 0.4), 2.5), v(0.3, 0.4));
    }
}
