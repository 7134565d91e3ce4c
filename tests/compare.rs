//! `swarm compare`: several configs on the same seeds. Its table must be
//! `swarm trials`' to the bit (the same code path), its figure a real PNG, its
//! JSON one object, and bad input exit 2 before any trial runs.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{repo, run, stderr};

/// Triangle and ring, 12 robots for 1 s: small enough for a few trials.
const A: &str = "[run]\nrobots = 12\nduration = 1.0\nseed = 4\n\n[formation]\nshape = \"SHAPES/triangle.txt\"\n";
const B: &str = "[run]\nrobots = 12\nduration = 1.0\nseed = 9\n\n[formation]\nshape = \"SHAPES/ring.txt\"\n";

/// Writes each `(file name, config)` into a fresh directory (shapes from the
/// repo); returns the directory and the config paths.
fn configs(files: &[(&str, &str)]) -> (tempfile::TempDir, Vec<PathBuf>) {
    let dir = tempfile::tempdir().unwrap();
    let shapes = repo().join("configs/shapes").display().to_string();
    let paths = files
        .iter()
        .map(|(name, text)| {
            let p = dir.path().join(name);
            std::fs::write(&p, text.replace("SHAPES", &shapes)).unwrap();
            p
        })
        .collect();
    (dir, paths)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "exit {:?}: {}", o.status, stderr(o));
    let text = String::from_utf8(o.stdout.clone()).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "exactly one JSON line: {text}");
    serde_json::from_str(text.trim()).expect("valid JSON")
}

/// Decodes a PNG whole; returns its size and the share of pixels that are
/// not white (a blank canvas would be 0).
fn png_ink(path: &Path) -> (u32, u32, f64) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a whole PNG image");
    let px = info.color_type.samples();
    let pixels = &buf[..info.buffer_size()];
    let inked = pixels.chunks(px).filter(|p| p.iter().take(3).any(|&c| c < 240)).count();
    (info.width, info.height, inked as f64 / (pixels.len() / px) as f64)
}

/// Two configs for three trials: the JSON's fields, a PNG of the size drawn
/// with ink in it, and every table figure equal to `swarm trials` of the same
/// config and seeds (compare's seed: the first config's, 4, for both).
#[test]
fn compare_matches_trials_and_draws_the_figure() {
    let (dir, cfgs) = configs(&[("tri.toml", A), ("ring.toml", B)]);
    let out = dir.path().join("out");
    let v = json(&run(&["compare", s(&cfgs[0]), s(&cfgs[1]), "--trials", "3", "--out", s(&out), "--json", "-q"]));
    assert_eq!((v["trials"].as_u64(), v["first_seed"].as_u64(), v["robots"].as_u64()), (Some(3), Some(4), Some(12)));
    assert_eq!((v["duration_s"].as_f64(), v["resampled"].as_bool()), (Some(1.0), Some(false)));
    assert_eq!(v["dir"].as_str(), Some(s(&out)));
    let configs = v["configs"].as_array().unwrap();
    assert_eq!(configs.iter().map(|c| c["name"].as_str().unwrap()).collect::<Vec<_>>(), ["tri", "ring"]);
    for (c, cfg) in configs.iter().zip(&cfgs) {
        let elsewhere = dir.path().join("trials");
        let t = json(&run(&["trials", s(cfg), "--trials", "3", "--seed", "4", "--json", "-q", "--out", s(&elsewhere)]));
        for key in ["converged", "convergence_time_s", "entering_rate", "coverage_rate", "uniformity", "min_distance_m"]
        {
            assert_eq!(c[key], t[key], "{key} of {}", c["name"]);
        }
        let sums: Vec<&Value> = t["runs"].as_array().unwrap().iter().map(|r| &r["checksum"]).collect();
        assert_eq!(c["checksums"].as_array().unwrap().iter().collect::<Vec<_>>(), sums);
        // The series end where the summaries do: the last sample is the last tick.
        let series = &c["series"];
        let n = series["time_s"].as_array().unwrap().len();
        assert_eq!(n, 10, "a sample every 0.1 s: {series}");
        assert_eq!(series["time_s"][n - 1].as_f64(), Some(1.0));
        assert_eq!(series["entering"]["min"][n - 1], t["entering_rate"]["min"]);
        assert_eq!(series["coverage"]["max"][n - 1], t["coverage_rate"]["max"]);
        for band in ["entering", "coverage"] {
            for i in 0..n {
                let at = |k: &str| series[band][k][i].as_f64().unwrap();
                assert!(0.0 <= at("min") && at("min") <= at("mean") && at("mean") <= at("max") && at("max") <= 1.0);
            }
        }
    }
    let (w, h, ink) = png_ink(&out.join("compare.png"));
    assert_eq!((w, h), (1500, 660));
    assert!(ink > 0.01 && ink < 0.5, "the figure is drawn, not blank nor filled: {ink}");
    assert!(std::fs::read_to_string(out.join("compare.svg")).unwrap().contains("<svg"));
    let stored: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    assert_eq!(stored, v, "compare.json is what --json printed");
}

