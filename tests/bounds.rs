//! Inputs at and past the edges the audit found: places beyond any arena
//! (a config, a scenario, the live page's API), a recording whose header
//! claims 2^62 bytes, a run directory whose recording holds extreme
//! positions. Each once hung or aborted (`swarm report` spun inside
//! plotters; the header aborted `report` and `export` with exit 134); each
//! now ends with exit 0 or 2, or the API's 400.
//!
//! Every `swarm` process a test starts runs under a guard that kills it
//! past [`common::HANG_GUARD`] (a hang fails the test instead of stalling
//! the suite) and on drop, if the test fails first.

mod common;
mod served;

use common::{HANG_GUARD, repo, stderr, swarm};
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};
use swarm_output::recording::{self, MAGIC, VERSION, crc32};

/// A `swarm` process, killed and reaped on drop.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `swarm ARGS` to its end; a process still running after [`HANG_GUARD`]
/// is killed and the test fails saying it hung.
fn guarded(args: &[&str]) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let (out, err) = (dir.path().join("stdout"), dir.path().join("stderr"));
    let child = swarm()
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("swarm runs");
    let mut guard = Guard(Some(child));
    let until = Instant::now() + HANG_GUARD;
    let status = loop {
        let child = guard.0.as_mut().expect("running");
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        assert!(Instant::now() < until, "swarm {args:?} hung: killed after {HANG_GUARD:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    guard.0 = None;
    Output { status, stdout: std::fs::read(out).unwrap(), stderr: std::fs::read(err).unwrap() }
}

/// Exit 2 with `what` said on stderr, no panic.
fn refused(o: &Output, what: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(what), "expected {what:?} in {err}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const SMALL: &str = "[run]\nrobots = 8\nduration = 0.5\n\n[formation]\nshape = \"SHAPES/triangle.txt\"\n";

/// A temp dir with `test.toml` (SMALL and `extra`) in it.
fn config(extra: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("test.toml");
    let shapes = repo().join("configs/shapes");
    std::fs::write(&cfg, format!("{SMALL}{extra}").replace("SHAPES", s(&shapes))).unwrap();
    (dir, cfg)
}

/// A run directory of SMALL, from `swarm sim`.
fn run_dir() -> (tempfile::TempDir, PathBuf) {
    let (dir, cfg) = config("");
    let out = dir.path().join("out");
    let o = guarded(&["sim", s(&cfg), "--out", s(&out), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    (dir, out)
}

/// A config or scenario that places robots at 1e308 (accepted once: the
/// run started there) is refused at the key, before anything runs.
#[test]
fn places_beyond_the_arena_in_a_config_or_scenario_exit_2_at_their_place() {
    let (_d, cfg) = config("[init]\ncentre = [1e308, 1e308]\n");
    refused(&guarded(&["sim", s(&cfg)]), ":8:10: `init.centre`: 1e308 m is beyond the arena");
    let (d, cfg) = config("");
    let sc = d.path().join("s.toml");
    std::fs::write(&sc, "[[event]]\nat = 0.1\naction = \"add\"\ncount = 1\nplace = [1e308, 1e308]\n").unwrap();
    for exe in ["sim", "run"] {
        let o = guarded(&[exe, s(&cfg), "--scenario", s(&sc)]);
        refused(&o, &format!("{}:5:9: `place` [1e308, 1e308]: 1e308 m is beyond the arena", sc.display()));
    }
}

/// The live page's add once answered 202 to a place at 1e308; it is a
/// scenario event, checked as one: a 400 that says why, and no robot.
#[test]
fn the_live_api_refuses_an_add_beyond_the_arena_with_a_400() {
    let s = served::Served::start(&["--duration", "60"]);
    let t = Some(s.token.as_str());
    for body in [
        r#"{"action": "add", "count": 1, "place": [1e308, 1e308]}"#,
        r#"{"action": "partition", "line": [0, 0, 1e300, 1], "duration": 1}"#,
    ] {
        let (status, _, answer) = served::http(&s.addr, "POST", "/api/action", t, body);
        assert_eq!(status, 400, "{body}: {answer}");
        assert!(answer.contains("is beyond the arena"), "{body}: {answer}");
    }
    assert_eq!(served::http(&s.addr, "POST", "/api/action", t, r#"{"action": "stop"}"#).0, 202);
    let out = s.finish(HANG_GUARD);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_eq!(out.summary["robots"], 12, "nobody was added");
}

/// The recording's chain start (the magic and version).
fn chain_start() -> u32 {
    crc32(crc32(0, &MAGIC), &VERSION.to_le_bytes())
}

/// A record of `body` chained to `chain`, checksums right.
fn record(body: &[u8], chain: u32) -> Vec<u8> {
    let len = (body.len() as u32).to_le_bytes();
    let head = crc32(chain, &len);
    [&len[..], &head.to_le_bytes(), body, &crc32(head, body).to_le_bytes()].concat()
}

/// A header record whose config name claims 2^62 bytes, every checksum
/// right: `report` and `export` once tried to allocate them and aborted.
#[test]
fn a_recording_header_claiming_2_62_bytes_is_refused_by_report_and_export() {
    let (_d, out) = run_dir();
    // bincode's varint: 253, then the length as 8 bytes little-endian.
    let body = [&[253u8][..], &(1u64 << 62).to_le_bytes(), b"test"].concat();
    let bytes = [&MAGIC[..], &VERSION.to_le_bytes(), &record(&body, chain_start())].concat();
    let rec = out.join("recording.bin");
    std::fs::write(&rec, bytes).unwrap();
    let what = format!("{}: the recording's header is unreadable", rec.display());
    refused(&guarded(&["report", s(&out)]), &what);
    for format in ["--csv", "--mcap"] {
        refused(&guarded(&["export", s(&out), format]), &what);
    }
}

/// `out`'s recording rewritten with `edit` applied to every robot of every
/// frame after the first.
fn rewrite(out: &Path, edit: impl Fn(&mut recording::RobotState)) {
    let path = out.join("recording.bin");
    let mut rec = recording::read(&path).unwrap();
    for f in &mut rec.frames[1..] {
        f.robots.iter_mut().for_each(&edit);
    }
    let mut w = recording::Writer::create(&path, &rec.header).unwrap();
    for f in &rec.frames {
        w.frame(f).unwrap();
    }
    w.flush().unwrap();
}

/// A run directory is untrusted: a recording may hold any finite number.
/// Robots at ±1e308 (their span overflows) once made `swarm report` spin
/// in plotters for ever; now the figures show them at their edge and say
/// so. Non-finite positions are refused with the frame (exit 2).
#[test]
fn a_report_over_extreme_positions_ends_with_its_figures_or_exit_2() {
    let (_d, out) = run_dir();
    rewrite(&out, |r| {
        r.p = if r.slot % 2 == 0 { [1e308, -1e308] } else { [-1e308, 1e308] };
        if let Some(i) = &mut r.interp {
            i.p = [1e308, 1e308];
            i.phi = -1e308;
        }
    });
    let o = guarded(&["report", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("recording.bin holds values beyond what a figure shows (±1e13; the largest 1e308)"), "{err}");
    for f in ["snapshots.png", "trajectories.svg", "negotiation.png", "report.md"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // Nearly on top of each other, far out: a span a few floats wide.
    rewrite(&out, |r| r.p = [1e15 + r.slot as f64 * 0.125, 1e15]);
    let o = guarded(&["report", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    rewrite(&out, |r| r.p[1] = f64::NAN);
    refused(&guarded(&["report", s(&out)]), "frame 1 (at byte");
}

/// The metrics too: a uniformity whose axis (5 % above it) overflows to
/// infinity, on which plotters' axis search once spun.
#[test]
fn a_report_over_extreme_metrics_ends_with_its_figures() {
    let (_d, out) = run_dir();
    let path = out.join("metrics.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut fields: Vec<String> = lines[2].split(',').map(str::to_string).collect();
    fields[4] = "1.75e308".into();
    lines[2] = fields.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let o = guarded(&["report", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("metrics.csv holds values beyond what a figure shows"), "{}", stderr(&o));
    assert!(out.join("metrics.png").is_file());
}
