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
//! The parser reads each `[[event]]` as written ([`EventKeys`]), checks it
//! and builds its [`Event`]: a [`Trigger`] and an [`Action`] holding exactly
//! the keys it reads. [`write`] turns events back into a file (the live
//! session's record).

use crate::error::{InputError, line_col};
use serde::Deserialize;
use std::path::Path;

/// A `when` trigger: a live metric past a threshold, held for a while.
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

/// An `after` trigger: another event (by name) plus a delay.
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct After {
    pub event: String,
    #[serde(default)]
    pub delay: f64,
}

/// When an event fires (first).
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
pub enum Trigger {
    /// At this simulated time, s.
    At(f64),
    When(When),
    After(After),
}

/// `every` + `times`: an event that fires again on a fixed period.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Repeat {
    /// The period, s (positive).
    pub every: f64,
    /// How many times in all (at least 1).
    pub times: u64,
}

/// One event, checked: when it fires and what it does.
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Event {
    /// For `after`.
    pub name: Option<String>,
    pub trigger: Trigger,
    pub repeat: Option<Repeat>,
    pub action: Action,
}

impl Event {
    /// `action` at `time` s, once, unnamed (a live action, a stop).
    pub fn at(time: f64, action: Action) -> Event {
        Event { name: None, trigger: Trigger::At(time), repeat: None, action }
    }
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

/// Most events a scenario holds (a live session's actions count with the
/// scripted ones). Its checks are linear in them; past this a file is more
/// likely a mistake than a plan (`every` and `times` repeat one event).
pub const MAX_EVENTS: usize = 100_000;

mod action;
mod build;
mod chains;
mod engine;
mod keys;
mod parse;
mod write;

pub use action::{Action, ActionKind, Count, HostFault, Place, Selection, ShapeChange, Split, Targets};
pub use build::{GridError, MAX_HOST_DELAY_MS, grid_of};
pub use engine::{Ending, Engine, Firing, Live};
pub use keys::{EventKeys, FaultKind, Select, WrittenPlace};
use keys::{File, StudySection};
pub use parse::parse;
pub use write::{write, write_keys};
