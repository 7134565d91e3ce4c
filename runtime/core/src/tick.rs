//! The tick: the one step every executor runs.
//!
//! A tick k: the medium builds each live robot's neighbourhood from positions
//! at k; the faults in force draw their losses, delays and noise; each acting
//! robot's sense (neighbours' payloads from k−1) goes out through an
//! [`Exchange`] and the commands come back; a robot that was not asked or did
//! not answer gets its held command (or none); the broadcasts are swapped in
//! and the world integrates to k+1.
//!
//! What differs between executors is only the [`Exchange`]: the in-process
//! one ([`InProcess`]) calls the behaviours directly, the physics process's
//! goes over iceoryx2. Because both run [`Tick::run`], a lockstep run without
//! deadline misses is bit-identical to `swarm sim` by construction.

use crate::dynamics::Dynamics;
use crate::faults::Faults;
pub use crate::medium::Neighbourhoods;
use crate::medium::{self, Medium};
use crate::message::{Broadcast, Command, Neighbour, Reference, Sense};
use crate::reference::ReferencePath;
use crate::sensing::{MotionCapture, Radio, RadioLink, Tracker};
use crate::world::{Limits, World};
use crate::{Behaviour, Vec2};

/// Everything that defines how a run ticks, apart from the brains.
#[derive(Clone, Debug)]
pub struct SimSetup {
    pub dt: f64,
    pub limits: Limits,
    /// How every robot moves under its command.
    pub dynamics: Dynamics,
    /// The motion-capture system robots see the world through (`None`: the
    /// world itself, exactly and at once).
    pub sensing: Option<MotionCapture>,
    /// The radio their setpoints go through (`None`: applied at once).
    pub radio: Option<RadioLink>,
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

/// Counters a run accumulates.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Commands that were not finite or too large (neutralised).
    pub invalid_commands: u64,
    /// Of those, each slot's (for the operator: `swarm run` sums them per
    /// robot program).
    pub invalid_by_slot: Vec<u64>,
    /// Neighbours dropped because a sense message was full.
    pub neighbour_overflow: u64,
    /// Robots asked for a command that did not answer in time.
    pub deadline_misses: u64,
}

/// The state a tick changes, and that a scenario acts on: the world, what
/// each robot last broadcast, the faults and freezes in force.
#[derive(Clone, Debug)]
pub struct Swarm {
    pub setup: SimSetup,
    pub world: World,
    pub broadcasts: Vec<Option<Broadcast>>,
    /// Link faults, partitions and noise in force.
    pub faults: Faults,
    /// The motion-capture system at work (`SimSetup::sensing`).
    pub tracker: Option<Tracker>,
    /// The radio at work (`SimSetup::radio`).
    pub radio: Option<Radio>,
    /// Per slot: freezes in force (they nest). A frozen robot is not asked;
    /// it gets its held command.
    pub frozen: Vec<u32>,
    /// Per slot: the last command it answered, for robots that are not asked
    /// or do not answer (with `hold`).
    pub held: Vec<Option<Command>>,
    /// Per slot: the goal a central planner told it (`Sense::goal`); `None`
    /// for every slot under the identity-less laws.
    pub goal: Vec<Option<Vec2>>,
    /// `hold` the last command for a robot that sends none, else zero.
    pub hold: bool,
    /// Ticks done.
    pub tick: u64,
    pub counters: Counters,
}

impl Swarm {
    /// The swarm at tick 0; faults drawn from `seed`.
    pub fn new(setup: SimSetup, world: World, seed: u64) -> Swarm {
        let n = world.len();
        let mut informed = setup.informed.clone();
        informed.resize(n, false);
        Swarm {
            tracker: setup.sensing.map(|m| Tracker::new(m, seed)),
            radio: setup.radio.map(|r| Radio::new(r, seed)),
            setup: SimSetup { informed, ..setup },
            world,
            broadcasts: vec![None; n],
            faults: Faults::new(seed),
            frozen: vec![0; n],
            held: vec![None; n],
            goal: vec![None; n],
            hold: true,
            tick: 0,
            counters: Counters::default(),
        }
    }

