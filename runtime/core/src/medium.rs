//! The medium: who senses whom. From ground-truth positions it builds, for each
//! robot, the anonymous set of robots within `r_sense`, through a uniform grid of
//! cell size `r_sense` (O(n·k) queries, k = neighbours).

use crate::Vec2;
use crate::message::{Broadcast, Neighbour};
use crate::world::World;

/// Spatial index over the live bodies of a world, rebuilt every tick: a dense
/// grid over their bounding box, cells of at least `r_sense` (larger when the
/// swarm is spread so thin that the grid would outgrow the swarm).
#[derive(Clone, Debug)]
pub struct Medium {
    r_sense: f64,
    max_neighbours: usize,
    cell: f64,
    origin: Vec2,
    width: usize,
    height: usize,
    /// Bodies of cell c are `order[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    order: Vec<u32>,
    scratch: Vec<(f64, u32)>,
    /// `index`'s buffers, kept across ticks: the tick path allocates nothing
    /// in steady state (`tests/no_alloc.rs`).
    cell_ids: Vec<(usize, u32)>,
    fill: Vec<u32>,
}

impl Medium {
    /// `max_neighbours` is the capacity of a sense message; the nearest that
    /// many are kept and the rest counted as overflow.
    pub fn new(r_sense: f64, max_neighbours: usize) -> Medium {
        Medium {
            r_sense,
            max_neighbours,
            cell: r_sense,
            origin: Vec2::zeros(),
            width: 0,
            height: 0,
            start: Vec::new(),
            order: Vec::new(),
            scratch: Vec::new(),
            cell_ids: Vec::new(),
            fill: Vec::new(),
        }
    }

    pub fn r_sense(&self) -> f64 {
        self.r_sense
    }

    #[inline]
    fn cell_of(&self, p: Vec2) -> (usize, usize) {
        let c = (p - self.origin) / self.cell;
        ((c.x as usize).min(self.width - 1), (c.y as usize).min(self.height - 1))
    }

    /// Rebuilds the index from the live bodies' positions (counting sort).
    pub fn index(&mut self, world: &World) {
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        let mut live = 0usize;
        for (i, p) in world.position.iter().enumerate() {
            if world.alive[i] && finite(p) {
                live += 1;
                lo = lo.zip_map(p, f64::min);
                hi = hi.zip_map(p, f64::max);
            }
        }
        if live == 0 {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        let cap = (16 * live + 1024) as f64;
        let mut cell = self.r_sense;
        let extent = hi - lo;
        while (extent.x / cell + 1.0) * (extent.y / cell + 1.0) > cap {
            cell *= 2.0;
        }
        self.cell = cell;
        self.origin = lo;
        self.width = (extent.x / cell) as usize + 1;
        self.height = (extent.y / cell) as usize + 1;
        let cells = self.width * self.height;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        let mut cell_ids = std::mem::take(&mut self.cell_ids);
        cell_ids.clear();
        for (i, p) in world.position.iter().enumerate() {
            if world.alive[i] && finite(p) {
                let (x, y) = self.cell_of(*p);
                let c = y * self.width + x;
                self.start[c + 1] += 1;
                cell_ids.push((c, i as u32));
            }
        }
        for c in 0..cells {
            self.start[c + 1] += self.start[c];
        }
        self.order.clear();
        self.order.resize(cell_ids.len(), 0);
        self.fill.clone_from(&self.start);
        for &(c, i) in &cell_ids {
            self.order[self.fill[c] as usize] = i;
            self.fill[c] += 1;
        }
        self.cell_ids = cell_ids;
        // Within a cell, order by position, so that the order a robot's
        // neighbours come in says where they are, never who they are.
        let pos = &world.position;
        for c in 0..cells {
            let cell = &mut self.order[self.start[c] as usize..self.start[c + 1] as usize];
            if cell.len() > 1 {
                cell.sort_unstable_by(|&a, &b| by_position(&pos[a as usize], &pos[b as usize]));
            }
        }
    }

    /// The live bodies within `r_sense` of `slot` (excluding itself), as
    /// `(slot, squared distance)`, at most `max_neighbours` (the nearest; the
    /// rest are cut off and counted in the return value). They come in an
    /// order given by positions alone (grid cell, then x, then y), never by
    /// slot: deterministic, and it names no one.
    pub fn near(&mut self, world: &World, slot: usize, out: &mut Vec<(usize, f64)>) -> usize {
        out.clear();
        self.scratch.clear();
        let p = world.position[slot];
        if !finite(&p) || self.width == 0 {
            return 0;
        }
        let (cx, cy) = self.cell_of(p);
        let r2 = self.r_sense * self.r_sense;
        for y in cy.saturating_sub(1)..=(cy + 1).min(self.height - 1) {
            let row = y * self.width;
            let (a, b) = (row + cx.saturating_sub(1), row + (cx + 1).min(self.width - 1));
            for &j in &self.order[self.start[a] as usize..self.start[b + 1] as usize] {
                if j as usize == slot {
                    continue;
                }
                let d2 = (world.position[j as usize] - p).norm_squared();
                if d2 < r2 {
                    self.scratch.push((d2, j));
                }
            }
        }
        let overflow = self.scratch.len().saturating_sub(self.max_neighbours);
        if overflow > 0 {
            // Keep the nearest; ties in distance by position, never by slot.
            let pos = &world.position;
            self.scratch.sort_unstable_by(|a, b| {
                a.0.total_cmp(&b.0).then_with(|| by_position(&pos[a.1 as usize], &pos[b.1 as usize]))
            });
        }
        out.extend(self.scratch.iter().take(self.max_neighbours).map(|e| (e.1 as usize, e.0)));
        overflow
    }
}

fn finite(p: &Vec2) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

/// Positions ordered by x, then y: the order neighbours come in.
fn by_position(a: &Vec2, b: &Vec2) -> std::cmp::Ordering {
    a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y))
}

