//! Generic swarm metrics: spacing, contacts, uniformity, polarisation, speed,
//! and the sensing graph's connected groups. Formation-specific ones
//! (entering rate, coverage) belong to the behaviour.

use crate::Vec2;
use crate::faults::Faults;
use crate::medium::Neighbourhoods;
use crate::world::World;
use std::collections::HashSet;

/// Spacing and motion of the live swarm at one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SwarmStats {
    /// Smallest distance between two live robots within sensing range, m
    /// (`None` when no robot senses another).
    pub min_distance: Option<f64>,
    /// Σ (d_i − mean d)², d_i the nearest-neighbour distance within r_sense
    /// (r_sense if none): a sum over robots, not normalised by n. This is the
    /// authors' M3 ("dist_var", Fcn_GetPerformMetric.m of Sun et al. 2023).
    pub uniformity: f64,
    /// `uniformity / n`.
    pub uniformity_mean: f64,
    /// |Σ v_i/|v_i|| / n over moving robots (0 when none moves).
    pub polarisation: f64,
    pub mean_speed: f64,
}

/// Computes [`SwarmStats`] from each live robot's nearest-neighbour distance
/// (`nearest[slot]`, `None` for robots that sense nobody).
pub fn swarm_stats(world: &World, nearest: &[Option<f64>], r_sense: f64) -> SwarmStats {
    let live: Vec<usize> = (0..world.len()).filter(|&i| world.acts(i)).collect();
    let n = live.len();
    if n == 0 {
        return SwarmStats::default();
    }
    let d: Vec<f64> = live.iter().map(|&i| nearest[i].unwrap_or(r_sense)).collect();
    let mean_d = d.iter().sum::<f64>() / n as f64;
    let uniformity: f64 = d.iter().map(|x| (x - mean_d).powi(2)).sum();
    let min_distance = live.iter().filter_map(|&i| nearest[i]).reduce(f64::min);
    let mut heading = Vec2::zeros();
    let mut speed = 0.0;
    let mut moving = 0;
    for &i in &live {
        let v = world.velocity[i];
        let s = v.x.hypot(v.y);
        speed += s;
        if s > 1e-9 {
            heading += v / s;
            moving += 1;
        }
    }
    SwarmStats {
        min_distance,
        uniformity,
        uniformity_mean: uniformity / n as f64,
        polarisation: if moving > 0 { heading.x.hypot(heading.y) / moving as f64 } else { 0.0 },
        mean_speed: speed / n as f64,
    }
}

/// Counts collisions as onsets: a pair of slots closer than 2·r_body counts
/// once when it comes into contact, not once per tick it stays there.
#[derive(Clone, Debug, Default)]
pub struct Contacts {
    touching: HashSet<(u32, u32)>,
    next: HashSet<(u32, u32)>,
    pub onsets: u64,
}

impl Contacts {
    /// Feeds this tick's pairs in contact (`a < b`); returns how many are new.
    pub fn update(&mut self, pairs: impl Iterator<Item = (u32, u32)>) -> u64 {
        self.next.clear();
        let mut new = 0;
        for p in pairs {
            if self.next.insert(p) && !self.touching.contains(&p) {
                new += 1;
            }
        }
        std::mem::swap(&mut self.touching, &mut self.next);
        self.onsets += new;
        new
    }

    pub fn current(&self) -> usize {
        self.touching.len()
    }
}

/// The connected groups of the sensing graph at one tick: robots that act,
/// two of them linked when one sensed the other and no partition in force
/// stands between them. A swarm split by a partition, or drifted apart,
/// counts more than one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Groups {
    /// How many groups (0 when no robot acts).
    pub count: u32,
    /// Robots in the largest one.
    pub largest: u32,
    /// Robots that act.
    pub robots: u32,
}

impl Groups {
    /// The largest group's share of the robots that act (1 when none acts:
    /// nothing is split).
    pub fn largest_share(&self) -> f64 {
        if self.robots == 0 { 1.0 } else { self.largest as f64 / self.robots as f64 }
    }
}

/// Finds [`Groups`] (union-find over the neighbourhoods, O(n·k)); keeps its
/// buffers from one tick to the next.
#[derive(Clone, Debug, Default)]
pub struct GroupFinder {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl GroupFinder {
    /// The groups of `world`'s acting robots over the links of `hoods`,
    /// partitions of `faults` cutting the links they block.
    pub fn groups(&mut self, world: &World, hoods: &Neighbourhoods, faults: &Faults) -> Groups {
        let n = world.len();
        self.parent.clear();
        self.parent.extend(0..n as u32);
        self.size.clear();
        self.size.resize(n, 1);
        for i in 0..n {
            if !world.acts(i) || hoods.start.len() <= i + 1 {
                continue;
            }
            for &j in hoods.of(i) {
                let blocked = || faults.partitions.iter().any(|(_, p)| p.blocks(world.position[i], world.position[j]));
                if j < n && world.acts(j) && self.find(i) != self.find(j) && !blocked() {
                    self.union(i, j);
                }
            }
        }
        let mut out = Groups::default();
        for i in (0..n).filter(|&i| world.acts(i)) {
            out.robots += 1;
            if self.find(i) == i {
                out.count += 1;
                out.largest = out.largest.max(self.size[i]);
            }
        }
        out
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] as usize != i {
            let up = self.parent[self.parent[i] as usize];
            self.parent[i] = up;
            i = up as usize;
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        let (big, small) = if self.size[a] >= self.size[b] { (a, b) } else { (b, a) };
        self.parent[small] = big as u32;
        self.size[big] += self.size[small];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(xy: &[[f64; 2]]) -> Vec<Vec2> {
        xy.iter().map(|&p| p.into()).collect()
    }

    #[test]
    fn uniformity_is_zero_for_equal_spacing() {
        let w = World::new(points(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]));
        let s = swarm_stats(&w, &[Some(1.0), Some(1.0), Some(1.0)], 2.5);
        assert_eq!(s.uniformity, 0.0);
        assert_eq!(s.min_distance, Some(1.0));
        let s = swarm_stats(&w, &[Some(1.0), Some(1.0), None], 2.5);
        // d = 1, 1, 2.5: mean 1.5, Σ = 0.25 + 0.25 + 1 = 1.5.
        assert!((s.uniformity - 1.5).abs() < 1e-12);
        assert!((s.uniformity_mean - 0.5).abs() < 1e-12);
    }