    /// Simulated time of the current tick.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.setup.dt
    }

    /// Adds a robot at rest at `position`; returns its slot.
    pub fn add(&mut self, position: Vec2, informed: bool) -> usize {
        let slot = self.world.add(position);
        self.setup.informed.push(informed);
        self.broadcasts.push(None);
        self.frozen.push(0);
        self.held.push(None);
        self.goal.push(None);
        slot
    }

    /// Takes a robot out of the world.
    pub fn remove(&mut self, slot: usize) {
        if slot < self.world.len() {
            self.world.alive[slot] = false;
        }
    }

    /// Kills a robot but leaves its body where it is, as an obstacle that
    /// sends nothing.
    pub fn make_inert(&mut self, slot: usize) {
        if slot < self.world.len() && self.world.alive[slot] {
            self.world.make_inert(slot);
            self.broadcasts[slot] = None;
        }
    }
}

/// The neighbour messages of one robot's sense, as the tick has them: read
/// straight from the world (no fault in force), or drawn by the faults.
#[derive(Clone, Copy, Debug)]
pub enum Neighbours<'a> {
    Medium { world: &'a World, broadcasts: &'a [Option<Broadcast>], slots: &'a [usize] },
    Drawn(&'a [Neighbour]),
}

impl Neighbours<'_> {
    pub fn len(&self) -> usize {
        match self {
            Neighbours::Medium { slots, .. } => slots.len(),
            Neighbours::Drawn(m) => m.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `k`-th message.
    #[inline]
    pub fn get(&self, k: usize) -> Neighbour {
        match self {
            Neighbours::Medium { world, broadcasts, slots } => medium::message(world, broadcasts, slots[k]),
            Neighbours::Drawn(m) => m[k],
        }
    }

    /// Copies the messages into `out`.
    pub fn fill(&self, out: &mut Vec<Neighbour>) {
        match self {
            Neighbours::Medium { world, broadcasts, slots } => medium::messages(world, broadcasts, slots, out),
            Neighbours::Drawn(m) => {
                out.clear();
                out.extend_from_slice(m);
            }
        }
    }
}

/// One robot's sense on its way out: a [`Sense`] whose neighbours are still
/// where the tick keeps them (the exchange writes them where they go).
#[derive(Clone, Copy, Debug)]
pub struct Outgoing<'a> {
    pub tick: u64,
    pub time: f64,
    pub dt: f64,
    pub robots: u32,
    pub target: u32,
    pub reference: Option<Reference>,
    pub goal: Option<Vec2>,
    pub position: Vec2,
    pub velocity: Vec2,
    pub neighbours: Neighbours<'a>,
}

impl Outgoing<'_> {
    /// The sense a behaviour gets, over messages copied into `neighbours`.
    pub fn sense<'b>(&self, neighbours: &'b [Neighbour]) -> Sense<'b> {
        Sense {
            tick: self.tick,
            time: self.time,
            dt: self.dt,
            robots: self.robots,
            target: self.target,
            reference: self.reference,
            goal: self.goal,
            position: self.position,
            velocity: self.velocity,
            neighbours,
        }
    }
}

/// What became of one slot's command this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reply {
    /// Not acting (dead, inert): no command.
    Absent,
    /// Acting but not asked (frozen, or its process not up yet): it gets its
    /// held command.
    Held,
    /// Asked, and no answer for this tick in time: a deadline miss. `late`
    /// is an answer to an earlier tick that came meanwhile (it is held from
    /// now on); `after` is this tick's answer, come after the deadline (held
    /// from the next tick on).
    Waiting { late: Option<Command>, after: Option<Command> },
    /// Answered in time.
    Answered(Command),
    /// Its process ended during the tick: no command, no miss.
    Gone,
}

impl Reply {
    /// Still waiting for this slot's answer?
    pub fn pending(&self) -> bool {
        matches!(self, Reply::Waiting { .. })
    }

    /// Was this slot asked this tick (it may answer)?
    pub fn asked(&self) -> bool {
        matches!(self, Reply::Waiting { .. } | Reply::Answered(_))
    }
}

/// How one tick's senses reach the robots and their commands come back.
pub trait Exchange {
    type Error;

    /// Whether `slot` can be asked this tick (its process is up).
    fn reachable(&self, _slot: usize) -> bool {
        true
    }

    /// The tick is about to send its senses.
    fn begin(&mut self, _tick: u64, _slots: usize) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Sends robot `slot` its sense.
    fn send(&mut self, slot: usize, sense: &Outgoing) -> Result<(), Self::Error>;

