//! Reading a scenario file: TOML in, a checked [`Scenario`] out.

use super::*;

/// Parses and checks a scenario file's text.
pub fn parse(path: &Path, src: &str, bounds: &Bounds) -> Result<Scenario, InputError> {
    let file: File = toml::from_str(src).map_err(|e| match e.span() {
        Some(s) => {
            let (l, c) = line_col(src, s.start);
            InputError::at(path, l, c, crate::error::toml_message(src, &e))
        }
        None => InputError::new(Some(path), crate::error::toml_message(src, &e)),
    })?;
    let at = |i: usize, key: &str, msg: String| event_error(path, src, i, key, msg);
    let names: Vec<&str> = file.event.iter().filter_map(|e| e.name.as_deref()).collect();
    // Every added robot takes a new slot (slots of dead robots are not reused).
    let robots = bounds.robots as i64;
    let mut slots = robots;
    let keys = event_keys(src);
    for (i, e) in file.event.iter().enumerate() {
        let place = |(key, msg): (&str, String)| at(i, key, msg);
        if let Some(key) = keys.get(i).into_iter().flatten().find(|k| !belongs(e.action, k)) {
            let msg =
                format!("`{key}` does not belong to a `{}` event (see the README's scenario keys)", e.action.name());
            return Err(at(i, key, msg));
        }
        check_trigger(e, &names).map_err(place)?;
        let n = count_of(e, robots).map_err(place)?;
        check_common(e, &names).map_err(place)?;
        check_action(e, n, bounds, &mut slots).map_err(place)?;
    }
    if let Some((i, chain)) = after_cycle(&file.event) {
        return Err(at(i, "after", format!("`after` goes round in a circle ({chain}): these events never fire")));
    }
    let study = check_study(path, src, file.study.as_ref())?;
    let warnings = late_events(path, src, &file.event, bounds.duration);
    Ok(Scenario { seed: file.seed, events: file.event, source: src.to_string(), study, warnings })
}

/// `[study]`: each key a finite number at least 0, else the default.
fn check_study(path: &Path, src: &str, section: Option<&StudySection>) -> Result<Study, InputError> {
    let Some(section) = section else { return Ok(Study::default()) };
    let check = |key: &str, v: Option<f64>, default: f64, unit: &str| match v {
        None => Ok(default),
        Some(x) if x.is_finite() && x >= 0.0 => Ok(x),
        Some(x) => {
            let msg = format!("`study.{key}` is {unit}, at least 0 (default {default}), got {x}");
            Err(match locate(src, &["study", key]) {
                Some((l, c)) => InputError::at(path, l, c, msg),
                None => InputError::new(Some(path), msg),
            })
        }
    };
    let tolerance = check("tolerance", section.tolerance, Study::TOLERANCE, "a share of 1 (0.02 = 2 points)")?;
    if tolerance > 1.0 {
        let msg = format!("`study.tolerance` is a share of 1 (0.02 = 2 points), at most 1, got {tolerance}");
        let (l, c) = locate(src, &["study", "tolerance"]).unwrap_or((1, 1));
        return Err(InputError::at(path, l, c, msg));
    }
    Ok(Study { tolerance, hold_s: check("hold_s", section.hold_s, Study::HOLD_S, "a time in seconds")? })
}

/// Warnings for events whose first firing is known to come at or after the
/// run's end (`at`, or an `after` chain rooted in one): they never fire.
fn late_events(path: &Path, src: &str, events: &[Event], duration: f64) -> Vec<String> {
    let index = |name: &str| events.iter().position(|e| e.name.as_deref() == Some(name));
    let mut out = Vec::new();
    for (i, e) in events.iter().enumerate() {
        // Walk the chain back to its root (checked acyclic before).
        let (mut t, mut at) = (0.0, i);
        let first = loop {
            let ev = &events[at];
            if let Some(a) = ev.at {
                break Some(t + a);
            }
            match ev.after.as_ref().and_then(|a| index(&a.event).map(|k| (k, a.delay))) {
                Some((k, delay)) => (t, at) = (t + delay, k),
                None => break None,
            }
        };
        if let Some(first) = first.filter(|&f| f >= duration) {
            let place = event_error(path, src, i, if e.at.is_some() { "at" } else { "after" }, String::new());
            let what = e.name.clone().map_or_else(|| format!("event {}", i + 1), |n| format!("event {n:?}"));
            out.push(format!(
                "{}warning: {what} ({}) would first fire at {first} s, at or after the run's end ({duration} s): it never fires",
                place,
                e.action.name()
            ));
        }
    }
    out
}

