//! Generic swarm metrics: spacing, contacts, uniformity, polarisation, speed.
//! Formation-specific ones (entering rate, coverage) belong to the behaviour.

use crate::Vec2;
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
}
