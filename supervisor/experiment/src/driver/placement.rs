//! Where a scenario's `add` puts its robots.

use crate::scenario::Place;
use swarm_core::rng::Rng;

/// Live robots a newcomer at the swarm's edge should sense: with fewer, its
/// own interpretation can win over theirs and pull it away with others.
const EDGE_CONTACTS: usize = 10;

/// Where to put `n` new robots: around `place`, or at the swarm's edge,
/// each within sensing range of robots already there and clear of all.
pub fn placements(
    place: Place,
    n: usize,
    live: &[(usize, [f64; 2])],
    r_sense: f64,
    r_body: f64,
    rng: &mut Rng,
) -> Vec<[f64; 2]> {
    let mut taken: Vec<[f64; 2]> = live.iter().map(|l| l.1).collect();
    let k = taken.len().max(1) as f64;
    let c = taken.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / k, a[1] + p[1] / k]);
    let dist = |p: &[f64; 2], q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let clear = |q: &[f64; 2], taken: &[[f64; 2]]| taken.iter().all(|p| dist(p, q) > 4.0 * r_body);
    // The outer quarter of the live robots (by distance from the centroid):
    // always the very outermost would pile newcomers onto a few stragglers.
    let mut far: Vec<[f64; 2]> = taken.clone();
    far.sort_by(|a, b| dist(b, &c).total_cmp(&dist(a, &c)));
    far.truncate((far.len() / 4).max(1));
    let contacts = |q: &[f64; 2]| live.iter().filter(|l| dist(&l.1, q) < r_sense).count();
    let mut out = Vec::new();
    for _ in 0..n {
        // The first clear spot with enough contacts, else the best clear one.
        let mut best: Option<([f64; 2], usize)> = None;
        for attempt in 0..200 {
            let q = match place {
                Place::Near(p) => {
                    let r = 0.3 * r_sense * (attempt as f64).sqrt();
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    [p[0] + r * a.cos(), p[1] + r * a.sin()]
                }
                Place::Edge => {
                    let Some(base) = far.get(rng.below(far.len())).copied() else { break };
                    // Beside it, facing away from the centroid.
                    let out_dir = (base[1] - c[1]).atan2(base[0] - c[0]);
                    let a = out_dir + rng.range(-1.2, 1.2);
                    let r = rng.range(0.4, 0.7) * r_sense;
                    [base[0] + r * a.cos(), base[1] + r * a.sin()]
                }
            };
            if !clear(&q, &taken) {
                continue;
            }
            if matches!(place, Place::Near(_)) {
                best = Some((q, 0));
                break;
            }
            let m = contacts(&q);
            if best.is_none_or(|b| m > b.1) {
                best = Some((q, m));
            }
            if m >= EDGE_CONTACTS {
                break;
            }
        }
        let q = best.map_or_else(|| [c[0] + rng.range(-1.0, 1.0), c[1] + rng.range(-1.0, 1.0)], |b| b.0);
        taken.push(q);
        out.push(q);
    }
    out
}