/// The anonymous message of body `j`: its ground-truth state and its last
/// broadcast (if any).
#[inline]
pub fn message(world: &World, broadcasts: &[Option<Broadcast>], j: usize) -> Neighbour {
    Neighbour::new(world.position[j].into(), world.velocity[j].into(), broadcasts[j])
}

/// Fills `out` with the anonymous messages of `slots`.
pub fn messages(world: &World, broadcasts: &[Option<Broadcast>], slots: &[usize], out: &mut Vec<Neighbour>) {
    out.clear();
    out.extend(slots.iter().map(|&j| message(world, broadcasts, j)));
}

/// Who senses whom at one tick, for every live slot.
#[derive(Clone, Debug, Default)]
pub struct Neighbourhoods {
    /// `slots[start[i]..start[i + 1]]` are the robots slot `i` senses.
    pub start: Vec<usize>,
    pub slots: Vec<usize>,
    /// Distance to the nearest sensed robot, per slot.
    pub nearest: Vec<Option<f64>>,
    /// Pairs (a < b) closer than 2·r_body.
    pub contacts: Vec<(u32, u32)>,
    /// Neighbours dropped because a sense message was full.
    pub overflow: u64,
    /// One robot's neighbours while building (kept: no allocation a tick).
    near: Vec<(usize, f64)>,
}

impl Neighbourhoods {
    pub fn of(&self, slot: usize) -> &[usize] {
        &self.slots[self.start[slot]..self.start[slot + 1]]
    }

