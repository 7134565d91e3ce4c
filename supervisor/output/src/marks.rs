//! What `events.csv` says happened, as the figures draw it: an instantaneous
//! event (add, kill, remove, restart, shape, reference, stop, a host's kill)
//! is a line at its time, a lasting one (freeze, link, noise, partition, a
//! host's partition or delay: those with an `X_end` row) a band from its start
//! to its end; the partitions in force, with their geometry from the
//! scenario; and the snapshot times that tell a fault's story.

use super::rundir::Event;

/// `10`, `12.5`: a time without a trailing `.0`.
fn secs(t: f64) -> String {
    let s = format!("{t:.1}");
    s.strip_suffix(".0").map_or(s.clone(), str::to_string)
}
use swarm_core::faults::Partition;
use swarm_experiment::scenario::{Action, Scenario};

/// One event as a figure draws it, named for its legend.
#[derive(Clone, Debug, PartialEq)]
pub enum Mark {
    /// An instantaneous event at `t`.
    Line { t: f64, label: String },
    /// A lasting event from `from` to `to` (the run's end if it had not
    /// ended by then).
    Band { from: f64, to: f64, label: String },
}

impl Mark {
    pub fn label(&self) -> &str {
        match self {
            Mark::Line { label, .. } | Mark::Band { label, .. } => label,
        }
    }

    /// The action the label starts with (`kill`, `freeze`, `host`, …).
    pub fn action(&self) -> &str {
        self.label().split(' ').next().unwrap_or_default()
    }

    /// When it starts.
    pub fn start(&self) -> f64 {
        match self {
            Mark::Line { t, .. } => *t,
            Mark::Band { from, .. } => *from,
        }
    }

    /// The legend's words: `kill 30 % at 10 s`, `freeze 8–12 s`.
    pub fn legend(&self) -> String {
        match self {
            Mark::Line { t, label } => format!("{label} at {} s", secs(*t)),
            Mark::Band { from, to, label } => format!("{label} {}–{} s", secs(*from), secs(*to)),
        }
    }
}

/// An event's start row and, for a lasting one, when it ended.
#[derive(Clone, Debug, PartialEq)]
struct Span {
    /// The start row's place among the start rows (the summary's `events`
    /// are in the same order).
    ordinal: usize,
    action: String,
    label: String,
    from: f64,
    /// `Some` for a lasting event (its end, or the run's).
    to: Option<f64>,
}

/// `N of M` at the end of a selection (`random 3 of 30`), and the word before.
fn picked(selection: &str) -> Option<(&str, u64, u64)> {
    let words: Vec<&str> = selection.split_whitespace().collect();
    match words[..] {
        [select, n, "of", m] => Some((select, n.parse().ok()?, m.parse().ok()?)),
        _ => None,
    }
}

/// The legend's name of a start row: the action and what it acted on.
fn label_of(action: &str, e: &Event) -> String {
    let mut label = match (action, picked(&e.selection)) {
        (_, Some((select, n, m))) if m > 0 => {
            let pct = (100.0 * n as f64 / m as f64).round();
            let how = if select == "random" { String::new() } else { format!(", {select}") };
            format!("{action} {n} of {m} ({pct} %{how})")
        }
        ("add", _) => format!("add {}", e.targets),
        // `host 2: delay 30 ms` -> `host 2 delay 30 ms`.
        ("host", _) if !e.selection.is_empty() => e.selection.replacen(':', "", 1),
        _ => action.to_string(),
    };
    if e.outcome.starts_with("ignored") {
        label.push_str(" (ignored)");
    }
    label
}

/// Whether a start of `action` lasts (has an end row to come).
fn lasting(action: &str, selection: &str) -> bool {
    match action {
        "freeze" | "link" | "noise" | "partition" => true,
        "host" => selection.contains("partition") || selection.contains("delay"),
        _ => false,
    }
}

