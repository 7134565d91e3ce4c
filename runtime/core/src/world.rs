//! The world: bodies moved by their [`Dynamics`] (double integrators or
//! quadrotors), integrated by semi-implicit Euler with speed and
//! acceleration clamps.

use crate::Vec2;
use crate::dynamics::{Attitude, Dynamics, follow};
use crate::rng::Rng;

/// Physical limits of every robot.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Speed clamp, m/s.
    pub max_speed: f64,
    /// Acceleration clamp, m/s² (`f64::INFINITY` for none; `null` when
    /// serialised, since JSON has no infinity).
    #[serde(with = "unbounded")]
    pub max_accel: f64,
}

/// An `f64` bound whose infinity (no bound) is written as `None`.
mod unbounded {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        v.is_finite().then_some(*v).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// Ground truth: one slot per body ever placed. A slot is the operator's handle
/// on a body; robots never see it.
#[derive(Clone, Debug, Default)]
pub struct World {
    pub position: Vec<Vec2>,
    pub velocity: Vec<Vec2>,
    pub alive: Vec<bool>,
    /// An inert body (a killed robot left where it died): still in the world
    /// and sensed as an obstacle without a message, but it neither moves nor
    /// counts as a robot.
    pub inert: Vec<bool>,
    /// Per slot: the attitude (level, and left so, under the double
    /// integrator). Not in the checksum: it moves the position the next tick.
    pub attitude: Vec<Attitude>,
}

impl World {
    pub fn new(positions: Vec<Vec2>) -> World {
        let n = positions.len();
        World {
            position: positions,
            velocity: vec![Vec2::zeros(); n],
            alive: vec![true; n],
            inert: vec![false; n],
            attitude: vec![Attitude::default(); n],
        }
    }

    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Robots in the world (inert bodies are not robots).
    pub fn live_count(&self) -> usize {
        (0..self.len()).filter(|&i| self.acts(i)).count()
    }

    /// Is slot `i` a robot in the world (alive and not inert)?
    pub fn acts(&self, i: usize) -> bool {
        self.alive[i] && !self.inert[i]
    }

    /// Leaves the body in `slot` where it is, at rest, as an obstacle.
    pub fn make_inert(&mut self, slot: usize) {
        self.inert[slot] = true;
        self.velocity[slot] = Vec2::zeros();
        self.attitude[slot] = Attitude::default();
    }

    /// Places a new body at rest and returns its slot.
    pub fn add(&mut self, position: Vec2) -> usize {
        self.position.push(position);
        self.velocity.push(Vec2::zeros());
        self.alive.push(true);
        self.inert.push(false);
        self.attitude.push(Attitude::default());
        self.position.len() - 1
    }

    /// Integrates every live body over `dt` under its command `accel[slot]`.
    pub fn step(&mut self, accel: &[Vec2], dt: f64, limits: Limits, dynamics: &Dynamics) {
        let Dynamics::Quadrotor(vehicle) = dynamics else {
            return self.step_double_integrators(accel, dt, limits);
        };
        let k = vehicle.lag(dt);
        for i in 0..self.position.len() {
            if !self.acts(i) {
                continue;
            }
            let u = clamp_norm(accel[i], limits.max_accel);
            let now = self.attitude[i];
            let sp = vehicle.setpoint(u, now);
            let a = vehicle.acceleration(sp.thrust, now, self.velocity[i]);
            self.attitude[i] = follow(now, sp.attitude, k);
            let v = clamp_norm(self.velocity[i] + a * dt, limits.max_speed);
            self.velocity[i] = v;
            self.position[i] += v * dt;
        }
    }

