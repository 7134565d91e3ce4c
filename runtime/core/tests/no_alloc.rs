//! The tick path allocates nothing in steady state. The core's
//! tick (neighbourhoods, senses, faults, commands, the world's step) runs
//! through the in-process exchange under a counting allocator; after a
//! warm-up in which every buffer reaches its size, 100 more ticks must not
//! allocate once.

// A counting allocator needs `unsafe impl GlobalAlloc`: the one place the
// core's tests allow it.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use swarm_core::sensing::{MotionCapture, RadioLink};
use swarm_core::tick::{InProcess, SimSetup, Swarm, Tick};
use swarm_core::world::{Limits, World};
use swarm_core::{Behaviour, Broadcast, Command, Dynamics, Kind, Payload, Sense, Vec2, Vehicle};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; counting is a relaxed atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout goes to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Drifts towards its neighbours' mean and broadcasts its tick: reads every
/// part of the sense, allocates nothing itself.
struct Gather;

impl Behaviour for Gather {
    fn act(&mut self, s: &Sense) -> Command {
        let n = s.neighbours.len().max(1) as f64;
        let (sx, sy) = s.neighbours.iter().fold((0.0, 0.0), |a, m| (a.0 + m.position[0], a.1 + m.position[1]));
        let mut p = Payload::default();
        p.0[0] = s.tick as f64;
        let told = Broadcast { kind: Kind::named("gather"), payload: p };
        Command::new([sx / n - s.position[0], sy / n - s.position[1]], Some(told))
    }
}

/// Allocations in 100 ticks after 50, of 150 robots gathering under `dynamics`,
/// `sensing` and `radio`.
fn steady_state_allocations(dynamics: Dynamics, sensing: Option<MotionCapture>, radio: Option<RadioLink>) -> u64 {
    let n = 150;
    let positions = (0..n).map(|i| Vec2::new((i % 15) as f64 * 1.1, (i / 15) as f64 * 1.1)).collect();
    let setup = SimSetup {
        dt: 0.01,
        limits: Limits { max_speed: 3.0, max_accel: f64::INFINITY },
        dynamics,
        sensing,
        radio,
        r_sense: 2.5,
        r_body: 0.2,
        max_neighbours: 48,
        max_command_accel: 1e4,
        informed: vec![false; n],
        reference: None,
        targets: vec![(0, 0)],
    };
    let mut swarm = Swarm::new(setup, World::new(positions), 7);
    let mut tick = Tick::new(&swarm.setup);
    let mut exchange = InProcess::new((0..n).map(|_| Gather).collect());
    for _ in 0..50 {
        tick.run(&mut swarm, &mut exchange).unwrap();
    }
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    for _ in 0..100 {
        tick.run(&mut swarm, &mut exchange).unwrap();
    }
    COUNTING.store(false, Ordering::Relaxed);
    assert_eq!(swarm.tick, 150);
    ALLOCATIONS.load(Ordering::Relaxed)
}

#[test]
fn the_tick_path_allocates_nothing_in_steady_state() {
    assert_eq!(steady_state_allocations(Dynamics::DoubleIntegrator, None, None), 0, "double integrators");
    let mocap = MotionCapture { position_noise: 0.01, velocity_noise: 0.02, period: 2, latency: 3 };
    let radio = RadioLink { latency: 2, loss: 0.1 };
    let quad = Dynamics::Quadrotor(Vehicle::CRAZYFLIE);
    assert_eq!(steady_state_allocations(quad, Some(mocap), Some(radio)), 0, "quadrotors, motion capture and radio");
}