/// Pairs start rows with end rows: an `X_end` closes the earliest open
/// `X_start` with the same targets, else the earliest open one.
fn spans(events: &[Event], end: f64) -> Vec<Span> {
    let mut out: Vec<Span> = Vec::new();
    // Open lasting spans: index into `out`, and the start row's targets.
    let mut open: Vec<(usize, String)> = Vec::new();
    let mut ordinal = 0;
    for e in events {
        if let Some(what) = e.action.strip_suffix("_end") {
            let same = |(i, t): &(usize, String)| out[*i].action == what && *t == e.targets;
            let any = |(i, _): &(usize, String)| out[*i].action == what;
            if let Some(k) = open.iter().position(same).or_else(|| open.iter().position(any)) {
                let (i, _) = open.remove(k);
                out[i].to = Some(e.time.max(out[i].from));
            }
            continue;
        }
        let what = e.action.strip_suffix("_start").unwrap_or(&e.action);
        let lasts = lasting(what, &e.selection);
        if lasts {
            open.push((out.len(), e.targets.clone()));
        }
        out.push(Span {
            ordinal,
            action: what.to_string(),
            label: label_of(what, e),
            from: e.time,
            to: lasts.then_some(end.max(e.time)),
        });
        ordinal += 1;
    }
    out
}

/// The events of `events.csv` as marks, in the order they started.
pub fn marks(events: &[Event], end: f64) -> Vec<Mark> {
    spans(events, end)
        .into_iter()
        .map(|s| match s.to {
            Some(to) => Mark::Band { from: s.from, to, label: s.label },
            None => Mark::Line { t: s.from, label: s.label },
        })
        .collect()
}

/// A partition in force from `from` to `to`.
#[derive(Clone, Debug, PartialEq)]
pub struct PartitionSpan {
    pub from: f64,
    pub to: f64,
    pub geometry: Partition,
}

fn geometry(e: &swarm_experiment::scenario::Event) -> Option<Partition> {
    match e.action {
        Action::Partition { split, .. } => Some(split.partition()),
        _ => None,
    }
}

/// The partitions of the run with their geometry from the scenario: the
/// summary's `events` name each start row's scenario event (in the same
/// order); without a summary (a run that did not finish) only a scenario
/// whose partitions share one geometry says where they were. A warning when
/// some partition's geometry is not known.
pub fn partitions(
    events: &[Event],
    end: f64,
    scenario: Option<&Scenario>,
    summary: Option<&serde_json::Value>,
) -> (Vec<PartitionSpan>, Option<String>) {
    let Some(sc) = scenario else { return (Vec::new(), None) };
    let stats = summary.and_then(|s| s.get("events")).and_then(|e| e.as_array());
    let mut shapes = sc.events.iter().filter_map(geometry);
    let only = match (shapes.next(), shapes.next()) {
        (Some(g), None) => Some(g),
        (Some(g), Some(h)) if g == h && shapes.all(|x| x == g) => Some(g),
        _ => None,
    };
    let mut out = Vec::new();
    let mut unknown = 0;
    for s in spans(events, end).into_iter().filter(|s| s.action == "partition") {
        let named = stats
            .and_then(|st| st.get(s.ordinal))
            .filter(|st| st.get("action").and_then(|a| a.as_str()) == Some("partition"))
            .and_then(|st| st.get("event"))
            .and_then(|i| i.as_u64())
            .and_then(|i| sc.events.get(i as usize))
            .and_then(geometry);
        match named.or_else(|| only.clone()) {
            Some(geometry) => out.push(PartitionSpan { from: s.from, to: s.to.unwrap_or(end), geometry }),
            None => unknown += 1,
        }
    }
    let warning = (unknown > 0).then(|| {
        format!("{unknown} partitions are not drawn in the snapshots: without summary.json their geometry is not known")
    });
    (out, warning)
}

/// At most this many default snapshots.
pub const MAX_SNAPSHOTS: usize = 8;
/// After an event, the snapshot that shows what it did, s.
pub const AFTER_EVENT_S: f64 = 1.0;

/// How close two default snapshot times merge, s: a second; a twentieth of a
/// run with events shorter than 20 s (so each event keeps its snapshots).
pub fn merge_within(end: f64, events: bool) -> f64 {
    if events { (end / 20.0).min(1.0) } else { 1.0 }
}

/// Why a snapshot time is there; the first kinds are kept longest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Why {
    Edge,
    AfterEvent,
    BeforeEvent,
    BeforeSwitch,
    Middle,
}

