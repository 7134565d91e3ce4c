//! End-to-end tests of the `swarm` binary: the CLI contract scripts rely on,
//! determinism, and what bad input gets.

use std::path::PathBuf;
use std::process::Output;

mod common;
use common::{repo, run, stderr};

fn shapes() -> PathBuf {
    repo().join("configs/shapes")
}

/// Writes `config` into a fresh directory (with a copy of the shapes) and
/// returns (dir, config path).
fn config(config: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test.toml");
    std::fs::write(&path, config.replace("SHAPES", &shapes().display().to_string())).unwrap();
    (dir, path)
}

const SMALL: &str = "[run]\nrobots = 12\nduration = 2.0\nseed = 4\n\n[formation]\nshape = \"SHAPES/triangle.txt\"\n";

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "exit {:?}: {}", o.status, stderr(o));
    let text = String::from_utf8(o.stdout.clone()).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "exactly one JSON line: {text}");
    serde_json::from_str(text.trim()).expect("valid JSON")
}

#[test]
fn sim_json_has_the_contracted_keys() {
    let (_d, cfg) = config(SMALL);
    let v = json(&run(&["sim", cfg.to_str().unwrap(), "--json"]));
    for key in [
        "robots",
        "duration_s",
        "ticks",
        "convergence_time_s",
        "entering_rate",
        "coverage_rate",
        "uniformity",
        "min_distance_m",
        "collisions",
        "negotiation_error_m",
        "checksum",
        "wall_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["robots"], 12);
    assert_eq!(v["ticks"], 200);
    assert!(u64::from_str_radix(v["checksum"].as_str().unwrap(), 16).is_ok());
}

#[test]
fn overrides_change_the_run() {
    let (_d, cfg) = config(SMALL);
    let v = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--robots", "7", "--duration", "0.5", "--seed", "9"]));
    assert_eq!((v["robots"].as_u64(), v["ticks"].as_u64(), v["seed"].as_u64()), (Some(7), Some(50), Some(9)));
    let other = shapes().join("ring.txt");
    let w =
        json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--shape", other.to_str().unwrap(), "--duration", "0.5"]));
    assert_ne!(w["checksum"], json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--duration", "0.5"]))["checksum"]);
}

/// Same config and seed: the same result to the bit (the final state's
/// checksum); another seed: another result.
#[test]
fn determinism_same_seed_same_checksum() {
    let (_d, cfg) = config(SMALL);
    let a = json(&run(&["sim", cfg.to_str().unwrap(), "--json"]));
    let b = json(&run(&["sim", cfg.to_str().unwrap(), "--json"]));
    assert_eq!(a["checksum"], b["checksum"]);
    let c = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--seed", "5"]));
    assert_ne!(a["checksum"], c["checksum"]);
}

#[test]
fn trials_report_statistics_and_replayable_seeds() {
    let (_d, cfg) = config(SMALL);
    let v = json(&run(&["trials", cfg.to_str().unwrap(), "--trials", "3", "--json", "--duration", "1.0"]));
    assert_eq!(v["trials"], 3);
    // The count agrees with the runs it summarises.
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    let converged = runs.iter().filter(|r| r["convergence_time_s"].is_f64()).count() as u64;
    assert_eq!(v["converged"].as_u64(), Some(converged), "{v}");
    for key in ["entering_rate", "uniformity", "coverage_rate"] {
        let s = &v[key];
        assert!(s["min"].as_f64().unwrap() <= s["median"].as_f64().unwrap(), "{key}: {s}");
        assert!(s["median"].as_f64().unwrap() <= s["max"].as_f64().unwrap(), "{key}: {s}");
    }
    // Trial i ran with seed + i: replaying it through `sim` gives its checksum.
    let second = &v["runs"][1];
    let replay = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--duration", "1.0", "--seed", "5"]));
    assert_eq!(second["checksum"], replay["checksum"]);
}

#[test]
fn the_paper_triangle_converges() {
    // Two seeds of the paper case, in full: it must reach 100 % entering.
    let cfg = repo().join("configs/paper/triangle.toml");
    for seed in ["1", "2"] {
        let v = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--seed", seed, "--duration", "10"]));
        assert!(v["convergence_time_s"].is_f64(), "seed {seed}: {v}");
        assert_eq!(v["entering_rate"], 1.0, "seed {seed}: {v}");
        assert_eq!(v["collisions"], 0, "seed {seed}: {v}");
    }
}

#[test]
fn png_shapes_load() {
    let (_d, cfg) =
        config("[run]\nrobots = 10\nduration = 0.5\n\n[formation]\nshape = \"SHAPES/starfish.png\"\npng_cell_px = 8\n");
    json(&run(&["sim", cfg.to_str().unwrap(), "--json"]));
}

/// Asserts exit code 2, no panic, and a message that names `place` and says
/// `what`.
fn rejects(args: &[&str], place: &str, what: &str) {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(place), "{args:?}: expected {place:?} in {err}");
    assert!(err.contains(what), "{args:?}: expected {what:?} in {err}");
    assert!(o.stdout.is_empty(), "nothing on stdout on bad input");
}

#[test]
fn bad_configs_get_file_line_column_and_exit_2() {
    let cases = [
        (SMALL.replace("seed = 4", "seed = 4\nspeed = 3"), ":5:1:", "unknown field `speed`"),
        (SMALL.replace("robots = 12", "robots = 0"), ":2:10:", "at least 1"),
        (format!("{SMALL}\n[robot]\nr_sense = -2.5\n"), ":10:11:", "positive"),
        (format!("{SMALL}r_avoid = 0.0\n"), ":8:11:", "positive"),
        (format!("{SMALL}r_avoid = 3.0\n"), ":8:11:", "smaller than `robot.r_sense`"),
        (SMALL.replace("duration = 2.0", "duration = \"long\""), ":3:12:", "invalid type"),
        (SMALL.replace("[formation]", "[formation\n"), ":6:", "invalid table header"),
        // Sizes that would hang or run for hours fail fast, naming the limit.
        (SMALL.replace("robots = 12", "robots = 4294967297"), ":2:10:", "at most 100000"),
        (SMALL.replace("seed = 4", "seed = 4\ndt = 5e-10"), ":3:12:", "between 1 and 100000000"),
        (
            SMALL.replace("robots = 12", "robots = 100000").replace("duration = 2.0", "duration = 20000.0"),
            ":3:12:",
            "robot-ticks, more than",
        ),
        // Non-finite numbers are refused.
        (format!("{SMALL}\n[init]\ncentre = [nan, nan]\n"), ":10:10:", "finite numbers"),
        (format!("{SMALL}\n[init]\ncentre = [inf, 0.0]\n"), ":10:10:", "finite numbers"),
        // The exploration option and its gain.
        (format!("{SMALL}explore_gain = -1.0\n"), ":8:16:", "finite number >= 0"),
        (format!("{SMALL}explore_gain = nan\n"), ":8:16:", "finite number >= 0"),
        (format!("{SMALL}explore = 1\n"), ":8:11:", "invalid type"),
        (format!("{SMALL}explore_rate = 1.0\n"), ":8:1:", "unknown field `explore_rate`"),
        // Where the interpretations start.
        (format!("{SMALL}\n[init]\ninterpretation = \"mine\"\n"), ":10:18:", "\"own\""),
        (format!("{SMALL}\n[init]\ninterpretation = \"common\"\nshape_at = [nan, 1.0]\n"), ":11:12:", "two finite"),
        (format!("{SMALL}\n[init]\ninterpretation = \"common\"\nshape_at = [1.0]\n"), ":11:12:", "two finite"),
        (format!("{SMALL}\n[init]\ninterpretation = \"own\"\nshape_at = [1.0, 2.0]\n"), ":11:12:", "needs"),
        (
            format!(
                "{SMALL}negotiation = \"time-varying\"\n[reference]\ninformed = 0.5\nkind = \"waypoints\"\npoints = [[0.0, 0.0, 0.0], [nan, 1.0, 1.0]]\n"
            ),
            ":12:10:",
            "`points` must hold finite numbers",
        ),
    ];
    for (text, place, what) in cases {
        let (_d, cfg) = config(&text);
        rejects(&["sim", cfg.to_str().unwrap()], &format!("test.toml{place}"), what);
    }
}

/// `[run] behaviour` and `[mean_shift]`, and what the mean-shift
/// baseline cannot be asked for, through the binary.
#[test]
fn bad_behaviours_get_file_line_column_and_exit_2() {
    // Lines: 5 the behaviour, 8 the shape, 10 [init], 11 the interpretation.
    let ms = SMALL.replace("seed = 4\n", "seed = 4\nbehaviour = \"mean-shift\"\n")
        + "\n[init]\ninterpretation = \"common\"\n";
    let cases = [
        (ms.replace("\"mean-shift\"", "\"meanshift\""), ":5:13:", "\"identity-less\""),
        (format!("{SMALL}[mean_shift]\nexplore_gain = 5.0\n"), ":8:1:", "needs `run.behaviour = \"mean-shift\"`"),
        (format!("{ms}[mean_shift]\nexplore_gian = 5.0\n"), ":13:1:", "unknown field `explore_gian`"),
        (format!("{ms}[mean_shift]\nenter_gain = -10.0\n"), ":13:14:", "finite number >= 0"),
        (ms.replace("triangle.txt\"\n", "triangle.txt\"\nexplore = true\n"), ":9:11:", "explores by itself"),
        (ms.replace("\"common\"", "\"own\""), ":11:18:", "known to every robot"),
    ];
    for (text, place, what) in cases {
        let (_d, cfg) = config(&text);
        rejects(&["sim", cfg.to_str().unwrap()], &format!("test.toml{place}"), what);
        rejects(&["run", cfg.to_str().unwrap()], &format!("test.toml{place}"), what);
    }
    // And the good one runs.
    let (_d, cfg) = config(&ms);
    let v = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--duration", "0.5"]));
    assert_eq!(v["invalid_commands"], 0, "{v}");
}

/// `[world]`, `[vehicle]`, `[sensing]` and `[radio]`, through the binary:
/// unknown keys, values no vehicle or sensor has, a vehicle without wings to
/// fly it (the double integrator), each with its place.
#[test]
fn bad_dynamics_vehicles_and_sensing_get_file_line_column_and_exit_2() {
    // Lines: 9 [world] (or the section), 10 its first key; with the quadrotor, 12 the vehicle's key.
    let quad = format!("{SMALL}\n[world]\ndynamics = \"quadrotor\"\n[vehicle]\n");
    let cases = [
        (format!("{quad}mas = 0.03\n"), ":12:1:", "unknown field `mas`"),
        (format!("{quad}mass = 0.0\n"), ":12:8:", "`vehicle.mass` must be a positive number"),
        (format!("{quad}attitude_time_constant = -0.1\n"), ":12:26:", "must be a positive number"),
        (format!("{quad}max_tilt = 90.0\n"), ":12:12:", "in (0, 90), got 90"),
        (format!("{quad}max_tilt = 0\n"), ":12:12:", "in (0, 90), got 0"),
        (format!("{quad}max_thrust = 0.2\n"), ":12:14:", "it could not hover"),
        (format!("{quad}drag = -1.0\n"), ":12:8:", "finite number >= 0"),
        (format!("{SMALL}\n[vehicle]\nmass = 0.03\n"), ":9:1:", "needs `[world] dynamics = \"quadrotor\"`"),
        (
            format!("{SMALL}\n[world]\ndynamics = \"double-integrator\"\n[vehicle]\n"),
            ":11:1:",
            "needs `[world] dynamics = \"quadrotor\"`",
        ),
        (format!("{SMALL}\n[world]\ndynamics = \"helicopter\"\n"), ":10:12:", "got \"helicopter\""),
        (format!("{SMALL}\n[sensing]\nposition_noise = -0.01\n"), ":10:18:", "a finite number >= 0"),
        (format!("{SMALL}\n[sensing]\nvelocity_noise = -1\n"), ":10:18:", "a finite number >= 0"),
        (format!("{SMALL}\n[sensing]\nrate = 0.0\n"), ":10:8:", "positive"),
        (format!("{SMALL}\n[sensing]\nlatncy = 0.01\n"), ":10:1:", "unknown field `latncy`"),
        (format!("{SMALL}\n[sensing]\nlatency = 2.0\n"), ":10:11:", "from 0 to 1"),
        (format!("{SMALL}\n[radio]\nloss = 1.0\n"), ":10:8:", "in [0, 1)"),
        (format!("{SMALL}\n[radio]\nlatency = -0.01\n"), ":10:11:", "from 0 to 1"),
    ];
    for (text, place, what) in cases {
        let (_d, cfg) = config(&text);
        rejects(&["sim", cfg.to_str().unwrap()], &format!("test.toml{place}"), what);
    }
    // And a quadrotor with every section runs.
    let good = format!("{quad}mass = 0.03\n[sensing]\nposition_noise = 0.01\nrate = 100.0\n[radio]\nloss = 0.1\n");
    let (_d, cfg) = config(&good);
    let v = json(&run(&["sim", cfg.to_str().unwrap(), "--json", "--duration", "0.5"]));
    assert_eq!(v["invalid_commands"], 0, "{v}");
}

#[test]
fn bad_shapes_and_files_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.txt");
    std::fs::write(&empty, "....\n....\n").unwrap();
    let typo = dir.path().join("typo.txt");
    std::fs::write(&typo, "##.\n#o.\n").unwrap();
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"this is not a png").unwrap();
    let (_d, cfg) = config(SMALL);
    let c = cfg.to_str().unwrap();
    rejects(&["sim", c, "--shape", empty.to_str().unwrap()], "empty.txt", "no black cells");
    rejects(&["sim", c, "--shape", typo.to_str().unwrap()], "typo.txt:2:2:", "'#' for a black cell");
    rejects(&["sim", c, "--shape", junk.to_str().unwrap()], "junk.png", "not a readable PNG");
    rejects(&["sim", c, "--shape", "/nonexistent/shape.txt"], "/nonexistent/shape.txt", "cannot read shape file");
    rejects(&["sim", "/nonexistent/config.toml"], "/nonexistent/config.toml", "cannot read config");
    rejects(&["sim", c, "--robots", "0"], "--robots", "at least 1");
    rejects(&["sim", c, "--duration=-1"], "--duration", "positive");
    rejects(&["trials", c, "--trials", "0"], "--trials", "at least 1");
}

