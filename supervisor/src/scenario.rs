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
//! Actions: add, kill, remove, freeze, restart, link, noise, partition, shape,
//! reference, stop.

use crate::config::locate;
use crate::error::{InputError, line_col};
use serde::Deserialize;
use std::path::Path;
use swarm_core::tick::Swarm;
use swarm_core::world::World;

/// What an event does.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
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
        }
    }

    /// Actions that pick existing robots.
    fn selects(self) -> bool {
        matches!(self, Action::Kill | Action::Remove | Action::Freeze | Action::Restart | Action::Link | Action::Noise)
    }

    /// Actions that last `duration` seconds.
    fn lasts(self) -> bool {
        matches!(self, Action::Freeze | Action::Link | Action::Noise | Action::Partition)
    }
}

/// Which robots an action picks.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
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

#[derive(Deserialize, Debug, Clone, PartialEq)]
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

#[derive(Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct After {
    pub event: String,
    #[serde(default)]
    pub delay: f64,
}

#[derive(Deserialize, Debug, Clone, PartialEq)]
#[serde(untagged)]
pub enum Place {
    Point([f64; 2]),
    Word(String),
}

/// One event as written.
#[derive(Deserialize, Debug, Clone, PartialEq)]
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
    pub every: Option<f64>,
    /// With `every`: how many times in all.
    pub times: Option<i64>,
    pub trajectory: Option<toml::Value>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct File {
    seed: Option<u64>,
    #[serde(default)]
    event: Vec<Event>,
}

/// A checked scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub seed: Option<u64>,
    pub events: Vec<Event>,
    pub source: String,
}

/// Limits a scenario is checked against.
pub struct Bounds {
    pub robots: usize,
    pub max_robots: usize,
    pub shapes: usize,
}

