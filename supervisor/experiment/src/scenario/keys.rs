//! An event as written: the flat table of a scenario file's `[[event]]` (and
//! of the live interface's JSON), read by serde before the parser checks it
//! and builds its [`Event`]; [`EventKeys::from`] writes an event back.

use super::*;

/// Which robots an action picks, as written (`select = "region"` with `region`).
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

/// A `host` event's `fault` as written.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    Kill,
    Partition,
    Delay,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Partition => "partition",
            FaultKind::Delay => "delay",
        }
    }
}

/// An `add`'s `place` as written: `[x, y]` or `"edge"`.
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(untagged)]
pub enum WrittenPlace {
    Point([f64; 2]),
    Word(String),
}

/// One `[[event]]` table as written: every key any action reads.
#[derive(serde::Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EventKeys {
    pub name: Option<String>,
    pub at: Option<f64>,
    pub when: Option<When>,
    pub after: Option<After>,
    pub action: ActionKind,
    pub count: Option<i64>,
    pub percent: Option<f64>,
    #[serde(default)]
    pub select: Select,
    pub region: Option<[f64; 4]>,
    pub place: Option<WrittenPlace>,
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
    pub fault: Option<FaultKind>,
    /// A `host` delay: how late each command leaves the host, ms.
    pub delay_ms: Option<i64>,
}

impl EventKeys {
    /// An event of `action` with every other key left out.
    pub fn new(action: ActionKind) -> EventKeys {
        EventKeys {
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

    /// Whether this event lasts `duration` seconds (then ends).
    pub fn lasts(&self) -> bool {
        self.action.lasts() && !(self.action == ActionKind::Host && self.fault == Some(FaultKind::Kill))
    }

    fn set_count(&mut self, count: Count) {
        match count {
            Count::Robots(n) => self.count = Some(n as i64),
            Count::Percent(p) => self.percent = Some(p),
        }
    }

    fn set_targets(&mut self, t: &Targets) {
        self.set_count(t.count);
        self.select = match t.select {
            Selection::Random => Select::Random,
            Selection::Centroid => Select::Centroid,
            Selection::Boundary => Select::Boundary,
            Selection::Region(r) => {
                self.region = Some(r);
                Select::Region
            }
        };
    }

    fn set_action(&mut self, action: &Action) {
        match action {
            Action::Add { count, place } => {
                self.set_count(*count);
                self.place = Some(match place {
                    Place::Edge => WrittenPlace::Word("edge".into()),
                    Place::Near(p) => WrittenPlace::Point(*p),
                });
            }
            Action::Kill { targets, inert } => {
                self.set_targets(targets);
                self.inert = *inert;
            }
            Action::Remove { targets } | Action::Restart { targets } => self.set_targets(targets),
            Action::Freeze { targets, .. } => self.set_targets(targets),
            Action::Link { targets, drop, delay, jitter, duplicate, .. } => {
                self.set_targets(targets);
                (self.drop, self.duplicate) = (Some(*drop), Some(*duplicate));
                (self.delay, self.jitter) = (Some(*delay as i64), Some(*jitter as i64));
            }
            Action::Noise { targets, std, .. } => {
                self.set_targets(targets);
                self.std = Some(*std);
            }
            Action::Partition { split: Split::Line(l), .. } => self.line = Some(*l),
            Action::Partition { split: Split::Region(r), .. } => self.region = Some(*r),
            Action::Shape(ShapeChange::Index(k)) => self.shape = Some(*k as i64),
            Action::Shape(ShapeChange::Drawn(rows)) => self.grid = Some(rows.clone()),
            Action::Reference(path) => self.trajectory = Some(crate::trajectory::written(path)),
            Action::Stop => {}
            Action::Host { host, fault } => {
                self.host = Some(*host as i64);
                self.fault = Some(match fault {
                    HostFault::Kill => FaultKind::Kill,
                    HostFault::Partition { .. } => FaultKind::Partition,
                    HostFault::Delay { ms, .. } => {
                        self.delay_ms = Some(*ms as i64);
                        FaultKind::Delay
                    }
                });
            }
        }
        self.duration = action.duration();
    }
}

impl From<&Event> for EventKeys {
    fn from(e: &Event) -> EventKeys {
        let mut keys = EventKeys::new(e.action.kind());
        keys.name = e.name.clone();
        match &e.trigger {
            Trigger::At(t) => keys.at = Some(*t),
            Trigger::When(w) => keys.when = Some(w.clone()),
            Trigger::After(a) => keys.after = Some(a.clone()),
        }
        if let Some(r) = e.repeat {
            (keys.every, keys.times) = (Some(r.every), Some(r.times as i64));
        }
        keys.set_action(&e.action);
        keys
    }
}

#[derive(serde::Serialize, Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct File {
    pub seed: Option<u64>,
    pub study: Option<StudySection>,
    #[serde(default)]
    pub event: Vec<EventKeys>,
}

/// `[study]` as written: how each event's recovery is judged.
#[derive(serde::Serialize, Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct StudySection {
    pub tolerance: Option<f64>,
    pub hold_s: Option<f64>,
}