/// The Markdown table on stdout is compare.md's, and its numbers are
/// `swarm trials`' figures, rounded as the README's tables are.
#[test]
fn compare_prints_the_table_it_writes() {
    let (dir, cfgs) = configs(&[("tri.toml", A), ("ring.toml", B)]);
    let out = dir.path().join("out");
    let o = run(&["compare", s(&cfgs[0]), s(&cfgs[1]), "--trials", "2", "--seed", "7", "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8(o.stdout).unwrap();
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(rows.len(), 4, "header, rule and a row per config: {stdout}");
    for row in &rows {
        assert!(md.lines().any(|l| l == *row), "{row} in compare.md: {md}");
    }
    assert!(stdout.contains("seeds 7–8") && stdout.contains(s(&out.join("compare.png"))), "{stdout}");
    assert!(md.contains("](compare.png)"), "{md}");
    let elsewhere = dir.path().join("trials");
    let t =
        json(&run(&["trials", s(&cfgs[1]), "--trials", "2", "--seed", "7", "--json", "-q", "--out", s(&elsewhere)]));
    let c = &t["coverage_rate"];
    let pct = |k: &str| 100.0 * c[k].as_f64().unwrap();
    let coverage = format!("{:.1} / {:.1} / {:.1}", pct("min"), pct("median"), pct("max"));
    assert!(rows[3].starts_with("| ring |") && rows[3].contains(&coverage), "{} has {coverage}", rows[3]);
    assert!(rows[3].contains(&format!("| {:.3} |", t["uniformity"]["median"].as_f64().unwrap())), "{}", rows[3]);
}

/// Another dt and sample_every: the curves go onto the coarser config's
/// sample times, and the output says so. Without --out the directory is a
/// fresh one under runs/.
#[test]
fn compare_resamples_different_sample_times_onto_the_coarsest() {
    let coarse = B.replace("seed = 9", "dt = 0.02\nsample_every = 7");
    let (dir, cfgs) = configs(&[("tri.toml", A), ("ring.toml", &coarse)]);
    let o = common::swarm()
        .current_dir(dir.path())
        .args(["compare", s(&cfgs[0]), s(&cfgs[1]), "--trials", "2", "--json"])
        .output()
        .unwrap();
    let v = json(&o);
    assert_eq!(v["resampled"], true);
    let times = |k: usize| v["configs"][k]["series"]["time_s"].as_array().unwrap().clone();
    assert_eq!(times(0), times(1), "one time axis for both");
    let t: Vec<f64> = times(1).iter().map(|x| x.as_f64().unwrap()).collect();
    assert!((t[0] - 0.14).abs() < 1e-12 && t[t.len() - 1] == 1.0, "every 0.14 s and the end: {t:?}");
    assert_eq!(
        (v["configs"][0]["sample_step_s"].as_f64(), v["configs"][1]["sample_step_s"].as_f64()),
        (Some(0.1), Some(0.14))
    );
    let made = PathBuf::from(v["dir"].as_str().unwrap()).canonicalize().unwrap();
    assert_eq!(made.parent(), Some(dir.path().join("runs").canonicalize().unwrap().as_path()));
    assert!(made.file_name().unwrap().to_string_lossy().starts_with("compare-tri-vs-ring-"), "{}", made.display());
    assert!(made.join("compare.png").is_file() && made.join("compare.md").is_file());
    let o = run(&["compare", s(&cfgs[0]), s(&cfgs[1]), "--trials", "1", "--out", s(&dir.path().join("o"))]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("sample times differ (tri every 0.1 s, ring every 0.14 s)"));
}

/// Asserts exit 2, no panic, nothing on stdout, a message with each of
/// `words`, and no output directory made.
fn rejects(args: &[&str], out: &Path, words: &[&str]) {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: expected {w:?} in {err}");
    }
    assert!(o.stdout.is_empty(), "nothing on stdout on bad input");
    assert!(!out.exists(), "{args:?}: no output directory for bad input");
}

#[test]
fn compare_bad_input_exits_2_and_says_what_differs() {
    let bigger = A.replace("robots = 12", "robots = 20");
    let longer = B.replace("duration = 1.0", "duration = 2.5");
    let typo = A.replace("seed = 4", "seed = 4\nspeed = 3");
    let (dir, c) =
        configs(&[("a.toml", A), ("b.toml", B), ("big.toml", &bigger), ("long.toml", &longer), ("typo.toml", &typo)]);
    let out = dir.path().join("out");
    let o = s(&out);
    let (a, b, big, long, typo) = (s(&c[0]), s(&c[1]), s(&c[2]), s(&c[3]), s(&c[4]));
    rejects(&["compare", a, big, "--out", o], &out, &["robot count", "a.toml: 12", "big.toml: 20"]);
    rejects(&["compare", a, long, "--out", o], &out, &["duration", "a.toml: 1 s", "long.toml: 2.5 s"]);
    rejects(&["compare", big, long, "--out", o], &out, &["robot count", " and duration", "--robots N"]);
    rejects(&["compare", a, "--out", o], &out, &["at least two configs, got 1"]);
    rejects(&["compare", a, b, "--trials", "0", "--out", o], &out, &["--trials must be at least 1"]);
    rejects(&["compare", a, "/nonexistent/x.toml", "--out", o], &out, &["/nonexistent/x.toml", "cannot read config"]);
    rejects(&["compare", a, typo, "--out", o], &out, &["typo.toml:5:1:", "unknown field `speed`"]);
    rejects(&["compare", a, b, "--robots", "0", "--out", o], &out, &["--robots must be at least 1"]);
    rejects(&["compare", a, b, "--duration=-1", "--out", o], &out, &["--duration", "positive"]);
    assert_eq!(run(&["compare"]).status.code(), Some(2));
    // Overrides make unlike configs alike.
    let v =
        json(&run(&["compare", a, big, "--robots", "6", "--duration", "0.2", "--trials", "1", "--json", "--out", o]));
    assert_eq!((v["robots"].as_u64(), v["duration_s"].as_f64()), (Some(6), Some(0.2)));
}

/// A link at an output's name is refused (exit 2) before any trial runs, and
/// its target is left as it was.
#[test]
fn compare_never_writes_through_a_link() {
    let (dir, c) = configs(&[("a.toml", A), ("b.toml", B)]);
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let victim = dir.path().join("victim");
    std::fs::write(&victim, "keep").unwrap();
    std::os::unix::fs::symlink(&victim, out.join("compare.md")).unwrap();
    let o = run(&["compare", s(&c[0]), s(&c[1]), "--trials", "1", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("compare.md: is a symbolic link"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    assert!(!out.join("compare.png").exists());
}

/// A kill at 0.5 s and a 0.3 s freeze at 0.4 s, judged over a short hold.
const KILL: &str =
    "[study]\ntolerance = 0.05\nhold_s = 0.2\n\n[[event]]\nname = \"kill 3\"\nat = 0.5\naction = \"kill\"\ncount = 3\n";
const FREEZE: &str = "[study]\ntolerance = 0.05\nhold_s = 0.2\n\n[[event]]\nname = \"freeze 3\"\nat = 0.4\n\
                      action = \"freeze\"\ncount = 3\nduration = 0.3\n";

/// A study of two scenarios: each scenario's folder has the curves with the
/// events marked and the recovery figure, the top folder study.png linked
/// from study.md; every event row carries one time to recover per trial,
/// `null` exactly where it did not recover.
#[test]
fn a_study_draws_the_recovery_and_study_figures_with_a_time_per_trial() {
    let (dir, cfgs) = configs(&[("tri.toml", A), ("ring.toml", B), ("kill.toml", KILL), ("freeze.toml", FREEZE)]);
    let out = dir.path().join("out");
    let (a, b, kill, freeze) = (s(&cfgs[0]), s(&cfgs[1]), s(&cfgs[2]), s(&cfgs[3]));
    let args = ["compare", a, b, "--scenario", kill, "--scenario", freeze, "--trials", "2", "--out", s(&out)];
    let v = json(&run(&[&args[..], &["--json", "-q"]].concat()));
    for (cmp, stem, lasting) in [(&v[0], "kill", false), (&v[1], "freeze", true)] {
        for k in cmp["configs"].as_array().unwrap() {
            let row = &k["events"][0];
            assert_eq!(row["end_s"].is_number(), lasting, "{stem}: {row}");
            let each = row["recovery_each_s"].as_array().unwrap();
            assert_eq!(each.len() as u64, row["trials"].as_u64().unwrap(), "one per trial: {row}");
            let recovered = each.iter().filter(|t| t.is_number()).count() as u64;
            assert_eq!(recovered, row["recovered"].as_u64().unwrap(), "null where not recovered: {row}");
        }
        for figure in ["compare.png", "recovery.png"] {
            let (_, _, ink) = png_ink(&out.join(stem).join(figure));
            assert!(ink > 0.01 && ink < 0.5, "{stem}/{figure} is drawn: {ink}");
        }
        let svg = std::fs::read_to_string(out.join(stem).join("compare.svg")).unwrap();
        assert!(svg.contains(if lasting { "freeze 3 0.4–0.7 s" } else { "kill 3 at 0.5 s" }), "the event's legend");
    }
    let (w, _, ink) = png_ink(&out.join("study.png"));
    assert!(w >= 1500 && ink > 0.01 && ink < 0.5, "study.png is drawn: {w} px, {ink}");
    let md = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(md.contains("![study](study.png)") && md.contains("](kill/recovery.png)"), "{md}");
}