/// Parses and checks a scenario file's text.
pub fn parse(path: &Path, src: &str, bounds: &Bounds) -> Result<Scenario, InputError> {
    let file: File = toml::from_str(src).map_err(|e| match e.span() {
        Some(s) => {
            let (l, c) = line_col(src, s.start);
            InputError::at(path, l, c, e.message().trim().to_string())
        }
        None => InputError::new(Some(path), e.message().trim().to_string()),
    })?;
    let at = |i: usize, key: &str, msg: String| -> InputError {
        let idx = i.to_string();
        match locate(src, &["event", &idx, key]).or_else(|| locate(src, &["event", &idx])) {
            Some((l, c)) => InputError::at(path, l, c, msg),
            None => InputError::new(Some(path), msg),
        }
    };
    let names: Vec<&str> = file.event.iter().filter_map(|e| e.name.as_deref()).collect();
    // Every added robot takes a new slot (slots of dead robots are not reused).
    let robots = bounds.robots as i64;
    let mut slots = robots;
    for (i, e) in file.event.iter().enumerate() {
        let triggers = e.at.is_some() as u8 + e.when.is_some() as u8 + e.after.is_some() as u8;
        if triggers != 1 {
            return Err(at(i, "action", "each event needs exactly one trigger: `at`, `when` or `after`".into()));
        }
        if let Some(t) = e.at
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(at(i, "at", format!("`at` is a time in seconds, at least 0, got {t}")));
        }
        if let Some(w) = &e.when {
            if !["entering", "coverage", "negotiation_error"].contains(&w.metric.as_str()) {
                return Err(at(
                    i,
                    "when",
                    format!("unknown metric {:?}: use entering, coverage or negotiation_error", w.metric),
                ));
            }
            if w.at_least.or(w.at_most).is_some_and(|v| !v.is_finite()) {
                return Err(at(i, "when", "the threshold must be a finite number".into()));
            }
            if w.at_least.is_some() == w.at_most.is_some() {
                return Err(at(i, "when", "`when` needs exactly one of `at_least` and `at_most`".into()));
            }
            if w.hold.is_nan() || w.hold < 0.0 {
                return Err(at(i, "when", "`for` must be at least 0 seconds".into()));
            }
        }
        if let Some(a) = &e.after {
            if !names.contains(&a.event.as_str()) {
                return Err(at(i, "after", format!("no event is named {:?}", a.event)));
            }
            if a.delay.is_nan() || a.delay < 0.0 {
                return Err(at(i, "after", "`delay` must be at least 0 seconds".into()));
            }
        }
        let n = match (e.count, e.percent) {
            (Some(_), Some(_)) => return Err(at(i, "count", "give `count` or `percent`, not both".into())),
            (Some(c), None) if c <= 0 => return Err(at(i, "count", format!("`count` must be at least 1, got {c}"))),
            (Some(c), None) => c,
            (None, Some(p)) if !(p > 0.0 && p <= 100.0) => {
                return Err(at(i, "percent", format!("`percent` is in (0, 100], got {p}")));
            }
            (None, Some(p)) => ((p / 100.0 * robots as f64).round() as i64).max(1),
            (None, None) => 1,
        };
        if e.inert && e.action != Action::Kill {
            return Err(at(i, "inert", "`inert` belongs to `kill` (the body stays as an obstacle)".into()));
        }
        if e.action.selects() && e.select == Select::Region && e.region.is_none() {
            return Err(at(i, "select", "`select = \"region\"` needs `region = [x0, y0, x1, y1]`".into()));
        }
        for (key, v) in [("line", e.line), ("region", e.region)] {
            if v.is_some_and(|v| v.iter().any(|x| !x.is_finite())) {
                return Err(at(i, key, format!("`{key}` must hold finite numbers")));
            }
        }
        if e.line.is_some_and(|l| l[0] == l[2] && l[1] == l[3]) {
            return Err(at(i, "line", "`line` needs two different points".into()));
        }
        if let Some(Place::Point(p)) = &e.place
            && p.iter().any(|x| !x.is_finite())
        {
            return Err(at(i, "place", "`place` must hold finite numbers".into()));
        }
        if let Some(name) = &e.name
            && names.iter().filter(|n| *n == name).count() > 1
        {
            return Err(at(i, "name", format!("two events are named {name:?}")));
        }
        if let Some(r) = e.region
            && !(r[0] < r[2] && r[1] < r[3])
        {
            return Err(at(
                i,
                "region",
                "`region` is [x0, y0, x1, y1] with x0 < x1 and y0 < y1: it selects nothing".into(),
            ));
        }
        if e.action.lasts() {
            match e.duration {
                Some(d) if d.is_finite() && d > 0.0 => {}
                _ => return Err(at(i, "action", format!("`{}` needs a positive `duration` (s)", e.action.name()))),
            }
        }
        if e.every.is_some() != e.times.is_some()
            || e.every.is_some_and(|p| p.is_nan() || p <= 0.0)
            || e.times.is_some_and(|n| n < 1)
        {
            return Err(at(
                i,
                "every",
                "repeat with both `every` (a positive period, s) and `times` (at least 1)".into(),
            ));
        }
        match e.action {
            Action::Add => {
                slots = n.checked_mul(e.times.unwrap_or(1)).and_then(|k| slots.checked_add(k)).unwrap_or(i64::MAX);
                if slots as usize > bounds.max_robots {
                    return Err(at(
                        i,
                        "count",
                        format!(
                            "adding {n} robots would need {slots} robot slots, beyond the configured maximum of {} (raise `runtime.max_robots`)",
                            bounds.max_robots
                        ),
                    ));
                }
                if let Some(Place::Word(w)) = &e.place
                    && w != "edge"
                {
                    return Err(at(i, "place", format!("`place` is [x, y] or \"edge\", got {w:?}")));
                }
            }
            Action::Link => {
                for (k, v) in [("drop", e.drop), ("duplicate", e.duplicate)] {
                    if let Some(p) = v
                        && !(0.0..=1.0).contains(&p)
                    {
                        return Err(at(i, k, format!("`{k}` is a probability in [0, 1], got {p}")));
                    }
                }
                for (k, v) in [("delay", e.delay), ("jitter", e.jitter)] {
                    if let Some(d) = v
                        && !(0..=1000).contains(&d)
                    {
                        return Err(at(i, k, format!("`{k}` is a number of ticks in 0..=1000, got {d}")));
                    }
                }
            }
            Action::Noise if !e.std.is_some_and(|s| s.is_finite() && s >= 0.0) => {
                return Err(at(i, "action", "`noise` needs `std` (m), at least 0".into()));
            }
            Action::Partition if e.line.is_some() == e.region.is_some() => {
                return Err(at(
                    i,
                    "action",
                    "`partition` needs exactly one of `line = [x0, y0, x1, y1]` and `region`".into(),
                ));
            }
            Action::Shape => match e.shape {
                Some(s) if s >= 0 && (s as usize) < bounds.shapes => {}
                _ => {
                    return Err(at(
                        i,
                        "shape",
                        format!(
                            "`shape` is the index of one of the config's {} shapes (0 = formation.shape)",
                            bounds.shapes
                        ),
                    ));
                }
            },
            Action::Reference => match &e.trajectory {
                None => {
                    return Err(at(
                        i,
                        "action",
                        "`reference` needs `trajectory = { kind = ..., ... }` like [reference]".into(),
                    ));
                }
                Some(v) => {
                    if let Err(msg) = crate::config::parse_trajectory(v) {
                        return Err(at(i, "trajectory", format!("bad trajectory: {msg}")));
                    }
                }
            },
            _ => {}
        }
    }
    Ok(Scenario { seed: file.seed, events: file.event, source: src.to_string() })
}