/// An error at event `i`'s `key` (or the event, if the key is not written).
fn event_error(path: &Path, src: &str, i: usize, key: &str, msg: String) -> InputError {
    let idx = i.to_string();
    match locate(src, &["event", &idx, key]).or_else(|| locate(src, &["event", &idx])) {
        Some((l, c)) => InputError::at(path, l, c, msg),
        None => InputError::new(Some(path), msg),
    }
}

impl Scenario {
    /// Checks its `host` events against the run's `hosts` (how many
    /// `--hosts` or `[runtime] hosts` gives): each must name one of them.
    pub fn check_hosts(&self, path: &Path, hosts: usize) -> Result<(), InputError> {
        for (i, e) in self.events.iter().enumerate() {
            let Some(h) = e.host.filter(|_| e.action == Action::Host) else { continue };
            if h as usize > hosts {
                let msg = match hosts {
                    0 => format!(
                        "host {h}: this run has no hosts (give them with `swarm run --hosts` or `[runtime] hosts`)"
                    ),
                    n => {
                        format!("host {h}: this run has {n} host(s) (`--hosts` or `[runtime] hosts`), numbered from 1")
                    }
                };
                return Err(event_error(path, &self.source, i, "host", msg));
            }
        }
        Ok(())
    }
}

/// The longest `delay_ms` of a `host` delay (what a host carries out).
pub const MAX_HOST_DELAY_MS: i64 = 3_600_000;

/// The keys each `[[event]]` table holds, as written.
fn event_keys(src: &str) -> Vec<Vec<String>> {
    let Ok(doc) = toml_edit::ImDocument::parse(src) else { return Vec::new() };
    let Some(events) = doc.get("event").and_then(|e| e.as_array_of_tables()) else { return Vec::new() };
    events.iter().map(|t| t.iter().map(|(k, _)| k.to_string()).collect()).collect()
}