    /// The authors' M3 (Fcn_GetPerformMetric.m, Sun et al. 2023) from
    /// positions, through the real neighbourhood build: robots at x = 0, 1, 3
    /// and 10 on a line, r_sense = 2.5. Nearest neighbours within r_sense:
    /// 1, 1, 2, and none for the robot at 10, which counts r_sense = 2.5.
    /// Mean 6.5 / 4 = 1.625; deviations −0.625, −0.625, 0.375, 0.875;
    /// Σ squares = 0.390625 + 0.390625 + 0.140625 + 0.765625 = 1.6875
    /// (a sum, not a mean); per robot 1.6875 / 4 = 0.421875. All dyadic, so exact.
    #[test]
    fn uniformity_is_the_authors_sum_from_positions() {
        let w = World::new(points(&[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [10.0, 0.0]]));
        let mut medium = crate::medium::Medium::new(2.5, 1000);
        let mut hoods = crate::medium::Neighbourhoods::default();
        hoods.build(&w, &mut medium, 0.2);
        assert_eq!(hoods.nearest, vec![Some(1.0), Some(1.0), Some(2.0), None]);
        let s = swarm_stats(&w, &hoods.nearest, 2.5);
        assert_eq!(s.uniformity, 1.6875);
        assert_eq!(s.uniformity_mean, 0.421875);
        // A unit square: every nearest neighbour at 1 (the diagonal √2 is not
        // the nearest), so the distribution is perfectly even.
        let w = World::new(points(&[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]));
        hoods.build(&w, &mut medium, 0.2);
        assert_eq!(hoods.nearest, vec![Some(1.0); 4]);
        assert_eq!(swarm_stats(&w, &hoods.nearest, 2.5).uniformity, 0.0);
    }

    #[test]
    fn polarisation_of_aligned_and_opposed_motion() {
        let mut w = World::new(points(&[[0.0, 0.0], [1.0, 0.0]]));
        w.velocity = points(&[[1.0, 0.0], [2.0, 0.0]]);
        assert!((swarm_stats(&w, &[None, None], 2.5).polarisation - 1.0).abs() < 1e-12);
        w.velocity = points(&[[1.0, 0.0], [-1.0, 0.0]]);
        assert!(swarm_stats(&w, &[None, None], 2.5).polarisation.abs() < 1e-12);
    }

    #[test]
    fn contacts_count_onsets_once() {
        let mut c = Contacts::default();
        assert_eq!(c.update([(0, 1)].into_iter()), 1);
        assert_eq!(c.update([(0, 1)].into_iter()), 0);
        assert_eq!(c.update([(0, 1), (2, 3)].into_iter()), 1);
        assert_eq!(c.update(std::iter::empty()), 0);
        assert_eq!(c.update([(0, 1)].into_iter()), 1);
        assert_eq!(c.onsets, 3);
    }

    #[test]
    fn a_partition_splits_the_sensing_graph_and_distance_does_too() {
        use crate::faults::Partition;
        // Two rows 1 m apart, x = 0..4: one group, all five robots in reach.
        let mut w = World::new(points(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]]));
        let mut medium = crate::medium::Medium::new(1.5, 1000);
        let mut hoods = Neighbourhoods::default();
        let mut faults = Faults::new(0);
        let mut finder = GroupFinder::default();
        hoods.build(&w, &mut medium, 0.2);
        assert_eq!(finder.groups(&w, &hoods, &faults), Groups { count: 1, largest: 5, robots: 5 });
        // A wall at x = 2.5 cuts the line between the third and fourth.
        faults.partitions.push((0, Partition::Line { a: [2.5, -1.0], b: [2.5, 1.0] }));
        let g = finder.groups(&w, &hoods, &faults);
        assert_eq!(g, Groups { count: 2, largest: 3, robots: 5 });
        assert_eq!(g.largest_share(), 0.6);
        faults.partitions.clear();
        // Robot 2 leaves: 0-1 and 3-4 are 2 m apart, out of sensing range;
        // a robot that does not act is in no group.
        w.alive[2] = false;
        hoods.build(&w, &mut medium, 0.2);
        assert_eq!(finder.groups(&w, &hoods, &faults), Groups { count: 2, largest: 2, robots: 4 });
        w.alive.iter_mut().for_each(|a| *a = false);
        let none = finder.groups(&w, &hoods, &faults);
        assert_eq!((none.count, none.largest_share()), (0, 1.0));
    }
}