/// Reads and checks a scenario file.
pub fn load(path: &Path, bounds: &Bounds) -> Result<Scenario, InputError> {
    let src =
        std::fs::read_to_string(path).map_err(|e| InputError::new(Some(path), format!("cannot read scenario: {e}")))?;
    parse(path, &src, bounds)
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: Bounds = Bounds { robots: 10, max_robots: 12, shapes: 2 };

    fn check(src: &str) -> Result<Scenario, InputError> {
        parse(Path::new("s.toml"), src, &B)
    }

    #[test]
    fn a_good_scenario_parses() {
        let s = check(
            r#"
seed = 3
[[event]]
name = "formed"
when = { metric = "entering", at_least = 1.0, for = 2.0 }
action = "kill"
percent = 10
[[event]]
after = { event = "formed", delay = 1.0 }
action = "add"
count = 2
place = "edge"
[[event]]
at = 5.0
action = "link"
duration = 3.0
drop = 0.1
delay = 2
[[event]]
at = 9.0
action = "shape"
shape = 1
"#,
        )
        .unwrap();
        assert_eq!(s.events.len(), 4);
        assert_eq!(s.seed, Some(3));
    }

    #[test]
    fn bad_scenarios_name_the_place() {
        let cases: &[(&str, usize, &str)] = &[
            ("[[event]]\nat = 1.0\naction = \"dance\"\n", 3, "unknown variant"),
            ("[[event]]\nat = -1.0\naction = \"stop\"\n", 2, "at least 0"),
            ("[[event]]\nat = 1.0\naction = \"stop\"\ncolour = 1\n", 4, "unknown field"),
            ("[[event]]\nat = 1.0\naction = \"add\"\ncount = 5\n", 4, "beyond the configured maximum"),
            (
                "[[event]]\nat = 1.0\naction = \"kill\"\nselect = \"region\"\nregion = [1.0, 1.0, 0.0, 2.0]\n",
                5,
                "selects nothing",
            ),
            ("[[event]]\naction = \"stop\"\n", 2, "exactly one trigger"),
            ("[[event]]\nat = 1.0\naction = \"freeze\"\n", 3, "positive `duration`"),
            ("[[event]]\nafter = { event = \"x\" }\naction = \"stop\"\n", 2, "no event is named"),
            ("[[event]]\nat = 1.0\naction = \"shape\"\nshape = 7\n", 4, "index of one of"),
        ];
        for (src, line, what) in cases {
            let e = check(src).unwrap_err();
            assert_eq!(e.line, Some(*line), "{src}: {e}");
            assert!(e.message.contains(what), "{src}: {e}");
        }
    }
}

/// The live figures conditions look at.
#[derive(Clone, Copy, Debug, Default)]
pub struct Live {
    pub entering: f64,
    pub coverage: f64,
    pub negotiation_error: f64,
}

/// An event firing now, its targets resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct Firing {
    /// Index of the event in the scenario.
    pub event: usize,
    pub action: Action,
    /// The robots it acts on (slots), for actions that select.
    pub slots: Vec<usize>,
    /// How many robots it asked for (selecting actions) or adds.
    pub asked: usize,
    /// When it ends (lasting actions), s.
    pub until: Option<f64>,
    /// Identifies this firing's faults, to take them away when it ends.
    pub tag: usize,
}

/// A lasting action that ends now.
#[derive(Clone, Debug, PartialEq)]
pub struct Ending {
    pub event: usize,
    pub action: Action,
    pub slots: Vec<usize>,
    /// Identifies this firing's faults (unique per firing).
    pub tag: usize,
}

#[derive(Clone, Debug, Default)]
struct EventState {
    fired: u32,
    first_fired: Option<f64>,
    last_fired: Option<f64>,
    hold_since: Option<f64>,
    done: bool,
}

/// Runs a scenario's timeline: which events fire at each tick, on whom.
/// Deterministic for its seed; both executors drive it the same way.
#[derive(Clone, Debug)]
pub struct Engine {
    pub scenario: Scenario,
    state: Vec<EventState>,
    ending: Vec<(f64, Ending)>,
    rng: swarm_core::rng::Rng,
    firings: usize,
}

impl Engine {
    pub fn new(scenario: Scenario, run_seed: u64) -> Engine {
        let seed = scenario.seed.unwrap_or(run_seed);
        let state = vec![EventState::default(); scenario.events.len()];
        Engine { scenario, state, ending: Vec::new(), rng: swarm_core::rng::Rng::stream(seed, 21), firings: 0 }
    }

    fn fired_at(&self, name: &str) -> Option<f64> {
        let i = self.scenario.events.iter().position(|e| e.name.as_deref() == Some(name))?;
        self.state[i].last_fired
    }

    /// Lasting actions whose time is up at `t`.
    pub fn endings(&mut self, t: f64) -> Vec<Ending> {
        let mut out = Vec::new();
        self.ending.retain(|(end, e)| {
            if *end <= t + 1e-9 {
                out.push(e.clone());
                false
            } else {
                true
            }
        });
        out
    }

