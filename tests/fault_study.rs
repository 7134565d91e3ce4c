//! Fault studies through the `swarm` binary: each scenario event judged by
//! what it does to the formation (docs/fault-studies.md), the final figures
//! from the final state, and the recovery tables of `trials` and `compare`.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{repo, run, stderr};

/// A config of `robots` on `shape` (a file in configs/shapes), with room
/// for joiners, in a fresh directory beside `scenario`; returns the
/// directory and both paths.
fn setup(shape: &str, robots: usize, duration: f64, scenario: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let shapes = repo().join("configs/shapes");
    let cfg = dir.path().join("study.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nrobots = {robots}\nduration = {duration}\nseed = 1\n\n[formation]\nshape = \"{}/{shape}\"\ncell_scale = 3\n\n\
             [runtime]\nmax_robots = {}\n",
            shapes.display(),
            robots * 2
        ),
    )
    .unwrap();
    let sc = dir.path().join("scenario.toml");
    std::fs::write(&sc, scenario).unwrap();
    (dir, cfg, sc)
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "exit {:?}: {}", o.status, stderr(o));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

fn sim(cfg: &Path, sc: &Path, out: &Path) -> serde_json::Value {
    json(&run(&["sim", p(cfg), "--scenario", p(sc), "--out", p(out), "--json", "-q"]))
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("a number: {v}"))
}

/// metrics.csv's rows as (time, entering, coverage).
fn metrics(dir: &Path) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            (c[0], c[2], c[3])
        })
        .collect()
}

/// The shipped study's letter G (200 robots, formed by 2 s) and `scenario`.
fn letter_g(scenario: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("scenario.toml");
    std::fs::write(&sc, scenario).unwrap();
    (dir, repo().join("configs/studies/letter-g.toml"), sc)
}

#[test]
fn a_kill_of_30_percent_on_a_formed_shape_dips_coverage_and_takes_time_to_recover() {
    let (d, cfg, sc) = letter_g("[[event]]\nat = 8.0\naction = \"kill\"\npercent = 30\n");
    let out = d.path().join("run");
    let v = json(&run(&["sim", p(&cfg), "--scenario", p(&sc), "--duration", "16", "--out", p(&out), "--json", "-q"]));
    let e = &v["events"][0];
    let before = f(&e["before"]["coverage"]);
    assert!(before > 0.99, "formed before the kill: {e}");
    assert!(f(&e["dip"]["coverage"]) < before - 0.05, "a kill leaves holes: {e}");
    assert_eq!(e["recovered"], true, "{e}");
    let rec = f(&e["recovery_s"]);
    assert!(rec > 0.0, "{e}");
    // At the recovery time the metrics are back, and they were not just after the kill.
    let rows = metrics(&out);
    let at = |t: f64| rows.iter().find(|r| (r.0 - t).abs() < 1e-6).copied().unwrap();
    let back = at(8.0 + rec);
    assert!(back.2 >= before - 0.02 - 1e-9, "{back:?}");
    let first_after = rows.iter().find(|r| r.0 > 8.0 + 1e-9).unwrap();
    assert!(first_after.2 < before - 0.02, "the sample after the kill shows the hole: {first_after:?}");
}

#[test]
fn an_add_at_the_edge_dips_entering_and_recovers_only_once_the_joiners_are_inside() {
    let sc = "[[event]]\nat = 10.0\naction = \"add\"\ncount = 10\nplace = \"edge\"\n";
    let (d, cfg, sc) = setup("ring.txt", 45, 25.0, sc);
    let out = d.path().join("run");
    let v = sim(&cfg, &sc, &out);
    let e = &v["events"][0];
    assert_eq!(e["asked"], 10);
    assert!(f(&e["dip"]["entering"]) < 0.95, "the joiners are outside at first: {e}");
    let rec = f(&e["recovery_s"]);
    let rows = metrics(&out);
    // Entering is below the tolerance somewhere after the add and before the recovery...
    let low = rows.iter().filter(|r| r.0 > 10.0 && r.0 < 10.0 + rec - 1e-9).any(|r| r.1 < 0.98 - 1e-9);
    assert!(low, "recovered at {rec} s only after entering came back");
    // ...and holds from the recovery for the hold time (2 s by default).
    let held = rows.iter().filter(|r| r.0 >= 10.0 + rec - 1e-9 && r.0 <= 12.0 + rec + 1e-9).all(|r| r.1 >= 0.98 - 1e-9);
    assert!(held, "entering held from {rec} s");
}

