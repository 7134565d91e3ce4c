//! The central planner's one step: n goal points spread evenly over the
//! shape's black cells, then the assignment of robots to goals with the
//! least sum of squared distances. Pure and deterministic: the same shape,
//! pose and robots give the same goals to the bit, whoever runs it.
//!
//! Goals: a farthest-point start (the cell at ρ_cen, then again and again
//! the black cell farthest from every goal so far, first in row order on a
//! tie), then [`LLOYD_ITERATIONS`] Lloyd iterations over the black cells'
//! centres (each cell to its nearest goal, each goal to its cells' mean),
//! each mean snapped to the nearest cell of its own cluster: a goal is
//! always a black cell's centre, and no two are the same cell. All of it in
//! cell coordinates, mapped to the world by [`Placement::to_world`] at the
//! cell size of eq. (1) for the robots planned for.
//!
//! Assignment: the Hungarian method (`pathfinding`'s `kuhn_munkres_min`) on
//! i64 costs, the squared distance in mm² rounded (at most [`MAX_COST`]).

use crate::gray::{GrayShape, Placement};
use pathfinding::prelude::{Matrix, kuhn_munkres_min};
use swarm_core::Vec2;

/// Lloyd iterations after the farthest-point start.
pub const LLOYD_ITERATIONS: usize = 8;

/// The cost of one pairing is capped here (10⁹ m², in mm²), so that a sum
/// over [`crate::params::assignment::MAX_PLANNED`] robots stays far inside an i64.
pub const MAX_COST: i64 = 1_000_000_000_000_000;

/// The shape and where it stands: what the planner is told.
#[derive(Clone, Copy, Debug)]
pub struct Target<'a> {
    pub shape: &'a GrayShape,
    /// Where ρ_cen is in the world, m.
    pub centre: Vec2,
    /// The shape's heading, rad.
    pub heading: f64,
    /// r_avoid, m (the cell size of eq. (1) follows from it).
    pub r_avoid: f64,
}

/// The black cells of `shape` in row order (x fastest), as cell coordinates.
pub fn black_cells(shape: &GrayShape) -> Vec<Vec2> {
    let mut cells = Vec::with_capacity(shape.n_cell);
    for y in 0..shape.height {
        for x in 0..shape.width {
            if shape.xi[y * shape.width + x] == 0.0 {
                cells.push(Vec2::new(x as f64, y as f64));
            }
        }
    }
    cells
}

#[inline]
fn d2(a: Vec2, b: Vec2) -> f64 {
    (a - b).norm_squared()
}

/// The index of the point of `among` nearest `q` (the first on a tie).
fn nearest(q: Vec2, among: impl Iterator<Item = Vec2>) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, c) in among.enumerate() {
        let d = d2(q, c);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// `k` indices into `cells`: the cell nearest `start`, then each time the
/// cell farthest from those chosen (the first on a tie).
fn farthest_points(cells: &[Vec2], start: Vec2, k: usize) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(k);
    if k == 0 || cells.is_empty() {
        return chosen;
    }
    let first = nearest(start, cells.iter().copied());
    let mut gap: Vec<f64> = cells.iter().map(|c| d2(*c, cells[first])).collect();
    chosen.push(first);
    while chosen.len() < k.min(cells.len()) {
        let mut far = (0, -1.0);
        for (i, &g) in gap.iter().enumerate() {
            if g > far.1 {
                far = (i, g);
            }
        }
        chosen.push(far.0);
        let c = cells[far.0];
        for (g, q) in gap.iter_mut().zip(cells) {
            *g = g.min(d2(*q, c));
        }
    }
    chosen
}

/// One Lloyd iteration: every cell to its nearest goal, each goal moved to
/// the cell of its own cluster nearest the cluster's mean. `goals` are
/// indices into `cells`; `owner` is scratch. Returns whether a goal moved.
fn lloyd(cells: &[Vec2], goals: &mut [usize], owner: &mut Vec<usize>) -> bool {
    owner.clear();
    owner.extend(cells.iter().map(|c| nearest(*c, goals.iter().map(|&g| cells[g]))));
    // Per goal: the sum of its cells and how many they are.
    let mut sum = vec![(Vec2::zeros(), 0.0); goals.len()];
    for (c, &o) in cells.iter().zip(owner.iter()) {
        sum[o] = (sum[o].0 + c, sum[o].1 + 1.0);
    }
    let mut snap = vec![(usize::MAX, f64::INFINITY); goals.len()];
    for (i, (c, &o)) in cells.iter().zip(owner.iter()).enumerate() {
        let d = d2(*c, sum[o].0 / sum[o].1);
        if d < snap[o].1 {
            snap[o] = (i, d);
        }
    }
    let mut moved = false;
    for (g, s) in goals.iter_mut().zip(snap) {
        // A goal's own cell is in its cluster (distance 0 to itself, and
        // goals are distinct cells), so every cluster has a cell.
        if s.0 != usize::MAX && s.0 != *g {
            *g = s.0;
            moved = true;
        }
    }
    moved
}

