//! One event as written, checked and built: its trigger, its repeat and its
//! [`Action`]. Every error names the key it is about (the parser turns that
//! into `file:line:column`).

use super::*;
use swarm_shape::shape::{BinaryGrid, ShapeError};

/// What is wrong with one event, and the key to point at.
pub(super) type Checked<T> = Result<T, (&'static str, String)>;

/// The longest `delay_ms` of a `host` delay (what a host carries out).
pub const MAX_HOST_DELAY_MS: i64 = 3_600_000;

/// Whether `key` means something for `action`.
pub(super) fn belongs(action: ActionKind, key: &str) -> bool {
    use ActionKind::*;
    match key {
        "name" | "at" | "when" | "after" | "action" | "every" | "times" => true,
        "count" | "percent" => action.selects() || action == Add,
        "select" => action.selects(),
        "region" => action.selects() || action == Partition,
        "place" => action == Add,
        "inert" => action == Kill,
        "duration" => action.lasts(),
        "drop" | "delay" | "jitter" | "duplicate" => action == Link,
        "std" => action == Noise,
        "line" => action == Partition,
        "shape" | "grid" => action == Shape,
        "trajectory" => action == Reference,
        "host" | "fault" | "delay_ms" => action == Host,
        // Unknown keys are serde's to report.
        _ => true,
    }
}

/// Every event's name, with how many events have it.
pub(super) type Names<'a> = std::collections::HashMap<&'a str, usize>;

/// Checks event `e` (robots in the config: `robots`; `names`: every event's
/// name; `slots`: the robot slots the adds so far need) and builds it.
pub(super) fn event_of(e: &EventKeys, names: &Names, robots: i64, bounds: &Bounds, slots: &mut i64) -> Checked<Event> {
    let trigger = trigger_of(e, names)?;
    let n = count_of(e, robots)?;
    check_common(e, names)?;
    let action = action_of(e, n, bounds, slots)?;
    let repeat = e.every.zip(e.times).map(|(every, times)| Repeat { every, times: times as u64 });
    Ok(Event { name: e.name.clone(), trigger, repeat, action })
}

/// An event's trigger: exactly one of `at`, `when` and `after`, each sound.
fn trigger_of(e: &EventKeys, names: &Names) -> Checked<Trigger> {
    match (e.at, &e.when, &e.after) {
        (Some(t), None, None) if !(t.is_finite() && t >= 0.0) => {
            Err(("at", format!("`at` is a time in seconds, at least 0, got {t}")))
        }
        (Some(t), None, None) => Ok(Trigger::At(t)),
        (None, Some(w), None) => check_when(w).map(|()| Trigger::When(w.clone())),
        (None, None, Some(a)) if !names.contains_key(a.event.as_str()) => {
            Err(("after", format!("no event is named {:?}", a.event)))
        }
        (None, None, Some(a)) if !(a.delay.is_finite() && a.delay >= 0.0) => {
            Err(("after", "`delay` must be at least 0 seconds".into()))
        }
        (None, None, Some(a)) => Ok(Trigger::After(a.clone())),
        _ => Err(("action", "each event needs exactly one trigger: `at`, `when` or `after`".into())),
    }
}

fn check_when(w: &When) -> Checked<()> {
    if !["entering", "coverage", "negotiation_error"].contains(&w.metric.as_str()) {
        return Err(("when", format!("unknown metric {:?}: use entering, coverage or negotiation_error", w.metric)));
    }
    if w.at_least.or(w.at_most).is_some_and(|v| !v.is_finite()) {
        return Err(("when", "the threshold must be a finite number".into()));
    }
    if w.at_least.is_some() == w.at_most.is_some() {
        return Err(("when", "`when` needs exactly one of `at_least` and `at_most`".into()));
    }
    if !(w.hold.is_finite() && w.hold >= 0.0) {
        return Err(("when", "`for` must be at least 0 seconds".into()));
    }
    Ok(())
}

/// How many robots an event asks for (`count`, or `percent` of `robots`).
fn count_of(e: &EventKeys, robots: i64) -> Checked<i64> {
    Ok(match (e.count, e.percent) {
        (Some(_), Some(_)) => return Err(("count", "give `count` or `percent`, not both".into())),
        (Some(c), None) if c <= 0 => return Err(("count", format!("`count` must be at least 1, got {c}"))),
        (Some(c), None) => c,
        (None, Some(p)) if !(p > 0.0 && p <= 100.0) => {
            return Err(("percent", format!("`percent` is in (0, 100], got {p}")));
        }
        (None, Some(p)) => ((p / 100.0 * robots as f64).round() as i64).max(1),
        (None, None) if e.action.selects() || e.action == ActionKind::Add => {
            let what = if e.action == ActionKind::Add { "how many robots it adds" } else { "how many robots it hits" };
            return Err(("action", format!("a `{}` event needs `count` or `percent`: {what}", e.action.name())));
        }
        (None, None) => 0,
    })
}

/// The keys every action shares: targets, places, durations, repeats.
fn check_common(e: &EventKeys, names: &Names) -> Checked<()> {
    if e.inert && e.action != ActionKind::Kill {
        return Err(("inert", "`inert` belongs to `kill` (the body stays as an obstacle)".into()));
    }
    if e.action.selects() && e.select == Select::Region && e.region.is_none() {
        return Err(("select", "`select = \"region\"` needs `region = [x0, y0, x1, y1]`".into()));
    }
    for (key, v) in [("line", e.line), ("region", e.region)] {
        if v.is_some_and(|v| v.iter().any(|x| !x.is_finite())) {
            return Err((key, format!("`{key}` must hold finite numbers")));
        }
        if let Some(v) = v {
            within(key, &v)?;
        }
    }
    if e.line.is_some_and(|l| l[0] == l[2] && l[1] == l[3]) {
        return Err(("line", "`line` needs two different points".into()));
    }
    if let Some(WrittenPlace::Point(p)) = &e.place
        && p.iter().any(|x| !x.is_finite())
    {
        return Err(("place", "`place` must hold finite numbers".into()));
    }
    if let Some(WrittenPlace::Point(p)) = &e.place {
        within("place", p)?;
    }
    if let Some(name) = &e.name
        && names.get(name.as_str()).is_some_and(|&n| n > 1)
    {
        return Err(("name", format!("two events are named {name:?}")));
    }
    if let Some(r) = e.region
        && !(r[0] < r[2] && r[1] < r[3])
    {
        return Err(("region", "`region` is [x0, y0, x1, y1] with x0 < x1 and y0 < y1: it selects nothing".into()));
    }
    if e.action == ActionKind::Host && e.fault.is_none() {
        return Err(("action", "a `host` event needs `fault = \"kill\"`, `\"partition\"` or `\"delay\"`".into()));
    }
    if e.lasts() {
        duration_of(e)?;
    }
    if e.every.is_some() != e.times.is_some()
        || e.every.is_some_and(|p| !(p.is_finite() && p > 0.0))
        || e.times.is_some_and(|n| n < 1)
    {
        return Err(("every", "repeat with both `every` (a positive period, s) and `times` (at least 1)".into()));
    }
    Ok(())
}

/// A key's coordinates, each within [`crate::bounds::MAX_COORDINATE_M`].
fn within(key: &'static str, xs: &[f64]) -> Checked<()> {
    crate::bounds::coordinates(xs).map_err(|e| (key, format!("`{key}` {xs:?}: {e}")))
}

/// A lasting event's `duration`: positive, s.
fn duration_of(e: &EventKeys) -> Checked<f64> {
    match e.duration {
        Some(d) if d.is_finite() && d > 0.0 => Ok(d),
        _ => {
            let what = match e.fault.filter(|_| e.action == ActionKind::Host) {
                Some(f) => format!("a host `{}`", f.name()),
                None => format!("`{}`", e.action.name()),
            };
            Err(("action", format!("{what} needs a positive `duration` (s)")))
        }
    }
}

/// The robots a selecting action picks (its count checked before).
fn targets_of(e: &EventKeys, n: i64) -> Targets {
    let count = match e.percent {
        Some(p) => Count::Percent(p),
        None => Count::Robots(n as usize),
    };
    let select = match (e.select, e.region) {
        (Select::Centroid, _) => Selection::Centroid,
        (Select::Boundary, _) => Selection::Boundary,
        (Select::Region, Some(r)) => Selection::Region(r),
        _ => Selection::Random,
    };
    Targets { count, select }
}

/// The event's own action, checked against `bounds`; `slots` counts the
/// robot slots the adds so far need.
fn action_of(e: &EventKeys, n: i64, bounds: &Bounds, slots: &mut i64) -> Checked<Action> {
    let targets = || targets_of(e, n);
    Ok(match e.action {
        ActionKind::Add => add_of(e, n, bounds, slots)?,
        ActionKind::Kill => Action::Kill { targets: targets(), inert: e.inert },
        ActionKind::Remove => Action::Remove { targets: targets() },
        ActionKind::Freeze => Action::Freeze { targets: targets(), duration: duration_of(e)? },
        ActionKind::Restart => Action::Restart { targets: targets() },
        ActionKind::Link => link_of(e, targets())?,
        ActionKind::Noise => match e.std {
            Some(std) if std.is_finite() && std >= 0.0 => {
                crate::bounds::length(std).map_err(|err| ("std", format!("`std`: {err}")))?;
                Action::Noise { targets: targets(), duration: duration_of(e)?, std }
            }
            _ => return Err(("action", "`noise` needs `std` (m), at least 0".into())),
        },
        ActionKind::Partition => {
            let split = match (e.line, e.region) {
                (Some(l), None) => Split::Line(l),
                (None, Some(r)) => Split::Region(r),
                _ => {
                    let msg = "`partition` needs exactly one of `line = [x0, y0, x1, y1]` and `region`";
                    return Err(("action", msg.into()));
                }
            };
            Action::Partition { split, duration: duration_of(e)? }
        }
        ActionKind::Shape => Action::Shape(shape_of(e, bounds)?),
        ActionKind::Host => host_of(e)?,
        ActionKind::Reference => match &e.trajectory {
            None => {
                return Err(("action", "`reference` needs `trajectory = { kind = ..., ... }` like [reference]".into()));
            }
            Some(v) => match crate::trajectory::parse_trajectory(v) {
                Ok(path) => Action::Reference(path),
                Err(err) => return Err(("trajectory", format!("bad trajectory: {err}"))),
            },
        },
        ActionKind::Stop => Action::Stop,
    })
}

/// An `add`: room for its robots (every repeat of it) and where they go.
fn add_of(e: &EventKeys, n: i64, bounds: &Bounds, slots: &mut i64) -> Checked<Action> {
    *slots = n.checked_mul(e.times.unwrap_or(1)).and_then(|k| slots.checked_add(k)).unwrap_or(i64::MAX);
    if *slots as usize > bounds.max_robots {
        return Err((
            if e.count.is_some() { "count" } else { "percent" },
            format!(
                "adding {n} robots would need {slots} robot slots, beyond the configured maximum of {} (raise `runtime.max_robots`)",
                bounds.max_robots
            ),
        ));
    }
    let place = match &e.place {
        None => Place::Edge,
        Some(WrittenPlace::Word(w)) if w == "edge" => Place::Edge,
        Some(WrittenPlace::Word(w)) => return Err(("place", format!("`place` is [x, y] or \"edge\", got {w:?}"))),
        Some(WrittenPlace::Point(p)) => Place::Near(*p),
    };
    let count = match e.percent {
        Some(p) => Count::Percent(p),
        None => Count::Robots(n as usize),
    };
    Ok(Action::Add { count, place })
}

/// A `link` fault: probabilities in [0, 1], delays in ticks.
fn link_of(e: &EventKeys, targets: Targets) -> Checked<Action> {
    let probability = |k: &'static str, v: Option<f64>| match v {
        Some(p) if !(0.0..=1.0).contains(&p) => Err((k, format!("`{k}` is a probability in [0, 1], got {p}"))),
        v => Ok(v.unwrap_or(0.0)),
    };
    let ticks = |k: &'static str, v: Option<i64>| match v {
        Some(d) if !(0..=1000).contains(&d) => Err((k, format!("`{k}` is a number of ticks in 0..=1000, got {d}"))),
        v => Ok(v.unwrap_or(0) as u32),
    };
    let (drop, duplicate) = (probability("drop", e.drop)?, probability("duplicate", e.duplicate)?);
    let (delay, jitter) = (ticks("delay", e.delay)?, ticks("jitter", e.jitter)?);
    Ok(Action::Link { targets, duration: duration_of(e)?, drop, delay, jitter, duplicate })
}