#[test]
fn a_run_stopped_between_two_samples_reports_the_final_state_coverage() {
    let sc = "[[event]]\nat = 3.05\naction = \"stop\"\n";
    let (d, cfg, sc) = setup("triangle.txt", 30, 10.0, sc);
    let out = d.path().join("run");
    let v = sim(&cfg, &sc, &out);
    assert!((f(&v["duration_s"]) - 3.05).abs() < 1e-9, "{v}");
    let last = *metrics(&out).last().unwrap();
    assert!((last.0 - 3.05).abs() < 1e-9, "the final state is the last row: {last:?}");
    assert!(f(&v["coverage_rate"]) > 0.5, "never 0 for a formed swarm: {v}");
    assert_eq!(f(&v["coverage_rate"]), last.2);
}

#[test]
fn an_event_past_the_runs_end_is_a_warning_at_load_and_a_short_kill_says_how_many_it_hit() {
    let sc = "[[event]]\nat = 1.0\naction = \"kill\"\ncount = 100\n[[event]]\nat = 50.0\naction = \"stop\"\n";
    let (d, cfg, sc) = setup("triangle.txt", 12, 2.0, sc);
    let out = d.path().join("run");
    let o = run(&["sim", p(&cfg), "--scenario", p(&sc), "--out", p(&out), "--json", "-q"]);
    let err = stderr(&o);
    assert!(err.contains("scenario.toml:6:6: warning: event 2 (stop) would first fire at 50 s"), "{err}");
    assert!(err.contains("asked for 100 robots, hit 12"), "{err}");
    let v = json(&o);
    assert_eq!((v["events"][0]["asked"].as_u64(), v["events"][0]["targets"].as_u64()), (Some(100), Some(12)));
    let events = std::fs::read_to_string(out.join("events.csv")).unwrap();
    assert!(events.contains("hit 12 of 100 asked"), "{events}");
}

#[test]
fn trials_with_a_scenario_print_and_write_the_recovery_table() {
    let sc = "[study]\nhold_s = 1.0\n[[event]]\nname = \"cut\"\nat = 6.0\naction = \"kill\"\npercent = 30\n";
    let (d, cfg, sc) = setup("triangle.txt", 30, 12.0, sc);
    let out = d.path().join("trials");
    let o = run(&["trials", p(&cfg), "--scenario", p(&sc), "--trials", "3", "--out", p(&out), "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("min / median / p90 / max"), "{text}");
    assert!(text.contains("cut @ 6.0 s"), "{text}");
    let csv = std::fs::read_to_string(out.join("recovery.csv")).unwrap();
    assert!(csv.starts_with("config,event,firing,label,action,start_s,trials,recovered,recovery_s_min"), "{csv}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trials.json")).unwrap()).unwrap();
    assert_eq!(v["events"][0]["trials"], 3);
}