/// `k` goal points over the black cells of the shape, in cell coordinates:
/// distinct black cells' centres, spread evenly (at most one per cell, so
/// at most `n_cell`).
pub fn goal_cells(shape: &GrayShape, k: usize) -> Vec<Vec2> {
    let cells = black_cells(shape);
    let start = Vec2::new(shape.centre.0 as f64, shape.centre.1 as f64);
    let mut goals = farthest_points(&cells, start, k);
    let mut owner = Vec::new();
    for _ in 0..LLOYD_ITERATIONS {
        if !lloyd(&cells, &mut goals, &mut owner) {
            break;
        }
    }
    goals.into_iter().map(|g| cells[g]).collect()
}

/// The cost of sending a robot at `p` to `goal`: the squared distance in
/// mm², rounded, capped at [`MAX_COST`] (a NaN costs the cap too).
pub fn cost(p: Vec2, goal: Vec2) -> i64 {
    let mm2 = (d2(p, goal) * 1e6).round();
    if mm2 < MAX_COST as f64 { mm2 as i64 } else { MAX_COST }
}

/// The assignment with the least total [`cost`]: for each robot (in the
/// order given) the index of its goal, `None` when there are more robots
/// than goals and it gets none.
pub fn assign(robots: &[Vec2], goals: &[Vec2]) -> Vec<Option<usize>> {
    let mut out = vec![None; robots.len()];
    if robots.is_empty() || goals.is_empty() {
        return out;
    }
    // kuhn_munkres wants no more rows than columns: the fewer side are rows.
    if robots.len() <= goals.len() {
        let m = Matrix::from_fn(robots.len(), goals.len(), |(r, g)| cost(robots[r], goals[g]));
        for (r, g) in kuhn_munkres_min(&m).1.into_iter().enumerate() {
            out[r] = Some(g);
        }
    } else {
        let m = Matrix::from_fn(goals.len(), robots.len(), |(g, r)| cost(robots[r], goals[g]));
        for (g, r) in kuhn_munkres_min(&m).1.into_iter().enumerate() {
            out[r] = Some(g);
        }
    }
    out
}

