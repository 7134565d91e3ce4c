//! `swarm export RUN --mcap` for Foxglove. A short run of the paper's
//! triangle (with a scenario, so there are events) is exported and read back
//! with the `mcap` crate, and with the `mcap` Python package; the counts
//! expected are taken from the run directory's own files, not from the
//! exporter. Without the Python package its test says it skipped, except on
//! CI (CI=true), where that is a failure (`.ci/run` installs it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use swarm_output::recording;

mod common;
use common::{rejects, repo, run, stderr};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "exit {:?}: {}", o.status, stderr(&o));
    o
}

/// Kills two robots at 0.5 s (so entities must go), freezes three for 0.5 s:
/// three rows in events.csv (kill, freeze start and end).
const SCENARIO: &str = "[[event]]\nat = 0.5\naction = \"kill\"\ncount = 2\n\n[[event]]\nat = 1.0\naction = \"freeze\"\ncount = 3\nduration = 0.5\n";

/// `swarm sim configs/paper/triangle.toml --duration 2` into `DIR/out`.
fn sim_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("scenario.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let out = dir.path().join("out");
    let config = repo().join("configs/paper/triangle.toml");
    ok(run(&["sim", s(&config), "--duration", "2", "--out", s(&out), "--scenario", s(&scenario), "--quiet"]));
    (dir, out)
}

/// Rows after the header of a CSV file of the run directory.
fn rows(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().skip(1).filter(|l| !l.is_empty()).count()
}

/// What the run directory says each topic must hold.
struct Expected {
    frames: Vec<recording::Frame>,
    metrics: usize,
    events: usize,
}

fn expected(out: &Path) -> Expected {
    let rec = recording::read(&out.join("recording.bin")).unwrap();
    Expected { frames: rec.frames, metrics: rows(&out.join("metrics.csv")), events: rows(&out.join("events.csv")) }
}

/// `swarm export OUT --mcap [extra]`; returns the path it printed.
fn export(out: &Path, extra: &[&str]) -> PathBuf {
    let o = ok(run(&[&["export", s(out), "--mcap"][..], extra].concat()));
    PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
}

#[test]
fn mcap_holds_a_message_per_frame_row_and_event() {
    let (_d, out) = sim_dir();
    let want = expected(&out);
    assert_eq!(want.frames.len(), 21, "frames at 0, 0.1, ..., 2 s");
    assert_eq!((want.metrics, want.events), (20, 3));
    assert!(want.frames.first().unwrap().robots.len() > want.frames.last().unwrap().robots.len());

    let path = export(&out, &[]);
    assert_eq!(path, out.join("run.mcap"));
    let bytes = std::fs::read(&path).unwrap();

    // The channels, as the summary lists them (a channel with no message is
    // listed too).
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let mut channels: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        channels.insert(ch.topic.clone(), (schema.name.clone(), schema.encoding.clone(), ch.message_encoding.clone()));
        let parsed: serde_json::Value = serde_json::from_slice(&schema.data).expect("the schema is JSON");
        assert_eq!(parsed["title"], schema.name.as_str());
    }
    let json = |name: &str| (name.to_string(), "jsonschema".to_string(), "json".to_string());
    let want_channels: BTreeMap<String, _> = [
        ("/robots", json("foxglove.SceneUpdate")),
        ("/shape", json("foxglove.SceneUpdate")),
        ("/metrics", json("swarm.Metrics")),
        ("/events", json("foxglove.Log")),
    ]
    .into_iter()
    .map(|(t, c)| (t.to_string(), c))
    .collect();
    assert_eq!(channels, want_channels);

    // Every message, counted per topic, its body kept.
    let mut got: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let body = serde_json::from_slice(&m.data).expect("a message is JSON");
        got.entry(m.channel.topic.clone()).or_default().push((m.log_time, body));
    }
    let count = |t: &str| got.get(t).map_or(0, Vec::len);
    assert_eq!(count("/robots"), want.frames.len());
    assert_eq!(count("/shape"), want.frames.len());
    assert_eq!(count("/metrics"), want.metrics);
    assert_eq!(count("/events"), want.events);

    // Each frame: stamped with its simulated time, a sphere per live robot at
    // its position, everything older deleted first; the shape drawn in cubes.
    for (frame, ((log_time, robots), (_, shape))) in want.frames.iter().zip(got["/robots"].iter().zip(&got["/shape"])) {
        assert_eq!(*log_time, (frame.time * 1e9).round() as u64);
        assert_eq!(robots["deletions"][0]["type"], 1);
        let entities = robots["entities"].as_array().unwrap();
        assert_eq!(entities.len(), frame.robots.len(), "t = {}", frame.time);
        for (e, r) in entities.iter().zip(&frame.robots) {
            assert_eq!(e["frame_id"], "world");
            let p = &e["spheres"][0]["pose"]["position"];
            assert_eq!((p["x"].as_f64(), p["y"].as_f64()), (Some(r.p[0]), Some(r.p[1])));
        }
        assert!(shape["entities"][0]["cubes"].as_array().is_some_and(|c| !c.is_empty()), "t = {}", frame.time);
    }
    let (_, first_event) = &got["/events"][0];
    assert_eq!(first_event["level"], 2, "INFO");
    assert!(first_event["message"].as_str().unwrap().starts_with("kill_start 2 robots"), "{first_event}");
    let (_, last_row) = got["/metrics"].last().unwrap();
    assert_eq!(last_row["time_s"], 2.0);

    // --to writes the same file elsewhere.
    let other = out.with_file_name("elsewhere.mcap");
    assert_eq!(export(&out, &["--to", s(&other)]), other);
    assert_eq!(std::fs::read(&other).unwrap(), bytes);
}

