//! Faults the medium injects between robots: lossy, late, jittery and
//! duplicated links, partitions, and positioning noise. Pure and seeded: both
//! executors apply the same faults in the same order and stay identical.

use crate::Vec2;
use crate::medium::Neighbourhoods;
use crate::message::{Broadcast, Neighbour};
use crate::rng::Rng;
use crate::world::World;

/// One link fault, on the links that touch its target robots.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkFault {
    /// Probability a message is lost.
    pub drop: f64,
    /// Every message arrives this many ticks late (it says where the sender
    /// was and what it broadcast then).
    pub delay: u32,
    /// Plus a uniform extra delay of 0..=jitter ticks.
    pub jitter: u32,
    /// Probability a message arrives twice.
    pub duplicate: f64,
    /// Per slot: is this robot a target?
    pub targets: Vec<bool>,
    /// Who put it there (a scenario event), to take it away again.
    pub tag: usize,
}

/// A barrier messages cannot cross.
#[derive(Clone, Debug, PartialEq)]
pub enum Partition {
    /// The infinite line through `a` and `b`: robots on opposite sides do not
    /// hear each other.
    Line { a: [f64; 2], b: [f64; 2] },
    /// An axis-aligned box: robots inside do not hear robots outside.
    Region { min: [f64; 2], max: [f64; 2] },
}

impl Partition {
    fn side(&self, p: Vec2) -> bool {
        match self {
            Partition::Line { a, b } => {
                let a = Vec2::from(*a);
                // The z of (b − a) × (p − a): which side of the line p is on.
                (Vec2::from(*b) - a).perp(&(p - a)) >= 0.0
            }
            Partition::Region { min, max } => p.x >= min[0] && p.x <= max[0] && p.y >= min[1] && p.y <= max[1],
        }
    }

    /// Does this partition block the message between positions `p` and `q`?
    pub fn blocks(&self, p: Vec2, q: Vec2) -> bool {
        self.side(p) != self.side(q)
    }
}

/// Gaussian noise on what the positioning system reports to targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    pub std: f64,
    pub targets: Vec<bool>,
    pub tag: usize,
}

/// The faults in force, and what they need to remember.
#[derive(Clone, Debug)]
pub struct Faults {
    pub links: Vec<LinkFault>,
    /// Partitions, each with the tag of who put it there.
    pub partitions: Vec<(usize, Partition)>,
    pub noise: Vec<Noise>,
    rng: Rng,
    /// Past messages of every slot, newest last, for delayed delivery.
    history: Vec<std::collections::VecDeque<Neighbour>>,
    depth: usize,
}

impl Faults {
    pub fn new(seed: u64) -> Faults {
        Faults {
            links: Vec::new(),
            partitions: Vec::new(),
            noise: Vec::new(),
            rng: Rng::stream(seed, 11),
            history: Vec::new(),
            depth: 0,
        }
    }

    /// Takes away every fault tagged `tag`.
    pub fn clear(&mut self, tag: usize) {
        self.links.retain(|l| l.tag != tag);
        self.noise.retain(|n| n.tag != tag);
        self.partitions.retain(|(t, _)| *t != tag);
    }

    /// True when no fault is in force: the medium's fast path applies.
    pub fn is_quiet(&self) -> bool {
        self.links.is_empty() && self.partitions.is_empty() && self.noise.is_empty()
    }

    /// Remembers every slot's current message, for delays up to the longest
    /// in force (and forgets all when none is). Call every tick, faults or
    /// not, before [`Faults::messages`].
    pub fn remember(&mut self, world: &World, broadcasts: &[Option<Broadcast>]) {
        let depth = self.links.iter().map(|l| (l.delay + l.jitter) as usize).max().unwrap_or(0);
        self.depth = depth;
        if depth == 0 {
            self.history.clear();
            return;
        }
        self.history.resize_with(world.len(), Default::default);
        for (j, h) in self.history.iter_mut().enumerate() {
            h.push_back(crate::medium::message(world, broadcasts, j));
            while h.len() > depth + 1 {
                h.pop_front();
            }
        }
    }