/// The whole step: goals for the robots at `robots` (one per robot, or one
/// per black cell when there are more robots than cells), placed in the
/// world at the cell size for `robots.len()`, and each robot's goal (in the
/// order given; `None`: no goal left for it).
pub fn plan(target: &Target, robots: &[Vec2]) -> Vec<Option<Vec2>> {
    let n = robots.len();
    if n == 0 {
        return Vec::new();
    }
    let cell = target.shape.cell_size(n, target.r_avoid);
    let pl = Placement::new(target.shape, target.centre, target.heading, cell);
    let goals: Vec<Vec2> = goal_cells(target.shape, n).into_iter().map(|q| pl.to_world(q)).collect();
    assign(robots, &goals).into_iter().map(|g| g.map(|g| goals[g])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;

    fn shape(ascii: &str) -> GrayShape {
        GrayShape::new(&BinaryGrid::parse_ascii(ascii).unwrap(), 2)
    }

    /// An L of 5 × 5 cells less a 3 × 3 corner: 16 black cells.
    const ELL: &str = "#####\n#####\n##...\n##...\n##...\n";

    #[test]
    fn goals_are_distinct_black_cells_spread_over_the_shape() {
        let g = shape(ELL);
        assert_eq!(black_cells(&g).len(), 16);
        for k in [1, 4, 9, 16] {
            let goals = goal_cells(&g, k);
            assert_eq!(goals.len(), k);
            for (i, q) in goals.iter().enumerate() {
                assert_eq!(g.xi_at(q[0] as i64, q[1] as i64), 0.0, "goal {q:?} is black");
                assert!(goals[..i].iter().all(|o| o != q), "goal {q:?} is taken twice");
            }
        }
        // More goals than cells: one per cell, no more.
        assert_eq!(goal_cells(&g, 40).len(), 16);
        // Spread: 4 goals on the L leave no black cell farther than 2 cells
        // from a goal (clumped ones would leave an arm's end uncovered), and
        // no two goals share an edge.
        let (reach, gap) = spread(&g, &goal_cells(&g, 4));
        assert!(reach <= 2.0 + 1e-9 && gap >= 2f64.sqrt() - 1e-9, "{reach} {gap}");
        // 25 goals on a 20 × 20 square: about a 4-cell lattice (a square
        // cell of 16 cells each has a covering radius of 2.83).
        let square = shape(&"####################\n".repeat(20));
        let (reach, gap) = spread(&square, &goal_cells(&square, 25));
        assert!(reach <= 3.6 && gap >= 3.0, "{reach} {gap}");
    }

    /// The farthest a black cell is from its nearest goal, and the least
    /// distance between two goals, in cells.
    fn spread(g: &GrayShape, goals: &[Vec2]) -> (f64, f64) {
        let near = |c: Vec2, among: &[Vec2]| among.iter().map(|q| d2(c, *q)).fold(f64::MAX, f64::min);
        let reach = black_cells(g).into_iter().map(|c| near(c, goals)).fold(0.0, f64::max).sqrt();
        let gap = (1..goals.len()).map(|i| near(goals[i], &goals[..i])).fold(f64::MAX, f64::min).sqrt();
        (reach, gap)
    }

    /// Every permutation's total cost, the least of them.
    fn brute_force(robots: &[Vec2], goals: &[Vec2]) -> i64 {
        fn go(r: usize, robots: &[Vec2], goals: &[Vec2], used: &mut Vec<bool>) -> i64 {
            if r == robots.len() {
                return 0;
            }
            let mut best = i64::MAX;
            for g in 0..goals.len() {
                if !used[g] {
                    used[g] = true;
                    best = best.min(cost(robots[r], goals[g]) + go(r + 1, robots, goals, used));
                    used[g] = false;
                }
            }
            best
        }
        go(0, robots, goals, &mut vec![false; goals.len()])
    }

    #[test]
    fn the_assignment_is_optimal_against_brute_force() {
        // Deterministic pseudo-random points (a small LCG).
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 10.0 - 5.0
        };
        for case in 0..20 {
            let (nr, ng) = (2 + case % 5, 2 + (case * 3) % 5);
            let robots: Vec<Vec2> = (0..nr).map(|_| Vec2::from([next(), next()])).collect();
            let goals: Vec<Vec2> = (0..ng).map(|_| Vec2::from([next(), next()])).collect();
            let got = assign(&robots, &goals);
            let given: Vec<usize> = got.iter().flatten().copied().collect();
            assert_eq!(given.len(), nr.min(ng), "every robot a goal, or every goal a robot");
            assert!(given.iter().enumerate().all(|(i, g)| !given[..i].contains(g)), "a goal given twice");
            let total: i64 = got.iter().zip(&robots).filter_map(|(g, p)| g.map(|g| cost(*p, goals[g]))).sum();
            let best = if nr <= ng { brute_force(&robots, &goals) } else { brute_force(&goals, &robots) };
            assert_eq!(total, best, "case {case}: {nr} robots, {ng} goals");
        }
    }

    #[test]
    fn a_plan_is_deterministic_and_in_the_shape_where_it_stands() {
        let g = shape(ELL);
        let t = Target { shape: &g, centre: Vec2::new(10.0, -3.0), heading: 0.7, r_avoid: 1.5 };
        let robots: Vec<Vec2> = (0..9).map(|i| Vec2::new(i as f64 * 0.8, 2.0 - i as f64 * 0.3)).collect();
        let a = plan(&t, &robots);
        let b = plan(&t, &robots);
        let bits = |v: &[Option<Vec2>]| v.iter().map(|g| g.map(|g| g.map(f64::to_bits))).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        let pl = Placement::new(&g, t.centre, t.heading, g.cell_size(9, 1.5));
        for goal in a.iter().map(|g| g.unwrap()) {
            let c = pl.cell_of(goal);
            assert_eq!(g.xi_at(c.0, c.1), 0.0, "{goal:?} lies in a black cell");
        }
        // 20 robots on 16 cells: 16 get a goal, 4 none.
        let many: Vec<Vec2> = (0..20).map(|i| Vec2::new(i as f64, 0.0)).collect();
        assert_eq!(plan(&t, &many).iter().filter(|g| g.is_some()).count(), 16);
        assert!(plan(&t, &[]).is_empty());
    }

    #[test]
    fn absurd_distances_cost_the_cap_not_an_overflow() {
        assert_eq!(cost(Vec2::zeros(), Vec2::new(3.0, 4.0)), 25_000_000);
        assert_eq!(cost(Vec2::zeros(), Vec2::new(1e300, 0.0)), MAX_COST);
        assert_eq!(cost(Vec2::new(f64::NAN, 0.0), Vec2::zeros()), MAX_COST);
    }
}
