//! What a scenario event does, parsed: each action holds exactly the keys it
//! reads, checked when the scenario is loaded (a trajectory is a path by
//! then, a count a number of robots or a share of them).

use serde::{Deserialize, Serialize};
use swarm_core::faults::Partition;
use swarm_core::reference::ReferencePath;

/// An action's name as written (`action = "kill"`).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ActionKind {
    Add,
    Kill,
    Remove,
    Freeze,
    Restart,
    Link,
    Noise,
    Partition,
    Shape,
    Reference,
    Stop,
    /// A fault of one of the run's hosts (`swarm run --hosts`): its robots'
    /// machine dies, or its link drops or slows.
    Host,
}

impl ActionKind {
    pub fn name(self) -> &'static str {
        match self {
            ActionKind::Add => "add",
            ActionKind::Kill => "kill",
            ActionKind::Remove => "remove",
            ActionKind::Freeze => "freeze",
            ActionKind::Restart => "restart",
            ActionKind::Link => "link",
            ActionKind::Noise => "noise",
            ActionKind::Partition => "partition",
            ActionKind::Shape => "shape",
            ActionKind::Reference => "reference",
            ActionKind::Stop => "stop",
            ActionKind::Host => "host",
        }
    }

    /// Actions that pick existing robots.
    pub fn selects(self) -> bool {
        use ActionKind::*;
        matches!(self, Kill | Remove | Freeze | Restart | Link | Noise)
    }

    /// Actions that may last `duration` seconds (every `host` fault but a kill).
    pub fn lasts(self) -> bool {
        use ActionKind::*;
        matches!(self, Freeze | Link | Noise | Partition | Host)
    }
}

/// How many robots an action asks for.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum Count {
    /// `count = n`, at least 1.
    Robots(usize),
    /// `percent = p`, in (0, 100]: of the robots alive when it fires, at least one.
    Percent(f64),
}

impl Count {
    /// How many robots this asks for when `live` robots are alive.
    pub fn of(self, live: usize) -> usize {
        match self {
            Count::Robots(n) => n,
            Count::Percent(p) => ((p / 100.0 * live as f64).round() as usize).max(1),
        }
    }
}

/// Which robots an action picks.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum Selection {
    Random,
    /// Nearest the swarm's centroid.
    Centroid,
    /// Farthest from the centroid.
    Boundary,
    /// Inside `[x0, y0, x1, y1]` (x0 < x1, y0 < y1), in random order.
    Region([f64; 4]),
}

impl Selection {
    /// As events.csv shows it.
    pub fn name(self) -> &'static str {
        match self {
            Selection::Random => "random",
            Selection::Centroid => "centroid",
            Selection::Boundary => "boundary",
            Selection::Region(_) => "region",
        }
    }
}

/// The robots an action that selects acts on.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    pub count: Count,
    pub select: Selection,
}

/// Where an `add` puts its robots.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum Place {
    /// At the swarm's edge, within sensing range of robots there.
    Edge,
    /// Around this point.
    Near([f64; 2]),
}

/// Where a `partition` splits the swarm.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum Split {
    /// `line = [x0, y0, x1, y1]`: the infinite line through two different points.
    Line([f64; 4]),
    /// `region = [x0, y0, x1, y1]`: inside from outside.
    Region([f64; 4]),
}

impl Split {
    /// The world's fault for this split.
    pub fn partition(self) -> Partition {
        match self {
            Split::Line(l) => Partition::Line { a: [l[0], l[1]], b: [l[2], l[3]] },
            Split::Region(r) => Partition::Region { min: [r[0], r[1]], max: [r[2], r[3]] },
        }
    }
}

/// A `shape` event's new target.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub enum ShapeChange {
    /// One of the config's shapes (0 = `formation.shape`).
    Index(u32),
    /// A drawn shape: rows top to bottom, `#` black and `.` white (checked
    /// when parsed; what the live interface's grid editor sends).
    Drawn(Vec<String>),
}