#[test]
fn a_disconnected_shape_is_a_warning_not_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let two = dir.path().join("two.txt");
    std::fs::write(&two, "##....##\n##....##\n").unwrap();
    let (_d, cfg) = config(SMALL);
    let o = run(&["sim", cfg.to_str().unwrap(), "--shape", two.to_str().unwrap(), "--duration", "0.2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: the shape has 2 separate parts"), "{}", stderr(&o));
}

#[test]
fn usage_errors_exit_2() {
    let o = run(&["sim"]);
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["fly", "x.toml"]);
    assert_eq!(o.status.code(), Some(2));
}

/// A scenario runs under `swarm sim`: every event is in the summary and in
/// the run directory's `events.csv`, and a bad scenario is refused before
/// anything runs.
#[test]
fn scenarios_play_under_sim_and_bad_ones_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("s.toml");
    std::fs::write(
        &sc,
        "[[event]]\nat = 0.5\naction = \"add\"\ncount = 2\nplace = \"edge\"\n\n[[event]]\nat = 1.0\naction = \"freeze\"\ncount = 2\nduration = 0.5\n\n[[event]]\nat = 1.2\naction = \"kill\"\ncount = 1\n",
    )
    .unwrap();
    let (_d, cfg) = config(&format!("{SMALL}\n[runtime]\nmax_robots = 14\n"));
    let out_dir = dir.path().join("run");
    let v = json(&run(&[
        "sim",
        cfg.to_str().unwrap(),
        "--json",
        "--scenario",
        sc.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]));
    assert_eq!(
        (v["robots_added"].as_u64(), v["robots_killed"].as_u64(), v["robots"].as_u64()),
        (Some(2), Some(1), Some(13))
    );
    let actions: Vec<&str> = v["events"].as_array().unwrap().iter().map(|e| e["action"].as_str().unwrap()).collect();
    assert_eq!(actions, ["add", "freeze", "kill"]);
    let csv = std::fs::read_to_string(out_dir.join("events.csv")).unwrap();
    for row in ["add_start", "freeze_start", "freeze_end", "kill_start"] {
        assert!(csv.contains(row), "{row} missing in {csv}");
    }
    // Bad: adding beyond the maximum, named by file, line and column.
    std::fs::write(&sc, "[[event]]\nat = 0.5\naction = \"add\"\ncount = 20\n").unwrap();
    let o = run(&["sim", cfg.to_str().unwrap(), "--scenario", sc.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("s.toml:4:9:") && stderr(&o).contains("beyond the configured maximum"),
        "{}",
        stderr(&o)
    );
    std::fs::write(&sc, "[[event]]\nat = 0.5\naction = \"teleport\"\n").unwrap();
    let o = run(&["sim", cfg.to_str().unwrap(), "--scenario", sc.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("s.toml:3:"), "{}", stderr(&o));
}

/// A reader that has gone (`swarm sim … | head`) ends the output quietly:
/// no panic, exit 0.
#[test]
fn a_closed_stdout_pipe_is_no_panic() {
    let cfg = repo().join("configs/paper/triangle.toml");
    for json in [false, true] {
        let mut c = common::swarm();
        c.args(["sim", cfg.to_str().unwrap(), "--duration", "1", "--quiet"]);
        if json {
            c.arg("--json");
        }
        let mut child =
            c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().expect("swarm runs");
        // Close the read end before swarm writes anything.
        drop(child.stdout.take());
        let out = child.wait_with_output().expect("swarm ends");
        assert!(!stderr(&out).contains("panicked"), "json {json}: {}", stderr(&out));
        assert!(out.status.success(), "json {json}: {:?} {}", out.status, stderr(&out));
    }
}