#[test]
fn compare_with_two_scenarios_writes_a_comparison_each_and_the_study() {
    let (d, cfg, kill) = setup("triangle.txt", 20, 8.0, "[[event]]\nat = 4.0\naction = \"kill\"\ncount = 4\n");
    let add = d.path().join("add.toml");
    std::fs::write(&add, "[[event]]\nat = 4.0\naction = \"add\"\ncount = 4\n").unwrap();
    let other = d.path().join("other.toml");
    std::fs::write(&other, std::fs::read_to_string(&cfg).unwrap().replace("seed = 1", "seed = 2")).unwrap();
    let out = d.path().join("cmp");
    let o = run(&[
        "compare",
        p(&cfg),
        p(&other),
        "--scenario",
        p(&kill),
        "--scenario",
        p(&add),
        "--trials",
        "2",
        "--out",
        p(&out),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("== scenario scenario") && text.contains("== scenario add"), "{text}");
    assert!(text.contains("recovery per event"), "{text}");
    for f in ["scenario/compare.png", "scenario/compare.md", "add/compare.json", "study.md", "study.csv"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let study = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(
        study.contains("## add") && study.contains("| study | event 1 (add) @ 4.0 s | 2/2 |")
            || study.contains("(add)"),
        "{study}"
    );
}

#[test]
fn bad_study_sections_exit_2_with_their_place() {
    for (sc, place) in [
        ("[study]\nwindow = 1\n", "scenario.toml:2:1"),
        ("[study]\ntolerance = -0.5\n", "scenario.toml:2:13"),
        ("[study]\nhold_s = -1.0\n", "scenario.toml:2:10"),
        ("[[event]]\nat = 1.0\naction = \"freeze\"\nduration = 1.0\n", "scenario.toml:3:10"),
    ] {
        let (_d, cfg, path) = setup("triangle.txt", 12, 2.0, sc);
        let o = run(&["sim", p(&cfg), "--scenario", p(&path), "-q"]);
        assert_eq!(o.status.code(), Some(2), "{sc}");
        assert!(stderr(&o).contains(place), "{sc}: {}", stderr(&o));
    }
}

#[test]
fn implausible_parameters_warn_naming_their_key_and_a_missing_shape_names_the_config_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("odd.toml");
    let shape = repo().join("configs/shapes/triangle.txt");
    let text = format!(
        "[run]\nrobots = 500\ndt = 0.5\nduration = 5.0\n[robot]\nr_sense = 250.0\n[formation]\nshape = \"{}\"\n",
        shape.display()
    );
    std::fs::write(&cfg, &text).unwrap();
    let o = run(&["sim", p(&cfg), "--out", p(&dir.path().join("run")), "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    for (place, key) in [
        ("odd.toml:3:6", "`run.dt`"),
        ("odd.toml:6:11", "`robot.r_sense`"),
        ("odd.toml:8:9", "black cells for 500 robots"),
    ] {
        assert!(
            err.lines().any(|l| l.contains(place) && l.contains("warning") && l.contains(key)),
            "{place} {key}: {err}"
        );
    }
    std::fs::write(&cfg, text.replace(&shape.display().to_string(), "nowhere/shape.txt")).unwrap();
    let o = run(&["sim", p(&cfg), "-q"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("odd.toml:8:9: cannot read shape file") && err.contains("nowhere/shape.txt"), "{err}");
}

/// The paper's contrast: on the same seeds, after the same 30 % kill, the
/// identity-less law refills the letter and the assignment baseline that
/// never replans does not (its dead robots' goals stay empty).
#[test]
fn assignment_without_reassignment_does_not_recover_a_kill_the_identity_less_law_recovers_from() {
    let studies = repo().join("configs/studies");
    let sc = studies.join("kill-30.toml");
    for seed in ["1", "2"] {
        let judge = |cfg: &str| {
            let o = run(&[
                "sim",
                p(&studies.join(cfg)),
                "--scenario",
                p(&sc),
                "--seed",
                seed,
                "--duration",
                "20",
                "--json",
                "-q",
            ]);
            json(&o)["events"][0].clone()
        };
        let free = judge("letter-g.toml");
        let fixed = judge("letter-g-assignment.toml");
        assert_eq!(free["recovered"], true, "seed {seed}: {free}");
        assert_eq!(fixed["recovered"], false, "seed {seed}: {fixed}");
        assert!(fixed["recovery_s"].is_null(), "never a number when not recovered: {fixed}");
        assert!(f(&fixed["dip"]["coverage"]) < f(&fixed["before"]["coverage"]) - 0.02, "{fixed}");
    }
}

/// The shipped freeze-and-partition experiment: a line through the
/// starfish from 17 s to 22 s. The sensing graph is one group before it,
/// two while it stands (metrics.csv and the summary's most), and one again
/// once it is lifted and the halves hear each other.
#[test]
fn a_partition_shows_two_groups_while_it_lasts_and_one_after() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    let cfg = repo().join("configs/experiments/freeze-and-partition.toml");
    let v = json(&run(&["sim", p(&cfg), "--duration", "26", "--out", p(&out), "--json", "-q"]));
    assert_eq!(v["groups_max"], 2, "{v}");
    assert_eq!(v["groups"], 1, "healed by the end: {v}");
    assert!(f(&v["largest_group_share_min"]) < 0.75, "a real split, not a straggler: {v}");
    let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("{name} in {head:?}"));
    let (t, g, robots, largest) = (col("time_s"), col("groups"), col("robots"), col("largest_group"));
    let rows: Vec<Vec<f64>> =
        text.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect()).collect();
    let groups_in =
        |from: f64, to: f64| -> Vec<f64> { rows.iter().filter(|r| r[t] > from && r[t] < to).map(|r| r[g]).collect() };
    let during = groups_in(17.2, 21.8);
    assert!(!during.is_empty() && during.iter().all(|&n| n == 2.0), "two groups under the partition: {during:?}");
    assert!(groups_in(10.0, 16.8).iter().all(|&n| n == 1.0), "one group before it");
    assert!(groups_in(24.0, 26.0).iter().all(|&n| n == 1.0), "one group after it");
    assert!(rows.iter().all(|r| r[largest] <= r[robots]), "no group larger than the swarm");
}