    /// The double integrator: the command is the acceleration.
    fn step_double_integrators(&mut self, accel: &[Vec2], dt: f64, limits: Limits) {
        for i in 0..self.position.len() {
            if !self.acts(i) {
                continue;
            }
            let u = clamp_norm(accel[i], limits.max_accel);
            let v = clamp_norm(self.velocity[i] + u * dt, limits.max_speed);
            self.velocity[i] = v;
            self.position[i] += v * dt;
        }
    }
}

/// `x` scaled down to length `max` if longer.
fn clamp_norm(x: Vec2, max: f64) -> Vec2 {
    let n = x.norm();
    if n > max { x * (max / n) } else { x }
}

/// A random connected cluster of `n` bodies centred on the origin, grown on a
/// square lattice of `pitch` the way the authors' simulations start: a random
/// site next to the cluster (8-neighbourhood) joins when fewer than three of its
/// 3×3 cells are taken, which keeps the cluster sparse and branching. Each
/// body is jittered uniformly by up to `jitter · pitch` per axis. Diagonal
/// lattice neighbours stay within `pitch · √2 · (1 + 2·jitter)`: keep that
/// inside the sensing range and the cluster's graph is connected.
pub fn cluster(n: usize, pitch: f64, jitter: f64, rng: &mut Rng) -> Vec<Vec2> {
    use std::collections::HashSet;
    let mut taken: HashSet<(i64, i64)> = HashSet::from([(0, 0)]);
    let mut sites: Vec<(i64, i64)> = vec![(0, 0)];
    let around = |c: (i64, i64)| {
        (-1..=1).flat_map(move |dx| (-1..=1).map(move |dy| (c.0 + dx, c.1 + dy))).filter(move |q| *q != c)
    };
    let mut misses = 0usize;
    while sites.len() < n {
        let from = sites[rng.below(sites.len())];
        let sparse = misses < 64 * n;
        let candidates: Vec<(i64, i64)> = around(from)
            .filter(|q| !taken.contains(q))
            .filter(|q| !sparse || around(*q).filter(|r| taken.contains(r)).count() < 3)
            .collect();
        if candidates.is_empty() {
            misses += 1;
            continue;
        }
        let site = candidates[rng.below(candidates.len())];
        taken.insert(site);
        sites.push(site);
    }
    let mut out: Vec<Vec2> = sites
        .iter()
        .map(|&(x, y)| {
            Vec2::new((x as f64 + rng.range(-jitter, jitter)) * pitch, (y as f64 + rng.range(-jitter, jitter)) * pitch)
        })
        .collect();
    let mut c = Vec2::zeros();
    for p in &out {
        c += p / n as f64;
    }
    for p in &mut out {
        *p -= c;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn semi_implicit_euler_with_clamps() {
        let mut w = World::new(vec![Vec2::new(0.0, 0.0), Vec2::new(5.0, 5.0)]);
        let limits = Limits { max_speed: 3.0, max_accel: f64::INFINITY };
        w.step(&[Vec2::new(1.0, 0.0), Vec2::zeros()], 0.5, limits, &Dynamics::DoubleIntegrator);
        // v = 0.5 first, then p moves by the new v (semi-implicit).
        assert_eq!(w.velocity[0], Vec2::new(0.5, 0.0));
        assert_eq!(w.position[0], Vec2::new(0.25, 0.0));
        w.step(&[Vec2::new(1000.0, 0.0), Vec2::zeros()], 0.5, limits, &Dynamics::DoubleIntegrator);
        assert!((w.velocity[0].x - 3.0).abs() < 1e-12, "speed clamp");
        let limits = Limits { max_speed: 3.0, max_accel: 2.0 };
        let mut w = World::new(vec![Vec2::zeros()]);
        w.step(&[Vec2::new(0.0, 100.0)], 0.1, limits, &Dynamics::DoubleIntegrator);
        assert!((w.velocity[0].y - 0.2).abs() < 1e-12, "accel clamp");
        w.alive[0] = false;
        w.step(&[Vec2::new(0.0, 100.0)], 0.1, limits, &Dynamics::DoubleIntegrator);
        assert!((w.velocity[0].y - 0.2).abs() < 1e-12, "dead bodies do not move");
    }

    /// A quadrotor at rest is level: its first tick's thrust is all lift,
    /// so it moves only once it has leant, and then towards its command.
    #[test]
    fn a_quadrotor_leans_before_it_moves() {
        let quad = Dynamics::Quadrotor(crate::dynamics::Vehicle::CRAZYFLIE);
        let limits = Limits { max_speed: 3.0, max_accel: f64::INFINITY };
        let mut w = World::new(vec![Vec2::zeros()]);
        w.step(&[Vec2::new(1.0, 0.0)], 0.01, limits, &quad);
        assert_eq!(w.velocity[0], Vec2::zeros(), "level: no horizontal thrust yet");
        assert!(w.attitude[0].pitch < 0.0, "leaning towards +x: {:?}", w.attitude[0]);
        for _ in 0..100 {
            w.step(&[Vec2::new(1.0, 0.0)], 0.01, limits, &quad);
        }
        assert!(
            w.velocity[0].x > 0.5 && w.velocity[0].x < 1.0,
            "behind the double integrator's 1.01 m/s: {:?}",
            w.velocity[0]
        );
        w.make_inert(0);
        assert_eq!(w.attitude[0], Attitude::default(), "an inert body is level");
        let slot = w.add(Vec2::zeros());
        assert_eq!(w.attitude[slot], Attitude::default(), "a new body starts level");
    }

    #[test]
    fn cluster_is_connected_and_spaced() {
        let mut rng = Rng::new(3);
        let pitch = 2.5 / (1.5 * 2f64.sqrt());
        let pts = cluster(200, pitch, 0.18, &mut rng);
        assert_eq!(pts.len(), 200);
        let mut min = f64::INFINITY;
        for i in 0..pts.len() {
            for j in 0..i {
                let d = pts[i] - pts[j];
                min = min.min(d.x.hypot(d.y));
            }
        }
        assert!(min > 0.65 * pitch, "min spacing {min}");
        // Connected under r_sense = 2.5.
        let mut seen = vec![false; pts.len()];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(i) = stack.pop() {
            for j in 0..pts.len() {
                let d = pts[i] - pts[j];
                if !seen[j] && d.x.hypot(d.y) < 2.5 {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        assert!(seen.iter().all(|s| *s));
    }
}
