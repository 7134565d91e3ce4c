//! The tick, and the in-process executor that runs it with every brain in one
//! process.
//!
//! A tick k: the medium builds each live robot's neighbourhood from positions
//! at k; each robot gets its sense (neighbours' payloads from k−1) and answers
//! a command; then the broadcasts are swapped in and the world integrates to
//! k+1. The multi-process runtime runs the same [`Medium`], [`sense_messages`]
//! and [`apply_commands`]; only the transport differs.

use crate::Behaviour;
use crate::faults::Faults;
use crate::medium::{self, Medium};
use crate::message::{Command, Neighbour, Payload, Sense};
use crate::reference::ReferencePath;
use crate::world::{Limits, World};

/// Everything that defines how a run ticks, apart from the brains.
#[derive(Clone, Debug)]
pub struct SimSetup {
    pub dt: f64,
    pub limits: Limits,
    pub r_sense: f64,
    pub r_body: f64,
    /// Capacity of a sense message.
    pub max_neighbours: usize,
    /// Commands above this acceleration are counted as invalid and clamped.
    pub max_command_accel: f64,
    /// Per slot: does this robot receive the reference?
    pub informed: Vec<bool>,
    pub reference: Option<ReferencePath>,
    /// `(tick, target)`, sorted by tick: from that tick on, the run asks for
    /// that target (0 before the first).
    pub targets: Vec<(u64, u32)>,
}

impl SimSetup {
    /// Target index in force at `tick`.
    pub fn target_at(&self, tick: u64) -> u32 {
        self.targets.iter().rev().find(|(t, _)| *t <= tick).map_or(0, |(_, k)| *k)
    }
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
        let mut near = Vec::new();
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
    }
}

/// The neighbour messages robot `slot` receives this tick.
pub fn sense_messages(
    world: &World,
    hoods: &Neighbourhoods,
    broadcasts: &[Option<Payload>],
    slot: usize,
    out: &mut Vec<Neighbour>,
) {
    medium::messages(world, broadcasts, hoods.of(slot), out);
}

/// Applies this tick's commands: sanitises each (counting the invalid ones),
/// swaps the broadcasts in and integrates the world over `dt`. `commands[slot]`
/// is `None` for a robot that sent nothing (it then keeps its last broadcast
/// and gets zero acceleration).
pub fn apply_commands(
    world: &mut World,
    commands: &[Option<Command>],
    broadcasts: &mut [Option<Payload>],
    accel: &mut Vec<[f64; 2]>,
    setup: &SimSetup,
) -> u64 {
    let mut invalid = 0;
    accel.clear();
    accel.resize(world.len(), [0.0; 2]);
    for (i, c) in commands.iter().enumerate() {
        if !world.alive[i] {
            continue;
        }
        if let Some(c) = c {
            let (c, bad) = c.sanitized(setup.max_command_accel);
            invalid += bad as u64;
            accel[i] = c.accel;
            broadcasts[i] = Some(c.payload);
        }
    }
    world.step(accel, setup.dt, setup.limits);
    invalid
}

/// FNV-1a over the bits of every slot's state: equal checksums mean equal runs.
pub fn checksum(world: &World) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for i in 0..world.len() {
        eat(world.alive[i] as u64);
        for k in 0..2 {
            eat(world.position[i][k].to_bits());
            eat(world.velocity[i][k].to_bits());
        }
    }
    h
}

/// Counters a run accumulates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub invalid_commands: u64,
    pub neighbour_overflow: u64,
}

/// The in-process executor: every brain and the world in one process.
pub struct Sim<B> {
    pub setup: SimSetup,
    pub world: World,
    /// One brain per slot; `None` once a robot is gone.
    pub brains: Vec<Option<B>>,
    pub broadcasts: Vec<Option<Payload>>,
    pub tick: u64,
    pub hoods: Neighbourhoods,
    pub counters: Counters,
    /// Link faults, partitions and noise in force.
    pub faults: Faults,
    /// Per slot: frozen robots do not act (the multi-process runtime's
    /// SIGSTOP, emulated); they get their last command again if `hold`.
    /// (A count: freezes nest.)
    pub frozen: Vec<u32>,
    pub hold: bool,
    last: Vec<Option<Command>>,
    medium: Medium,
    commands: Vec<Option<Command>>,
    accel: Vec<[f64; 2]>,
    msgs: Vec<Neighbour>,
}

impl<B: Behaviour> Sim<B> {
    pub fn new(setup: SimSetup, world: World, brains: Vec<B>) -> Sim<B> {
        assert_eq!(world.len(), brains.len(), "one brain per body");
        let n = world.len();
        let medium = Medium::new(setup.r_sense, setup.max_neighbours);
        let mut informed = setup.informed.clone();
        informed.resize(n, false);
        Sim {
            setup: SimSetup { informed, ..setup },
            world,
            brains: brains.into_iter().map(Some).collect(),
            broadcasts: vec![None; n],
            tick: 0,
            hoods: Neighbourhoods::default(),
            counters: Counters::default(),
            faults: Faults::new(0),
            frozen: vec![0; n],
            hold: true,
            last: vec![None; n],
            medium,
            commands: Vec::new(),
            accel: Vec::new(),
            msgs: Vec::new(),
        }
    }