    /// Events that fire at `t` given the live figures; `positions` are the
    /// live robots' (slot, position), `dt` the tick.
    pub fn due(&mut self, t: f64, dt: f64, live: Option<&Live>, positions: &[(usize, [f64; 2])]) -> Vec<Firing> {
        let mut out = Vec::new();
        for i in 0..self.scenario.events.len() {
            if self.state[i].done {
                continue;
            }
            let e = &self.scenario.events[i];
            let fire = if let (Some(every), Some(first)) = (e.every, self.state[i].first_fired) {
                // On a fixed grid from the first firing: no drift by tick rounding.
                t + 1e-9 >= first + self.state[i].fired as f64 * every
            } else if self.state[i].fired > 0 {
                false
            } else if let Some(at) = e.at {
                t + 1e-9 >= at
            } else if let Some(after) = &e.after {
                self.fired_at(&after.event).is_some_and(|f| t + 1e-9 >= f + after.delay)
            } else if let (Some(w), Some(live)) = (&e.when, live) {
                let value = match w.metric.as_str() {
                    "entering" => live.entering,
                    "coverage" => live.coverage,
                    _ => live.negotiation_error,
                };
                let ok = w.at_least.is_none_or(|v| value >= v) && w.at_most.is_none_or(|v| value <= v);
                let st = &mut self.state[i];
                if ok {
                    let since = *st.hold_since.get_or_insert(t);
                    t + 1e-9 >= since + w.hold
                } else {
                    st.hold_since = None;
                    false
                }
            } else {
                false
            };
            if !fire {
                continue;
            }
            // Only a firing event is copied (selection needs `self` mutably).
            let e = e.clone();
            let st = &mut self.state[i];
            st.fired += 1;
            st.first_fired.get_or_insert(t);
            st.last_fired = Some(t);
            if st.fired as i64 >= e.times.unwrap_or(1) {
                st.done = true;
            }
            let live_n = positions.len();
            let asked = match (e.count, e.percent) {
                (Some(c), _) => c as usize,
                (None, Some(p)) => ((p / 100.0 * live_n as f64).round() as usize).max(1),
                _ => 1,
            };
            let slots = if e.action.selects() { self.select(&e, asked, positions) } else { Vec::new() };
            let until = e.duration.filter(|_| e.action.lasts()).map(|d| t + d.max(dt));
            let tag = self.firings;
            self.firings += 1;
            if let Some(end) = until {
                self.ending.push((end, Ending { event: i, action: e.action, slots: slots.clone(), tag }));
            }
            out.push(Firing { event: i, action: e.action, slots, asked, until, tag });
        }
        out
    }

    fn select(&mut self, e: &Event, n: usize, positions: &[(usize, [f64; 2])]) -> Vec<usize> {
        let k = positions.len().max(1) as f64;
        let c = positions.iter().fold([0.0, 0.0], |a, (_, p)| [a[0] + p[0] / k, a[1] + p[1] / k]);
        let d = |p: [f64; 2]| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
        let mut pool: Vec<(usize, [f64; 2])> = match (e.select, e.region) {
            (Select::Region, Some(r)) => positions
                .iter()
                .copied()
                .filter(|(_, p)| p[0] >= r[0] && p[0] <= r[2] && p[1] >= r[1] && p[1] <= r[3])
                .collect(),
            _ => positions.to_vec(),
        };
        match e.select {
            Select::Centroid => pool.sort_by(|a, b| d(a.1).total_cmp(&d(b.1))),
            Select::Boundary => pool.sort_by(|a, b| d(b.1).total_cmp(&d(a.1))),
            Select::Random | Select::Region => {
                for i in (1..pool.len()).rev() {
                    let j = self.rng.below(i + 1);
                    pool.swap(i, j);
                }
            }
        }
        pool.into_iter().take(n).map(|(s, _)| s).collect()
    }
}

#[cfg(test)]
mod engine_tests {
    use super::*;

    fn engine(src: &str) -> Engine {
        let s = parse(Path::new("s.toml"), src, &Bounds { robots: 10, max_robots: 40, shapes: 2 }).unwrap();
        Engine::new(s, 1)
    }

    fn swarm(n: usize) -> Vec<(usize, [f64; 2])> {
        (0..n).map(|i| (i, [i as f64, 0.0])).collect()
    }

    #[test]
    fn at_when_after_and_every() {
        let mut e = engine(
            r#"
[[event]]
name = "formed"
when = { metric = "entering", at_least = 0.99, for = 0.5 }
action = "stop"
[[event]]
after = { event = "formed", delay = 1.0 }
action = "kill"
count = 2
select = "boundary"
[[event]]
at = 0.2
every = 0.5
times = 3
action = "freeze"
duration = 0.1
"#,
        );
        let live = |entering| Live { entering, ..Default::default() };
        let mut fired = Vec::new();
        for k in 0..400 {
            let t = k as f64 * 0.01;
            let ent = if t >= 1.0 { 1.0 } else { 0.5 };
            for f in e.due(t, 0.01, Some(&live(ent)), &swarm(10)) {
                fired.push((f.event, (t * 100.0).round() / 100.0, f.slots));
            }
        }
        let times = |ev: usize| fired.iter().filter(|f| f.0 == ev).map(|f| f.1).collect::<Vec<_>>();
        assert_eq!(times(0), vec![1.5], "held 0.5 s from 1.0");
        assert_eq!(times(1), vec![2.5]);
        let mut far = fired.iter().find(|f| f.0 == 1).unwrap().2.clone();
        far.sort();
        assert_eq!(far, vec![0, 9], "the two farthest from the centroid");
        assert_eq!(times(2), vec![0.2, 0.7, 1.2]);
        assert_eq!(e.endings(0.31).len(), 1, "only the first freeze is over at 0.31 s");
        assert_eq!(e.endings(10.0).len(), 2);
    }

