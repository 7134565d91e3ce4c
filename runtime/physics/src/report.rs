//! What physics reports when it ends (`physics.json`, which the supervisor
//! reads into `swarm run --json`).

use crate::phases::Misses;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarm_core::latency::HopStats;
use swarm_experiment::config::Mode;
use swarm_experiment::observer::Summary;

/// Percentiles of a latency, µs.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl From<HopStats> for Percentiles {
    fn from(h: HopStats) -> Percentiles {
        Percentiles { p50: h.p50, p99: h.p99, p999: h.p999, max: h.max }
    }
}

/// The robot whose control loop was slowest (p99), by slot: for the
/// operator, never shown to a behaviour.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct WorstRobot {
    pub slot: usize,
    pub loop_us: HopStats,
}

/// The control loop's latency while scenario events act and while none do, µs.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct EventWindows {
    pub during_us: HopStats,
    pub outside_us: HopStats,
}

/// The tick loop's own figures, as `swarm run --json` prints them.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LoopFigures {
    pub mode: Mode,
    pub deadline_misses: u64,
    pub late_commands: u64,
    pub robots_lost: u64,
    /// Commands (and READYs) not taken: from a process that did not carry
    /// its slot's token, or not from the publisher admitted for the slot.
    #[serde(default)]
    pub rejected_commands: u64,
    /// Realtime only: ticks that physics itself started more than
    /// [`MAX_LAG`](crate::MAX_LAG) behind the wall-clock schedule, and how far the schedule
    /// slipped in all (s).
    pub overruns: u64,
    pub slip_s: f64,
    /// Physics publishing a tick to having all its commands, µs.
    pub tick_latency_us: Percentiles,
    /// Every hop of the control loop (`sense_to_wake`, `compute`,
    /// `command_to_physics`, `loop`, `tick`, `jitter`), µs.
    pub latency_us: BTreeMap<String, HopStats>,
    pub worst_robot: Option<WorstRobot>,
    /// Each phase of physics' tick (`1_prelude`: scenario and
    /// neighbourhoods, `2_sense`, `3_wait`, `4_apply`, `5_observe`), µs.
    #[serde(default)]
    pub phases_us: BTreeMap<String, HopStats>,
    /// Where the deadline misses fell.
    #[serde(default)]
    pub misses: Misses,
    /// The scheduling physics asked for and got (`[runtime]
    /// physics_priority`): `fifo 10`, `nice -10` or `normal`, with why not.
    #[serde(default)]
    pub physics_sched: String,
    /// Where the observer ran (`thread`, or `inline` when a scenario's
    /// conditions read its figures) and the frames it never saw: a full
    /// queue drops them in realtime rather than hold the tick.
    #[serde(default)]
    pub observer: String,
    #[serde(default)]
    pub observer_frames_dropped: u64,
    /// CPU of physics' tick thread over the tick loop, s, and per robot-tick
    /// (a sense sent, its command taken), µs: what one robot costs physics.
    #[serde(default)]
    pub loop_cpu_s: f64,
    #[serde(default)]
    pub cpu_us_per_robot_tick: f64,
    /// CPU of physics' live threads by name as the tick loop ended, s (the
    /// tick thread is `swarm-physics`, `serve` beside it), and `process`:
    /// the whole process's, threads that ended included (the observer's
    /// thread has ended by then: it is `process` less the others).
    #[serde(default)]
    pub threads_cpu_s: BTreeMap<String, f64>,
    /// What a robot of this machine and one on a host cost physics, each
    /// per robot-tick (the remote figures 0 without hosts).
    #[serde(default)]
    pub robot_cost: Option<RobotCost>,
}

/// What one robot-tick of each kind of robot costs physics, µs: its sense
/// built and sent, its command taken (a local robot's over iceoryx2 with its
/// wake-up; a remote one's in its host's frame, with its share of the
/// frames' sealing, sending, opening and of the Zenoh threads' CPU over the
/// loop). The world's own work (neighbourhoods, the step, the observer) is
/// neither's.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct RobotCost {
    pub local_us: f64,
    pub remote_us: f64,
    pub local_robot_ticks: u64,
    pub remote_robot_ticks: u64,
    /// The Zenoh threads' CPU over the loop, s (in `remote_us`).
    pub zenoh_threads_cpu_s: f64,
    /// `remote_us` in parts: senses built into frames; frames sealed and
    /// handed to Zenoh; frames opened, commands taken; Zenoh's threads.
    pub remote_send_us: f64,
    pub remote_flush_us: f64,
    pub remote_gather_us: f64,
    pub remote_zenoh_us: f64,
    /// An empty interval on the thread's CPU clock, taken off each timed
    /// interval (a send phase, a flush, a gather's pass that took commands
    /// from hosts), µs.
    pub clock_us: f64,
}

/// What physics reports when it ends.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PhysicsReport {
    pub summary: Summary,
    #[serde(flatten)]
    pub figures: LoopFigures,
    /// The hops' HDR histograms (V2, base64, `name data` per line).
    pub histograms: String,
    /// A scenario's `add`: physics asking for the process -> its first
    /// command, µs.
    pub join_us: HopStats,
    /// Of that: asking -> its READY read.
    #[serde(default)]
    pub join_ready_us: HopStats,
    /// With a scenario: loop latency inside any event's window and outside.
    pub event_windows: Option<EventWindows>,
    /// CLOCK_MONOTONIC of the first tick, ns.
    pub first_tick_ns: u64,
    /// Per host of `--hosts` (in their order): what physics measured of it.
    #[serde(default)]
    pub hosts: Vec<crate::wire::HostReport>,
    /// Whether the run was stopped early.
    pub stopped: bool,
    /// Per robot program (`[runtime] agents`, in their order).
    #[serde(default)]
    pub programs: Vec<crate::wire::figures::ProgramFigures>,
    /// Wall time of the tick loop alone, s.
    pub tick_loop_s: f64,
}