/// A `shape` event's target: one of the config's shapes or a drawing.
fn shape_of(e: &EventKeys, bounds: &Bounds) -> Checked<ShapeChange> {
    match (e.shape, &e.grid) {
        (Some(_), Some(_)) => Err(("grid", "give `shape` (an index) or `grid` (a drawing), not both".into())),
        (None, Some(rows)) => match grid_of(rows) {
            Ok(_) => Ok(ShapeChange::Drawn(rows.clone())),
            Err(err) => Err(("grid", err.to_string())),
        },
        (Some(s), None) if s >= 0 && (s as usize) < bounds.shapes => Ok(ShapeChange::Index(s as u32)),
        _ => Err((
            "shape",
            format!("`shape` is the index of one of the config's {} shapes (0 = formation.shape)", bounds.shapes),
        )),
    }
}

/// A `host` event's own keys (its `fault` is there, checked before).
fn host_of(e: &EventKeys) -> Checked<Action> {
    let host = match e.host {
        None => {
            return Err((
                "action",
                "a `host` event needs `host = N`: 1 for the first of the run's hosts (`--hosts`, `[runtime] hosts`)"
                    .into(),
            ));
        }
        Some(h) if h < 1 => {
            return Err((
                "host",
                format!("`host` is 1 for the first of the run's hosts (this machine is not one), got {h}"),
            ));
        }
        Some(h) => h as usize,
    };
    let fault = match (e.fault, e.delay_ms) {
        (Some(FaultKind::Kill), _) if e.duration.is_some() => {
            let msg = "a host `kill` is over at once: `duration` belongs to `partition` and `delay`";
            return Err(("duration", msg.into()));
        }
        (Some(FaultKind::Delay), None) => return Err(("action", "a host `delay` needs `delay_ms` (ms)".into())),
        (Some(FaultKind::Delay), Some(ms)) if !(1..=MAX_HOST_DELAY_MS).contains(&ms) => {
            return Err(("delay_ms", format!("`delay_ms` is in 1..={MAX_HOST_DELAY_MS} ms, got {ms}")));
        }
        (Some(FaultKind::Kill | FaultKind::Partition), Some(_)) => {
            return Err(("delay_ms", "`delay_ms` belongs to a host `delay`".into()));
        }
        (Some(FaultKind::Delay), Some(ms)) => HostFault::Delay { duration: duration_of(e)?, ms: ms as u32 },
        (Some(FaultKind::Partition), None) => HostFault::Partition { duration: duration_of(e)? },
        (Some(FaultKind::Kill), None) => HostFault::Kill,
        (None, _) => {
            return Err(("action", "a `host` event needs `fault = \"kill\"`, `\"partition\"` or `\"delay\"`".into()));
        }
    };
    Ok(Action::Host { host, fault })
}

