//! Run outputs: the run directory `swarm sim` and `swarm run` write, its
//! recording, `swarm report`, `swarm export`, and what bad run directories get.

use std::path::{Path, PathBuf};
use std::process::Output;
use swarm_output::recording::{self, Activity, Frame, Header, Interp, RobotState};

mod common;
use common::{rejects, repo, run, stderr};

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "exit {:?}: {}", o.status, stderr(&o));
    o
}

/// 12 robots for 1 s (100 ticks), a frame every 10 ticks, a shape switch at 0.6 s.
const SMALL: &str = "[run]\nrobots = 12\nduration = 1.0\nseed = 4\nrecord_every = 10\n\n[formation]\nshape = \"SHAPES/triangle.txt\"\n\n[[formation.switch]]\nat = 0.6\nshape = \"SHAPES/ring.txt\"\n";

/// A fresh directory holding `test.toml` (shapes from the repo) and an empty
/// `out` path for the run directory.
fn setup(config: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("test.toml");
    let shapes = repo().join("configs/shapes");
    std::fs::write(&cfg, config.replace("SHAPES", &shapes.display().to_string())).unwrap();
    let out = dir.path().join("out");
    (dir, cfg, out)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `swarm sim` of SMALL into a run directory.
fn sim_dir() -> (tempfile::TempDir, PathBuf) {
    let (d, cfg, out) = setup(SMALL);
    ok(run(&["sim", s(&cfg), "--out", s(&out), "--quiet"]));
    (d, out)
}

#[test]
fn a_recording_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.bin");
    let header = Header {
        config: "x".into(),
        robots: 3,
        seed: 9,
        dt: 0.01,
        record_every: 5,
        ticks: 50,
        shape_files: vec!["shapes/0-a.txt".into(), "shapes/1-b.txt".into()],
        switches: vec![(25, 1)],
    };
    let frames: Vec<Frame> = (0..11u64)
        .map(|k| Frame {
            tick: 5 * k,
            time: 0.05 * k as f64,
            target: (k >= 5) as u32,
            reference: (k % 2 == 0).then_some([k as f64, -1.5, 0.3]),
            robots: (0..3u32)
                .filter(|&i| !(k > 7 && i == 1))
                .map(|i| RobotState {
                    slot: i,
                    p: [i as f64 + 0.1 * k as f64, -(i as f64)],
                    v: [0.25, f64::MIN_POSITIVE],
                    interp: (k > 0).then_some(Interp {
                        p: [1.0, 2.0],
                        phi: 0.1 * i as f64,
                        w: -3.5,
                        ..Default::default()
                    }),
                    activity: if k == 3 && i == 2 { Activity::Frozen } else { Activity::Acting },
                    attitude: None,
                })
                .collect(),
        })
        .collect();
    let mut w = recording::Writer::create(&path, &header).unwrap();
    for f in &frames {
        w.frame(f).unwrap();
    }
    w.flush().unwrap();
    let back = recording::read(&path).unwrap();
    assert_eq!(back.header, header);
    assert_eq!(back.frames, frames);
    assert_eq!(back.cut_short, None);
}