/// What a `host` event does to its host.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum HostFault {
    /// SIGKILL of the host's daemon and every robot it runs (a machine that
    /// loses power): over at once.
    Kill,
    /// The host's link drops (senses and commands lost both ways) for `duration` s.
    Partition { duration: f64 },
    /// The host's commands leave it `ms` late, for `duration` s.
    Delay { duration: f64, ms: u32 },
}

impl HostFault {
    pub fn name(self) -> &'static str {
        match self {
            HostFault::Kill => "kill",
            HostFault::Partition { .. } => "partition",
            HostFault::Delay { .. } => "delay",
        }
    }
}

/// What an event does, with exactly the keys it reads.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub enum Action {
    /// New robots (each in a new slot).
    Add { count: Count, place: Place },
    /// SIGKILL; an `inert` body stays as an obstacle.
    Kill { targets: Targets, inert: bool },
    /// A graceful leave.
    Remove { targets: Targets },
    /// SIGSTOP for `duration` s.
    Freeze { targets: Targets, duration: f64 },
    /// SIGKILL and a fresh robot in the same place.
    Restart { targets: Targets },
    /// The targets' messages are lost (`drop`, a probability), late by
    /// `delay` ticks plus up to `jitter`, or duplicated, for `duration` s.
    Link { targets: Targets, duration: f64, drop: f64, delay: u32, jitter: u32, duplicate: f64 },
    /// Gaussian noise of `std` m on what the targets sense, for `duration` s.
    Noise { targets: Targets, duration: f64, std: f64 },
    /// No message crosses `split`, for `duration` s.
    Partition { split: Split, duration: f64 },
    /// A new target shape from now on.
    Shape(ShapeChange),
    /// A new reference trajectory from now on.
    Reference(ReferencePath),
    /// The run ends.
    Stop,
    /// A fault of host `host` of the run (1 = the first given).
    Host { host: usize, fault: HostFault },
}

impl Action {
    pub fn kind(&self) -> ActionKind {
        match self {
            Action::Add { .. } => ActionKind::Add,
            Action::Kill { .. } => ActionKind::Kill,
            Action::Remove { .. } => ActionKind::Remove,
            Action::Freeze { .. } => ActionKind::Freeze,
            Action::Restart { .. } => ActionKind::Restart,
            Action::Link { .. } => ActionKind::Link,
            Action::Noise { .. } => ActionKind::Noise,
            Action::Partition { .. } => ActionKind::Partition,
            Action::Shape(_) => ActionKind::Shape,
            Action::Reference(_) => ActionKind::Reference,
            Action::Stop => ActionKind::Stop,
            Action::Host { .. } => ActionKind::Host,
        }
    }

    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// The robots it picks, for actions that select.
    pub fn targets(&self) -> Option<&Targets> {
        match self {
            Action::Kill { targets, .. }
            | Action::Remove { targets }
            | Action::Freeze { targets, .. }
            | Action::Restart { targets }
            | Action::Link { targets, .. }
            | Action::Noise { targets, .. } => Some(targets),
            _ => None,
        }
    }

    /// How long it lasts, s, for actions that end (a host kill does not).
    pub fn duration(&self) -> Option<f64> {
        match *self {
            Action::Freeze { duration, .. }
            | Action::Link { duration, .. }
            | Action::Noise { duration, .. }
            | Action::Partition { duration, .. }
            | Action::Host { fault: HostFault::Partition { duration } | HostFault::Delay { duration, .. }, .. } => {
                Some(duration)
            }
            _ => None,
        }
    }

    /// Whether it takes robots out of the world for good (a kill, a remove,
    /// a host's kill).
    pub fn shrinks(&self) -> bool {
        matches!(self, Action::Kill { .. } | Action::Remove { .. } | Action::Host { fault: HostFault::Kill, .. })
    }
}