    #[test]
    fn random_selection_is_seeded_and_distinct() {
        let src = "[[event]]\nat = 0.0\naction = \"kill\"\npercent = 50\n";
        let a = engine(src).due(0.0, 0.01, None, &swarm(10));
        let b = engine(src).due(0.0, 0.01, None, &swarm(10));
        assert_eq!(a, b);
        let mut s = a[0].slots.clone();
        s.sort();
        s.dedup();
        assert_eq!(s.len(), 5);
    }
}

/// One line of the event history (`events.csv`).
#[derive(Clone, Debug, serde::Serialize, PartialEq)]
pub struct EventRecord {
    pub time: f64,
    /// `start` or `end`.
    pub phase: &'static str,
    pub action: &'static str,
    pub targets: usize,
    pub selection: String,
    pub outcome: String,
}

/// What an event did to the swarm, for the summary.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct EventStats {
    pub event: usize,
    pub name: Option<String>,
    pub action: String,
    pub start_s: f64,
    pub end_s: Option<f64>,
    pub targets: usize,
    /// From the fault to the supervisor knowing (process faults), s.
    pub detection_s: Option<f64>,
    /// From the start back to 100 % entering, s.
    pub recovery_s: Option<f64>,
    pub worst_entering: f64,
    pub worst_negotiation_error_m: f64,
    /// `swarm run`: the control loop's latency (sense published -> command
    /// received) within the event's window, µs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_us: Option<swarm_core::latency::HopStats>,
    #[serde(skip)]
    open: bool,
}

/// How long after an instantaneous event (add, kill, remove, restart) its
/// latency window lasts, s; a lasting one's window is its duration.
pub const EVENT_WINDOW_S: f64 = 1.0;

impl EventStats {
    /// Is `t` inside this event's latency window?
    pub fn in_window(&self, t: f64) -> bool {
        self.action != "stop" && t >= self.start_s && t < self.end_s.unwrap_or(self.start_s + EVENT_WINDOW_S)
    }
}

impl EventStats {
    /// Feeds the live figures at `t`; closes once recovered after the end.
    pub fn observe(&mut self, t: f64, live: &Live) {
        if !self.open {
            return;
        }
        self.worst_entering = self.worst_entering.min(live.entering);
        self.worst_negotiation_error_m = self.worst_negotiation_error_m.max(live.negotiation_error);
        let over = self.end_s.is_none_or(|e| t >= e);
        if live.entering >= 1.0 && t > self.start_s && over {
            self.recovery_s.get_or_insert(t - self.start_s);
            self.open = false;
        }
    }
}

/// Live robots a newcomer at the swarm's edge should sense: with fewer, its
/// own interpretation can win over theirs and pull it away with others.
const EDGE_CONTACTS: usize = 10;

/// Where to put `n` new robots: around `place`, or at the swarm's edge,
/// each within sensing range of robots already there and clear of all.
pub fn placements(
    place: Option<&Place>,
    n: usize,
    live: &[(usize, [f64; 2])],
    r_sense: f64,
    r_body: f64,
    rng: &mut swarm_core::rng::Rng,
) -> Vec<[f64; 2]> {
    let mut taken: Vec<[f64; 2]> = live.iter().map(|l| l.1).collect();
    let k = taken.len().max(1) as f64;
    let c = taken.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / k, a[1] + p[1] / k]);
    let dist = |p: &[f64; 2], q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let clear = |q: &[f64; 2], taken: &[[f64; 2]]| taken.iter().all(|p| dist(p, q) > 4.0 * r_body);
    // The outer quarter of the live robots (by distance from the centroid):
    // always the very outermost would pile newcomers onto a few stragglers.
    let mut far: Vec<[f64; 2]> = taken.clone();
    far.sort_by(|a, b| dist(b, &c).total_cmp(&dist(a, &c)));
    far.truncate((far.len() / 4).max(1));
    let contacts = |q: &[f64; 2]| live.iter().filter(|l| dist(&l.1, q) < r_sense).count();
    let mut out = Vec::new();
    for _ in 0..n {
        // The first clear spot with enough contacts, else the best clear one.
        let mut best: Option<([f64; 2], usize)> = None;
        for attempt in 0..200 {
            let q = match place {
                Some(Place::Point(p)) => {
                    let r = 0.3 * r_sense * (attempt as f64).sqrt();
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    [p[0] + r * a.cos(), p[1] + r * a.sin()]
                }
                _ => {
                    let Some(base) = far.get(rng.below(far.len())).copied() else { break };
                    // Beside it, facing away from the centroid.
                    let out_dir = (base[1] - c[1]).atan2(base[0] - c[0]);
                    let a = out_dir + rng.range(-1.2, 1.2);
                    let r = rng.range(0.4, 0.7) * r_sense;
                    [base[0] + r * a.cos(), base[1] + r * a.sin()]
                }
            };
            if !clear(&q, &taken) {
                continue;
            }
            if matches!(place, Some(Place::Point(_))) {
                best = Some((q, 0));
                break;
            }
            let m = contacts(&q);
            if best.is_none_or(|b| m > b.1) {
                best = Some((q, m));
            }
            if m >= EDGE_CONTACTS {
                break;
            }
        }
        let q = best.map_or_else(|| [c[0] + rng.range(-1.0, 1.0), c[1] + rng.range(-1.0, 1.0)], |b| b.0);
        taken.push(q);
        out.push(q);
    }
    out
}

