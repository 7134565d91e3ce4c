//! Run directories are untrusted data. A damaged or
//! reordered recording, NaN or wrong types in metrics.csv and summary.json,
//! links placed at output names, and broken files all exit 2 with one line
//! `file:line:column: what is wrong`; outputs never write through a link;
//! copies keep their permission bits.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use swarm_output::recording::{self, ReadError};

mod common;
use common::{repo, run, stderr};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// 12 robots for 1 s (100 ticks), a frame every 10 ticks, a shape switch at 0.6 s.
const SMALL: &str = "[run]\nrobots = 12\nduration = 1.0\nseed = 4\nrecord_every = 10\n\n[formation]\nshape = \"SHAPES/triangle.txt\"\n\n[[formation.switch]]\nat = 0.6\nshape = \"SHAPES/ring.txt\"\n";

/// `swarm sim` of SMALL into `DIR/out`; returns the scratch dir and `out`.
fn sim_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("test.toml");
    std::fs::write(&cfg, SMALL.replace("SHAPES", s(&repo().join("configs/shapes")))).unwrap();
    let out = dir.path().join("out");
    let o = run(&["sim", s(&cfg), "--out", s(&out), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    (dir, out)
}

/// Exit 2 and exactly one line on stderr, `error: FILE:...: ...`, where
/// FILE is `file`, with no Debug text and no panic. Returns the line.
fn refused(args: &[&str], file: &Path) -> String {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(o.stdout.is_empty(), "{args:?}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    let line = err.trim_end().to_string();
    assert!(line.starts_with(&format!("error: {}:", file.display())), "{line}");
    for debug in ["{ ", " }", "inner:", "UnexpectedEnd", "Utf8Error", " at line "] {
        assert!(!line.contains(debug), "Debug or serde text {debug:?} in {line}");
    }
    line
}

/// `file:LINE:COLUMN: ` right after the file name.
fn placed(line: &str, file: &Path, at: (usize, usize)) -> bool {
    line.starts_with(&format!("error: {}:{}:{}: ", file.display(), at.0, at.1))
}

/// Why: 38 of 39 random bit flips used to read as a good recording. Every
/// single-bit flip of a real recording is now refused, each as an error (no
/// panic), and so are seeded multi-bit flips.
#[test]
fn every_bit_flip_in_a_recording_is_refused() {
    let (_d, out) = sim_dir();
    let path = out.join("recording.bin");
    let good = std::fs::read(&path).unwrap();
    assert!(recording::parse(&good).is_ok());
    let (mut caught, mut total) = (0, 0);
    for at in 0..good.len() {
        for bit in 0..8 {
            let mut b = good.clone();
            b[at] ^= 1 << bit;
            total += 1;
            caught += recording::parse(&b).is_err() as usize;
        }
    }
    // A few bits at once, at random places (xorshift, fixed seed).
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for _ in 0..2000 {
        let mut b = good.clone();
        for _ in 0..2 + next() % 7 {
            let at = (next() % b.len() as u64) as usize;
            b[at] ^= 1 << (next() % 8);
        }
        if b != good {
            total += 1;
            caught += recording::parse(&b).is_err() as usize;
        }
    }
    println!("bit flips refused: {caught} of {total} ({} bytes)", good.len());
    assert_eq!(caught, total, "{} flipped recordings read as good", total - caught);
    // Through the binary: exit 2, the file and the frame or header named.
    for k in 0..12 {
        let at = 12 + k * (good.len() - 13) / 11;
        let mut b = good.clone();
        b[at] ^= 0x04;
        std::fs::write(&path, &b).unwrap();
        for cmd in [&["report", s(&out)][..], &["export", s(&out), "--csv"]] {
            let line = refused(cmd, &path);
            assert!(line.contains("frame ") || line.contains("header"), "{line}");
            assert!(line.contains("damaged") && line.contains("run the experiment again"), "{line}");
        }
    }
}

/// Why: frames out of order or repeated were accepted, and time ran
/// backwards in the figures. Each is written here with good checksums.
#[test]
fn frames_swapped_or_repeated_are_refused() {
    let (_d, out) = sim_dir();
    let path = out.join("recording.bin");
    let rec = recording::read(&path).unwrap();
    let n = rec.frames.len();
    let mut swapped = rec.frames.clone();
    swapped.swap(4, 5);
    let mut repeated = rec.frames.clone();
    repeated.insert(7, rec.frames[6].clone());
    for (frames, bad) in [(swapped, 5), (repeated, 7)] {
        let mut w = recording::Writer::create(&path, &rec.header).unwrap();
        for f in &frames {
            w.frame(f).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let e = recording::read(&path).unwrap_err();
        assert!(matches!(e, ReadError::BadFrame { frame, .. } if frame == bad), "{e}");
        let line = refused(&["report", s(&out)], &path);
        assert!(line.contains(&format!("frame {bad} (at byte ")), "{line}");
        assert!(line.contains("does not come after") && line.contains("out of order or repeated"), "{line}");
    }
    assert!(n > 7);
}

/// Replaces the first `from` in `path` with `to`.
fn edit(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{from:?} in {text}");
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

/// Why: NaN, inf and wrong types in metrics.csv and summary.json were read
/// as numbers (or shown as they were).
#[test]
fn nan_and_wrong_types_in_metrics_and_summary_exit_2() {
    let (_d, out) = sim_dir();
    let metrics = out.join("metrics.csv");
    let good = std::fs::read_to_string(&metrics).unwrap();
    let row3: Vec<&str> = good.lines().nth(2).unwrap().split(',').collect();
    // Column of field k in row 3 (no quotes in metrics rows).
    let col = |k: usize| 1 + row3[..k].iter().map(|f| f.len() + 1).sum::<usize>();
    for (k, value, what) in [
        (3, "NaN", "`coverage` must be a number between 0 and 1, got \"NaN\""),
        (0, "inf", "`time_s` must be a number from 0 up, got \"inf\""),
        (2, "1.5", "`entering` must be a number between 0 and 1"),
        (1, "12.5", "`robots` must be a whole number from 0 up, got \"12.5\""),
        (7, "-1", "`collisions` must be a whole number from 0 up"),
        (9, "fast", "`mean_speed_mps` must be a number from 0 up"),
    ] {
        let mut fields = row3.clone();
        fields[k] = value;
        std::fs::write(&metrics, good.replacen(&row3.join(","), &fields.join(","), 1)).unwrap();
        let line = refused(&["report", s(&out)], &metrics);
        assert!(placed(&line, &metrics, (3, col(k))) && line.contains(what), "{line}");
    }
    // Rows out of order.
    let lines: Vec<&str> = good.lines().collect();
    let mut swapped = lines.clone();
    swapped.swap(3, 4);
    std::fs::write(&metrics, swapped.join("\n") + "\n").unwrap();
    let line = refused(&["report", s(&out)], &metrics);
    assert!(placed(&line, &metrics, (5, 1)) && line.contains("does not come after"), "{line}");
    std::fs::write(&metrics, &good).unwrap();

    let summary = out.join("summary.json");
    let text = std::fs::read_to_string(&summary).unwrap();
    let line_of = |key: &str| 1 + text[..text.find(&format!("\"{key}\"")).unwrap()].matches('\n').count();
    let value_col = |key: &str| {
        let l = text.lines().nth(line_of(key) - 1).unwrap();
        l.find(": ").unwrap() + 3
    };
    let rate = text.lines().find(|l| l.contains("\"entering_rate\"")).unwrap().trim().trim_end_matches(',');
    edit(&summary, rate, "\"entering_rate\": 7.5");
    let line = refused(&["report", s(&out)], &summary);
    let at = (line_of("entering_rate"), value_col("entering_rate"));
    assert!(placed(&line, &summary, at), "{line}");
    assert!(line.ends_with("`entering_rate` must be a number between 0 and 1, got 7.5"), "{line}");
    edit(&summary, "\"entering_rate\": 7.5", "\"entering_rate\": \"high\"");
    let line = refused(&["report", s(&out)], &summary);
    assert!(line.contains(&format!("summary.json:{}:", line_of("entering_rate"))), "{line}");
    assert!(line.ends_with("invalid type: string \"high\", expected f64"), "{line}");
    edit(&summary, "\"entering_rate\": \"high\"", "\"entering_rate\": 1e999");
    let line = refused(&["report", s(&out)], &summary);
    assert!(line.contains(&format!("summary.json:{}:", line_of("entering_rate"))), "{line}");
}

/// A file the tests must find unchanged.
fn victim(dir: &Path) -> PathBuf {
    let v = dir.join("victim.txt");
    std::fs::write(&v, "precious\n").unwrap();
    v
}

/// Why: `swarm report` and `swarm export` wrote through a link placed at an
/// output name, overwriting its target; so could a run into an `--out` with
/// links in it.
#[test]
fn outputs_never_write_through_links() {
    let (d, out) = sim_dir();
    let v = victim(d.path());
    for name in ["report.md", "snapshots.png", "metrics.svg"] {
        let link = out.join(name);
        std::os::unix::fs::symlink(&v, &link).unwrap();
        let line = refused(&["report", s(&out)], &link);
        assert!(line.contains("symbolic link"), "{line}");
        assert_eq!(std::fs::read_to_string(&v).unwrap(), "precious\n", "{name}");
        std::fs::remove_file(&link).unwrap();
    }
    let link = out.join("trajectories.csv");
    std::os::unix::fs::symlink(&v, &link).unwrap();
    let line = refused(&["export", s(&out), "--csv"], &link);
    assert!(line.contains("symbolic link"), "{line}");
    let to = d.path().join("elsewhere.csv");
    std::os::unix::fs::symlink(&v, &to).unwrap();
    refused(&["export", s(&out), "--csv", "--to", s(&to)], &to);
    assert_eq!(std::fs::read_to_string(&v).unwrap(), "precious\n");
    std::fs::remove_file(&link).unwrap();

    // The run writer, into an --out that holds links.
    let cfg = d.path().join("test.toml");
    for name in ["recording.bin", "metrics.csv", "summary.json", "config.toml", "manifest.json", "shapes"] {
        let (_d2, fresh) = sim_dir();
        let link = fresh.join(name);
        let _ = std::fs::remove_dir_all(&link);
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(if name == "shapes" { d.path() } else { &v }, &link).unwrap();
        let line = refused(&["sim", s(&cfg), "--out", s(&fresh), "--quiet"], &link);
        assert!(line.contains("link") || line.contains("not a folder"), "{line}");
        assert_eq!(std::fs::read_to_string(&v).unwrap(), "precious\n", "{name}");
        assert!(!d.path().join("0-triangle.txt").exists(), "shape copied through a linked shapes/");
    }
}

/// Why: a 0600 config (or shape, or scenario) was copied into the run as 0644.
#[test]
fn copies_keep_their_permission_bits() {
    let dir = tempfile::tempdir().unwrap();
    let shape = dir.path().join("tri.txt");
    std::fs::copy(repo().join("configs/shapes/triangle.txt"), &shape).unwrap();
    std::fs::set_permissions(&shape, std::fs::Permissions::from_mode(0o640)).unwrap();
    let scenario = dir.path().join("sc.toml");
    std::fs::write(&scenario, "[[event]]\nat = 0.2\naction = \"kill\"\ncount = 1\n").unwrap();
    std::fs::set_permissions(&scenario, std::fs::Permissions::from_mode(0o604)).unwrap();
    let cfg = dir.path().join("secret.toml");
    std::fs::write(&cfg, "[run]\nrobots = 6\nduration = 0.3\n\n[formation]\nshape = \"tri.txt\"\n").unwrap();
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o600)).unwrap();
    let out = dir.path().join("out");
    let o = run(&["sim", s(&cfg), "--out", s(&out), "--quiet", "--scenario", s(&scenario)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&out.join("config.toml")), 0o600);
    assert_eq!(mode(&out.join("shapes/0-tri.txt")), 0o640);
    assert_eq!(mode(&out.join("scenario.toml")), 0o604);
    // And the directory still reads back.
    let o = run(&["report", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Why: run-dir readers printed toml's multi-line block, serde_json's "at
/// line N column M", Debug text, or the content of a linked file.
#[test]
fn run_dir_errors_are_one_placed_line() {
    let (d, out) = sim_dir();
    let secret = d.path().join("secret");
    std::fs::write(&secret, "TOPSECRET = [[[\nhunter2\n").unwrap();

    let config = out.join("config.toml");
    let good = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, good.replacen("robots = 12", "robots = = 12", 1)).unwrap();
    let line = refused(&["report", s(&out)], &config);
    assert!(placed(&line, &config, (2, 10)), "{line}");
    // Every shape the config names must be a copy in the directory.
    let extra = "\n[[formation.switch]]\nat = 0.8\nshape = \"/etc/passwd\"\n";
    std::fs::write(&config, format!("{good}{extra}")).unwrap();
    let line = refused(&["report", s(&out)], &config);
    assert!(line.contains("names 3 shape files but the manifest lists 2 copies"), "{line}");
    std::fs::write(&config, &good).unwrap();

    let manifest = out.join("manifest.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, text.replacen("\"executor\"", "\"executor\" 1,", 1)).unwrap();
    let line = refused(&["report", s(&out)], &manifest);
    assert!(line.contains(": not valid JSON: "), "{line}");
    assert!(placed(&line, &manifest, (4, 14)), "{line}");
    std::fs::write(&manifest, text.replacen("\"version\": 1", "\"version\": \"one\"", 1)).unwrap();
    refused(&["report", s(&out)], &manifest);
    std::fs::write(&manifest, &text).unwrap();

    let overrides = out.join("overrides.json");
    let text = std::fs::read_to_string(&overrides).unwrap();
    std::fs::write(&overrides, text.replacen("\"robots\": null", "\"robots\": 0", 1)).unwrap();
    let line = refused(&["report", s(&out)], &overrides);
    assert!(line.ends_with("`robots` must be a whole number from 1 up, got 0"), "{line}");
    std::fs::write(&overrides, &text).unwrap();

    // Links to a secret: refused, and not a word of it shown.
    for name in ["config.toml", "metrics.csv", "summary.json", "scenario.toml", "shapes/0-triangle.txt"] {
        let path = out.join(name);
        let kept = std::fs::read(&path).ok();
        let _ = std::fs::remove_file(&path);
        std::os::unix::fs::symlink(&secret, &path).unwrap();
        let line = refused(&["report", s(&out)], &path);
        assert!(line.contains("symbolic link"), "{line}");
        assert!(!line.contains("TOPSECRET") && !line.contains("hunter2"), "{line}");
        std::fs::remove_file(&path).unwrap();
        if let Some(k) = kept {
            std::fs::write(&path, k).unwrap();
        }
    }
    // Bad UTF-8 in the summary is placed too.
    let summary = out.join("summary.json");
    let text = std::fs::read(&summary).unwrap();
    let mut bad = text.clone();
    bad[4] = 0xff;
    std::fs::write(&summary, &bad).unwrap();
    let line = refused(&["report", s(&out)], &summary);
    assert!(placed(&line, &summary, (2, 3)), "{line}");
}
