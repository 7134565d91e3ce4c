//! A person's action, as the page sends it: one scenario event in JSON
//! (`{"action": "kill", "count": 3}`), checked exactly as a scenario file's
//! events are, against the run's bounds and every event before it.

use std::path::Path;
use swarm_experiment::config::Experiment;
use swarm_experiment::error::InputError;
use swarm_experiment::scenario::{Bounds, Event, EventKeys, Select, parse, write_keys};

/// Keys a person does not set: the server times every action.
const TIMING: &str =
    "an action takes effect at the next tick boundary: leave out `name`, `at`, `when`, `after`, `every` and `times`";

/// Why an action was refused (the text of the 400 answer).
#[derive(Debug, thiserror::Error)]
pub enum ActionError {
    #[error("malformed JSON: {0}")]
    Malformed(#[source] serde_json::Error),
    #[error("not an action: {0}")]
    NotAnAction(#[source] serde_json::Error),
    #[error("{TIMING}")]
    Timed,
    /// Refused as the same event in a scenario file would be.
    #[error("{}", .0.message)]
    Refused(InputError),
}

/// Checks actions against the run: its bounds, the scripted events and the
/// actions accepted so far (adds share the free robot slots).
pub struct Checker {
    bounds: Bounds,
    seed: Option<u64>,
    events: Vec<EventKeys>,
}

impl Checker {
    pub fn new(exp: &Experiment) -> Checker {
        let sc = exp.scenario.as_ref();
        Checker {
            bounds: Bounds {
                robots: exp.run.robots,
                max_robots: exp.runtime.max_robots,
                shapes: exp.formation.shapes.len(),
                duration: exp.run.duration,
            },
            seed: sc.and_then(|s| s.seed),
            events: sc.map(|s| s.events.iter().map(EventKeys::from).collect()).unwrap_or_default(),
        }
    }

    /// The event a request's body asks for, or why not (for a 400).
    pub fn check(&mut self, body: &[u8]) -> Result<Event, ActionError> {
        let mut e: EventKeys = serde_json::from_slice(body).map_err(|e| match e.classify() {
            serde_json::error::Category::Data => ActionError::NotAnAction(e),
            _ => ActionError::Malformed(e),
        })?;
        if e.name.is_some() || e.at.is_some() || e.when.is_some() || e.after.is_some() || e.every.is_some() {
            return Err(ActionError::Timed);
        }
        if e.times.is_some() {
            return Err(ActionError::Timed);
        }
        if e.action.selects() && e.region.is_some() && e.select == Select::Random {
            e.select = Select::Region;
        }
        // A rectangle with no count: every robot in it.
        if e.select == Select::Region && e.count.is_none() && e.percent.is_none() {
            e.percent = Some(100.0);
        }
        e.at = Some(0.0);
        self.events.push(e.clone());
        let text = write_keys(self.seed, &self.events);
        // The last event parsed is this one.
        let checked = match parse(Path::new("request"), &text, &self.bounds).map(|mut sc| sc.events.pop()) {
            Ok(Some(checked)) => checked,
            Ok(None) => unreachable!("the text holds this event"),
            Err(err) => {
                self.events.pop();
                return Err(ActionError::Refused(err));
            }
        };
        if e.grid.is_some() {
            // A later `shape = k` may name the drawn one.
            self.bounds.shapes += 1;
        }
        Ok(checked)
    }

    /// Takes back the last action checked (it could not be queued).
    pub fn forget_last(&mut self) {
        if let Some(e) = self.events.pop()
            && e.grid.is_some()
        {
            self.bounds.shapes -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_experiment::config::{Overrides, parse as parse_config};
    use swarm_experiment::scenario::{Action, Count, Selection, Targets};

    fn checker() -> Checker {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml");
        let src = "[run]\nrobots = 8\nduration = 1.0\n[formation]\nshape = \"../shapes/triangle.txt\"\n[runtime]\nmax_robots = 10\n";
        Checker::new(&parse_config(&dir, src, &Overrides::default()).unwrap())
    }

    #[test]
    fn actions_are_checked_like_scenario_events() {
        let mut c = checker();
        let e = c.check(br#"{"action": "kill", "region": [0, 0, 1, 1]}"#).unwrap();
        let targets = Targets { count: Count::Percent(100.0), select: Selection::Region([0.0, 0.0, 1.0, 1.0]) };
        assert_eq!(e.action, Action::Kill { targets, inert: false });
        c.check(br#"{"action": "add", "count": 2}"#).unwrap();
        let cases: &[(&[u8], &str)] = &[
            (b"{\"action\": ", "malformed JSON"),
            (br#"{"action": "dance"}"#, "unknown variant `dance`"),
            (br#"{"action": "kill", "colour": 1}"#, "unknown field `colour`"),
            (br#"{"action": "add", "count": 1}"#, "beyond the configured maximum of 10"),
            (br#"{"action": "kill", "at": 3}"#, "next tick boundary"),
            (br#"{"action": "freeze", "count": 1}"#, "positive `duration`"),
            (br###"{"action": "shape", "grid": ["#.", "#"]}"###, "every row"),
            (br#"{"action": "shape", "shape": 1}"#, "index of one of"),
        ];
        for (body, what) in cases {
            let err = c.check(body).unwrap_err().to_string();
            assert!(err.contains(what), "{}: {err}", String::from_utf8_lossy(body));
        }
        let big =
            format!(r#"{{"action": "shape", "grid": [{}]}}"#, vec![format!("\"{}\"", "#".repeat(200)); 2].join(","));
        assert!(c.check(big.as_bytes()).unwrap_err().to_string().contains("draw at most 128x128"));
        c.check(br###"{"action": "shape", "grid": ["##", "#."]}"###).unwrap();
        c.check(br#"{"action": "shape", "shape": 1}"#).unwrap();
    }

    /// The page's JSON goes through the scenario's checks, bounds included:
    /// an add at 1e308 once got its 202 and put a robot there.
    #[test]
    fn places_beyond_the_arena_are_refused_and_take_no_slot() {
        let mut c = checker();
        for body in [
            &br#"{"action": "add", "count": 1, "place": [1e308, 1e308]}"#[..],
            br#"{"action": "add", "count": 1, "place": [0, -2e6]}"#,
            br#"{"action": "kill", "region": [-1e300, 0, 1, 1]}"#,
            br#"{"action": "partition", "line": [0, 0, 1e7, 1], "duration": 1}"#,
            br#"{"action": "reference", "trajectory": {"kind": "linear", "velocity": [5e3, 0]}}"#,
        ] {
            let err = c.check(body).unwrap_err();
            assert!(matches!(err, ActionError::Refused(_)), "{err}");
            let words = err.to_string();
            assert!(words.contains("beyond the arena") || words.contains("faster than any robot"), "{words}");
        }
        // Nothing refused took a slot: both free ones are still there.
        c.check(br#"{"action": "add", "count": 2, "place": [1e6, -1e6]}"#).unwrap();
    }
}