/// Whether `key` means something for `action`.
pub(super) fn belongs(action: Action, key: &str) -> bool {
    use Action::*;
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

/// An event whose `after` chain comes back to itself, and the chain.
fn after_cycle(events: &[Event]) -> Option<(usize, String)> {
    let index = |name: &str| events.iter().position(|e| e.name.as_deref() == Some(name));
    for (start, e) in events.iter().enumerate() {
        let mut chain = vec![e.name.clone().unwrap_or_else(|| format!("event {}", start + 1))];
        let mut at = start;
        // A chain longer than the events has repeated one.
        for _ in 0..events.len() {
            let Some(next) = events[at].after.as_ref().and_then(|a| index(&a.event)) else { break };
            chain.push(events[next].name.clone().unwrap_or_default());
            if next == start {
                return Some((start, chain.join(" -> ")));
            }
            at = next;
        }
    }
    None
}

/// An event's trigger: exactly one of `at`, `when` and `after`, each sound.
fn check_trigger(e: &Event, names: &[&str]) -> Result<(), (&'static str, String)> {
    let triggers = e.at.is_some() as u8 + e.when.is_some() as u8 + e.after.is_some() as u8;
    if triggers != 1 {
        return Err(("action", "each event needs exactly one trigger: `at`, `when` or `after`".into()));
    }
    if let Some(t) = e.at
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(("at", format!("`at` is a time in seconds, at least 0, got {t}")));
    }
    if let Some(w) = &e.when {
        if !["entering", "coverage", "negotiation_error"].contains(&w.metric.as_str()) {
            return Err((
                "when",
                format!("unknown metric {:?}: use entering, coverage or negotiation_error", w.metric),
            ));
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
    }
    if let Some(a) = &e.after {
        if !names.contains(&a.event.as_str()) {
            return Err(("after", format!("no event is named {:?}", a.event)));
        }
        if !(a.delay.is_finite() && a.delay >= 0.0) {
            return Err(("after", "`delay` must be at least 0 seconds".into()));
        }
    }
    Ok(())
}

/// How many robots an event asks for (`count`, or `percent` of `robots`).
fn count_of(e: &Event, robots: i64) -> Result<i64, (&'static str, String)> {
    Ok(match (e.count, e.percent) {
        (Some(_), Some(_)) => return Err(("count", "give `count` or `percent`, not both".into())),
        (Some(c), None) if c <= 0 => return Err(("count", format!("`count` must be at least 1, got {c}"))),
        (Some(c), None) => c,
        (None, Some(p)) if !(p > 0.0 && p <= 100.0) => {
            return Err(("percent", format!("`percent` is in (0, 100], got {p}")));
        }
        (None, Some(p)) => ((p / 100.0 * robots as f64).round() as i64).max(1),
        (None, None) if e.action.selects() || e.action == Action::Add => {
            let what = if e.action == Action::Add { "how many robots it adds" } else { "how many robots it hits" };
            return Err(("action", format!("a `{}` event needs `count` or `percent`: {what}", e.action.name())));
        }
        (None, None) => 0,
    })
}

/// The keys every action shares: targets, places, durations, repeats.
fn check_common(e: &Event, names: &[&str]) -> Result<(), (&'static str, String)> {
    if e.inert && e.action != Action::Kill {
        return Err(("inert", "`inert` belongs to `kill` (the body stays as an obstacle)".into()));
    }
    if e.action.selects() && e.select == Select::Region && e.region.is_none() {
        return Err(("select", "`select = \"region\"` needs `region = [x0, y0, x1, y1]`".into()));
    }
    for (key, v) in [("line", e.line), ("region", e.region)] {
        if v.is_some_and(|v| v.iter().any(|x| !x.is_finite())) {
            return Err((key, format!("`{key}` must hold finite numbers")));
        }
    }
    if e.line.is_some_and(|l| l[0] == l[2] && l[1] == l[3]) {
        return Err(("line", "`line` needs two different points".into()));
    }
    if let Some(Place::Point(p)) = &e.place
        && p.iter().any(|x| !x.is_finite())
    {
        return Err(("place", "`place` must hold finite numbers".into()));
    }
    if let Some(name) = &e.name
        && names.iter().filter(|n| *n == name).count() > 1
    {
        return Err(("name", format!("two events are named {name:?}")));
    }
    if let Some(r) = e.region
        && !(r[0] < r[2] && r[1] < r[3])
    {
        return Err(("region", "`region` is [x0, y0, x1, y1] with x0 < x1 and y0 < y1: it selects nothing".into()));
    }
    if e.action == Action::Host && e.fault.is_none() {
        return Err(("action", "a `host` event needs `fault = \"kill\"`, `\"partition\"` or `\"delay\"`".into()));
    }
    if e.lasts() && !e.duration.is_some_and(|d| d.is_finite() && d > 0.0) {
        let what = match e.fault.filter(|_| e.action == Action::Host) {
            Some(f) => format!("a host `{}`", f.name()),
            None => format!("`{}`", e.action.name()),
        };
        return Err(("action", format!("{what} needs a positive `duration` (s)")));
    }
    if e.every.is_some() != e.times.is_some()
        || e.every.is_some_and(|p| !(p.is_finite() && p > 0.0))
        || e.times.is_some_and(|n| n < 1)
    {
        return Err(("every", "repeat with both `every` (a positive period, s) and `times` (at least 1)".into()));
    }
    Ok(())
}

/// What belongs to the event's own action; `slots` counts the robot slots
/// the adds so far need.
fn check_action(e: &Event, n: i64, bounds: &Bounds, slots: &mut i64) -> Result<(), (&'static str, String)> {
    match e.action {
        Action::Add => {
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
            if let Some(Place::Word(w)) = &e.place
                && w != "edge"
            {
                return Err(("place", format!("`place` is [x, y] or \"edge\", got {w:?}")));
            }
        }
        Action::Link => {
            for (k, v) in [("drop", e.drop), ("duplicate", e.duplicate)] {
                if let Some(p) = v
                    && !(0.0..=1.0).contains(&p)
                {
                    return Err((k, format!("`{k}` is a probability in [0, 1], got {p}")));
                }
            }
            for (k, v) in [("delay", e.delay), ("jitter", e.jitter)] {
                if let Some(d) = v
                    && !(0..=1000).contains(&d)
                {
                    return Err((k, format!("`{k}` is a number of ticks in 0..=1000, got {d}")));
                }
            }
        }
        Action::Noise if !e.std.is_some_and(|s| s.is_finite() && s >= 0.0) => {
            return Err(("action", "`noise` needs `std` (m), at least 0".into()));
        }
        Action::Partition if e.line.is_some() == e.region.is_some() => {
            return Err(("action", "`partition` needs exactly one of `line = [x0, y0, x1, y1]` and `region`".into()));
        }
        Action::Shape => match (e.shape, &e.grid) {
            (Some(_), Some(_)) => {
                return Err(("grid", "give `shape` (an index) or `grid` (a drawing), not both".into()));
            }
            (None, Some(rows)) => {
                grid_of(rows).map_err(|m| ("grid", m))?;
            }
            (Some(s), None) if s >= 0 && (s as usize) < bounds.shapes => {}
            _ => {
                return Err((
                    "shape",
                    format!(
                        "`shape` is the index of one of the config's {} shapes (0 = formation.shape)",
                        bounds.shapes
                    ),
                ));
            }
        },
        Action::Host => check_host(e)?,
        Action::Reference => match &e.trajectory {
            None => {
                return Err(("action", "`reference` needs `trajectory = { kind = ..., ... }` like [reference]".into()));
            }
            Some(v) => {
                if let Err(msg) = crate::trajectory::parse_trajectory(v) {
                    return Err(("trajectory", format!("bad trajectory: {msg}")));
                }
            }
        },
        _ => {}
    }
    Ok(())
}

/// A `host` event's own keys (its `fault` is there, checked before).
fn check_host(e: &Event) -> Result<(), (&'static str, String)> {
    match e.host {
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
        Some(_) => {}
    }
    match (e.fault, e.delay_ms) {
        (Some(HostFault::Kill), _) if e.duration.is_some() => {
            Err(("duration", "a host `kill` is over at once: `duration` belongs to `partition` and `delay`".into()))
        }
        (Some(HostFault::Delay), None) => Err(("action", "a host `delay` needs `delay_ms` (ms)".into())),
        (Some(HostFault::Delay), Some(ms)) if !(1..=MAX_HOST_DELAY_MS).contains(&ms) => {
            Err(("delay_ms", format!("`delay_ms` is in 1..={MAX_HOST_DELAY_MS} ms, got {ms}")))
        }
        (Some(HostFault::Kill | HostFault::Partition), Some(_)) => {
            Err(("delay_ms", "`delay_ms` belongs to a host `delay`".into()))
        }
        _ => Ok(()),
    }
}

/// A drawn shape's grid, checked: rows of `#` and `.`, at most
/// [`MAX_GRID_SIDE`] a side, with a black cell.
pub fn grid_of(rows: &[String]) -> Result<swarm_formation::shape::BinaryGrid, String> {
    let (h, w) = (rows.len(), rows.iter().map(|r| r.chars().count()).max().unwrap_or(0));
    if h > MAX_GRID_SIDE || w > MAX_GRID_SIDE {
        return Err(format!("the drawn shape is {w}x{h} cells; draw at most {MAX_GRID_SIDE}x{MAX_GRID_SIDE}"));
    }
    if let Some((y, r)) = rows.iter().enumerate().find(|(_, r)| r.chars().any(|c| c != '#' && c != '.')) {
        return Err(format!("row {} of the drawn shape holds {r:?}: use only `#` (black) and `.` (white)", y + 1));
    }
    if !rows.iter().any(|r| r.contains('#')) {
        return Err("the drawn shape has no black cell".into());
    }
    if rows.iter().any(|r| r.chars().count() != w) {
        return Err(format!("every row of the drawn shape must be {w} cells long"));
    }
    swarm_formation::shape::BinaryGrid::parse_ascii(&rows.join("\n")).map_err(|e| format!("the drawn shape: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: Bounds = Bounds { robots: 10, max_robots: 12, shapes: 2, duration: 100.0 };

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
percent = 50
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

    /// A `host` event on host 1 with `keys`.
    fn host(keys: &str) -> String {
        format!("[[event]]\nat = 1.0\naction = \"host\"\nhost = 1\n{keys}\n")
    }

    #[test]
    fn host_events_parse_and_name_a_host_of_the_run() {
        let src = "[[event]]\nat = 1.0\naction = \"host\"\nhost = 2\nfault = \"partition\"\nduration = 0.5\n\
                   [[event]]\nat = 2.0\naction = \"host\"\nhost = 1\nfault = \"delay\"\nduration = 1.0\ndelay_ms = 30\n\
                   [[event]]\nat = 3.0\naction = \"host\"\nhost = 1\nfault = \"kill\"\n";
        let s = check(src).unwrap();
        assert_eq!(s.events.iter().map(Event::lasts).collect::<Vec<_>>(), [true, true, false]);
        assert_eq!(s.events[0].host_index(), Some(1));
        assert!(s.check_hosts(Path::new("s.toml"), 2).is_ok());
        let e = s.check_hosts(Path::new("s.toml"), 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml:4:8: host 2: this run has 1 host(s) (`--hosts` or `[runtime] hosts`), numbered from 1"
        );
        let e = s.check_hosts(Path::new("s.toml"), 0).unwrap_err();
        assert!(e.message.contains("this run has no hosts"), "{e}");
    }

    #[test]
    fn bad_scenarios_name_the_place() {
        let cases: &[(&str, usize, &str)] = &[
            ("[[event]]\nat = 1.0\naction = \"dance\"\n", 3, "unknown variant"),
            ("[[event]]\nat = -1.0\naction = \"stop\"\n", 2, "at least 0"),
            ("[[event]]\nat = 1.0\naction = \"stop\"\ncolour = 1\n", 4, "unknown field"),
            ("[[event]]\nat = 1.0\naction = \"add\"\ncount = 5\n", 4, "beyond the configured maximum"),
            (
                "[[event]]\nat = 1.0\naction = \"kill\"\ncount = 1\nselect = \"region\"\nregion = [1.0, 1.0, 0.0, 2.0]\n",
                6,
                "selects nothing",
            ),
            ("[[event]]\naction = \"stop\"\n", 2, "exactly one trigger"),
            ("[[event]]\nat = 1.0\naction = \"freeze\"\ncount = 1\n", 3, "positive `duration`"),
            // A targeted action says how many it hits; nothing is silently one.
            ("[[event]]\nat = 1.0\naction = \"link\"\nduration = 1.0\n", 3, "needs `count` or `percent`"),
            ("[[event]]\nat = 1.0\naction = \"add\"\n", 3, "needs `count` or `percent`: how many robots it adds"),
            ("[study]\ntolerance = -0.1\n", 2, "`study.tolerance` is a share of 1"),
            ("[study]\nhold_s = nan\n", 2, "`study.hold_s` is a time in seconds"),
            ("[study]\ntolerance = 2.0\n", 2, "at most 1"),
            ("[study]\nhold = 2.0\n", 2, "unknown field `hold`"),
            ("[[event]]\nafter = { event = \"x\" }\naction = \"stop\"\n", 2, "no event is named"),
            ("[[event]]\nat = 1.0\naction = \"shape\"\nshape = 7\n", 4, "index of one of"),
            ("[[event]]\nat = 1.0\naction = \"shape\"\ngrid = [\"#x\"]\n", 4, "use only `#`"),
            ("[[event]]\nat = 1.0\naction = \"shape\"\ngrid = [\"..\"]\n", 4, "no black cell"),
            ("[[event]]\nat = 1.0\naction = \"shape\"\nshape = 0\ngrid = [\"#\"]\n", 5, "not both"),
            // Issue 11: keys of other actions were silently ignored.
            ("[[event]]\nat = 1.0\naction = \"kill\"\nplace = \"edge\"\n", 4, "does not belong to a `kill`"),
            ("[[event]]\nat = 1.0\naction = \"kill\"\nstd = 0.1\n", 4, "does not belong"),
            ("[[event]]\nat = 1.0\naction = \"kill\"\ndrop = 0.5\n", 4, "does not belong"),
            // Issue 11: an event after itself, or a circle of them, never fires.
            (
                "[[event]]\nname = \"x\"\nafter = { event = \"x\" }\naction = \"stop\"\n",
                3,
                "goes round in a circle (x -> x)",
            ),
            (
                "[[event]]\nname = \"x\"\nafter = { event = \"y\" }\naction = \"stop\"\n[[event]]\nname = \"y\"\nafter = { event = \"x\" }\naction = \"stop\"\n",
                3,
                "x -> y -> x",
            ),
            // Issue 14: host faults.
            (&host("fault = \"reboot\""), 5, "unknown variant `reboot`"),
            ("[[event]]\nat = 1.0\naction = \"host\"\nhost = 0\nfault = \"kill\"\n", 4, "`host` is 1 for the first"),
            ("[[event]]\nat = 1.0\naction = \"host\"\nfault = \"kill\"\n", 3, "needs `host = N`"),
            (&host(""), 3, "needs `fault = \"kill\"`"),
            (&host("fault = \"partition\""), 3, "a host `partition` needs a positive `duration`"),
            (&host("fault = \"partition\"\nduration = -1.0"), 3, "positive `duration`"),
            (&host("fault = \"delay\"\nduration = 1.0"), 3, "needs `delay_ms`"),
            (&host("fault = \"delay\"\nduration = 1.0\ndelay_ms = -5"), 7, "`delay_ms` is in 1..=3600000 ms, got -5"),
            (&host("fault = \"kill\"\nduration = 1.0"), 6, "over at once"),
            (&host("fault = \"partition\"\nduration = 1.0\ndelay_ms = 5"), 7, "belongs to a host `delay`"),
            ("[[event]]\nat = 1.0\naction = \"kill\"\nhost = 1\n", 4, "does not belong to a `kill`"),
        ];
        for (src, line, what) in cases {
            let e = check(src).unwrap_err();
            assert_eq!(e.line, Some(*line), "{src}: {e}");
            assert!(e.message.contains(what), "{src}: {e}");
        }
    }

    #[test]
    fn a_study_section_sets_tolerance_and_hold_with_defaults_for_the_rest() {
        let s = check("[study]\nhold_s = 3.5\n").unwrap();
        assert_eq!(s.study, Study { tolerance: Study::TOLERANCE, hold_s: 3.5 });
        assert_eq!(check("").unwrap().study, Study::default());
    }

    #[test]
    fn an_event_timed_after_the_run_ends_is_a_warning_with_its_place() {
        let src = "[[event]]\nname = \"k\"\nat = 99.0\naction = \"kill\"\ncount = 1\n\
                   [[event]]\nafter = { event = \"k\", delay = 2.0 }\naction = \"stop\"\n\
                   [[event]]\nat = 5.0\naction = \"stop\"\n";
        let s = check(src).unwrap();
        assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
        assert!(
            s.warnings[0].starts_with("s.toml:7:9: warning: event 2 (stop) would first fire at 101 s"),
            "{}",
            s.warnings[0]
        );
        assert!(s.warnings[0].contains("at or after the run's end (100 s)"));
    }

    #[test]
    fn toml_syntax_errors_have_words() {
        let e = check("[[event]]\nat = ").unwrap_err();
        assert_eq!(e.to_string(), "s.toml:2:6: a value is missing after `at =`");
        let e = check("seed = 3 # \x01\n").unwrap_err();
        assert_eq!(e.to_string(), "s.toml:1:12: a control character (0x01) is not allowed in a comment");
    }
}