/// The initial heading interpretation of a robot that joins or restarts.
fn fresh_heading(exp: &crate::config::Experiment, rng: &mut swarm_core::rng::Rng) -> f64 {
    match exp.init_heading {
        crate::config::InitialHeading::Fixed(a) => a,
        crate::config::InitialHeading::Random => rng.range(-std::f64::consts::PI, std::f64::consts::PI),
    }
}

/// The process side of a scenario's actions: emulated by the in-process
/// executor, real under `swarm run` (physics asks the supervisor to spawn,
/// SIGKILL, SIGSTOP, SIGCONT). The world's side is the [`Stage`]'s, the same
/// for both, so both stay identical. `stat` is the event's entry in the
/// driver's stats (for detection times).
pub trait Processes {
    /// A new robot in `slot` with a fresh brain.
    fn added(&mut self, slot: usize, heading: f64);
    /// SIGKILL (the body has left the world, or stays inert).
    fn killed(&mut self, slot: usize, stat: usize);
    /// A graceful leave: the robot is told to stop.
    fn removed(&mut self, slot: usize, stat: usize);
    /// SIGKILL and respawn in place with a fresh brain.
    fn restarted(&mut self, slot: usize, heading: f64, stat: usize);
    /// SIGSTOP.
    fn frozen(&mut self, slot: usize, stat: usize);
    /// The last freeze in force ended: SIGCONT.
    fn thawed(&mut self, slot: usize);
    /// Whether process faults are emulated (their detection is immediate).
    fn emulated(&self) -> bool;
}

/// What a scenario acts on: the swarm (the world's side of every action,
/// done here at once) and the executor's processes. The driver passes only
/// slots that act (alive, not inert) to kill, remove, restart and freeze.
pub struct Stage<'a, P: ?Sized> {
    pub swarm: &'a mut Swarm,
    pub procs: &'a mut P,
}

impl<P: Processes + ?Sized> Stage<'_, P> {
    fn world(&self) -> &World {
        &self.swarm.world
    }
    fn add(&mut self, position: [f64; 2], heading: f64, informed: bool) -> usize {
        let slot = self.swarm.add(position, informed);
        self.procs.added(slot, heading);
        slot
    }
    fn kill(&mut self, slot: usize, inert: bool, stat: usize) {
        if inert {
            self.swarm.make_inert(slot);
        } else {
            self.swarm.remove(slot);
        }
        self.procs.killed(slot, stat);
    }
    fn remove(&mut self, slot: usize, stat: usize) {
        self.swarm.remove(slot);
        self.procs.removed(slot, stat);
    }
    fn restart(&mut self, slot: usize, heading: f64, stat: usize) {
        self.procs.restarted(slot, heading, stat);
    }
    /// Freezes nest: `thaw` once per `freeze`, SIGCONT on the last.
    fn freeze(&mut self, slot: usize, stat: usize) {
        self.swarm.frozen[slot] += 1;
        self.procs.frozen(slot, stat);
    }
    fn thaw(&mut self, slot: usize) {
        if let Some(f) = self.swarm.frozen.get_mut(slot) {
            *f = f.saturating_sub(1);
            if *f == 0 {
                self.procs.thawed(slot);
            }
        }
    }
}

/// Drives a scenario on a [`Stage`]: fires events at tick boundaries and
/// applies them. Under `swarm sim` process faults are emulated (a frozen robot
/// does not act, a killed one leaves the world, a restarted one gets a fresh
/// brain); under `swarm run` they are real.
pub struct Driver {
    pub engine: Engine,
    pub records: Vec<EventRecord>,
    pub stats: Vec<EventStats>,
    rng: swarm_core::rng::Rng,
    pub added: u64,
    pub killed: u64,
    stopped: bool,
}

impl Driver {
    pub fn new(scenario: Scenario, exp: &crate::config::Experiment) -> Driver {
        let seed = scenario.seed.unwrap_or(exp.seed);
        Driver {
            engine: Engine::new(scenario, exp.seed),
            records: Vec::new(),
            stats: Vec::new(),
            rng: swarm_core::rng::Rng::stream(seed, 23),
            added: 0,
            killed: 0,
            stopped: false,
        }
    }

    pub fn stopped(&self) -> bool {
        self.stopped
    }