#[test]
fn sim_writes_the_run_directory() {
    let (_d, cfg, out) = setup(SMALL);
    let o = ok(run(&["sim", s(&cfg), "--out", s(&out), "--json", "--seed", "5"]));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(printed, stored, "summary.json is the --json object");
    assert_eq!(printed["run_dir"].as_str().map(PathBuf::from), Some(std::path::absolute(&out).unwrap()));
    assert_eq!(std::fs::read_to_string(out.join("config.toml")).unwrap(), std::fs::read_to_string(&cfg).unwrap());
    let over: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("overrides.json")).unwrap()).unwrap();
    assert_eq!(over["seed"], 5);
    assert!(out.join("shapes/0-triangle.txt").is_file() && out.join("shapes/1-ring.txt").is_file());
    assert_eq!(std::fs::read_to_string(out.join("events.csv")).unwrap(), "time,action,targets,selection,outcome\n");
    // A metric sample every 10 ticks of 100.
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    assert!(lines.next().unwrap().starts_with("time_s,robots,entering,coverage,uniformity,min_distance_m"));
    assert_eq!(lines.count(), 10);
    // Frames at ticks 0, 10, ..., 100, all 12 robots, interpretations after tick 0.
    let rec = recording::read(&out.join("recording.bin")).unwrap();
    assert_eq!(rec.frames.iter().map(|f| f.tick).collect::<Vec<_>>(), (0..=10).map(|k| 10 * k).collect::<Vec<_>>());
    assert!(rec.frames.iter().all(|f| f.robots.len() == 12));
    assert!(rec.frames[0].robots.iter().all(|r| r.interp.is_none()));
    assert!(rec.frames[1..].iter().all(|f| f.robots.iter().all(|r| r.interp.is_some())));
    assert_eq!(rec.frames.last().unwrap().target, 1, "the switch at 0.6 s is recorded");
    assert_eq!((rec.header.robots, rec.header.seed, rec.header.switches.clone()), (12, 5, vec![(60, 1)]));
}

#[test]
fn the_recording_rate_is_configurable() {
    let (_d, cfg, out) = setup(&SMALL.replace("record_every = 10", "record_every = 30"));
    ok(run(&["sim", s(&cfg), "--out", s(&out), "--quiet"]));
    let rec = recording::read(&out.join("recording.bin")).unwrap();
    // 0, 30, 60, 90 and always the last tick.
    assert_eq!(rec.frames.iter().map(|f| f.tick).collect::<Vec<_>>(), vec![0, 30, 60, 90, 100]);
    let (_d, cfg, _) = setup(&SMALL.replace("record_every = 10", "record_every = 0"));
    let o = run(&["sim", s(&cfg)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("test.toml:5:16: `run.record_every` must be at least 1 tick"), "{}", stderr(&o));
}

/// The files report.md links to (relative links only).
fn links(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    for part in md.split("](").skip(1) {
        let target = part.split(')').next().unwrap();
        if !target.contains("://") {
            out.push(target.to_string());
        }
    }
    out
}

#[test]
fn report_writes_every_file_it_lists() {
    let (_d, out) = sim_dir();
    // A latency file as `swarm run` leaves it.
    let mut l = swarm_core::latency::Latency::new(12);
    for i in 1..=600u64 {
        l.record_loop((i % 12) as usize, 20_000 + 37 * i * i);
    }
    std::fs::write(out.join("latency.hdr"), l.serialize()).unwrap();
    let o = ok(run(&["report", s(&out)]));
    let printed: Vec<PathBuf> = String::from_utf8(o.stdout).unwrap().lines().map(PathBuf::from).collect();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let listed = links(&md);
    for figure in ["snapshots", "trajectories", "metrics", "negotiation", "latency"] {
        for ext in ["png", "svg"] {
            let name = format!("{figure}.{ext}");
            assert!(listed.contains(&name), "report.md lists {name}: {md}");
            assert!(printed.contains(&out.join(&name)), "report prints {name}");
        }
    }
    for name in &listed {
        let bytes = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name} is listed but: {e}"));
        assert!(!bytes.is_empty(), "{name} is empty");
        if name.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
        }
        if name.ends_with(".svg") {
            assert!(String::from_utf8_lossy(&bytes).contains("<svg"), "{name}");
        }
    }
    assert!(listed.contains(&"summary.json".to_string()) && listed.contains(&"recording.bin".to_string()));
    assert!(md.contains("| entering rate |"), "{md}");
    assert!(!listed.contains(&"tilt.png".to_string()), "double integrators have no tilt to draw");
}