/// The counts again, read by the Python `mcap` package through
/// `scripts/check_mcap.py`: a second reader of the same file.
#[test]
fn python_mcap_reads_the_same_counts() {
    let why = match Command::new("python3").args(["-c", "import mcap"]).output() {
        Err(e) => Some(format!("no python3 ({e})")),
        Ok(o) if !o.status.success() => {
            Some(format!("python3 lacks the mcap package: {}", String::from_utf8_lossy(&o.stderr).trim()))
        }
        Ok(_) => None,
    };
    if let Some(why) = why {
        common::skip_without_tool("python_mcap_reads_the_same_counts", &why, "`pip install mcap==1.6.0`");
        return;
    }
    let (_d, out) = sim_dir();
    let want = expected(&out);
    let path = export(&out, &[]);
    let script = repo().join("scripts/check_mcap.py");
    let check = |counts: &[String]| {
        let mut c = Command::new("python3");
        c.arg(&script).arg(&path).args(counts);
        for (topic, schema) in [
            ("/robots", "foxglove.SceneUpdate"),
            ("/shape", "foxglove.SceneUpdate"),
            ("/metrics", "swarm.Metrics"),
            ("/events", "foxglove.Log"),
        ] {
            c.args(["--schema", &format!("{topic}={schema}")]);
        }
        c.output().unwrap()
    };
    let n = want.frames.len();
    let counts = |robots: usize| {
        vec![
            format!("/robots={robots}"),
            format!("/shape={n}"),
            format!("/metrics={}", want.metrics),
            format!("/events={}", want.events),
        ]
    };
    let o = check(&counts(n));
    let printed = String::from_utf8_lossy(&o.stdout).into_owned();
    println!("{printed}");
    assert!(o.status.success(), "{printed}{}", stderr(&o));
    assert!(printed.contains(&format!("{:<10} {n:>6} messages  foxglove.SceneUpdate", "/robots")), "{printed}");
    // A wrong expectation fails: the script does check.
    let o = check(&counts(n + 1));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("/robots: {n} messages, expected {}", n + 1)), "{}", stderr(&o));
}

#[test]
fn bad_export_requests_exit_2() {
    let (d, out) = sim_dir();
    rejects(&["export", s(&out)], "", "say which format to export: --csv or --mcap");
    rejects(&["export", s(&out), "--csv", "--mcap"], "", "one format at a time");
    let nothing = d.path().join("nothing");
    rejects(&["export", s(&nothing), "--mcap"], s(&nothing), "no such run directory");
    assert!(!nothing.exists());

    // A link at the output is refused, its target kept.
    let victim = d.path().join("victim");
    std::fs::write(&victim, "precious\n").unwrap();
    let link = out.join("run.mcap");
    std::os::unix::fs::symlink(&victim, &link).unwrap();
    rejects(&["export", s(&out), "--mcap"], s(&link), "symbolic link");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    std::fs::remove_file(&link).unwrap();

    // A damaged recording: named, and no file written.
    let rec = out.join("recording.bin");
    let mut bytes = std::fs::read(&rec).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&rec, &bytes).unwrap();
    rejects(&["export", s(&out), "--mcap"], s(&rec), "damaged");
    assert!(!out.join("run.mcap").exists());
    std::fs::write(&rec, b"garbage").unwrap();
    rejects(&["export", s(&out), "--mcap"], s(&rec), "not a swarm recording");
    // Nothing half-written is left beside the outputs.
    let stray: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}
