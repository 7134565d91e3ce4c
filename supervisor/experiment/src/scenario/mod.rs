//! Scenarios: a TOML timeline of membership changes and faults.
//!
//! ```toml
//! seed = 7                      # random selections (default: the run's seed)
//!
//! [[event]]
//! name = "formed"               # optional, for `after`
//! when = { metric = "entering", at_least = 1.0, for = 2.0 }
//! action = "kill"
//! percent = 10                  # or count = 3
//! select = "random"             # random | centroid | boundary | region (with region = [x0, y0, x1, y1])
//!
//! [[event]]
//! after = { event = "formed", delay = 5.0 }
//! action = "add"
//! count = 2
//! place = [12.0, 0.0]           # or place = "edge"
//! ```
//!
//! Triggers: `at` (simulated seconds), `when` (a live metric held for a while),
//! `after` (another event plus a delay). `every` + `times` repeat an event.
//! Actions: add, kill, remove, freeze, restart, link, noise, partition, shape
//! (`shape = 1`, or a drawn `grid = ["##.", ".##"]`), reference, stop, and
//! `host` (`host = 1`, `fault = "kill"`, `"partition"` or `"delay"` with
//! `duration` and, for a delay, `delay_ms`): a fault of one of the run's hosts.
//! [`write`] turns events back into a file (the live session's record).

use crate::error::{InputError, line_col, locate};
use serde::Deserialize;
use std::path::Path;

/// What an event does.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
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

impl Action {
    pub fn name(self) -> &'static str {
        match self {
            Action::Add => "add",
            Action::Kill => "kill",
            Action::Remove => "remove",
            Action::Freeze => "freeze",
            Action::Restart => "restart",
            Action::Link => "link",
            Action::Noise => "noise",
            Action::Partition => "partition",
            Action::Shape => "shape",
            Action::Reference => "reference",
            Action::Stop => "stop",
            Action::Host => "host",
        }
    }

    /// Actions that pick existing robots.
    pub fn selects(self) -> bool {
        matches!(self, Action::Kill | Action::Remove | Action::Freeze | Action::Restart | Action::Link | Action::Noise)
    }

    /// Actions that last `duration` seconds (and `host`, but for a kill:
    /// see [`Event::lasts`]).
    pub fn lasts(self) -> bool {
        matches!(self, Action::Freeze | Action::Link | Action::Noise | Action::Partition | Action::Host)
    }
}

/// What a `host` event does to its host.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum HostFault {
    /// SIGKILL of the host's daemon and every robot it runs (a machine that
    /// loses power).
    Kill,
    /// The host's link drops (senses and commands lost both ways) for `duration`.
    Partition,
    /// The host's commands leave it `delay_ms` late, for `duration`.
    Delay,
}

impl HostFault {
    pub fn name(self) -> &'static str {
        match self {
            HostFault::Kill => "kill",
            HostFault::Partition => "partition",
            HostFault::Delay => "delay",
        }
    }
}

/// Which robots an action picks.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    #[default]
    Random,
    /// Nearest the swarm's centroid.
    Centroid,
    /// Farthest from the centroid.
    Boundary,
    /// Inside `region`.
    Region,
}

#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct When {
    /// `entering`, `coverage` or `negotiation_error`.
    pub metric: String,
    pub at_least: Option<f64>,
    pub at_most: Option<f64>,
    /// Held for this long, s.
    #[serde(default, rename = "for")]
    pub hold: f64,
}

#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct After {
    pub event: String,
    #[serde(default)]
    pub delay: f64,
}

#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(untagged)]
pub enum Place {
    Point([f64; 2]),
    Word(String),
}