/// Quadrotors' attitudes reach the recording, the same bits from `swarm run`
/// (whose observer copies the world on its own thread) as from `swarm sim`;
/// their tilt stays within the vehicle's limit and `swarm report` draws it.
#[test]
fn a_quadrotor_run_records_its_attitude_and_reports_its_tilt() {
    let quad = format!(
        "{SMALL}\n[world]\ndynamics = \"quadrotor\"\n[vehicle]\nmax_tilt = 15.0\n[runtime]\ndeadline_ms = 10000.0\n"
    );
    let (_d, cfg, out) = setup(&quad);
    let run_out = out.with_file_name("run-out");
    ok(run(&["sim", s(&cfg), "--out", s(&out), "--quiet"]));
    ok(run(&["run", s(&cfg), "--out", s(&run_out), "--quiet", "--mode", "lockstep"]));
    let a = std::fs::read(out.join("recording.bin")).unwrap();
    assert!(a == std::fs::read(run_out.join("recording.bin")).unwrap(), "swarm run and swarm sim recordings differ");
    let rec = recording::parse(&a).unwrap();
    assert_eq!(rec.version, recording::VERSION);
    assert!(rec.frames[0].robots.iter().all(|r| r.attitude.is_none()), "every robot starts level");
    let tilts: Vec<f64> = rec.frames.iter().flat_map(|f| f.robots.iter().map(RobotState::tilt)).collect();
    let most = tilts.iter().copied().fold(0.0, f64::max);
    assert!(most > 0.0 && most <= 15f64.to_radians() + 1e-12, "leaned at most {}°", most.to_degrees());
    ok(run(&["report", s(&out)]));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(links(&md).contains(&"tilt.png".to_string()), "{md}");
    // The CSV export carries the attitude as recorded.
    ok(run(&["export", s(&out), "--csv"]));
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let last = rec.frames.last().unwrap();
    let want = last.robots[0].attitude.expect("leaning at the end").map(|x| x.to_string()).join(",");
    let row = format!("{},{},{},", last.tick, last.time, last.robots[0].slot);
    let line = csv.lines().find(|l| l.starts_with(&row)).unwrap();
    assert!(line.ends_with(&want), "{line} against {want}");
    assert_eq!(&std::fs::read(out.join("tilt.png")).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn report_takes_snapshot_times() {
    let (_d, out) = sim_dir();
    ok(run(&["report", s(&out), "--at", "0,0.5"]));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("At 0.0 s, 0.5 s:"), "{md}");
    for bad in ["ten", "-1", "1,,2"] {
        let o = run(&["report", s(&out), "--at", bad]);
        assert_eq!(o.status.code(), Some(2), "--at {bad}: {}", stderr(&o));
        assert!(stderr(&o).contains("--at takes times in seconds"), "{}", stderr(&o));
    }
}

#[test]
fn a_recording_cut_short_still_reports_what_it_holds() {
    let (_d, out) = sim_dir();
    let path = out.join("recording.bin");
    let full = recording::read(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Cut the last frame in half, and drop the summary, as a crash would.
    std::fs::write(&path, &bytes[..bytes.len() - 200]).unwrap();
    std::fs::remove_file(out.join("summary.json")).unwrap();
    let cut = recording::read(&path).unwrap();
    assert_eq!(cut.frames.len(), full.frames.len() - 1);
    assert_eq!(cut.frames[..], full.frames[..full.frames.len() - 1]);
    assert!(cut.cut_short.is_some());
    let o = ok(run(&["report", s(&out)]));
    assert!(stderr(&o).contains("cut short"), "{}", stderr(&o));
    assert!(stderr(&o).contains("the run did not finish"), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("there is no summary.json"), "{md}");
    for name in links(&md) {
        assert!(out.join(&name).is_file(), "{name}");
    }
}

#[test]
fn missing_truncated_or_other_version_run_dirs_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let nothing = dir.path().join("nothing");
    for cmd in ["report", "export"] {
        let extra: &[&str] = if cmd == "export" { &["--csv"] } else { &[] };
        fn args<'a>(cmd: &'a str, p: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
            [&[cmd, s(p)][..], extra].concat()
        }
        rejects(&args(cmd, &nothing, extra), "nothing", "no such run directory");
        rejects(&args(cmd, dir.path(), extra), "manifest.json", "not a run directory");

        let (_d, out) = sim_dir();
        let manifest = out.join("manifest.json");
        let text = std::fs::read_to_string(&manifest).unwrap();
        std::fs::write(&manifest, text.replace("\"version\": 1", "\"version\": 99")).unwrap();
        rejects(&args(cmd, &out, extra), "manifest.json", "format version 99; this swarm reads version 1");
        std::fs::write(&manifest, &text).unwrap();

        let rec = out.join("recording.bin");
        let bytes = std::fs::read(&rec).unwrap();
        let mut other = bytes.clone();
        other[8] = 9;
        std::fs::write(&rec, &other).unwrap();
        rejects(&args(cmd, &out, extra), "recording.bin", "format version 9; this swarm reads versions 2 to 4");
        std::fs::write(&rec, &bytes[..20]).unwrap();
        rejects(&args(cmd, &out, extra), "recording.bin", "header");
        std::fs::write(&rec, b"garbage").unwrap();
        rejects(&args(cmd, &out, extra), "recording.bin", "not a swarm recording");
        std::fs::remove_file(&rec).unwrap();
        rejects(&args(cmd, &out, extra), "recording.bin", "cannot read the recording");
    }
    let (_d, out) = sim_dir();
    rejects(&["export", s(&out)], "", "--csv");
}

