//! The `after` chains of a scenario. Each event follows at most one other
//! (the one its `after` names), so the events and their `after`s make a
//! graph in which every event has at most one successor: a forest of
//! chains, and any circle is where a chain comes back to itself. One walk
//! over the events finds the circles and one their first firing times,
//! each visiting every event once: linear in the events (a walk per event
//! along its whole chain was cubic: 4 000 events took 38 s).

use super::{Event, Trigger};
use std::collections::HashMap;

/// Units of work the scenario's checks did: counted so a test can show
/// them linear in the events without a clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Steps(pub u64);

impl Steps {
    pub fn step(&mut self) {
        self.0 += 1;
    }

    pub fn add(&mut self, n: usize) {
        self.0 += n as u64;
    }
}

/// Each event's name, by how many events have it (more than one is an error).
pub(super) fn name_counts<'a>(names: impl Iterator<Item = &'a str>, steps: &mut Steps) -> HashMap<&'a str, usize> {
    let mut counts: HashMap<&str, usize> = HashMap::new();
    for name in names {
        steps.step();
        *counts.entry(name).or_default() += 1;
    }
    counts
}

/// The event each event's `after` names (the first of that name).
pub(super) struct Chains {
    next: Vec<Option<usize>>,
}

/// Where a walk over the chains has been.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Seen {
    No,
    /// On the walk under way, at this place in it.
    OnWalk(usize),
    Done,
}

impl Chains {
    pub fn new(events: &[Event], steps: &mut Steps) -> Chains {
        let mut index: HashMap<&str, usize> = HashMap::with_capacity(events.len());
        for (i, e) in events.iter().enumerate() {
            steps.step();
            if let Some(name) = e.name.as_deref() {
                index.entry(name).or_insert(i);
            }
        }
        let next = events
            .iter()
            .map(|e| {
                steps.step();
                match &e.trigger {
                    Trigger::After(a) => index.get(a.event.as_str()).copied(),
                    _ => None,
                }
            })
            .collect();
        Chains { next }
    }

    /// The first event (by index) whose chain comes back to itself, and the
    /// circle from it back to it (event indices, it first and last).
    pub fn circle(&self, steps: &mut Steps) -> Option<Vec<usize>> {
        let n = self.next.len();
        let mut seen = vec![Seen::No; n];
        let mut on_circle = vec![false; n];
        let mut walk = Vec::new();
        for start in 0..n {
            if seen[start] != Seen::No {
                continue;
            }
            walk.clear();
            let mut at = Some(start);
            while let Some(i) = at {
                steps.step();
                match seen[i] {
                    Seen::No => {
                        seen[i] = Seen::OnWalk(walk.len());
                        walk.push(i);
                        at = self.next[i];
                    }
                    // Back to an event of this walk: from it on, a circle.
                    Seen::OnWalk(k) => {
                        for &j in &walk[k..] {
                            steps.step();
                            on_circle[j] = true;
                        }
                        break;
                    }
                    Seen::Done => break,
                }
            }
            for &j in &walk {
                steps.step();
                seen[j] = Seen::Done;
            }
        }
        let first = on_circle.iter().position(|&c| c)?;
        let mut circle = vec![first];
        let mut at = self.next[first]?;
        while at != first {
            steps.step();
            circle.push(at);
            at = self.next[at]?;
        }
        circle.push(first);
        Some(circle)
    }

    /// When each event first fires, where the file alone says: its `at`, or
    /// an `after` chain rooted in one (the delays added from the root on);
    /// `None` for a chain rooted in a `when`. The chains must hold no circle.
    pub fn first_firings(&self, events: &[Event], steps: &mut Steps) -> Vec<Option<f64>> {
        let mut first: Vec<Option<Option<f64>>> = vec![None; events.len()];
        let mut walk = Vec::new();
        for start in 0..events.len() {
            // Up the chain to a root or to an event already known...
            let mut at = start;
            let mut known = loop {
                steps.step();
                if let Some(t) = first[at] {
                    break t;
                }
                match (&events[at].trigger, self.next[at]) {
                    (Trigger::At(t), _) => {
                        first[at] = Some(Some(*t));
                        break Some(*t);
                    }
                    (Trigger::After(a), Some(up)) => {
                        walk.push((at, a.delay));
                        at = up;
                    }
                    (Trigger::After(_) | Trigger::When(_), _) => {
                        first[at] = Some(None);
                        break None;
                    }
                }
            };
            // ... and back down, each event its delay after the one before.
            while let Some((i, delay)) = walk.pop() {
                steps.step();
                known = known.map(|t| t + delay);
                first[i] = Some(known);
            }
        }
        first.into_iter().map(Option::flatten).collect()
    }
}
