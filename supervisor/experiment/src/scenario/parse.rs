//! Reading a scenario file: TOML in, a checked [`Scenario`] out.

use super::build::{belongs, event_of};
use super::chains::{Chains, Steps, name_counts};
use super::*;
use crate::error::Places;

/// Parses and checks a scenario file's text.
pub fn parse(path: &Path, src: &str, bounds: &Bounds) -> Result<Scenario, InputError> {
    parse_counting(path, src, bounds, &mut Steps::default())
}

/// [`parse`], counting its steps: every check after the TOML readers' is
/// linear in the events (the test of that counts them, not a clock).
pub(crate) fn parse_counting(
    path: &Path,
    src: &str,
    bounds: &Bounds,
    steps: &mut Steps,
) -> Result<Scenario, InputError> {
    let file: File = toml::from_str(src).map_err(|e| match e.span() {
        Some(s) => {
            let (l, c) = line_col(src, s.start);
            InputError::at(path, l, c, crate::error::toml_message(src, &e))
        }
        None => InputError::new(Some(path), crate::error::toml_message(src, &e)),
    })?;
    let places = Places::new(src);
    steps.add(places.lines());
    let at = |i: usize, key: &str, msg: String| event_error(path, &places, i, key, msg);
    if file.event.len() > MAX_EVENTS {
        let msg = format!(
            "a scenario holds at most {MAX_EVENTS} events and this one has {}: split it into several runs, or repeat one event with `every` and `times`",
            file.event.len()
        );
        return Err(at(MAX_EVENTS, "action", msg));
    }
    let names = name_counts(file.event.iter().filter_map(|e| e.name.as_deref()), steps);
    // Every added robot takes a new slot (slots of dead robots are not reused).
    let robots = bounds.robots as i64;
    let mut slots = robots;
    let keys = event_keys(&places, steps);
    let mut events = Vec::with_capacity(file.event.len());
    for (i, e) in file.event.iter().enumerate() {
        steps.step();
        if let Some(key) = keys.get(i).into_iter().flatten().find(|k| !belongs(e.action, k)) {
            let msg = format!(
                "`{key}` does not belong to a `{}` event (see the scenario keys in docs/guide.md)",
                e.action.name()
            );
            return Err(at(i, key, msg));
        }
        events.push(event_of(e, &names, robots, bounds, &mut slots).map_err(|(key, msg)| at(i, key, msg))?);
    }
    let chains = Chains::new(&events, steps);
    if let Some(circle) = chains.circle(steps) {
        let start = circle[0];
        let words: Vec<String> = circle
            .iter()
            .enumerate()
            .map(|(k, &i)| match &events[i].name {
                Some(n) => n.clone(),
                None if k == 0 => format!("event {}", i + 1),
                None => String::new(),
            })
            .collect();
        let msg = format!("`after` goes round in a circle ({}): these events never fire", words.join(" -> "));
        return Err(at(start, "after", msg));
    }
    let study = check_study(path, &places, file.study.as_ref())?;
    let warnings = late_events(path, &places, &events, &chains.first_firings(&events, steps), bounds.duration, steps);
    Ok(Scenario { seed: file.seed, events, source: src.to_string(), study, warnings })
}

/// `[study]`: each key a finite number at least 0, else the default.
fn check_study(path: &Path, places: &Places, section: Option<&StudySection>) -> Result<Study, InputError> {
    let Some(section) = section else { return Ok(Study::default()) };
    let check = |key: &str, v: Option<f64>, default: f64, unit: &str| match v {
        None => Ok(default),
        Some(x) if x.is_finite() && x >= 0.0 => Ok(x),
        Some(x) => {
            let msg = format!("`study.{key}` is {unit}, at least 0 (default {default}), got {x}");
            Err(match places.locate(&["study", key]) {
                Some((l, c)) => InputError::at(path, l, c, msg),
                None => InputError::new(Some(path), msg),
            })
        }
    };
    let tolerance = check("tolerance", section.tolerance, Study::TOLERANCE, "a share of 1 (0.02 = 2 points)")?;
    if tolerance > 1.0 {
        let msg = format!("`study.tolerance` is a share of 1 (0.02 = 2 points), at most 1, got {tolerance}");
        let (l, c) = places.locate(&["study", "tolerance"]).unwrap_or((1, 1));
        return Err(InputError::at(path, l, c, msg));
    }
    Ok(Study { tolerance, hold_s: check("hold_s", section.hold_s, Study::HOLD_S, "a time in seconds")? })
}