#[test]
fn export_csv_has_one_row_per_robot_per_frame() {
    let (_d, out) = sim_dir();
    let o = ok(run(&["export", s(&out), "--csv"]));
    let path = PathBuf::from(String::from_utf8(o.stdout).unwrap().trim());
    assert_eq!(path, out.join("trajectories.csv"));
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("tick,time_s,slot,x,y,vx,vy,pc_x,pc_y,pc_vx,pc_vy,phi,omega,target,roll,pitch,yaw"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let rec = recording::read(&out.join("recording.bin")).unwrap();
    assert_eq!(rows.len(), 12 * rec.frames.len());
    assert!(rows.iter().all(|r| r.len() == 17 && r[14..] == ["0", "0", "0"]), "double integrators are level");
    // Every (frame, slot) exactly once, and the values are the recording's.
    let mut seen: Vec<(u64, u32)> = rows.iter().map(|r| (r[0].parse().unwrap(), r[2].parse().unwrap())).collect();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), rows.len());
    let last = rec.frames.last().unwrap();
    let r = rows.iter().find(|r| r[0] == last.tick.to_string() && r[2] == "3").unwrap();
    assert_eq!(r[3].parse::<f64>().unwrap(), last.robots[3].p[0]);
    let other = out.join("elsewhere.csv");
    ok(run(&["export", s(&out), "--csv", "--to", s(&other)]));
    assert_eq!(std::fs::read_to_string(other).unwrap(), text);
}

#[test]
fn trials_write_their_statistics_plot() {
    let (_d, cfg, out) = setup(SMALL);
    let o = ok(run(&["trials", s(&cfg), "--trials", "3", "--duration", "0.3", "--out", s(&out)]));
    assert!(String::from_utf8_lossy(&o.stdout).contains("trials.png"));
    for name in ["trials.png", "trials.svg", "trials.json"] {
        assert!(std::fs::metadata(out.join(name)).map(|m| m.len() > 0).unwrap_or(false), "{name}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trials.json")).unwrap()).unwrap();
    assert_eq!(report["trials"], 3);
}