    fn record(
        &mut self,
        time: f64,
        phase: &'static str,
        action: Action,
        targets: usize,
        selection: String,
        outcome: String,
    ) {
        self.records.push(EventRecord { time, phase, action: action.name(), targets, selection, outcome });
    }

    /// The supervisor learnt, `seconds` after the fault, that a target of
    /// event `stat` is down: the event's detection time is its slowest.
    pub fn detected(&mut self, stat: usize, seconds: f64) {
        if let Some(s) = self.stats.get_mut(stat) {
            s.detection_s = Some(s.detection_s.map_or(seconds, |d: f64| d.max(seconds)));
        }
    }

    /// Fires and applies what is due before tick `tick` (at `tick · dt`).
    pub fn before_tick<P: Processes + ?Sized>(
        &mut self,
        stage: &mut Stage<P>,
        tick: u64,
        exp: &crate::config::Experiment,
        live: Option<&Live>,
    ) {
        use swarm_core::faults::{LinkFault, Noise, Partition};
        let t = tick as f64 * exp.dt;
        for end in self.engine.endings(t) {
            match end.action {
                Action::Freeze => {
                    for &s in &end.slots {
                        stage.thaw(s);
                    }
                }
                Action::Link | Action::Noise | Action::Partition => stage.swarm.faults.clear(end.tag),
                _ => {}
            }
            self.record(t, "end", end.action, end.slots.len(), String::new(), "ended".into());
        }
        let world = stage.world();
        let positions: Vec<(usize, [f64; 2])> =
            (0..world.len()).filter(|&i| world.acts(i)).map(|i| (i, world.position[i])).collect();
        for mut f in self.engine.due(t, exp.dt, live, &positions) {
            // An earlier event of this tick may have taken a target already
            // (two kills of the same robot, a kill and a restart).
            f.slots.retain(|&s| stage.world().acts(s));
            let e = &self.engine.scenario.events[f.event];
            let selection = if e.action.selects() {
                format!("{:?} {} of {}", e.select, f.slots.len(), positions.len()).to_lowercase()
            } else {
                String::new()
            };
            let stat = self.stats.len();
            let mut targets = f.slots.len();
            let mut outcome = "ok".to_string();
            match f.action {
                Action::Add => {
                    let room = exp.runtime.max_robots.saturating_sub(stage.world().len());
                    let want = f.asked.min(room);
                    let where_ =
                        placements(e.place.as_ref(), want, &positions, exp.params.r_sense, exp.r_body, &mut self.rng);
                    targets = where_.len();
                    for q in where_ {
                        let heading = fresh_heading(exp, &mut self.rng);
                        let informed = exp.informed_fraction > 0.0 && self.rng.unit() < exp.informed_fraction;
                        stage.add(q, heading, informed);
                    }
                    self.added += targets as u64;
                    if targets < f.asked {
                        outcome = format!("added {targets} of {}: no more slots (runtime.max_robots)", f.asked);
                    }
                }
                Action::Kill => {
                    for &s in &f.slots {
                        stage.kill(s, e.inert, stat);
                    }
                    self.killed += f.slots.len() as u64;
                }
                Action::Remove => {
                    for &s in &f.slots {
                        stage.remove(s, stat);
                    }
                    self.killed += f.slots.len() as u64;
                }
                Action::Restart => {
                    for &s in &f.slots {
                        let heading = fresh_heading(exp, &mut self.rng);
                        stage.restart(s, heading, stat);
                    }
                }
                Action::Freeze => {
                    for &s in &f.slots {
                        stage.freeze(s, stat);
                    }
                }
                Action::Link => {
                    let mut mark = vec![false; stage.world().len()];
                    for &s in &f.slots {
                        mark[s] = true;
                    }
                    stage.swarm.faults.links.push(LinkFault {
                        drop: e.drop.unwrap_or(0.0),
                        delay: e.delay.unwrap_or(0) as u32,
                        jitter: e.jitter.unwrap_or(0) as u32,
                        duplicate: e.duplicate.unwrap_or(0.0),
                        targets: mark,
                        tag: f.tag,
                    });
                }
                Action::Noise => {
                    let mut mark = vec![false; stage.world().len()];
                    for &s in &f.slots {
                        mark[s] = true;
                    }
                    stage.swarm.faults.noise.push(Noise { std: e.std.unwrap_or(0.0), targets: mark, tag: f.tag });
                }
                Action::Partition => {
                    let p = match (e.line, e.region) {
                        (Some(l), _) => Partition::Line { a: [l[0], l[1]], b: [l[2], l[3]] },
                        (None, Some(r)) => Partition::Region { min: [r[0], r[1]], max: [r[2], r[3]] },
                        _ => unreachable!("checked when parsed"),
                    };
                    stage.swarm.faults.partitions.push((f.tag, p));
                }
                Action::Shape => {
                    let shape = e.shape.unwrap_or(0) as u32;
                    // In force from now until the next scheduled switch.
                    let targets = &mut stage.swarm.setup.targets;
                    let at = targets.partition_point(|(k, _)| *k <= tick);
                    targets.insert(at, (tick, shape));
                }
                Action::Reference => match e.trajectory.as_ref().map(crate::config::parse_trajectory) {
                    Some(Ok(path)) => stage.swarm.setup.reference = Some(path),
                    Some(Err(msg)) => outcome = format!("ignored: {msg}"),
                    None => {}
                },
                Action::Stop => self.stopped = true,
            }
            if f.slots.is_empty() && e.action.selects() {
                outcome = "selected nothing".into();
            }
            let name = e.name.clone();
            self.record(t, "start", f.action, targets, selection, outcome);
            let process = matches!(f.action, Action::Kill | Action::Remove | Action::Freeze | Action::Restart);
            self.stats.push(EventStats {
                event: f.event,
                name,
                action: f.action.name().to_string(),
                start_s: t,
                end_s: f.until,
                targets,
                detection_s: (process && stage.procs.emulated()).then_some(0.0),
                recovery_s: None,
                worst_entering: live.map_or(1.0, |l| l.entering),
                worst_negotiation_error_m: live.map_or(0.0, |l| l.negotiation_error),
                loop_us: None,
                open: f.action != Action::Stop,
            });
        }
    }

