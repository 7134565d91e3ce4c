//! The timeline: which events fire at each tick, and on whom.

use super::*;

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
    /// What it does (the event's own, copied).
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
    /// The event each event's `after` names (found once: a search by name
    /// at every tick made a tick quadratic in the events).
    after: Vec<Option<usize>>,
    /// Each event's name, for the `after` of an event pushed later.
    names: std::collections::HashMap<String, usize>,
    ending: Vec<(f64, Ending)>,
    rng: swarm_core::rng::Rng,
    firings: usize,
}

impl Engine {
    pub fn new(mut scenario: Scenario, run_seed: u64) -> Engine {
        let seed = scenario.seed.unwrap_or(run_seed);
        let events = std::mem::take(&mut scenario.events);
        let mut engine = Engine {
            scenario: Scenario { events: Vec::with_capacity(events.len()), ..scenario },
            state: Vec::with_capacity(events.len()),
            after: Vec::with_capacity(events.len()),
            names: Default::default(),
            ending: Vec::new(),
            rng: swarm_core::rng::Rng::stream(seed, 21),
            firings: 0,
        };
        // Names first: an `after` may name an event further down.
        for (i, e) in events.iter().enumerate() {
            if let Some(name) = &e.name {
                engine.names.entry(name.clone()).or_insert(i);
            }
        }
        for e in events {
            engine.push(e);
        }
        engine
    }

    /// Adds an event to the timeline (a live one, fired at its `at`).
    pub fn push(&mut self, event: Event) {
        let i = self.scenario.events.len();
        if let Some(name) = &event.name {
            self.names.entry(name.clone()).or_insert(i);
        }
        self.after.push(match &event.trigger {
            Trigger::After(a) => self.names.get(&a.event).copied(),
            _ => None,
        });
        self.scenario.events.push(event);
        self.state.push(EventState::default());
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
            let fire = match (e.repeat, self.state[i].first_fired) {
                // On a fixed grid from the first firing: no drift by tick rounding.
                (Some(r), Some(first)) => t + 1e-9 >= first + self.state[i].fired as f64 * r.every,
                _ if self.state[i].fired > 0 => false,
                _ => match &e.trigger {
                    Trigger::At(at) => t + 1e-9 >= *at,
                    Trigger::After(after) => self.after[i]
                        .and_then(|k| self.state[k].last_fired)
                        .is_some_and(|f| t + 1e-9 >= f + after.delay),
                    Trigger::When(w) => match live {
                        Some(live) => held(&mut self.state[i], w, live, t),
                        None => false,
                    },
                },
            };
            if !fire {
                continue;
            }
            // Only a firing event's action is copied (selection needs `self` mutably).
            let (action, times) = (e.action.clone(), e.repeat.map_or(1, |r| r.times));
            let st = &mut self.state[i];
            st.fired += 1;
            st.first_fired.get_or_insert(t);
            st.last_fired = Some(t);
            if st.fired as u64 >= times {
                st.done = true;
            }
            let live_n = positions.len();
            let (asked, slots) = match (action.targets(), &action) {
                (Some(targets), _) => {
                    let asked = targets.count.of(live_n);
                    (asked, self.select(targets.select, asked, positions))
                }
                (None, Action::Add { count, .. }) => (count.of(live_n), Vec::new()),
                (None, _) => (1, Vec::new()),
            };
            let until = action.duration().map(|d| t + d.max(dt));
            let tag = self.firings;
            self.firings += 1;
            if let Some(end) = until {
                self.ending.push((end, Ending { event: i, action: action.clone(), slots: slots.clone(), tag }));
            }
            out.push(Firing { event: i, action, slots, asked, until, tag });
        }
        out
    }

    fn select(&mut self, select: Selection, n: usize, positions: &[(usize, [f64; 2])]) -> Vec<usize> {
        let k = positions.len().max(1) as f64;
        let c = positions.iter().fold([0.0, 0.0], |a, (_, p)| [a[0] + p[0] / k, a[1] + p[1] / k]);
        let d = |p: [f64; 2]| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
        let mut pool: Vec<(usize, [f64; 2])> = match select {
            Selection::Region(r) => positions
                .iter()
                .copied()
                .filter(|(_, p)| p[0] >= r[0] && p[0] <= r[2] && p[1] >= r[1] && p[1] <= r[3])
                .collect(),
            _ => positions.to_vec(),
        };
        match select {
            Selection::Centroid => pool.sort_by(|a, b| d(a.1).total_cmp(&d(b.1))),
            Selection::Boundary => pool.sort_by(|a, b| d(b.1).total_cmp(&d(a.1))),
            Selection::Random | Selection::Region(_) => {
                for i in (1..pool.len()).rev() {
                    let j = self.rng.below(i + 1);
                    pool.swap(i, j);
                }
            }
        }
        pool.into_iter().take(n).map(|(s, _)| s).collect()
    }
}

/// Whether a `when` has held at `t` for its time (`st` keeps since when it holds).
fn held(st: &mut EventState, w: &When, live: &Live, t: f64) -> bool {
    let value = match w.metric.as_str() {
        "entering" => live.entering,
        "coverage" => live.coverage,
        _ => live.negotiation_error,
    };
    let ok = w.at_least.is_none_or(|v| value >= v) && w.at_most.is_none_or(|v| value <= v);
    if ok {
        let since = *st.hold_since.get_or_insert(t);
        t + 1e-9 >= since + w.hold
    } else {
        st.hold_since = None;
        false
    }
}

#[cfg(test)]
mod engine_tests {
    use super::*;

    fn engine(src: &str) -> Engine {
        let s = parse(Path::new("s.toml"), src, &Bounds { robots: 10, max_robots: 40, shapes: 2, duration: 100.0 })
            .unwrap();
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
count = 1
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