    /// Collects the answers: every slot sent to this tick starts as
    /// [`Reply::Waiting`]; set it to what came. `world` is there for robots
    /// found gone meanwhile. Returns true when the run was asked to stop
    /// (the tick still completes).
    fn gather(&mut self, tick: u64, world: &mut World, replies: &mut [Reply]) -> Result<bool, Self::Error>;
}

/// The tick's scratch memory: the medium's grid, the neighbourhoods and the
/// per-slot buffers. State comes in as a [`Swarm`].
pub struct Tick {
    medium: Medium,
    hoods: Neighbourhoods,
    msgs: Vec<Neighbour>,
    replies: Vec<Reply>,
    commands: Vec<Option<Command>>,
    accel: Vec<Vec2>,
}

impl Tick {
    pub fn new(setup: &SimSetup) -> Tick {
        Tick {
            medium: Medium::new(setup.r_sense, setup.max_neighbours),
            hoods: Neighbourhoods::default(),
            msgs: Vec::new(),
            replies: Vec::new(),
            commands: Vec::new(),
            accel: Vec::new(),
        }
    }

    /// Who sensed whom in the last tick.
    pub fn hoods(&self) -> &Neighbourhoods {
        &self.hoods
    }

    /// Runs tick `swarm.tick` and advances it. Returns true when the exchange
    /// was asked to stop.
    pub fn run<E: Exchange>(&mut self, swarm: &mut Swarm, exchange: &mut E) -> Result<bool, E::Error> {
        let n = swarm.world.len();
        self.hoods.build(&swarm.world, &mut self.medium, swarm.setup.r_body);
        swarm.counters.neighbour_overflow += self.hoods.overflow;
        let tick = swarm.tick;
        let time = swarm.time();
        let robots = swarm.world.live_count() as u32;
        let target = swarm.setup.target_at(tick);
        let reference = swarm.setup.reference.as_ref().map(|r| r.sample(time));
        exchange.begin(tick, n)?;
        // Who senses whom is the world's; what they sense of each other and
        // of themselves is the motion capture's report, if there is one.
        if let Some(t) = swarm.tracker.as_mut() {
            t.observe(tick, &swarm.world);
        }
        let seen = swarm.tracker.as_ref().map_or(&swarm.world, Tracker::view);
        // Remember every tick, and draw every acting robot's faulty messages,
        // asked this tick or not: the draws stay in one order.
        swarm.faults.remember(seen, &swarm.broadcasts);
        let faulty = !swarm.faults.is_quiet();
        self.replies.clear();
        self.replies.resize(n, Reply::Absent);
        for slot in 0..n {
            if !swarm.world.acts(slot) {
                continue;
            }
            let (position, velocity) = if faulty {
                swarm.faults.messages(seen, &self.hoods, &swarm.broadcasts, slot, &mut self.msgs)
            } else {
                (seen.position[slot], seen.velocity[slot])
            };
            if swarm.frozen[slot] > 0 || !exchange.reachable(slot) {
                self.replies[slot] = Reply::Held;
                continue;
            }
            let neighbours = if faulty {
                Neighbours::Drawn(&self.msgs)
            } else {
                Neighbours::Medium { world: seen, broadcasts: &swarm.broadcasts, slots: self.hoods.of(slot) }
            };
            let sense = Outgoing {
                tick,
                time,
                dt: swarm.setup.dt,
                robots,
                target,
                reference: if swarm.setup.informed[slot] { reference } else { None },
                goal: swarm.goal[slot],
                position,
                velocity,
                neighbours,
            };
            exchange.send(slot, &sense)?;
            self.replies[slot] = Reply::Waiting { late: None, after: None };
        }
        let stop = exchange.gather(tick, &mut swarm.world, &mut self.replies)?;
        self.commands.clear();
        self.commands.resize(n, None);
        for slot in 0..n {
            let held = &mut swarm.held[slot];
            self.commands[slot] = match self.replies[slot] {
                Reply::Absent | Reply::Gone => None,
                Reply::Held => held.filter(|_| swarm.hold),
                Reply::Answered(c) => {
                    *held = Some(c);
                    Some(c)
                }
                Reply::Waiting { late, after } => {
                    swarm.counters.deadline_misses += 1;
                    if late.is_some() {
                        *held = late;
                    }
                    let c = held.filter(|_| swarm.hold);
                    if after.is_some() {
                        *held = after;
                    }
                    c
                }
            };
        }
        swarm.counters.invalid_commands += apply_commands(
            &mut swarm.world,
            &self.commands,
            &mut swarm.broadcasts,
            &mut self.accel,
            swarm.radio.as_mut(),
            &swarm.setup,
            &mut swarm.counters.invalid_by_slot,
        );
        swarm.tick += 1;
        Ok(stop)
    }
}

