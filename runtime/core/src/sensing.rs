//! What a robot knows of the world, and how its commands reach it, as a
//! motion-capture system and a radio give them: a [`Tracker`] reports every
//! body's pose at its rate, late and noisy, and robots act on that report;
//! a [`Radio`] carries each robot's acceleration setpoint late, and loses
//! some (the robot then keeps the last one that arrived, as a Crazyflie
//! holds its setpoint). Pure and seeded: the draws are made in slot order,
//! once a tick, in the one tick loop, so every executor makes the same.

use crate::Vec2;
use crate::rng::Rng;
use crate::world::World;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The motion-capture system, in ticks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionCapture {
    /// Standard deviation of each reported coordinate, m.
    pub position_noise: f64,
    /// Standard deviation of each reported velocity component, m/s.
    pub velocity_noise: f64,
    /// Ticks between fixes (at least 1): between them the last fix stands.
    pub period: u64,
    /// Ticks between a pose and its fix reaching the robots.
    pub latency: usize,
}

/// The radio to the robots, in ticks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadioLink {
    /// Ticks between a setpoint being sent and the robot applying it.
    pub latency: usize,
    /// Probability a setpoint is lost.
    pub loss: f64,
}

/// The motion-capture system at work: the true poses it has yet to report,
/// and the world as the robots see it.
#[derive(Clone, Debug)]
pub struct Tracker {
    mocap: MotionCapture,
    rng: Rng,
    /// Per slot, its true (position, velocity) of the last `latency + 1`
    /// ticks, oldest first.
    history: Vec<VecDeque<(Vec2, Vec2)>>,
    /// The world as last reported: positions and velocities as fixed, who
    /// is alive and inert as in the world.
    view: World,
}

impl Tracker {
    pub fn new(mocap: MotionCapture, seed: u64) -> Tracker {
        Tracker { mocap, rng: Rng::stream(seed, 12), history: Vec::new(), view: World::default() }
    }

    /// The world as the robots see it this tick ([`Tracker::observe`] first).
    pub fn view(&self) -> &World {
        &self.view
    }

    /// Records this tick's true poses and, on a fix, reports each acting
    /// body's pose of `latency` ticks ago with its noise (x then y, the
    /// position's before the velocity's). A body new since the last fix is
    /// seen where it is.
    pub fn observe(&mut self, tick: u64, world: &World) {
        let n = world.len();
        while self.view.len() < n {
            let i = self.view.len();
            self.view.add(world.position[i]);
            self.view.velocity[i] = world.velocity[i];
        }
        self.view.alive.clone_from(&world.alive);
        self.view.inert.clone_from(&world.inert);
        self.history.resize_with(n, || VecDeque::with_capacity(self.mocap.latency + 1));
        for (j, h) in self.history.iter_mut().enumerate() {
            if h.len() > self.mocap.latency {
                h.pop_front();
            }
            h.push_back((world.position[j], world.velocity[j]));
        }
        if !tick.is_multiple_of(self.mocap.period) {
            return;
        }
        for j in 0..n {
            let (mut p, mut v) = self.history[j][0];
            if world.acts(j) {
                p += noise(&mut self.rng, self.mocap.position_noise);
                v += noise(&mut self.rng, self.mocap.velocity_noise);
            }
            self.view.position[j] = p;
            self.view.velocity[j] = v;
        }
    }
}

/// One draw of zero-mean noise of standard deviation `std` (none drawn
/// for 0): x first, then y.
fn noise(rng: &mut Rng, std: f64) -> Vec2 {
    if std > 0.0 {
        let x = std * rng.normal();
        Vec2::new(x, std * rng.normal())
    } else {
        Vec2::zeros()
    }
}

/// The radio at work: the setpoints in flight and the last that arrived.
#[derive(Clone, Debug)]
pub struct Radio {
    link: RadioLink,
    rng: Rng,
    /// Per slot, the setpoints sent in the last `latency + 1` ticks, oldest first.
    flying: Vec<VecDeque<Vec2>>,
    /// Per slot, the setpoint it applies.
    arrived: Vec<Vec2>,
}

impl Radio {
    pub fn new(link: RadioLink, seed: u64) -> Radio {
        Radio { link, rng: Rng::stream(seed, 13), flying: Vec::new(), arrived: Vec::new() }
    }