/// Warnings for events whose first firing is known to come at or after the
/// run's end (`at`, or an `after` chain rooted in one): they never fire.
fn late_events(
    path: &Path,
    places: &Places,
    events: &[Event],
    first: &[Option<f64>],
    duration: f64,
    steps: &mut Steps,
) -> Vec<String> {
    let mut out = Vec::new();
    for (i, (e, first)) in events.iter().zip(first).enumerate() {
        steps.step();
        if let Some(first) = first.filter(|&f| f >= duration) {
            let key = if matches!(e.trigger, Trigger::At(_)) { "at" } else { "after" };
            let place = event_error(path, places, i, key, String::new());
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
fn event_error(path: &Path, places: &Places, i: usize, key: &str, msg: String) -> InputError {
    let idx = i.to_string();
    match places.locate(&["event", &idx, key]).or_else(|| places.locate(&["event", &idx])) {
        Some((l, c)) => InputError::at(path, l, c, msg),
        None => InputError::new(Some(path), msg),
    }
}

impl Scenario {
    /// Checks its `host` events against the run's `hosts` (how many
    /// `--hosts` or `[runtime] hosts` gives): each must name one of them.
    pub fn check_hosts(&self, path: &Path, hosts: usize) -> Result<(), InputError> {
        for (i, e) in self.events.iter().enumerate() {
            let Action::Host { host: h, .. } = e.action else { continue };
            if h > hosts {
                let msg = match hosts {
                    0 => format!(
                        "host {h}: this run has no hosts (give them with `swarm run --hosts` or `[runtime] hosts`)"
                    ),
                    n => {
                        format!("host {h}: this run has {n} host(s) (`--hosts` or `[runtime] hosts`), numbered from 1")
                    }
                };
                return Err(event_error(path, &Places::new(&self.source), i, "host", msg));
            }
        }
        Ok(())
    }
}

/// The keys each `[[event]]` table holds, as written.
fn event_keys(places: &Places, steps: &mut Steps) -> Vec<Vec<String>> {
    let Some(events) = places.doc().and_then(|d| d.get("event")).and_then(|e| e.as_array_of_tables()) else {
        return Vec::new();
    };
    events
        .iter()
        .map(|t| {
            steps.add(t.len() + 1);
            t.iter().map(|(k, _)| k.to_string()).collect()
        })
        .collect()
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
        let lasting: Vec<Option<f64>> = s.events.iter().map(|e| e.action.duration()).collect();
        assert_eq!(lasting, [Some(0.5), Some(1.0), None]);
        assert_eq!(s.events[0].action, Action::Host { host: 2, fault: HostFault::Partition { duration: 0.5 } });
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
            // Keys of other actions are errors, not silently ignored.
            ("[[event]]\nat = 1.0\naction = \"kill\"\nplace = \"edge\"\n", 4, "does not belong to a `kill`"),
            ("[[event]]\nat = 1.0\naction = \"kill\"\nstd = 0.1\n", 4, "does not belong"),
            ("[[event]]\nat = 1.0\naction = \"kill\"\ndrop = 0.5\n", 4, "does not belong"),
            // An event after itself, or a circle of them, never fires.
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
            // Host faults.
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

    /// `n` events in one `after` chain, written leaf first: event i follows
    /// event i + 1, the last one fires at 1 s; every one of them after the
    /// run's end at 100 s (a warning each).
    fn chain(n: usize, circle: bool) -> String {
        let mut src = String::new();
        for i in 0..n {
            let trigger = match i + 1 {
                next if next < n => format!("after = {{ event = \"e{next}\", delay = 1.0 }}"),
                _ if circle => "after = { event = \"e0\" }".to_string(),
                _ => "at = 1.0".to_string(),
            };
            src.push_str(&format!("[[event]]\nname = \"e{i}\"\n{trigger}\naction = \"stop\"\n"));
        }
        src
    }

    fn steps(src: &str) -> (Result<Scenario, InputError>, u64) {
        let mut steps = Steps::default();
        let out = parse_counting(Path::new("s.toml"), src, &B, &mut steps);
        (out, steps.0)
    }

    /// The checks once took a walk along the whole chain from every event,
    /// with a search by name at each step: 4 000 events took 38 s, 20 000
    /// never ended. Now each event is visited a bounded number of times:
    /// the steps grow with n, not n², whether the chain ends or circles.
    #[test]
    fn an_after_chain_is_checked_in_linear_steps() {
        const N: usize = 20_000;
        for circle in [false, true] {
            let (out, n) = steps(&chain(N, circle));
            let (out2, n2) = steps(&chain(2 * N, circle));
            match (circle, &out, &out2) {
                (false, Ok(s), Ok(_)) => {
                    assert_eq!(s.warnings.len(), N - 99, "all but the last 99 fire after the run's end");
                    assert!(s.warnings[0].contains(&format!("would first fire at {N} s")), "{}", s.warnings[0]);
                }
                (true, Err(e), Err(_)) => assert!(e.message.contains("goes round in a circle (e0 -> e1 -> "), "{e}"),
                _ => panic!("circle {circle}: {:?} {:?}", out.map(|_| ()), out2.map(|_| ())),
            }
            eprintln!("circle {circle}: {n} steps for {N} events, {n2} for {}", 2 * N);
            assert!(n <= 20 * N as u64, "circle {circle}: {n} steps for {N} events");
            let ratio = n2 as f64 / n as f64;
            assert!((1.9..=2.1).contains(&ratio), "circle {circle}: doubling the events made {ratio} times the steps");
        }
    }

    #[test]
    fn more_events_than_the_maximum_are_refused_at_the_first_too_many() {
        let src = "[[event]]\nat = 1.0\naction = \"stop\"\n".repeat(MAX_EVENTS + 1);
        let e = check(&src).unwrap_err();
        assert_eq!((e.line, e.column), (Some(3 * MAX_EVENTS + 3), Some(10)), "{e}");
        assert!(e.message.starts_with("a scenario holds at most 100000 events and this one has 100001"), "{e}");
        assert!(check(&src[src.len() / (MAX_EVENTS + 1)..]).is_ok(), "the maximum itself is fine");
    }

    #[test]
    fn toml_syntax_errors_have_words() {
        let e = check("[[event]]\nat = ").unwrap_err();
        assert_eq!(e.to_string(), "s.toml:2:6: a value is missing after `at =`");
        let e = check("seed = 3 # \x01\n").unwrap_err();
        assert_eq!(e.to_string(), "s.toml:1:12: a control character (0x01) is not allowed in a comment");
    }
}
