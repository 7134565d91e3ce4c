//! End-to-end tests of the identity-based baseline (`[run] behaviour =
//! "assignment"`, docs/assignment.md) through the real binary: it forms the
//! shape in `swarm sim`, its planner's goals reach robot processes so that
//! lockstep `swarm run` ends with `swarm sim`'s bits (with and without
//! replanning after a kill), replanning is what recovers a shape after a
//! kill, and bad `[assignment]` input exits 2 naming its place.

use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

mod common;
use common::{rejects, repo, swarm};

/// The triangle (132 black cells) with the assignment baseline, made
/// test-friendly: absolute shape path, a lockstep deadline generous enough
/// for a loaded machine, `extra` appended (its own `[assignment]`, say).
fn config(dir: &Path, extra: &str) -> PathBuf {
    let shapes = repo().join("configs/shapes");
    let text = format!(
        "[run]\nrobots = 32\nduration = 12.0\nseed = 4\nbehaviour = \"assignment\"\n\n\
         [formation]\nshape = \"{}/triangle.txt\"\n\n[init]\ninterpretation = \"common\"\n\n\
         [runtime]\ndeadline_ms = 5000.0\n{extra}",
        shapes.display()
    );
    let path = dir.join("assignment.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("swarm-assignment-test-").tempdir().unwrap()
}

/// A kill of `percent` % of the robots at `at` s, chosen by `select`.
fn kill_scenario(dir: &Path, at: f64, percent: u32, select: &str) -> PathBuf {
    let path = dir.join("kill.toml");
    let text =
        format!("seed = 3\n[[event]]\nat = {at}\naction = \"kill\"\npercent = {percent}\nselect = \"{select}\"\n");
    std::fs::write(&path, text).unwrap();
    path
}

fn json(o: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {err}", o.status);
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_else(|e| panic!("{e}: {err}"))
}

fn sim(cfg: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["sim", cfg.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    json(&swarm().args(&args).output().unwrap())
}

/// A `swarm run` that is killed, and its namespace removed, even when the
/// test fails.
struct Supervisor(Option<Child>);

impl Supervisor {
    fn spawn(args: &[&str]) -> Supervisor {
        let child = swarm().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("swarm runs");
        Supervisor(Some(child))
    }

    fn wait(mut self) -> Output {
        let child = self.0.take().unwrap();
        let pid = child.id();
        let out = child.wait_with_output().unwrap();
        common::remove_namespace(pid);
        out
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            common::kill_run(&mut c);
        }
    }
}

/// `swarm run --mode lockstep` of `cfg` with `extra` ends clean and without
/// misses, with `swarm sim`'s checksum; returns the run's JSON.
fn run_matches_sim(cfg: &Path, extra: &[&str], what: &str) -> serde_json::Value {
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--mode", "lockstep"];
    args.extend_from_slice(extra);
    let v = json(&Supervisor::spawn(&args).wait());
    assert_eq!(v["deadline_misses"], 0, "{what}: {v}");
    assert_eq!(v["processes_alive_at_end"], 0, "{what}: {v}");
    assert_eq!(v["shm_objects_left"], 0, "{what}: {v}");
    let s = sim(cfg, extra);
    assert_eq!(v["checksum"], s["checksum"], "{what}: run and sim differ");
    assert_eq!(v["planner"]["replans"], s["planner"]["replans"], "{what}");
    v
}

/// 32 robots, each sent to a goal of its own: the triangle is entered and
/// covered, and the summary tells what the planner did.
#[test]
fn assignment_forms_the_shape_in_sim() {
    let d = scratch();
    let v = sim(&config(d.path(), ""), &[]);
    assert_eq!(v["entering_rate"], 1.0, "{v}");
    assert!(v["coverage_rate"].as_f64().unwrap() >= 0.9, "{v}");
    assert!(v["convergence_time_s"].as_f64().is_some_and(|t| t < 8.0), "{v}");
    assert_eq!(v["collisions"], 0, "{v}");
    assert_eq!(v["planner"]["replans"], 0, "{v}");
    assert!(v["planner"]["compute_ms"].as_f64().unwrap() > 0.0, "{v}");
    // Other laws have no planner.
    let il = std::fs::read_to_string(config(d.path(), "")).unwrap().replace("\"assignment\"", "\"identity-less\"");
    std::fs::write(d.path().join("il.toml"), il).unwrap();
    assert!(sim(&d.path().join("il.toml"), &["--duration", "0.5"]).get("planner").is_none());
}

/// The planner's goals reach robot processes (sense header, agent loop)
/// exactly as `swarm sim` hands them to its brains: plan once.
#[test]
fn lockstep_matches_sim_with_assignment_never() {
    let d = scratch();
    let cfg = config(d.path(), "");
    let v = run_matches_sim(&cfg, &["--duration", "3", "--robots", "16"], "never");
    assert_eq!(v["planner"]["replans"], 0, "{v}");
}

/// With `reassign = "on-detect"` and 30 % of the robots killed at 1 s, the
/// planner replans once at 1.5 s, in the physics process as in `swarm sim`.
#[test]
fn lockstep_matches_sim_with_assignment_on_detect_after_a_kill() {
    let d = scratch();
    let cfg = config(d.path(), "\n[assignment]\nreassign = \"on-detect\"\n");
    let sc = kill_scenario(d.path(), 1.0, 30, "random");
    let extra = ["--duration", "3", "--robots", "16", "--scenario", sc.to_str().unwrap()];
    let v = run_matches_sim(&cfg, &extra, "on-detect");
    assert_eq!(v["planner"]["replans"], 1, "{v}");
    assert_eq!(v["robots_killed"], 5, "{v}");
    // Without replanning the same run ends elsewhere.
    let never = sim(&config(d.path(), ""), &extra);
    assert_ne!(never["checksum"], v["checksum"], "replanning made no difference");
}

/// The paper's claim, on the baseline: after the 30 % of a formed swarm
/// nearest its centre are killed, a planner that never replans leaves their
/// goals empty (a hole, and survivors on a plan made for more robots), while
/// one that notices replans and the shape is covered again (same seed, same
/// kill). A random 30 % leaves holes so small that neighbours still cover
/// them at this density: the centre makes the difference plain.
#[test]
fn after_a_kill_only_replanning_recovers_the_coverage() {
    let d = scratch();
    let sc = kill_scenario(d.path(), 8.0, 30, "centroid");
    let extra = ["--duration", "16", "--scenario", sc.to_str().unwrap()];
    let never = sim(&config(d.path(), ""), &extra);
    let on_detect = sim(&config(d.path(), "\n[assignment]\nreassign = \"on-detect\"\n"), &extra);
    let (n, o) = (never["coverage_rate"].as_f64().unwrap(), on_detect["coverage_rate"].as_f64().unwrap());
    assert!(o >= 0.85 && n < o - 0.1, "never {n}, on-detect {o}");
    assert_eq!((never["planner"]["replans"].as_u64(), on_detect["planner"]["replans"].as_u64()), (Some(0), Some(1)));
}

/// Bad `[assignment]` input through the binary: exit 2, its line and
/// column, what to do (every case is in the config unit tests).
#[test]
fn bad_assignment_configs_exit_2_naming_the_place() {
    let d = scratch();
    let c = config(d.path(), "\n[assignment]\nevery_s = 1.0\n");
    let s = c.to_str().unwrap();
    rejects(&["sim", s], &format!("{s}:17:1"), "unknown field `every_s`");
    let c = config(d.path(), "\n[assignment]\ndetect_s = -1.0\n");
    rejects(&["run", c.to_str().unwrap()], &format!("{}:17:12", c.display()), "finite number >= 0");
    let c = config(d.path(), "");
    let text = std::fs::read_to_string(&c).unwrap().replace("robots = 32", "robots = 140");
    std::fs::write(&c, text).unwrap();
    rejects(&["sim", c.to_str().unwrap()], &format!("{}:2:10", c.display()), "use at most 132 robots");
    let c = config(d.path(), "");
    let text = std::fs::read_to_string(&c).unwrap().replace("\"assignment\"", "\"mean-shift\"");
    std::fs::write(&c, format!("{text}\n[assignment]\nreassign = \"on-detect\"\n")).unwrap();
    rejects(&["sim", c.to_str().unwrap()], &format!("{}:17:12", c.display()), "needs `run.behaviour = \"assignment\"`");
}

/// The shipped study's 30 % kill, on 30 robots of its letter G, in lockstep:
/// the same bits as `swarm sim`, and so the same per-event figures, for the
/// identity-less law and for the assignment baseline that replans.
#[test]
fn a_study_scenario_in_lockstep_equals_sim_with_its_event_figures() {
    let studies = common::repo().join("configs/studies");
    let sc = studies.join("kill-30.toml");
    for cfg in ["letter-g.toml", "letter-g-reassign.toml"] {
        let cfg = studies.join(cfg);
        let extra = ["--robots", "30", "--duration", "14", "--scenario", sc.to_str().unwrap()];
        let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--mode", "lockstep"];
        args.extend_from_slice(&extra);
        let v = json(&Supervisor::spawn(&args).wait());
        assert_eq!((v["deadline_misses"].as_u64(), v["processes_alive_at_end"].as_u64()), (Some(0), Some(0)), "{v}");
        let s = sim(&cfg, &extra);
        assert_eq!(v["checksum"], s["checksum"], "{}: run and sim differ", cfg.display());
        for key in ["before", "effect_s", "dip", "recovered", "recovery_s", "targets"] {
            assert_eq!(v["events"][0][key], s["events"][0][key], "{}: {key}", cfg.display());
        }
    }
}