/// One event as written.
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Event {
    pub name: Option<String>,
    pub at: Option<f64>,
    pub when: Option<When>,
    pub after: Option<After>,
    pub action: Action,
    pub count: Option<i64>,
    pub percent: Option<f64>,
    #[serde(default)]
    pub select: Select,
    pub region: Option<[f64; 4]>,
    pub place: Option<Place>,
    pub duration: Option<f64>,
    #[serde(default)]
    pub inert: bool,
    pub drop: Option<f64>,
    pub delay: Option<i64>,
    pub jitter: Option<i64>,
    pub duplicate: Option<f64>,
    pub std: Option<f64>,
    pub line: Option<[f64; 4]>,
    pub shape: Option<i64>,
    /// A shape drawn in place of `shape`'s index: rows top to bottom, `#`
    /// black and `.` white (what the live interface's grid editor sends).
    pub grid: Option<Vec<String>>,
    pub every: Option<f64>,
    /// With `every`: how many times in all.
    pub times: Option<i64>,
    pub trajectory: Option<toml::Value>,
    /// `host`: which of the run's hosts, 1 for the first given.
    pub host: Option<i64>,
    pub fault: Option<HostFault>,
    /// A `host` delay: how late each command leaves the host, ms.
    pub delay_ms: Option<i64>,
}

impl Event {
    /// Whether this event lasts `duration` seconds (then ends).
    pub fn lasts(&self) -> bool {
        self.action.lasts() && !(self.action == Action::Host && self.fault == Some(HostFault::Kill))
    }

    /// A `host` event's host as an index into the run's hosts (0 = the first).
    pub fn host_index(&self) -> Option<usize> {
        self.host.filter(|&h| h >= 1).map(|h| h as usize - 1)
    }

    /// An event of `action` with every other key left out.
    pub fn new(action: Action) -> Event {
        Event {
            name: None,
            at: None,
            when: None,
            after: None,
            action,
            count: None,
            percent: None,
            select: Select::Random,
            region: None,
            place: None,
            duration: None,
            inert: false,
            drop: None,
            delay: None,
            jitter: None,
            duplicate: None,
            std: None,
            line: None,
            shape: None,
            grid: None,
            every: None,
            times: None,
            trajectory: None,
            host: None,
            fault: None,
            delay_ms: None,
        }
    }
}

#[derive(serde::Serialize, Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct File {
    seed: Option<u64>,
    study: Option<StudySection>,
    #[serde(default)]
    event: Vec<Event>,
}

/// `[study]` as written: how each event's recovery is judged.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
struct StudySection {
    tolerance: Option<f64>,
    hold_s: Option<f64>,
}

/// How an event's recovery is judged (`[study]`; the recovery module judges by it).
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Study {
    /// How far below its level before the event (a share, 0 to 1) entering
    /// and coverage may stay and still count as recovered.
    pub tolerance: f64,
    /// How long both must stay there, s.
    pub hold_s: f64,
}

impl Default for Study {
    fn default() -> Study {
        Study { tolerance: Study::TOLERANCE, hold_s: Study::HOLD_S }
    }
}

impl Study {
    /// The default `[study] tolerance`: 2 percentage points.
    pub const TOLERANCE: f64 = 0.02;
    /// The default `[study] hold_s`, s.
    pub const HOLD_S: f64 = 2.0;
}

/// A checked scenario.
#[derive(Clone, Debug, serde::Serialize, Deserialize)]
pub struct Scenario {
    pub seed: Option<u64>,
    pub events: Vec<Event>,
    pub source: String,
    /// How recovery is judged.
    #[serde(default)]
    pub study: Study,
    /// What is suspicious but allowed (an event after the run's end), each
    /// `file:line:column: warning: ...`: printed by whoever loads it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl Scenario {
    /// A scenario with no events (a live session's start).
    pub fn empty() -> Scenario {
        Scenario {
            seed: None,
            events: Vec::new(),
            source: String::new(),
            study: Study::default(),
            warnings: Vec::new(),
        }
    }
}

/// Limits a scenario is checked against.
pub struct Bounds {
    pub robots: usize,
    pub max_robots: usize,
    pub shapes: usize,
    /// The run's duration, s: an event timed after it never fires (a warning).
    pub duration: f64,
}

/// Reads and checks a scenario file.
pub fn load(path: &Path, bounds: &Bounds) -> Result<Scenario, InputError> {
    let src = crate::input::read_text(path, "scenario", crate::input::Follow::Links)?;
    parse(path, &src, bounds)
}

/// Largest drawn shape (`grid`), cells a side.
pub const MAX_GRID_SIDE: usize = 128;

mod engine;
mod parse;
mod write;

pub use engine::{Ending, Engine, Firing, Live};
pub use parse::{MAX_HOST_DELAY_MS, grid_of, parse};
pub use write::write;