/// The default snapshot times. Without events: the start, the middle, the
/// end and the last frame before each shape switch (`before_switches`).
/// With events: the start, the end, the last frame before each switch, and
/// for each event (the first of those with one label) the last frame before
/// it and [`AFTER_EVENT_S`] after it (a band shorter than twice that: its
/// middle; clamped to the run). Times closer than
/// [`merge_within`] merge (the end and the kinds above first kept); past
/// [`MAX_SNAPSHOTS`] the later kinds go first, each time the one closest to
/// the time before it.
pub fn snapshot_times(frame_times: &[f64], before_switches: &[f64], marks: &[Mark]) -> Vec<f64> {
    let Some(&end) = frame_times.last() else { return Vec::new() };
    let before = |t: f64| frame_times.iter().rev().find(|&&f| f < t).copied();
    let mut c: Vec<(f64, Why)> = vec![(0.0, Why::Edge), (end, Why::Edge)];
    c.extend(before_switches.iter().map(|&t| (t, Why::BeforeSwitch)));
    if marks.is_empty() {
        c.push((end / 2.0, Why::Middle));
    }
    // A repeated event (one label again) tells no new story.
    let mut seen: Vec<&str> = Vec::new();
    for m in marks.iter().filter(|m| m.start() < end) {
        if seen.contains(&m.label()) {
            continue;
        }
        seen.push(m.label());
        if let Some(t) = before(m.start()) {
            c.push((t, Why::BeforeEvent));
        }
        // Within a short band, its middle: the snapshot shows it in force.
        let after = match m {
            Mark::Band { from, to, .. } => AFTER_EVENT_S.min((to - from) / 2.0),
            Mark::Line { .. } => AFTER_EVENT_S,
        };
        c.push(((m.start() + after).min(end), Why::AfterEvent));
    }
    c.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    // Merge close times, keeping the end and the earlier kinds.
    let within = merge_within(end, !marks.is_empty());
    let mut out: Vec<(f64, Why)> = Vec::new();
    for (t, why) in c {
        match out.last_mut() {
            Some(last) if t - last.0 <= within => {
                if t == end || (why < last.1 && last.0 != end && last.0 != 0.0) {
                    *last = (t, why.min(last.1));
                }
            }
            _ => out.push((t, why)),
        }
    }
    while out.len() > MAX_SNAPSHOTS {
        let worst = (1..out.len() - 1)
            .max_by(|&i, &j| {
                let gap = |k: usize| out[k].0 - out[k - 1].0;
                out[i].1.cmp(&out[j].1).then(gap(j).total_cmp(&gap(i))).then(j.cmp(&i))
            })
            .expect("more than two times");
        out.remove(worst);
    }
    out.into_iter().map(|(t, _)| t).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(time: f64, action: &str, targets: &str, selection: &str) -> Event {
        Event {
            time,
            action: action.into(),
            targets: targets.into(),
            selection: selection.into(),
            outcome: "ok".into(),
        }
    }

    #[test]
    fn an_instantaneous_event_is_a_line_not_a_band_to_the_end() {
        let events = [ev(5.0, "kill_start", "3", "random 3 of 10"), ev(6.0, "add_start", "2", "")];
        let m = marks(&events, 30.0);
        assert_eq!(
            m,
            vec![
                Mark::Line { t: 5.0, label: "kill 3 of 10 (30 %)".into() },
                Mark::Line { t: 6.0, label: "add 2".into() }
            ]
        );
    }

    #[test]
    fn a_freeze_band_closes_at_its_end() {
        let events = [
            ev(12.0, "freeze_start", "3", "random 3 of 30"),
            ev(13.0, "partition_start", "0", ""),
            ev(15.0, "freeze_end", "3", ""),
            ev(18.0, "partition_end", "0", ""),
            ev(20.0, "noise_start", "5", "boundary 5 of 30"),
        ];
        let m = marks(&events, 25.0);
        assert_eq!(m[0], Mark::Band { from: 12.0, to: 15.0, label: "freeze 3 of 30 (10 %)".into() });
        assert_eq!(m[1], Mark::Band { from: 13.0, to: 18.0, label: "partition".into() });
        // Still in force when the run ended: to the end.
        assert_eq!(m[2], Mark::Band { from: 20.0, to: 25.0, label: "noise 5 of 30 (17 %, boundary)".into() });
    }

    #[test]
    fn nested_freezes_pair_by_their_targets_and_host_faults_by_kind() {
        let events = [
            ev(1.0, "freeze_start", "4", "random 4 of 20"),
            ev(2.0, "freeze_start", "2", "random 2 of 20"),
            ev(3.0, "freeze_end", "2", ""),
            ev(4.0, "host_start", "5", "host 1: kill"),
            ev(5.0, "host_start", "5", "host 2: delay 30 ms"),
            ev(6.0, "freeze_end", "4", ""),
            ev(7.0, "host_end", "0", ""),
        ];
        let m = marks(&events, 10.0);
        assert_eq!(m[0], Mark::Band { from: 1.0, to: 6.0, label: "freeze 4 of 20 (20 %)".into() });
        assert_eq!(m[1], Mark::Band { from: 2.0, to: 3.0, label: "freeze 2 of 20 (10 %)".into() });
        assert_eq!(m[2], Mark::Line { t: 4.0, label: "host 1 kill".into() });
        assert_eq!(m[3], Mark::Band { from: 5.0, to: 7.0, label: "host 2 delay 30 ms".into() });
    }

    #[test]
    fn default_snapshot_times_include_each_event() {
        let frames: Vec<f64> = (0..=300).map(|k| k as f64 * 0.1).collect();
        let m = [
            Mark::Line { t: 5.0, label: "kill 3 of 10 (30 %)".into() },
            Mark::Band { from: 12.0, to: 15.0, label: "freeze".into() },
        ];
        let t = snapshot_times(&frames, &[], &m);
        let near = |x: f64| t.iter().any(|&y| (y - x).abs() < 1e-9);
        assert!(near(0.0) && near(30.0), "{t:?}");
        for at in [5.0, 12.0] {
            assert!(t.iter().any(|&y| y < at && at - y < 0.2), "just before {at}: {t:?}");
            assert!(near(at + AFTER_EVENT_S), "after {at}: {t:?}");
        }
        assert!(!near(15.0), "no middle with events: {t:?}");
        // A short band's snapshot falls inside it.
        let short = [Mark::Band { from: 12.0, to: 12.6, label: "freeze".into() }];
        let ts = snapshot_times(&frames, &[], &short);
        assert!(ts.iter().any(|&y| (y - 12.3).abs() < 1e-9), "{ts:?}");
        // No events: start, middle, end, as before.
        assert_eq!(snapshot_times(&frames, &[], &[]), vec![0.0, 15.0, 30.0]);
    }

    #[test]
    fn many_events_keep_at_most_eight_snapshots_with_the_start_and_end() {
        let frames: Vec<f64> = (0..=600).map(|k| k as f64 * 0.1).collect();
        let m: Vec<Mark> = (1..15).map(|k| Mark::Line { t: 4.0 * k as f64, label: format!("kill {k}") }).collect();
        let t = snapshot_times(&frames, &[], &m);
        assert_eq!(t.len(), MAX_SNAPSHOTS, "{t:?}");
        assert_eq!((t[0], *t.last().unwrap()), (0.0, 60.0));
        assert!(t.windows(2).all(|w| w[1] - w[0] > merge_within(60.0, true)), "{t:?}");
        assert_eq!(snapshot_times(&frames, &[], &m), t, "deterministic");
        // The same kill again and again: the first one's story only.
        let again: Vec<Mark> = (1..15).map(|k| Mark::Line { t: 4.0 * k as f64, label: "kill 5 %".into() }).collect();
        let t = snapshot_times(&frames, &[], &again);
        assert_eq!(t.len(), 4, "{t:?}");
    }

    #[test]
    fn partitions_take_their_geometry_from_the_scenario() {
        let bounds = swarm_experiment::scenario::Bounds { robots: 10, max_robots: 12, shapes: 1, duration: 100.0 };
        let src = "[[event]]\nat = 1.0\naction = \"partition\"\nline = [0.0, -5.0, 0.0, 5.0]\nduration = 2.0\n\
                   [[event]]\nat = 4.0\naction = \"partition\"\nregion = [0.0, 0.0, 2.0, 2.0]\nduration = 1.0\n";
        let sc = swarm_experiment::scenario::parse(std::path::Path::new("s.toml"), src, &bounds).unwrap();
        let events = [
            ev(1.0, "partition_start", "0", ""),
            ev(3.0, "partition_end", "0", ""),
            ev(4.0, "partition_start", "0", ""),
            ev(5.0, "partition_end", "0", ""),
        ];
        let summary = serde_json::json!({"events": [
            {"event": 0, "action": "partition"}, {"event": 1, "action": "partition"}
        ]});
        let (p, w) = partitions(&events, 9.0, Some(&sc), Some(&summary));
        assert_eq!(w, None);
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].from, p[0].to), (1.0, 3.0));
        assert_eq!(p[0].geometry, Partition::Line { a: [0.0, -5.0], b: [0.0, 5.0] });
        assert_eq!(p[1].geometry, Partition::Region { min: [0.0, 0.0], max: [2.0, 2.0] });
        // Two geometries and no summary: not known.
        let (p, w) = partitions(&events, 9.0, Some(&sc), None);
        assert!(p.is_empty() && w.is_some());
    }
}