/// Why a drawn shape (`grid`) cannot be a target.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("the drawn shape is {width}x{height} cells; draw at most {MAX_GRID_SIDE}x{MAX_GRID_SIDE}")]
    TooLarge { width: usize, height: usize },
    #[error("row {row} of the drawn shape holds {text:?}: use only `#` (black) and `.` (white)")]
    Cell { row: usize, text: String },
    #[error("the drawn shape has no black cell")]
    NoBlack,
    #[error("every row of the drawn shape must be {width} cells long")]
    Ragged { width: usize },
    #[error("the drawn shape: {0}")]
    Shape(ShapeError),
}

/// A drawn shape's grid, checked: rows of `#` and `.`, at most
/// [`MAX_GRID_SIDE`] a side, with a black cell.
pub fn grid_of(rows: &[String]) -> Result<BinaryGrid, GridError> {
    let (height, width) = (rows.len(), rows.iter().map(|r| r.chars().count()).max().unwrap_or(0));
    if height > MAX_GRID_SIDE || width > MAX_GRID_SIDE {
        return Err(GridError::TooLarge { width, height });
    }
    if let Some((y, r)) = rows.iter().enumerate().find(|(_, r)| r.chars().any(|c| c != '#' && c != '.')) {
        return Err(GridError::Cell { row: y + 1, text: r.clone() });
    }
    if !rows.iter().any(|r| r.contains('#')) {
        return Err(GridError::NoBlack);
    }
    if rows.iter().any(|r| r.chars().count() != width) {
        return Err(GridError::Ragged { width });
    }
    BinaryGrid::parse_ascii(&rows.join("\n")).map_err(GridError::Shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::reference::{ReferencePath, Trajectory};

    const B: Bounds = Bounds { robots: 10, max_robots: 12, shapes: 2, duration: 100.0 };

    /// The action of one event at 1 s with `keys`.
    fn action(keys: &str) -> Result<Action, InputError> {
        let src = format!("[[event]]\nat = 1.0\n{keys}\n");
        parse(Path::new("s.toml"), &src, &B).map(|mut s| s.events.remove(0).action)
    }

    fn targets(count: Count, select: Selection) -> Targets {
        Targets { count, select }
    }

    #[test]
    fn each_action_holds_exactly_its_keys() {
        let region = [0.0, 0.0, 1.0, 1.0];
        let cases: Vec<(&str, Action)> = vec![
            (
                "action = \"add\"\ncount = 2\nplace = [1.0, 2.0]",
                Action::Add { count: Count::Robots(2), place: Place::Near([1.0, 2.0]) },
            ),
            ("action = \"add\"\npercent = 10", Action::Add { count: Count::Percent(10.0), place: Place::Edge }),
            (
                "action = \"kill\"\npercent = 20\ninert = true",
                Action::Kill { targets: targets(Count::Percent(20.0), Selection::Random), inert: true },
            ),
            (
                "action = \"remove\"\ncount = 1\nselect = \"boundary\"",
                Action::Remove { targets: targets(Count::Robots(1), Selection::Boundary) },
            ),
            (
                "action = \"freeze\"\ncount = 1\nduration = 0.5",
                Action::Freeze { targets: targets(Count::Robots(1), Selection::Random), duration: 0.5 },
            ),
            (
                "action = \"restart\"\ncount = 3\nselect = \"region\"\nregion = [0.0, 0.0, 1.0, 1.0]",
                Action::Restart { targets: targets(Count::Robots(3), Selection::Region(region)) },
            ),
            (
                "action = \"link\"\ncount = 2\nduration = 1.0\ndrop = 0.5\njitter = 3",
                Action::Link {
                    targets: targets(Count::Robots(2), Selection::Random),
                    duration: 1.0,
                    drop: 0.5,
                    delay: 0,
                    jitter: 3,
                    duplicate: 0.0,
                },
            ),
            (
                "action = \"noise\"\ncount = 2\nselect = \"centroid\"\nduration = 1.0\nstd = 0.1",
                Action::Noise { targets: targets(Count::Robots(2), Selection::Centroid), duration: 1.0, std: 0.1 },
            ),
            (
                "action = \"partition\"\nline = [0.0, 0.0, 0.0, 1.0]\nduration = 2.0",
                Action::Partition { split: Split::Line([0.0, 0.0, 0.0, 1.0]), duration: 2.0 },
            ),
            (
                "action = \"partition\"\nregion = [0.0, 0.0, 1.0, 1.0]\nduration = 2.0",
                Action::Partition { split: Split::Region(region), duration: 2.0 },
            ),
            ("action = \"shape\"\nshape = 1", Action::Shape(ShapeChange::Index(1))),
            (
                "action = \"shape\"\ngrid = [\"#.\", \"##\"]",
                Action::Shape(ShapeChange::Drawn(vec!["#.".into(), "##".into()])),
            ),
            (
                "action = \"reference\"\ntrajectory = { kind = \"linear\", position = [1.0, 0.0], velocity = [0.5, 0.0] }",
                Action::Reference(ReferencePath {
                    trajectory: Trajectory::Linear { start: [1.0, 0.0], velocity: [0.5, 0.0] },
                    heading: 0.0,
                    turn_rate: 0.0,
                }),
            ),
            ("action = \"stop\"", Action::Stop),
            ("action = \"host\"\nhost = 2\nfault = \"kill\"", Action::Host { host: 2, fault: HostFault::Kill }),
            (
                "action = \"host\"\nhost = 1\nfault = \"delay\"\nduration = 1.0\ndelay_ms = 40",
                Action::Host { host: 1, fault: HostFault::Delay { duration: 1.0, ms: 40 } },
            ),
        ];
        for (keys, want) in cases {
            assert_eq!(action(keys).unwrap_or_else(|e| panic!("{keys}: {e}")), want, "{keys}");
        }
    }

    #[test]
    fn a_bad_action_is_named_at_its_key() {
        let cases: &[(&str, &str)] = &[
            ("action = \"add\"\ncount = 2\nplace = \"middle\"", "5:9: `place` is [x, y] or \"edge\", got \"middle\""),
            ("action = \"kill\"\ncount = 0", "4:9: `count` must be at least 1, got 0"),
            ("action = \"remove\"\npercent = 150", "4:11: `percent` is in (0, 100], got 150"),
            ("action = \"freeze\"\ncount = 1\nduration = 0.0", "3:10: `freeze` needs a positive `duration` (s)"),
            (
                "action = \"restart\"\ncount = 1\nselect = \"region\"",
                "5:10: `select = \"region\"` needs `region = [x0, y0, x1, y1]`",
            ),
            (
                "action = \"link\"\ncount = 1\nduration = 1.0\ndrop = 1.5",
                "6:8: `drop` is a probability in [0, 1], got 1.5",
            ),
            ("action = \"noise\"\ncount = 1\nduration = 1.0", "3:10: `noise` needs `std` (m), at least 0"),
            (
                "action = \"partition\"\nline = [1.0, 1.0, 1.0, 1.0]\nduration = 1.0",
                "4:8: `line` needs two different points",
            ),
            (
                "action = \"shape\"\nshape = 2",
                "4:9: `shape` is the index of one of the config's 2 shapes (0 = formation.shape)",
            ),
            (
                "action = \"reference\"\ntrajectory = { kind = \"sinusoidal\" }",
                "4:14: bad trajectory: a sinusoidal reference needs `period` (s)",
            ),
            (
                "action = \"stop\"\ncount = 1",
                "4:9: `count` does not belong to a `stop` event (see the scenario keys in docs/guide.md)",
            ),
            (
                "action = \"host\"\nhost = 1\nfault = \"delay\"\nduration = 1.0\ndelay_ms = 0",
                "7:12: `delay_ms` is in 1..=3600000 ms, got 0",
            ),
            // Beyond the arena's bound (bounds.rs): the live page's actions too.
            (
                "action = \"add\"\ncount = 1\nplace = [1e308, 1e308]",
                "5:9: `place` [1e308, 1e308]: 1e308 m is beyond the arena: every coordinate is within ±1e6 m of the origin (move it nearer)",
            ),
            (
                "action = \"partition\"\nline = [0.0, 0.0, 2e6, 1.0]\nduration = 1.0",
                "4:8: `line` [0.0, 0.0, 2000000.0, 1.0]: 2000000 m is beyond the arena: every coordinate is within ±1e6 m of the origin (move it nearer)",
            ),
            (
                "action = \"kill\"\ncount = 1\nselect = \"region\"\nregion = [-1e300, 0.0, 1.0, 1.0]",
                "6:10: `region` [-1e300, 0.0, 1.0, 1.0]: -1e300 m is beyond the arena: every coordinate is within ±1e6 m of the origin (move it nearer)",
            ),
            (
                "action = \"noise\"\ncount = 1\nduration = 1.0\nstd = 1e9",
                "6:7: `std`: 1e9 m is longer than any arena: lengths are at most 1e6 m",
            ),
            (
                "action = \"reference\"\ntrajectory = { kind = \"linear\", velocity = [0.0, -1e4] }",
                "4:14: bad trajectory: `velocity`: 10000 m/s is faster than any robot: speeds are at most 1e3 m/s",
            ),
        ];
        for (keys, want) in cases {
            let e = action(keys).unwrap_err();
            assert_eq!(e.to_string(), format!("s.toml:{want}"), "{keys}");
        }
    }

    #[test]
    fn a_written_event_reads_back_as_the_same_action() {
        let keys = "action = \"link\"\npercent = 50\nselect = \"region\"\nregion = [0.0, 0.0, 2.0, 2.0]\nduration = 1.0\ndelay = 2";
        let src = format!("[[event]]\nat = 1.0\n{keys}\n");
        let a = parse(Path::new("a.toml"), &src, &B).unwrap();
        let b = parse(Path::new("b.toml"), &write(a.seed, &a.events), &B).unwrap();
        assert_eq!(a.events, b.events);
    }
}