    /// Feeds the figures after a tick to the events still being judged.
    pub fn after_tick(&mut self, t: f64, live: &Live) {
        for s in &mut self.stats {
            s.observe(t, live);
        }
    }
}

#[cfg(test)]
mod driver_tests {
    use super::*;
    use crate::config::{Overrides, parse as parse_config};
    use crate::experiment::{Driven, Emulated, Observer, brain, drive as run, initial_swarm};
    use swarm_core::tick::{InProcess, Swarm};

    fn experiment(robots: usize, seconds: f64, scenario: &str) -> crate::config::Experiment {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/x.toml");
        let src = format!(
            "[run]\nrobots = {robots}\nduration = {seconds}\n[formation]\nshape = \"../shapes/triangle.txt\"\n[runtime]\nmax_robots = {}\n",
            robots + 4
        );
        let mut exp = parse_config(&dir, &src, &Overrides::default()).unwrap();
        let bounds = Bounds { robots, max_robots: robots + 4, shapes: 1 };
        exp.scenario = Some(parse(Path::new("s.toml"), scenario, &bounds).unwrap());
        exp
    }

    /// Runs `scenario` on the in-process executor through the run loop.
    fn drive(scenario: &str, robots: usize, seconds: f64) -> (Driven, Swarm) {
        let exp = experiment(robots, seconds, scenario);
        let (mut swarm, headings) = initial_swarm(&exp);
        let brains = headings.iter().map(|&h| brain(&exp, h)).collect();
        let mut exec = Emulated { exchange: InProcess::new(brains), exp: &exp };
        let mut obs = Observer::new(&exp);
        let started = std::time::Instant::now();
        let Ok(driven) = run(&exp, &mut swarm, &mut exec, &mut obs, started, |_| {});
        (driven, swarm)
    }

    #[test]
    fn each_action_on_a_small_swarm() {
        let (d, sim) = drive(include_str!("../../tests/scenarios/each-action.toml"), 8, 6.0);
        assert_eq!(sim.world.len(), 10, "two added");
        assert_eq!(sim.world.live_count(), 7, "one killed, one left inert, one removed");
        assert_eq!(sim.world.inert.iter().filter(|i| **i).count(), 1);
        assert_eq!((d.summary.robots_added, d.summary.robots_killed), (2, 3));
        assert!(d.stopped);
        assert!((sim.time() - 5.0).abs() < 1e-9, "stopped at 5 s, got {}", sim.time());
        let starts: Vec<&str> = d.records.iter().filter(|r| r.phase == "start").map(|r| r.action).collect();
        assert_eq!(
            starts,
            ["add", "kill", "kill", "freeze", "restart", "link", "noise", "partition", "remove", "stop"]
        );
        let ends: Vec<&str> = d.records.iter().filter(|r| r.phase == "end").map(|r| r.action).collect();
        assert_eq!(ends, ["freeze", "link", "noise", "partition"]);
        assert!(sim.faults.is_quiet(), "every fault ended");
        assert!(sim.frozen.iter().all(|f| *f == 0));
        let kill = d.summary.events.iter().find(|s| s.action == "kill").unwrap();
        assert_eq!(kill.detection_s, Some(0.0));
        assert!(kill.worst_entering <= 1.0);
    }

    #[test]
    fn the_same_scenario_replays_identically() {
        let sc = "[[event]]\nat = 0.3\naction = \"kill\"\npercent = 25\n[[event]]\nat = 0.6\naction = \"link\"\npercent = 50\ndrop = 0.2\nduration = 1.0\n";
        let (a, sa) = drive(sc, 8, 2.0);
        let (b, sb) = drive(sc, 8, 2.0);
        assert_eq!(a.records, b.records);
        assert_eq!(swarm_core::tick::checksum(&sa.world), swarm_core::tick::checksum(&sb.world));
    }
}