/// Applies this tick's commands: sanitises each (counting the invalid ones),
/// swaps the broadcasts in, sends the setpoints through the radio and
/// integrates the world over `dt`. `commands[slot]`
/// is `None` for a robot that sent nothing (it then keeps its last broadcast
/// and gets zero acceleration); a command of kind 0 broadcasts nothing from
/// now on.
fn apply_commands(
    world: &mut World,
    commands: &[Option<Command>],
    broadcasts: &mut [Option<Broadcast>],
    accel: &mut Vec<Vec2>,
    radio: Option<&mut Radio>,
    setup: &SimSetup,
    invalid_by_slot: &mut Vec<u64>,
) -> u64 {
    let mut invalid = 0;
    accel.clear();
    accel.resize(world.len(), Vec2::zeros());
    for (i, c) in commands.iter().enumerate() {
        if !world.alive[i] {
            continue;
        }
        if let Some(c) = c {
            let (c, bad) = c.sanitized(setup.max_command_accel);
            if bad {
                invalid += 1;
                if invalid_by_slot.len() <= i {
                    invalid_by_slot.resize(world.len(), 0);
                }
                invalid_by_slot[i] += 1;
            }
            accel[i] = c.accel.into();
            broadcasts[i] = c.broadcast();
        }
    }
    // The broadcasts are the workstation's; only the setpoints fly.
    if let Some(r) = radio {
        r.carry(world, accel);
    }
    world.step(accel, setup.dt, setup.limits, &setup.dynamics);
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

/// The in-process exchange: every brain in this process, called in slot
/// order as each sense is built.
pub struct InProcess<B> {
    /// One brain per slot; `None` once a robot is gone.
    pub brains: Vec<Option<B>>,
    answers: Vec<Option<Command>>,
    msgs: Vec<Neighbour>,
}

impl<B: Behaviour> InProcess<B> {
    pub fn new(brains: Vec<B>) -> InProcess<B> {
        InProcess { brains: brains.into_iter().map(Some).collect(), answers: Vec::new(), msgs: Vec::new() }
    }

    /// Gives `slot` a brain (a robot added, or restarted with a fresh one).
    pub fn put(&mut self, slot: usize, brain: B) {
        if slot >= self.brains.len() {
            self.brains.resize_with(slot + 1, || None);
        }
        self.brains[slot] = Some(brain);
    }

    /// Drops `slot`'s brain (the robot is gone).
    pub fn drop_brain(&mut self, slot: usize) {
        if let Some(b) = self.brains.get_mut(slot) {
            *b = None;
        }
    }
}

impl<B: Behaviour> Exchange for InProcess<B> {
    type Error = std::convert::Infallible;

    fn reachable(&self, slot: usize) -> bool {
        self.brains.get(slot).is_some_and(|b| b.is_some())
    }

    fn begin(&mut self, _tick: u64, slots: usize) -> Result<(), Self::Error> {
        self.answers.clear();
        self.answers.resize(slots, None);
        Ok(())
    }

    fn send(&mut self, slot: usize, sense: &Outgoing) -> Result<(), Self::Error> {
        sense.neighbours.fill(&mut self.msgs);
        if let Some(brain) = self.brains[slot].as_mut() {
            self.answers[slot] = Some(brain.act(&sense.sense(&self.msgs)));
        }
        Ok(())
    }

    fn gather(&mut self, _tick: u64, _world: &mut World, replies: &mut [Reply]) -> Result<bool, Self::Error> {
        for (r, a) in replies.iter_mut().zip(self.answers.drain(..)) {
            if let (true, Some(c)) = (r.pending(), a) {
                *r = Reply::Answered(c);
            }
        }
        Ok(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Kind, Payload};

    /// Every brain and the world in one process: a [`Swarm`] ticked through
    /// [`InProcess`], for the tests of the tick alone.
    pub struct Sim<B> {
        pub swarm: Swarm,
        pub exchange: InProcess<B>,
        pub tick: Tick,
    }

    impl<B: Behaviour> Sim<B> {
        pub fn new(setup: SimSetup, world: World, brains: Vec<B>) -> Sim<B> {
            assert_eq!(world.len(), brains.len(), "one brain per body");
            let tick = Tick::new(&setup);
            Sim { swarm: Swarm::new(setup, world, 0), exchange: InProcess::new(brains), tick }
        }

        /// Runs one tick.
        pub fn step(&mut self) {
            let Ok(_) = self.tick.run(&mut self.swarm, &mut self.exchange);
        }
    }

    /// Answers as scripted per tick: `Some(reply)` for slot 0.
    struct Scripted(Vec<Reply>);
    impl Exchange for Scripted {
        type Error = ();
        fn send(&mut self, _: usize, _: &Outgoing) -> Result<(), ()> {
            Ok(())
        }
        fn gather(&mut self, tick: u64, world: &mut World, replies: &mut [Reply]) -> Result<bool, ()> {
            let r = self.0[tick as usize];
            if r == Reply::Gone {
                world.alive[0] = false;
            }
            replies[0] = r;
            Ok(false)
        }
    }

    /// A late answer to an earlier tick is held from the tick it came; one
    /// for this tick after the deadline from the next; a gone robot gets
    /// nothing and is no miss.
    #[test]
    fn late_and_after_deadline_answers_are_held_when_they_should_be() {
        let c = |a: f64| Command::new([a, 0.0], None);
        let script = vec![
            Reply::Answered(c(1.0)),
            Reply::Waiting { late: Some(c(2.0)), after: None },
            Reply::Waiting { late: None, after: Some(c(3.0)) },
            Reply::Waiting { late: None, after: None },
            Reply::Gone,
        ];
        let mut swarm = Swarm::new(setup(1), World::new(vec![Vec2::zeros()]), 0);
        let mut tick = Tick::new(&swarm.setup);
        let mut ex = Scripted(script);
        let mut v = Vec::new();
        for _ in 0..5 {
            let before = swarm.world.velocity[0][0];
            tick.run(&mut swarm, &mut ex).unwrap();
            v.push(((swarm.world.velocity[0][0] - before) / 0.01).round());
        }
        // Ticks 0-3 applied 1, 2 (late, held now), 2 (this tick's came
        // after the deadline), 3 (held from then on); tick 4: gone.
        assert_eq!(&v[..4], &[1.0, 2.0, 2.0, 3.0]);
        assert_eq!(swarm.counters.deadline_misses, 3, "ticks 1-3 missed; the gone robot did not");
        assert!(!swarm.world.alive[0]);
    }

    const TEST: Kind = Kind::named("test");

    /// `accel`, broadcasting `payload` under the tests' kind.
    fn sending(accel: [f64; 2], payload: Payload) -> Command {
        Command::new(accel, Some(Broadcast { kind: TEST, payload }))
    }

    /// Broadcasts its tick; a NaN every third tick.
    struct Echo;
    impl Behaviour for Echo {
        fn act(&mut self, s: &Sense) -> Command {
            let mut p = Payload::default();
            p.0[0] = s.tick as f64;
            let a = if s.tick % 3 == 2 { f64::NAN } else { 0.1 };
            sending([a, 0.0], p)
        }
    }

    /// Broadcasts its tick without saying its kind.
    struct Unlabelled;
    impl Behaviour for Unlabelled {
        fn act(&mut self, s: &Sense) -> Command {
            let mut p = Payload::default();
            p.0[0] = 1.0 + s.tick as f64;
            Command { payload: p, ..Command::new([0.5, 0.0], None) }
        }
    }

    fn setup(n: usize) -> SimSetup {
        SimSetup {
            dt: 0.01,
            limits: Limits { max_speed: 3.0, max_accel: f64::INFINITY },
            dynamics: Dynamics::DoubleIntegrator,
            sensing: None,
            radio: None,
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
        let world = World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.0), Vec2::new(0.1, 0.1)]);
        let mut sim = Sim::new(setup(3), world, vec![Echo, Echo, Echo]);
        sim.step();
        assert!(sim.swarm.broadcasts.iter().all(|b| b.unwrap().payload.0[0] == 0.0));
        assert!(sim.swarm.broadcasts.iter().all(|b| b.unwrap().kind == TEST));
        sim.step();
        sim.step();
        assert_eq!(sim.swarm.counters.invalid_commands, 3, "tick 2 sent NaN from all three");
        assert_eq!(sim.swarm.counters.invalid_by_slot, [1, 1, 1], "one of each");
        // Contact between slots 0 and 2 (0.14 m < 0.4 m).
        assert_eq!(sim.tick.hoods().contacts, vec![(0, 2)]);
        assert_eq!(sim.swarm.setup.target_at(4), 0);
        assert_eq!(sim.swarm.setup.target_at(5), 1);
    }

    /// Broadcasts the goal it was told, 99 for none.
    struct Told;
    impl Behaviour for Told {
        fn act(&mut self, s: &Sense) -> Command {
            let mut p = Payload::default();
            p.0[..2].copy_from_slice(s.goal.unwrap_or(Vec2::repeat(99.0)).as_slice());
            sending([0.0; 2], p)
        }
    }

    /// A slot's goal reaches that robot's sense and no other's; a robot
    /// added later starts without one.
    #[test]
    fn a_planners_goal_reaches_its_own_robot() {
        let world = World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.0)]);
        let mut sim = Sim::new(setup(2), world, vec![Told, Told]);
        sim.swarm.goal[1] = Some(Vec2::new(3.0, -4.0));
        let slot = sim.swarm.add(Vec2::new(0.5, 0.5), false);
        sim.exchange.put(slot, Told);
        sim.step();
        let told = |s: usize| sim.swarm.broadcasts[s].map(|b| [b.payload.0[0], b.payload.0[1]]);
        assert_eq!((told(0), told(1), told(2)), (Some([99.0; 2]), Some([3.0, -4.0]), Some([99.0; 2])));
    }

    /// A robot that broadcasts words without a kind is counted every tick,
    /// moves as it asked, and its neighbours hear no payload from it.
    #[test]
    fn a_payload_without_a_kind_is_counted_and_not_heard() {
        let world = World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.0)]);
        let mut sim = Sim::new(setup(2), world, vec![Unlabelled, Unlabelled]);
        sim.step();
        sim.step();
        assert_eq!(sim.swarm.counters.invalid_commands, 4);
        assert_eq!(sim.swarm.broadcasts, vec![None, None]);
        assert!(sim.swarm.world.velocity[0][0] > 0.0, "its acceleration stands");
    }

    #[test]
    fn same_inputs_same_checksum() {
        let run = || {
            let world = World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.5)]);
            let mut sim = Sim::new(setup(2), world, vec![Echo, Echo]);
            for _ in 0..50 {
                sim.step();
            }
            checksum(&sim.swarm.world)
        };
        assert_eq!(run(), run());
    }

    /// An exchange that answers nobody: every asked robot misses.
    struct Silent;
    impl Exchange for Silent {
        type Error = ();
        fn send(&mut self, _: usize, _: &Outgoing) -> Result<(), ()> {
            Ok(())
        }
        fn gather(&mut self, _: u64, _: &mut World, _: &mut [Reply]) -> Result<bool, ()> {
            Ok(false)
        }
    }

    #[test]
    fn misses_are_counted_and_held_commands_applied() {
        let mut swarm = Swarm::new(setup(2), World::new(vec![Vec2::zeros(), Vec2::new(1.0, 0.0)]), 0);
        let mut tick = Tick::new(&swarm.setup);
        let push = Command::new([1.0, 0.0], None);
        swarm.held = vec![Some(push), None];
        swarm.frozen[1] = 1;
        tick.run(&mut swarm, &mut Silent).unwrap();
        assert_eq!(swarm.counters.deadline_misses, 1, "slot 0 was asked and missed; slot 1 was frozen");
        assert!(swarm.world.velocity[0][0] > 0.0, "slot 0 got its held command");
        assert_eq!(swarm.world.velocity[1], Vec2::zeros());
        swarm.hold = false;
        let v = swarm.world.velocity[0][0];
        tick.run(&mut swarm, &mut Silent).unwrap();
        assert_eq!(swarm.world.velocity[0][0], v, "without hold a miss gets no acceleration");
    }
}