    /// Simulated time of the current tick.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.setup.dt
    }

    /// Adds a robot at rest at `position`; returns its slot.
    pub fn add(&mut self, position: [f64; 2], brain: B, informed: bool) -> usize {
        let slot = self.world.add(position);
        self.brains.push(Some(brain));
        self.broadcasts.push(None);
        self.setup.informed.push(informed);
        self.frozen.push(0);
        self.last.push(None);
        slot
    }

    /// Takes a robot out of the world.
    pub fn remove(&mut self, slot: usize) {
        if slot < self.world.len() {
            self.world.alive[slot] = false;
            self.brains[slot] = None;
        }
    }

    /// Kills a robot but leaves its body where it is, as an obstacle.
    pub fn make_inert(&mut self, slot: usize) {
        if slot < self.world.len() && self.world.alive[slot] {
            self.world.make_inert(slot);
            self.brains[slot] = None;
            self.broadcasts[slot] = None;
        }
    }

    /// Runs one tick.
    pub fn step(&mut self) {
        self.hoods.build(&self.world, &mut self.medium, self.setup.r_body);
        self.counters.neighbour_overflow += self.hoods.overflow;
        let time = self.time();
        let robots = self.world.live_count() as u32;
        let target = self.setup.target_at(self.tick);
        let reference = self.setup.reference.as_ref().map(|r| r.sample(time));
        self.commands.clear();
        self.commands.resize(self.world.len(), None);
        let faulty = !self.faults.is_quiet();
        self.faults.remember(&self.world, &self.broadcasts);
        for i in 0..self.world.len() {
            let Some(brain) = self.brains[i].as_mut().filter(|_| self.world.acts(i)) else {
                continue;
            };
            // Every live robot's sense is built, frozen or not: the medium
            // cannot tell, and the faults' random draws stay in one order.
            let (position, velocity) = if faulty {
                self.faults.messages(&self.world, &self.hoods, &self.broadcasts, i, &mut self.msgs)
            } else {
                sense_messages(&self.world, &self.hoods, &self.broadcasts, i, &mut self.msgs);
                (self.world.position[i], self.world.velocity[i])
            };
            if self.frozen[i] > 0 {
                self.commands[i] = if self.hold { self.last[i] } else { None };
                continue;
            }
            let sense = Sense {
                tick: self.tick,
                time,
                dt: self.setup.dt,
                robots,
                target,
                reference: if self.setup.informed[i] { reference } else { None },
                position,
                velocity,
                neighbours: &self.msgs,
            };
            let c = brain.act(&sense);
            self.commands[i] = Some(c);
            self.last[i] = Some(c);
        }
        self.counters.invalid_commands +=
            apply_commands(&mut self.world, &self.commands, &mut self.broadcasts, &mut self.accel, &self.setup);
        self.tick += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Broadcasts its tick; a NaN every third tick.
    struct Echo;
    impl Behaviour for Echo {
        fn act(&mut self, s: &Sense) -> Command {
            let mut p = Payload::default();
            p.0[0] = s.tick as f64;
            let a = if s.tick % 3 == 2 { f64::NAN } else { 0.1 };
            Command { accel: [a, 0.0], payload: p }
        }
    }

    fn setup(n: usize) -> SimSetup {
        SimSetup {
            dt: 0.01,
            limits: Limits { max_speed: 3.0, max_accel: f64::INFINITY },
            r_sense: 2.5,
            r_body: 0.2,
            max_neighbours: 16,
            max_command_accel: 1e4,
            informed: vec![false; n],
            reference: None,
            targets: vec![(0, 0), (5, 1)],
        }
    }

    #[test]
    fn neighbours_see_last_ticks_payload_and_nan_is_counted() {
        let world = World::new(vec![[0.0, 0.0], [1.0, 0.0], [0.1, 0.1]]);
        let mut sim = Sim::new(setup(3), world, vec![Echo, Echo, Echo]);
        sim.step();
        assert!(sim.broadcasts.iter().all(|b| b.unwrap().0[0] == 0.0));
        sim.step();
        sim.step();
        assert_eq!(sim.counters.invalid_commands, 3, "tick 2 sent NaN from all three");
        // Contact between slots 0 and 2 (0.14 m < 0.4 m).
        assert_eq!(sim.hoods.contacts, vec![(0, 2)]);
        assert_eq!(sim.setup.target_at(4), 0);
        assert_eq!(sim.setup.target_at(5), 1);
    }

    #[test]
    fn same_inputs_same_checksum() {
        let run = || {
            let world = World::new(vec![[0.0, 0.0], [1.0, 0.5]]);
            let mut sim = Sim::new(setup(2), world, vec![Echo, Echo]);
            for _ in 0..50 {
                sim.step();
            }
            checksum(&sim.world)
        };
        assert_eq!(run(), run());
    }
}