    /// Rebuilds every neighbourhood from the world's ground truth.
    pub fn build(&mut self, world: &World, medium: &mut Medium, r_body: f64) {
        medium.index(world);
        self.start.clear();
        self.slots.clear();
        self.nearest.clear();
        self.contacts.clear();
        self.overflow = 0;
        let mut near = std::mem::take(&mut self.near);
        let contact = 2.0 * r_body;
        for i in 0..world.len() {
            self.start.push(self.slots.len());
            if !world.alive[i] {
                self.nearest.push(None);
                continue;
            }
            self.overflow += medium.near(world, i, &mut near) as u64;
            self.nearest.push(near.iter().map(|e| e.1).reduce(f64::min).map(f64::sqrt));
            for &(j, d2) in &near {
                if d2 < contact * contact && i < j {
                    self.contacts.push((i as u32, j as u32));
                }
            }
            self.slots.extend(near.iter().map(|e| e.0));
        }
        self.start.push(self.slots.len());
        self.near = near;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn points(xy: &[[f64; 2]]) -> Vec<Vec2> {
        xy.iter().map(|&p| p.into()).collect()
    }

    #[test]
    fn grid_matches_brute_force() {
        let mut rng = Rng::new(11);
        let pts: Vec<Vec2> = (0..300).map(|_| Vec2::new(rng.range(-20.0, 20.0), rng.range(-20.0, 20.0))).collect();
        let mut world = World::new(pts.clone());
        world.alive[5] = false;
        let mut m = Medium::new(2.5, 1000);
        m.index(&world);
        let mut out = Vec::new();
        for i in 0..pts.len() {
            if !world.alive[i] {
                continue;
            }
            assert_eq!(m.near(&world, i, &mut out), 0);
            let mut brute: Vec<usize> = (0..pts.len())
                .filter(|&j| j != i && world.alive[j])
                .filter(|&j| (pts[i].x - pts[j].x).hypot(pts[i].y - pts[j].y) < 2.5)
                .collect();
            let mut got: Vec<usize> = out.iter().map(|e| e.0).collect();
            got.sort();
            brute.sort();
            assert_eq!(got, brute, "robot {i}");
        }
    }

    /// Renumbering the bodies (the same world under other slots) gives every
    /// robot its neighbours in the same order: the order carries no identity.
    #[test]
    fn order_depends_on_positions_not_slots() {
        let mut rng = Rng::new(5);
        let pts: Vec<Vec2> = (0..80).map(|_| Vec2::new(rng.range(-6.0, 6.0), rng.range(-6.0, 6.0))).collect();
        let perm: Vec<usize> = (0..80).rev().collect();
        let shuffled: Vec<Vec2> = perm.iter().map(|&i| pts[i]).collect();
        let (a, b) = (World::new(pts.clone()), World::new(shuffled));
        let (mut ma, mut mb) = (Medium::new(2.5, 100), Medium::new(2.5, 100));
        ma.index(&a);
        mb.index(&b);
        let (mut oa, mut ob) = (Vec::new(), Vec::new());
        for (k, &i) in perm.iter().enumerate() {
            ma.near(&a, i, &mut oa);
            mb.near(&b, k, &mut ob);
            let pa: Vec<Vec2> = oa.iter().map(|e| a.position[e.0]).collect();
            let pb: Vec<Vec2> = ob.iter().map(|e| b.position[e.0]).collect();
            assert_eq!(pa, pb);
        }
    }

    #[test]
    fn a_far_straggler_is_still_found() {
        // The grid coarsens instead of growing without bound.
        let world = World::new(points(&[[0.0, 0.0], [1.0, 0.0], [1e7, 1e7], [1e7 + 1.0, 1e7]]));
        let mut m = Medium::new(2.5, 8);
        m.index(&world);
        let mut out = Vec::new();
        m.near(&world, 2, &mut out);
        assert_eq!(out.iter().map(|e| e.0).collect::<Vec<_>>(), vec![3]);
        m.near(&world, 0, &mut out);
        assert_eq!(out.iter().map(|e| e.0).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn overflow_keeps_the_nearest() {
        let world = World::new(points(&[[0.0, 0.0], [0.3, 0.0], [0.1, 0.0], [0.2, 0.0], [-5.0, -5.0]]));
        let mut m = Medium::new(2.5, 2);
        m.index(&world);
        let mut out = Vec::new();
        assert_eq!(m.near(&world, 0, &mut out), 1);
        assert_eq!(out.iter().map(|e| e.0).collect::<Vec<_>>(), vec![2, 3]);
    }
}