/// `swarm run` writes the same directory through its physics process; in
/// lockstep its recording is the very bytes of `swarm sim`'s.
#[test]
fn run_and_sim_record_the_same_bits() {
    // A deadline no loaded machine misses: a miss makes another (valid) run.
    let (_d, cfg, out) = setup(&format!("{SMALL}\n[runtime]\ndeadline_ms = 10000.0\n"));
    let run_out = out.with_file_name("run-out");
    ok(run(&["sim", s(&cfg), "--out", s(&out), "--quiet", "--robots", "8"]));
    let o = ok(run(&["run", s(&cfg), "--out", s(&run_out), "--quiet", "--robots", "8", "--json"]));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(printed, stored, "summary.json is the --json object of swarm run");
    assert!(stored.get("deadline_misses").is_some());
    let a = std::fs::read(out.join("recording.bin")).unwrap();
    let b = std::fs::read(run_out.join("recording.bin")).unwrap();
    assert!(a == b, "swarm run and swarm sim recordings differ");
    assert_eq!(
        std::fs::read_to_string(out.join("metrics.csv")).unwrap(),
        std::fs::read_to_string(run_out.join("metrics.csv")).unwrap()
    );
    assert!(run_out.join("latency.hdr").is_file());
    assert!(!out.join("latency.csv").exists(), "swarm sim has no loop to time");
    // The loop's latency at each metric sample, read back as report reads it.
    let series = std::fs::read_to_string(run_out.join("latency.csv")).unwrap();
    assert_eq!(series.lines().next(), Some("time_s,p50_us,p99_us,count"));
    let metrics = std::fs::read_to_string(run_out.join("metrics.csv")).unwrap();
    let times = |text: &str| text.lines().skip(1).map(|l| l.split(',').next().unwrap().to_string()).collect::<Vec<_>>();
    assert_eq!(times(&series), times(&metrics), "a latency row per metric sample");
    let rd = swarm_output::rundir::open(&run_out).unwrap();
    let rows = rd.latency_series.expect("latency.csv read back");
    assert_eq!(rows.iter().map(|r| r.count).sum::<u64>(), 8 * 100, "every robot-tick's loop, once");
    assert!(rows.iter().all(|r| r.loop_us.is_some_and(|p| p.p50 > 0.0 && p.p50 <= p.p99)), "{rows:?}");
    let manifest = std::fs::read_to_string(run_out.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"executor\": \"run\""), "{manifest}");
    ok(run(&["report", s(&run_out)]));
    assert!(run_out.join("latency.png").is_file());
    let md = std::fs::read_to_string(run_out.join("report.md")).unwrap();
    assert!(md.contains("from [latency.csv](latency.csv)"), "{md}");
}

/// A kill, an add, a freeze and a partition on 12 robots for 4 s.
const FAULTS: &str = "[[event]]\nat = 0.8\naction = \"kill\"\ncount = 2\n\
[[event]]\nat = 1.2\naction = \"add\"\ncount = 2\nplace = \"edge\"\n\
[[event]]\nat = 1.6\naction = \"freeze\"\ncount = 3\nduration = 0.8\n\
[[event]]\nat = 2.6\naction = \"partition\"\nline = [0.0, -50.0, 0.0, 50.0]\nduration = 0.8\n";

/// `swarm sim` of SMALL for 4 s with FAULTS into a run directory.
fn fault_dir() -> (tempfile::TempDir, PathBuf) {
    let (d, cfg, out) =
        setup(&format!("{}\n[runtime]\nmax_robots = 16\n", SMALL.replace("duration = 1.0", "duration = 4.0")));
    let sc = d.path().join("faults.toml");
    std::fs::write(&sc, FAULTS).unwrap();
    ok(run(&["sim", s(&cfg), "--out", s(&out), "--quiet", "--scenario", s(&sc)]));
    (d, out)
}

#[test]
fn instantaneous_events_are_lines_and_lasting_ones_bands_that_close() {
    use swarm_output::marks::{Mark, marks};
    let (_d, out) = fault_dir();
    let rd = swarm_output::rundir::open(&out).unwrap();
    let m = marks(&rd.events, 4.0);
    assert_eq!(m.len(), 4, "{m:?}");
    assert!(
        matches!(&m[0], Mark::Line { t, label } if (*t - 0.8).abs() < 1e-9 && label == "kill 2 of 12 (17 %)"),
        "{m:?}"
    );
    assert!(matches!(&m[1], Mark::Line { t, label } if (*t - 1.2).abs() < 1e-9 && label == "add 2"), "{m:?}");
    assert!(
        matches!(&m[2], Mark::Band { from, to, label } if (*from - 1.6).abs() < 1e-9 && (*to - 2.4).abs() < 1e-9 && label.starts_with("freeze 3 of 12")),
        "{m:?}"
    );
    assert!(
        matches!(&m[3], Mark::Band { from, to, label } if (*from - 2.6).abs() < 1e-9 && (*to - 3.4).abs() < 1e-9 && label == "partition"),
        "{m:?}"
    );
    ok(run(&["report", s(&out)]));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("the 4 events of [events.csv](events.csv) are lines"), "{md}");
    assert!(out.join("metrics.png").is_file() && out.join("snapshots.png").is_file());
}