    /// What robot `slot` hears this tick, with every fault applied, and its
    /// own reported position (noisy for noise targets) and velocity.
    pub fn messages(
        &mut self,
        world: &World,
        hoods: &Neighbourhoods,
        broadcasts: &[Option<Broadcast>],
        slot: usize,
        out: &mut Vec<Neighbour>,
    ) -> (Vec2, Vec2) {
        out.clear();
        let me = world.position[slot];
        for &j in hoods.of(slot) {
            if self.partitions.iter().any(|(_, p)| p.blocks(me, world.position[j])) {
                continue;
            }
            let mut msg = crate::medium::message(world, broadcasts, j);
            let mut copies = 1;
            let mut lost = false;
            for l in &self.links {
                let hit = l.targets.get(slot).copied().unwrap_or(false) || l.targets.get(j).copied().unwrap_or(false);
                if !hit {
                    continue;
                }
                if l.drop > 0.0 && self.rng.unit() < l.drop {
                    lost = true;
                }
                let extra = if l.jitter > 0 { self.rng.below(l.jitter as usize + 1) } else { 0 };
                let late = l.delay as usize + extra;
                if late > 0
                    && let Some(h) = self.history.get(j)
                {
                    // history[j] ends with this tick's message.
                    let k = h.len().saturating_sub(1 + late);
                    if let Some(old) = h.get(k) {
                        msg = *old;
                    }
                }
                if l.duplicate > 0.0 && self.rng.unit() < l.duplicate {
                    copies = 2;
                }
            }
            if lost {
                continue;
            }
            // A noisy robot reports a noisy fix of itself to everyone.
            for n in &self.noise {
                if n.std > 0.0 && n.targets.get(j).copied().unwrap_or(false) {
                    msg.position = (Vec2::from(msg.position) + noise(&mut self.rng, n.std)).into();
                }
            }
            for _ in 0..copies {
                out.push(msg);
            }
        }
        let mut p = world.position[slot];
        for n in &self.noise {
            if n.std > 0.0 && n.targets.get(slot).copied().unwrap_or(false) {
                p += noise(&mut self.rng, n.std);
            }
        }
        (p, world.velocity[slot])
    }
}

/// One draw of positioning noise: x first, then y.
fn noise(rng: &mut Rng, std: f64) -> Vec2 {
    let x = std * rng.normal();
    Vec2::new(x, std * rng.normal())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::medium::Medium;

    fn setup(pts: Vec<[f64; 2]>) -> (World, Neighbourhoods, Vec<Option<Broadcast>>) {
        let world = World::new(pts.into_iter().map(Vec2::from).collect());
        let mut m = Medium::new(2.5, 32);
        let mut h = Neighbourhoods::default();
        h.build(&world, &mut m, 0.2);
        let told = Broadcast { kind: crate::message::Kind::named("test"), payload: Default::default() };
        let b = vec![Some(told); world.len()];
        (world, h, b)
    }

    #[test]
    fn partitions_block_across_and_not_along() {
        let (w, h, b) = setup(vec![[-0.5, 0.0], [0.5, 0.0], [-0.5, 1.0]]);
        let mut f = Faults::new(1);
        f.partitions.push((0, Partition::Line { a: [0.0, -5.0], b: [0.0, 5.0] }));
        let mut out = Vec::new();
        f.messages(&w, &h, &b, 0, &mut out);
        assert_eq!(out.len(), 1, "hears only the robot on its side");
        assert_eq!(out[0].position, [-0.5, 1.0]);
        let mut f = Faults::new(1);
        f.partitions.push((1, Partition::Region { min: [0.0, -1.0], max: [1.0, 1.0] }));
        f.messages(&w, &h, &b, 1, &mut out);
        assert!(out.is_empty(), "inside hears no one outside");
        f.clear(1);
        assert!(f.is_quiet());
        f.messages(&w, &h, &b, 1, &mut out);
        assert_eq!(out.len(), 2, "hears both again once the partition is gone");
    }

    #[test]
    fn drop_rate_is_about_right_and_seeded() {
        let (w, h, b) = setup(vec![[0.0, 0.0], [1.0, 0.0]]);
        let count = |seed| {
            let mut f = Faults::new(seed);
            f.links.push(LinkFault {
                drop: 0.3,
                delay: 0,
                jitter: 0,
                duplicate: 0.0,
                targets: vec![true, true],
                tag: 0,
            });
            let mut out = Vec::new();
            let mut lost = 0;
            for _ in 0..10_000 {
                f.messages(&w, &h, &b, 0, &mut out);
                lost += out.is_empty() as usize;
            }
            lost
        };
        let lost = count(3);
        assert!((2700..3300).contains(&lost), "lost {lost} of 10000");
        assert_eq!(lost, count(3));
    }

    #[test]
    fn delay_delivers_the_old_message_and_duplicates_double() {
        let mut w = World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.0)]);
        let mut m = Medium::new(2.5, 32);
        let mut h = Neighbourhoods::default();
        let b = vec![None; 2];
        let mut f = Faults::new(1);
        f.links.push(LinkFault { drop: 0.0, delay: 2, jitter: 0, duplicate: 1.0, targets: vec![true, false], tag: 0 });
        let mut out = Vec::new();
        for t in 0..5 {
            w.position[1] = Vec2::new(1.0 + 0.1 * t as f64, 0.0);
            h.build(&w, &mut m, 0.2);
            f.remember(&w, &b);
            f.messages(&w, &h, &b, 0, &mut out);
        }
        assert_eq!(out.len(), 2);
        assert!((out[0].position[0] - 1.2).abs() < 1e-12, "two ticks old: {:?}", out[0].position);
    }
}
