//! `swarm export RUN --mcap` for Foxglove. A short run of the paper's
//! triangle (with a scenario, so there are events) is exported and read back
//! with the `mcap` crate (its messages decoded with the SDK's types), and
//! with the `mcap` Python package (and `mcap-protobuf-support`); the counts
//! expected are taken from the run directory's own files, not from the
//! exporter. Without the Python package its test says it skipped, except on
//! CI (CI=true), where that is a failure (`.ci/run` installs it).

use foxglove::Encode;
use foxglove::messages::{Log, SceneUpdate, log, scene_entity_deletion};
use prost::Message;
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
    // listed too): the SDK's protobuf schemas for Foxglove's own messages,
    // a JSON Schema for swarm's metrics.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let mut channels: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        channels.insert(ch.topic.clone(), (schema.name.clone(), schema.encoding.clone(), ch.message_encoding.clone()));
        let sdk = match schema.name.as_str() {
            "foxglove.SceneUpdate" => SceneUpdate::get_schema(),
            "foxglove.Log" => Log::get_schema(),
            _ => None,
        };
        match sdk {
            Some(sdk) => assert_eq!(schema.data.as_ref(), sdk.data.as_ref(), "{}: the SDK's schema", schema.name),
            None => {
                let parsed: serde_json::Value = serde_json::from_slice(&schema.data).expect("the schema is JSON");
                assert_eq!(parsed["title"], schema.name.as_str());
            }
        }
    }
    let proto = |name: &str| (name.to_string(), "protobuf".to_string(), "protobuf".to_string());
    let want_channels: BTreeMap<String, _> = [
        ("/robots", proto("foxglove.SceneUpdate")),
        ("/shape", proto("foxglove.SceneUpdate")),
        ("/metrics", ("swarm.Metrics".to_string(), "jsonschema".to_string(), "json".to_string())),
        ("/events", proto("foxglove.Log")),
    ]
    .into_iter()
    .map(|(t, c)| (t.to_string(), c))
    .collect();
    assert_eq!(channels, want_channels);

    // Every message, counted per topic, its bytes kept.
    let mut got: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        got.entry(m.channel.topic.clone()).or_default().push((m.log_time, m.data.to_vec()));
    }
    let count = |t: &str| got.get(t).map_or(0, Vec::len);
    assert_eq!(count("/robots"), want.frames.len());
    assert_eq!(count("/shape"), want.frames.len());
    assert_eq!(count("/metrics"), want.metrics);
    assert_eq!(count("/events"), want.events);

    // Each frame: stamped with its simulated time, a sphere per live robot at
    // its position, everything older deleted first, a frozen robot in a
    // colour of its own; the shape drawn in cubes.
    let mut colours = BTreeMap::new();
    for (frame, ((log_time, robots), (_, shape))) in want.frames.iter().zip(got["/robots"].iter().zip(&got["/shape"])) {
        assert_eq!(*log_time, (frame.time * 1e9).round() as u64);
        let robots = SceneUpdate::decode(robots.as_slice()).expect("a SceneUpdate");
        assert_eq!(robots.deletions[0].r#type, scene_entity_deletion::Type::All as i32);
        assert_eq!(robots.entities.len(), frame.robots.len(), "t = {}", frame.time);
        for (e, r) in robots.entities.iter().zip(&frame.robots) {
            assert_eq!((e.frame_id.as_str(), e.id.clone()), ("world", format!("robot/{}", r.slot)));
            let sphere = &e.spheres[0];
            let p = sphere.pose.unwrap().position.unwrap();
            assert_eq!((p.x, p.y), (r.p[0], r.p[1]));
            let c = sphere.color.unwrap();
            colours.entry(format!("{:?}", r.activity)).or_insert_with(Vec::new).push([c.r, c.g, c.b].map(f64::to_bits));
            assert_eq!(e.texts.len(), usize::from(r.activity == recording::Activity::Frozen));
        }
        let shape = SceneUpdate::decode(shape.as_slice()).expect("a SceneUpdate");
        assert!(!shape.entities[0].cubes.is_empty(), "t = {}", frame.time);
    }
    // The scenario froze three robots: they were drawn, each alike, apart
    // from the acting ones.
    let one = |k: &str| {
        let mut c = colours[k].clone();
        c.dedup();
        assert_eq!(c.len(), 1, "{k}: one colour");
        c[0]
    };
    assert_ne!(one("Frozen"), one("Acting"));
    let first_event = Log::decode(got["/events"][0].1.as_slice()).expect("a Log");
    assert_eq!(first_event.level, log::Level::Info as i32);
    assert!(first_event.message.starts_with("kill_start 2 robots"), "{first_event:?}");
    let last_row: serde_json::Value = serde_json::from_slice(&got["/metrics"].last().unwrap().1).unwrap();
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
    let why = match Command::new("python3").args(["-c", "import mcap, mcap_protobuf"]).output() {
        Err(e) => Some(format!("no python3 ({e})")),
        Ok(o) if !o.status.success() => Some(format!(
            "python3 lacks the mcap or mcap-protobuf-support package: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    };
    if let Some(why) = why {
        common::skip_without_tool(
            "python_mcap_reads_the_same_counts",
            &why,
            "`pip install mcap==1.6.0 mcap-protobuf-support==0.6.0`",
        );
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