#[test]
fn the_recording_marks_the_robots_frozen_during_a_freeze() {
    let (_d, out) = fault_dir();
    let rec = recording::read(&out.join("recording.bin")).unwrap();
    assert_eq!(rec.version, recording::VERSION);
    for f in &rec.frames {
        let frozen = f.robots.iter().filter(|r| r.activity == Activity::Frozen).count();
        // Frozen before tick 160, thawed before tick 240: the frames after
        // ticks 161..=240 ran frozen.
        let want = if (161..=240).contains(&f.tick) { 3 } else { 0 };
        assert_eq!(frozen, want, "tick {}", f.tick);
    }
    // Two robots killed at 0.8 s, two joined at 1.2 s.
    let first: Vec<u32> = rec.frames[0].robots.iter().map(|r| r.slot).collect();
    let last: Vec<u32> = rec.frames.last().unwrap().robots.iter().map(|r| r.slot).collect();
    assert_eq!(first.iter().filter(|s| !last.contains(s)).count(), 2);
    assert_eq!(last.iter().filter(|s| !first.contains(s)).count(), 2);
}

#[test]
fn default_snapshots_are_taken_around_each_event() {
    let (_d, out) = fault_dir();
    ok(run(&["report", s(&out)]));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let at = md.split("\nAt ").nth(1).unwrap().split(':').next().unwrap();
    let times: Vec<f64> = at.split(", ").map(|t| t.trim_end_matches(" s").parse().unwrap()).collect();
    // Start and end, and for each event the frame before it and 1 s after
    // it, or for a short lasting one a time inside it (close times merge).
    assert_eq!(times.first(), Some(&0.0), "{at}");
    assert_eq!(times.last(), Some(&4.0), "{at}");
    for (from, to) in [(0.8, 1.8), (1.2, 2.2), (1.6, 2.4), (2.6, 3.4)] {
        assert!(
            times.iter().any(|&t| (t - (from - 0.1)).abs() < 0.05 || (t > from + 0.05 && t <= to + 0.05)),
            "no snapshot around {from}: {at}"
        );
    }
    // The freeze and the partition are each seen in force.
    assert!(times.iter().any(|&t| t > 1.65 && t <= 2.4) && times.iter().any(|&t| t > 2.65 && t <= 3.4), "{at}");
    assert!(times.len() <= 8 && times.windows(2).all(|w| w[0] < w[1]), "{at}");
}

#[test]
fn a_hostile_latency_series_is_refused_with_its_place() {
    let (_d, out) = sim_dir();
    assert!(!out.join("latency.csv").exists(), "swarm sim writes no latency.csv");
    let path = out.join("latency.csv");
    let head = "time_s,p50_us,p99_us,count\n";
    for (rows, place, what) in [
        ("0.1,NaN,30,5\n", "latency.csv:2:5", "`p50_us` must be a number from 0 up"),
        ("0.1,20,30\n", "latency.csv:2:1", "3 fields where the header has 4"),
        ("0.1,20,30,5\n0.2,20,30,5,6\n", "latency.csv:3:1", "5 fields where the header has 4"),
    ] {
        std::fs::write(&path, format!("{head}{rows}")).unwrap();
        rejects(&["report", s(&out)], place, what);
    }
    std::fs::remove_file(&path).unwrap();
    let elsewhere = out.with_file_name("elsewhere.csv");
    std::fs::write(&elsewhere, format!("{head}0.1,20,30,5\n")).unwrap();
    std::os::unix::fs::symlink(&elsewhere, &path).unwrap();
    rejects(&["report", s(&out)], "latency.csv", "link");
}