    /// Sends this tick's setpoints `accel` and replaces each acting robot's
    /// with the one it applies: the one sent `latency` ticks ago, unless that
    /// was lost (one draw per acting robot, in slot order), when it keeps the
    /// last that arrived. A robot starts with a zero setpoint.
    pub fn carry(&mut self, world: &World, accel: &mut [Vec2]) {
        let n = world.len();
        self.flying.resize_with(n, || VecDeque::with_capacity(self.link.latency + 1));
        self.arrived.resize(n, Vec2::zeros());
        for (j, u) in accel.iter_mut().enumerate() {
            if !world.acts(j) {
                continue;
            }
            let h = &mut self.flying[j];
            h.push_back(*u);
            if h.len() <= self.link.latency {
                *u = self.arrived[j];
                continue;
            }
            let sent = h.pop_front().unwrap_or_default();
            if !(self.link.loss > 0.0 && self.rng.unit() < self.link.loss) {
                self.arrived[j] = sent;
            }
            *u = self.arrived[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mocap(period: u64, latency: usize, noise: f64) -> MotionCapture {
        MotionCapture { position_noise: noise, velocity_noise: noise, period, latency }
    }

    /// A body moving at 1 m/tick is reported 3 ticks late, fixed every
    /// second tick, and exactly without noise.
    #[test]
    fn fixes_are_late_and_held_between() {
        let mut w = World::new(vec![Vec2::zeros()]);
        let mut t = Tracker::new(mocap(2, 3, 0.0), 1);
        let mut seen = Vec::new();
        for k in 0..8u64 {
            w.position[0] = Vec2::new(k as f64, 0.0);
            t.observe(k, &w);
            seen.push(t.view().position[0].x);
        }
        // Fixes at 0, 2, 4, 6 of the poses at max(0, k − 3).
        assert_eq!(seen, vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 3.0, 3.0]);
    }

    #[test]
    fn noise_has_its_spread_and_is_seeded() {
        let w = World::new(vec![Vec2::new(1.0, 2.0), Vec2::new(-1.0, 0.0)]);
        let run = |seed| {
            let mut t = Tracker::new(mocap(1, 0, 0.05), seed);
            let mut sq = 0.0;
            let mut bits = Vec::new();
            for k in 0..4000 {
                t.observe(k, &w);
                let d = t.view().position[0] - w.position[0];
                sq += d.norm_squared() / 2.0;
                bits.push(t.view().velocity[1].x.to_bits());
            }
            ((sq / 4000.0).sqrt(), bits)
        };
        let (std, bits) = run(7);
        assert!((std - 0.05).abs() < 0.003, "std {std}");
        assert_eq!(bits, run(7).1, "same seed, same draws");
        assert_ne!(bits, run(8).1);
    }

    /// A joining body is seen where it is at once; an inert one without noise.
    #[test]
    fn joined_and_inert_bodies_are_seen() {
        let mut w = World::new(vec![Vec2::zeros()]);
        let mut t = Tracker::new(mocap(5, 2, 0.1), 1);
        t.observe(0, &w);
        let slot = w.add(Vec2::new(4.0, 4.0));
        w.make_inert(slot);
        t.observe(1, &w);
        assert_eq!(t.view().position[slot], Vec2::new(4.0, 4.0));
        assert!(t.view().inert[slot]);
        t.observe(5, &w);
        assert_eq!(t.view().position[slot], Vec2::new(4.0, 4.0), "inert: no noise");
    }

    #[test]
    fn setpoints_arrive_late_and_lost_ones_are_held() {
        let w = World::new(vec![Vec2::zeros()]);
        let mut r = Radio::new(RadioLink { latency: 2, loss: 0.0 }, 1);
        let got: Vec<f64> = (1..=5)
            .map(|k| {
                let mut u = [Vec2::new(k as f64, 0.0)];
                r.carry(&w, &mut u);
                u[0].x
            })
            .collect();
        assert_eq!(got, vec![0.0, 0.0, 1.0, 2.0, 3.0]);
        let mut r = Radio::new(RadioLink { latency: 0, loss: 0.5 }, 3);
        let mut held = 0;
        let mut last = 0.0;
        for k in 1..=2000 {
            let mut u = [Vec2::new(k as f64, 0.0)];
            r.carry(&w, &mut u);
            assert!(u[0].x == k as f64 || u[0].x == last, "the new setpoint or the last that arrived");
            held += (u[0].x != k as f64) as usize;
            last = u[0].x;
        }
        assert!((900..1100).contains(&held), "lost {held} of 2000");
    }
}
