//! End-to-end tests of `swarm run`: parity with `swarm sim`, teardown, and a
//! swarm that survives its own robots. Every run gets its own namespace from
//! the supervisor; a guard kills the supervisor (its children follow it by
//! parent-death signal) and removes the namespace even when a test fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

mod common;
use common::{
    alive, children_of, kill_run, namespace_leftovers, rejects, remove_namespace, repo, swarm, ticking, wait_for,
    wait_until,
};

/// A paper config made test-friendly: absolute shape paths and a lockstep
/// deadline generous enough for a loaded CI machine (parity needs no misses).
fn config(name: &str, extra: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("configs/paper").join(name)).unwrap();
    let shapes = repo().join("configs/shapes");
    let text = text.replace("\"../shapes", &format!("\"{}", shapes.display()));
    let path = dir.path().join(name);
    std::fs::write(&path, format!("{text}\n[runtime]\ndeadline_ms = 5000.0\n{extra}")).unwrap();
    (dir, path)
}

/// Kills a supervisor and removes what its run may have left when dropped.
struct Supervisor {
    child: Option<Child>,
}

impl Supervisor {
    fn spawn(args: &[&str]) -> Supervisor {
        let child = swarm().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("swarm runs");
        Supervisor { child: Some(child) }
    }

    fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    fn wait(mut self) -> Output {
        self.child.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            kill_run(&mut c);
        }
    }
}

fn json(o: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {err}", o.status);
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_else(|e| panic!("{e}: {err}"))
}

/// The JSON a run printed, whatever its exit code.
fn json_of(o: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&o.stderr);
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_else(|e| panic!("{e}: {err}"))
}

fn run_json(args: &[&str]) -> (serde_json::Value, u32) {
    let sup = Supervisor::spawn(args);
    let pid = sup.pid();
    let out = sup.wait();
    remove_namespace(pid);
    (json(&out), pid)
}

fn sim_json(cfg: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["sim", cfg.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    json(&swarm().args(&args).output().unwrap())
}

fn sim_checksum(cfg: &Path, extra: &[&str]) -> String {
    sim_json(cfg, extra)["checksum"].as_str().unwrap().to_string()
}

/// 16 robots for 3 s: a parity case that runs in a moment.
const SMALL: [&str; 4] = ["--duration", "3", "--robots", "16"];

/// `swarm run` of `cfg` (`SMALL`) ends clean, without misses, with `swarm
/// sim`'s checksum; returns it. `what` names the case in failures.
fn run_matches_sim(cfg: &Path, what: &str) -> String {
    let (v, pid) = run_json(&[&["run", cfg.to_str().unwrap(), "--json"][..], &SMALL[..]].concat());
    assert_eq!(v["deadline_misses"], 0, "{what}: {v}");
    assert_clean(&v, pid);
    let sim = sim_checksum(cfg, &SMALL);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "{what}: run and sim differ");
    sim
}

fn assert_clean(v: &serde_json::Value, pid: u32) {
    assert_eq!(v["processes_alive_at_end"], 0, "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
    assert!(namespace_leftovers(pid).is_empty(), "{:?}", namespace_leftovers(pid));
}

/// Lockstep with no deadline misses is bit-identical to the in-process
/// executor: the same checksum, for a stationary case and one with informed
/// robots following a reference through shape changes.
#[test]
fn run_and_sim_agree_to_the_bit() {
    for (name, duration, robots) in [("triangle.toml", "3", "32"), ("tie.toml", "21", "24")] {
        let (_d, cfg) = config(name, "");
        let c = cfg.to_str().unwrap();
        let (v, pid) = run_json(&["run", c, "--json", "--duration", duration, "--robots", robots]);
        assert_eq!(v["deadline_misses"], 0, "{name}: {v}");
        assert_eq!(v["mode"], "lockstep");
        assert_eq!(v["supervisor_sched"], "normal (lockstep)");
        assert_eq!(v["processes_spawned"].as_u64(), Some(robots.parse::<u64>().unwrap() + 1));
        assert_clean(&v, pid);
        let sim = sim_json(&cfg, &["--duration", duration, "--robots", robots]);
        assert_eq!(v["checksum"], sim["checksum"], "{name}: run and sim differ");
        // The observer ran on its own thread and saw every frame: the
        // figures are sim's.
        assert_eq!((v["observer"].as_str(), v["observer_frames_dropped"].as_u64()), (Some("thread"), Some(0)));
        for k in ["convergence_time_s", "entering_rate", "coverage_rate", "uniformity", "min_distance_m"] {
            assert_eq!(v[k], sim[k], "{name}: {k}");
        }
        for k in ["collisions", "negotiation_error_m", "negotiation_settled_s", "negotiation_error_late_max_m"] {
            assert_eq!(v[k], sim[k], "{name}: {k}");
        }
        for k in ["p50", "p99", "p999", "max"] {
            assert!(v["tick_latency_us"][k].as_f64().unwrap() > 0.0, "{v}");
        }
        // Every robot-tick is measured on every hop.
        let (ticks, n) = (v["ticks"].as_u64().unwrap(), robots.parse::<u64>().unwrap());
        for hop in ["sense_to_wake", "compute", "command_to_physics", "loop", "tick"] {
            let h = &v["latency_us"][hop];
            let want = if hop == "tick" { ticks } else { ticks * n };
            assert_eq!(h["count"].as_u64(), Some(want), "{hop}: {h}");
            assert!(h["max"].as_f64().unwrap() > 0.0, "{hop}: {h}");
        }
        assert_eq!(v["latency_us"]["jitter"]["count"], 0, "no jitter in lockstep");
        assert!(v["worst_robot"]["slot"].as_u64().unwrap() < n);
        // What a robot costs physics: its tick thread's CPU over the loop,
        // per robot-tick, and every thread's CPU by name.
        let (cpu, per) = (v["loop_cpu_s"].as_f64().unwrap(), v["cpu_us_per_robot_tick"].as_f64().unwrap());
        assert!(cpu > 0.0 && per > 0.0, "{v}");
        assert!((per - cpu * 1e6 / (ticks * n) as f64).abs() <= 1e-6 * per, "{per} µs vs {cpu} s over {ticks} x {n}");
        // /proc counts in clock ticks (10 ms): the thread has at least the loop's CPU, less one tick.
        assert!(v["threads_cpu_s"]["swarm-physics"].as_f64().unwrap() >= cpu - 0.011, "{}", v["threads_cpu_s"]);
    }
}

/// `[formation] explore = true` (and its gain) reaches every robot process
/// through its spec: `swarm run` agents explore exactly as `swarm sim` does.
#[test]
fn run_and_sim_agree_with_exploration() {
    let (_d, cfg) = config("triangle.toml", "");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains("[formation]\n"), "triangle.toml has a [formation] section");
    std::fs::write(&cfg, text.replacen("[formation]\n", "[formation]\nexplore = true\nexplore_gain = 21.5\n", 1))
        .unwrap();
    let sim = run_matches_sim(&cfg, "exploration");
    let plain = sim_checksum(&config("triangle.toml", "").1, &SMALL);
    assert_ne!(sim, plain, "exploration made no difference");
}

/// `[run] behaviour = "mean-shift"` and its `[mean_shift]` gains reach every
/// robot process through its spec: the agents run the mean-shift brain
/// exactly as `swarm sim` does (the shipped letter G case, scaled down).
#[test]
fn run_and_sim_agree_with_mean_shift() {
    let (_d, cfg) = config("letter-g-mean-shift.toml", "");
    let authors = run_matches_sim(&cfg, "mean-shift");
    let (_d2, tuned) = config("letter-g-mean-shift.toml", "[mean_shift]\nexplore_gain = 12.5\nconsensus_gain = 0.5\n");
    assert_ne!(run_matches_sim(&tuned, "mean-shift, tuned"), authors, "the gains made no difference");
    let identity_less = sim_checksum(&config("letter-g.toml", "").1, &SMALL);
    assert_ne!(authors, identity_less, "the behaviour made no difference");
}

/// A common start (`[init] interpretation = "common"`) reaches every robot
/// process through its spec, to the bit: the default (the initial cluster's
/// centroid, not a short decimal) and a given place.
#[test]
fn run_and_sim_agree_from_a_common_start() {
    for init in ["interpretation = \"common\"\n", "interpretation = \"common\"\nshape_at = [0.3, -1.7]\n"] {
        let (_d, cfg) = config("triangle.toml", &format!("[init]\n{init}"));
        let sim = run_matches_sim(&cfg, init);
        let own = sim_checksum(&config("triangle.toml", "").1, &SMALL);
        assert_ne!(sim, own, "{init}: the common start made no difference");
    }
}

#[test]
fn a_crashing_robot_is_noticed_and_the_run_goes_on() {
    let (_d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let (v, pid) = run_json(&["run", c, "--json", "--duration", "3", "--robots", "12", "--misbehave", "4:crash@50"]);
    assert_eq!(v["robots_lost"], 1, "{v}");
    assert_eq!(v["robots"], 11, "{v}");
    assert_eq!(v["ticks"], 300, "{v}");
    assert_clean(&v, pid);
}

#[test]
fn a_nan_sending_robot_is_neutralised() {
    let (_d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let (v, pid) = run_json(&["run", c, "--json", "--duration", "2", "--robots", "10", "--misbehave", "2:nan@10"]);
    assert_eq!(v["invalid_commands"], 190, "one per tick from tick 10: {v}");
    assert_eq!(v["robots"], 10);
    assert!(v["min_distance_m"].as_f64().unwrap().is_finite());
    assert_clean(&v, pid);
}

#[test]
fn a_hanging_robot_costs_deadlines_not_the_run() {
    let (_d, cfg) = config("triangle.toml", "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("deadline_ms = 5000.0", "deadline_ms = 20.0");
    std::fs::write(&cfg, text).unwrap();
    let c = cfg.to_str().unwrap();
    let (v, pid) = run_json(&["run", c, "--json", "--duration", "1", "--robots", "8", "--misbehave", "1:hang@60"]);
    assert!(v["deadline_misses"].as_u64().unwrap() >= 40, "{v}");
    assert_eq!(v["ticks"], 100);
    assert_clean(&v, pid);
}

/// A physics process that stalls (here SIGSTOP for 300 ms) slips the
/// realtime schedule (the schedule's own arithmetic is unit-tested in
/// swarm-physics without a clock); here the whole run: the slip is reported,
/// every tick runs, and every robot-tick is either measured or a miss.
#[test]
fn a_stalled_physics_slips_the_realtime_schedule() {
    let (d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let n = 8u64;
    let out = d.path().join("run");
    let o = out.to_str().unwrap();
    let sup =
        Supervisor::spawn(&["run", c, "--json", "--mode", "realtime", "--duration", "3", "--robots", "8", "--out", o]);
    let pid = sup.pid();
    let comm = |p: &u32| std::fs::read_to_string(format!("/proc/{p}/comm")).unwrap_or_default();
    let physics = wait_for("physics", || children_of(pid).into_iter().find(|p| comm(p).trim() == "swarm-physics"));
    // The stall falls in the ticks, not in the start.
    wait_until("the run's first ticks", || ticking(&out));
    Command::new("kill").args(["-STOP", &physics.to_string()]).status().unwrap();
    // The stall itself: how long physics is stopped, not a wait for anything.
    std::thread::sleep(Duration::from_millis(300));
    Command::new("kill").args(["-CONT", &physics.to_string()]).status().unwrap();
    let out = sup.wait();
    remove_namespace(pid);
    let v = json(&out);
    assert_eq!(v["mode"], "realtime");
    // Raised where permitted (this suite may run without CAP_SYS_NICE).
    let sched = v["supervisor_sched"].as_str().unwrap();
    assert!(sched == "nice -10" || sched.starts_with("normal (nice -10 refused"), "{sched}");
    assert_eq!(v["ticks"], 300, "{v}");
    assert!(v["overruns"].as_u64().unwrap() >= 1, "{v}");
    assert!(v["slip_s"].as_f64().unwrap() >= 0.25, "{v}");
    let misses = v["deadline_misses"].as_u64().unwrap();
    assert_eq!(v["latency_us"]["loop"]["count"].as_u64().unwrap() + misses, 300 * n, "{v}");
    assert_eq!(v["latency_us"]["jitter"]["count"], 300, "{v}");
    assert_eq!(v["latency_us"]["command_to_physics"]["count"], 0, "realtime reads commands at the deadline");
    assert_clean(&v, pid);
}

/// SIGKILL of the supervisor: every robot and the physics process die with
/// it, and the next run removes the dead run's namespace.
#[test]
fn supervisor_sigkill_leaves_no_orphans() {
    let (_d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let mut sup = Supervisor::spawn(&["run", c, "--json", "--duration", "600", "--robots", "8"]);
    let pid = sup.pid();
    // Wait until the swarm is up: physics plus 8 robots, in their namespace.
    let kids = wait_for("physics and 8 robots", || Some(children_of(pid)).filter(|k| k.len() >= 9));
    wait_until("the run's namespace", || !namespace_leftovers(pid).is_empty());
    let mut child = sup.child.take().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    common::wait_gone(&kids);
    let orphans: Vec<u32> = kids.iter().copied().filter(|k| alive(*k)).collect();
    for o in &orphans {
        let _ = Command::new("kill").args(["-9", &o.to_string()]).status();
    }
    assert!(orphans.is_empty(), "orphans left: {orphans:?}");
    // The dead run left its namespace; the next run removes it.
    let (v, next) = run_json(&["run", c, "--json", "--duration", "0.2", "--robots", "2"]);
    assert_clean(&v, next);
    let left = namespace_leftovers(pid);
    remove_namespace(pid);
    assert!(left.is_empty(), "not cleaned: {left:?}");
}

/// A run of 6 robots for 600 s simulated, once it ticks (a signal during
/// the start is `sigint_during_startup_stops_in_order`): its folder (keep
/// it), the supervisor.
fn ticking_run() -> (tempfile::TempDir, Supervisor) {
    let (d, cfg) = config("triangle.toml", "");
    let run = d.path().join("run");
    let o = run.to_str().unwrap();
    let sup =
        Supervisor::spawn(&["run", cfg.to_str().unwrap(), "--json", "--duration", "600", "--robots", "6", "--out", o]);
    wait_until("the run's first ticks", || ticking(&run));
    (d, sup)
}

/// A signalled run's end: exit `code` and its summary on stdout.
fn summary_of_stopped(sup: Supervisor, code: i32) -> serde_json::Value {
    let out = sup.wait();
    assert_eq!(out.status.code(), Some(code), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("summary on stdout")
}

/// [`ticking_run`] sent `sig` (`-INT`, `-TERM`), at the supervisor or at
/// physics (`to_physics`): it stops in order, the summary printed, exit
/// `code` (130, 143).
fn stops_in_order_on(sig: &str, code: i32, to_physics: bool) {
    let (_d, sup) = ticking_run();
    let pid = sup.pid();
    let to = if to_physics { physics_of(pid) } else { pid };
    Command::new("kill").args([sig, &to.to_string()]).status().unwrap();
    let v = summary_of_stopped(sup, code);
    assert!(v["ticks"].as_u64().unwrap() > 0 && v["ticks"].as_u64().unwrap() < 60000, "{v}");
    assert_eq!(v["stopped_by_signal"], code - 128, "{v}");
    assert_clean(&v, pid);
}

/// SIGINT or SIGTERM: an orderly stop, the summary still printed, exit 130 or 143.
#[test]
fn signals_stop_the_run_in_order() {
    stops_in_order_on("-INT", 130, false);
    stops_in_order_on("-TERM", 143, false);
}

/// The supervisor's child named swarm-physics, once it is there.
fn physics_of(supervisor: u32) -> u32 {
    wait_for("the physics process", || {
        children_of(supervisor)
            .into_iter()
            .find(|&c| std::fs::read_to_string(format!("/proc/{c}/comm")).is_ok_and(|n| n.trim() == "swarm-physics"))
    })
}

/// A SIGTERM or SIGINT sent to physics, not to the supervisor, stops the run
/// as one sent to the supervisor does: physics' report, the summary, exit
/// 128 + the signal (it used to end physics on the spot: exit 1, no report).
#[test]
fn a_signal_to_physics_stops_the_run_in_order() {
    stops_in_order_on("-TERM", 143, true);
    stops_in_order_on("-INT", 130, true);
}

/// SIGTERM to the supervisor while physics is stopped (SIGSTOP): physics is
/// continued to hear the stop, and the run ends in order with its summary
/// (it used to hang for good: physics never read the stop).
#[test]
fn sigterm_while_physics_is_stopped_ends_the_run_in_order() {
    let (_d, sup) = ticking_run();
    let pid = sup.pid();
    let physics = physics_of(pid);
    Command::new("kill").args(["-STOP", &physics.to_string()]).status().unwrap();
    wait_until("physics stopped", || {
        std::fs::read_to_string(format!("/proc/{physics}/stat"))
            .is_ok_and(|s| s.rsplit_once(')').is_some_and(|(_, rest)| rest.trim_start().starts_with('T')))
    });
    Command::new("kill").args(["-TERM", &pid.to_string()]).status().unwrap();
    let v = summary_of_stopped(sup, 143);
    assert_eq!(v["stopped_by_signal"], 15, "{v}");
    assert_clean(&v, pid);
}

#[test]
fn bad_input_to_run_exits_2_before_anything_starts() {
    let (_d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    // Too many robots for the services.
    let out = swarm().args(["run", c, "--robots", "5000"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("2000"), "{}", String::from_utf8_lossy(&out.stderr));
    // max_robots below the robot count names the key.
    let (_e, small) = config("triangle.toml", "max_robots = 4\n");
    let out = swarm().args(["run", small.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("runtime.max_robots"));
    // The agent binary missing: swarm copied where no swarm-agent is.
    let dir = tempfile::tempdir().unwrap();
    let lone = dir.path().join("swarm");
    std::fs::copy(env!("CARGO_BIN_EXE_swarm"), &lone).unwrap();
    let out = Command::new(&lone).args(["run", c]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("agent binary not found") && err.contains(&dir.path().display().to_string()), "{err}");
    // Misbehaviour flags are checked too.
    let out = swarm().args(["run", c, "--misbehave", "x"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// `runtime.wake` takes `socket` or `semaphore`; anything else exits 2 at
/// the key's place, before anything starts.
#[test]
fn a_bad_wake_exits_2_at_its_place() {
    let (_d, cfg) = config("triangle.toml", "wake = \"pigeon\"\n");
    let line = std::fs::read_to_string(&cfg).unwrap().lines().count();
    let place = format!("{}:{line}:8", cfg.display());
    rejects(&["run", cfg.to_str().unwrap()], &place, "unknown variant `pigeon`, expected `socket` or `semaphore`");
}

/// Robots woken by semaphore: lockstep still ends with `swarm sim`'s
/// checksum (and the socket's), and a robot killed mid-run and one
/// restarted leave nothing behind: both nodes of each dead process (its
/// own and its semaphore wake-up's) are removed by their ids, with no scan,
/// and the restarted robot takes its slot's one listener place again.
#[test]
fn robots_woken_by_semaphore_match_sim_and_a_killed_one_leaves_nothing() {
    let (d, cfg) = config("triangle.toml", "wake = \"semaphore\"\n");
    let sc = scenario(
        d.path(),
        "[[event]]\nat = 1.0\naction = \"kill\"\ncount = 1\n[[event]]\nat = 2.0\naction = \"restart\"\ncount = 1\n",
    );
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let args = ["--robots", "8", "--duration", "3", "--scenario", s];
    let (v, pid) = run_json(&[&["run", c, "--json"][..], &args[..]].concat());
    assert_clean(&v, pid);
    assert_eq!(v["deadline_misses"], 0, "{v}");
    assert_eq!(v["robots_lost"], 0, "{v}");
    let m = &v["membership"];
    assert!(
        m["nodes_cleaned_by_id"].as_u64().unwrap() >= 2,
        "the killed and the restarted robot, each by its ids: {v}"
    );
    assert_eq!(m["node_scans"], 0, "{v}");
    assert_eq!(v["robots"], 7, "8 - 1 killed; the restarted one is back: {v}");
    let sim = sim_checksum(&cfg, &args);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ");
    let (_e, socket) = config("triangle.toml", "wake = \"socket\"\n");
    let (w, pid) = run_json(&[&["run", socket.to_str().unwrap(), "--json"][..], &args[..]].concat());
    assert_clean(&w, pid);
    assert_eq!(w["checksum"], v["checksum"], "the wake-up changes no bit");
}

/// Writes a scenario next to a test config.
fn scenario(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A shape drawn during the run reaches every robot process (those that
/// join after it too): lockstep `swarm run` ends with `swarm sim`'s bits.
#[test]
fn a_drawn_shape_reaches_every_robot_process_and_matches_sim() {
    let (d, cfg) = config("triangle.toml", "max_robots = 12\n");
    let sc = repo().join("tests/scenarios/drawn-shape.toml");
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let out = d.path().join("run");
    let args = ["run", c, "--json", "--robots", "8", "--duration", "4", "--scenario", s, "--out"];
    let (v, pid) = run_json(&[&args[..], &[out.to_str().unwrap()]].concat());
    assert_clean(&v, pid);
    assert_eq!(v["deadline_misses"], 0, "{v}");
    let csv = std::fs::read_to_string(out.join("events.csv")).unwrap();
    assert!(csv.contains("shape_start") && !csv.contains("ignored"), "{csv}");
    let sim = sim_checksum(&cfg, &["--robots", "8", "--duration", "4", "--scenario", s]);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ: a robot did not learn the drawn shape");
}

/// Every scenario action on a small swarm with real processes: a robot
/// joins, is SIGKILLed (gone, or left inert), SIGSTOPped, restarted, has its
/// links and fix disturbed, is cut off, leaves; and since every action is
/// applied at a tick boundary in lockstep, `swarm sim` (which emulates the
/// process faults) ends with the same bits.
#[test]
fn each_scenario_action_runs_with_processes_and_matches_sim() {
    let (d, cfg) = config("triangle.toml", "max_robots = 12\n");
    let sc = repo().join("tests/scenarios/each-action.toml");
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let out = d.path().join("run");
    let args = ["run", c, "--json", "--robots", "8", "--duration", "6", "--scenario", s, "--out"];
    let (v, pid) = run_json(&[&args[..], &[out.to_str().unwrap()]].concat());
    assert_clean(&v, pid);
    assert_eq!(v["deadline_misses"], 0, "{v}");
    assert_eq!(v["robots_lost"], 0, "scenario kills are not losses: {v}");
    assert_eq!((v["robots_added"].as_u64(), v["robots_killed"].as_u64()), (Some(2), Some(3)), "{v}");
    // 8 robots, 2 added, 1 restarted; plus physics and the standby pool.
    assert_eq!(v["robot_processes"], 11, "{v}");
    assert!(v["processes_spawned"].as_u64().unwrap() > 12, "{v}");
    assert_eq!(v["robots"], 7, "8 + 2 - 2 killed (one inert) - 1 removed");
    assert!((v["duration_s"].as_f64().unwrap() - 5.0).abs() < 1e-9, "stopped at 5 s: {v}");
    let events = v["events"].as_array().unwrap();
    let actions: Vec<&str> = events.iter().map(|e| e["action"].as_str().unwrap()).collect();
    assert_eq!(actions, ["add", "kill", "kill", "freeze", "restart", "link", "noise", "partition", "remove", "stop"]);
    for e in events {
        let process = ["kill", "freeze", "restart", "remove"].contains(&e["action"].as_str().unwrap());
        // Detection is measured for process faults: the supervisor learnt of it.
        assert_eq!(e["detection_s"].as_f64().is_some_and(|d| d > 0.0), process, "{e}");
    }
    let m = &v["membership"];
    assert_eq!(m["join_us"]["count"], 2, "{m}");
    assert_eq!(m["kill_cleanup_us"]["count"], 3, "two kills and a restart, each a SIGKILL: {m}");
    // Loop latency is split by event window: every measured loop is in or out.
    let w = &v["event_windows"];
    let count = |h: &serde_json::Value| h["count"].as_u64().unwrap();
    assert_eq!(count(&w["during_us"]) + count(&w["outside_us"]), count(&v["latency_us"]["loop"]), "{w}");
    for h in [&w["during_us"], &w["outside_us"], &events[1]["loop_us"]] {
        assert!(count(h) > 0 && h["max"].as_f64().unwrap() > 0.0, "{h}");
    }
    let csv = std::fs::read_to_string(out.join("events.csv")).unwrap();
    assert!(csv.contains("freeze_end") && csv.contains("kill_start"), "{csv}");
    let sim = sim_checksum(&cfg, &["--robots", "8", "--duration", "6", "--scenario", s]);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ");
}

/// Parity under a scenario: deterministic actions (robots
/// added, the shape switched, the reference changed, seeded link faults)
/// prints the same checksum under `swarm run` and `swarm sim`.
#[test]
fn a_deterministic_scenario_runs_bit_identical_to_sim() {
    let (d, cfg) = config("tie.toml", "max_robots = 40\n");
    let sc = scenario(
        d.path(),
        r#"
seed = 9
[[event]]
at = 1.0
action = "add"
count = 4
place = "edge"
[[event]]
at = 1.5
action = "link"
percent = 50
drop = 0.2
delay = 3
jitter = 2
duplicate = 0.05
duration = 2.0
[[event]]
at = 2.0
action = "shape"
shape = 1
[[event]]
at = 3.0
action = "reference"
trajectory = { kind = "linear", position = [1.0, 0.0], velocity = [0.2, 0.1] }
[[event]]
at = 3.5
action = "add"
count = 2
place = [0.0, 0.0]
"#,
    );
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let (v, pid) = run_json(&["run", c, "--json", "--robots", "24", "--duration", "5", "--scenario", s]);
    assert_clean(&v, pid);
    assert_eq!(v["deadline_misses"], 0, "{v}");
    assert_eq!(v["robots"], 30, "{v}");
    let sim = sim_checksum(&cfg, &["--robots", "24", "--duration", "5", "--scenario", s]);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ");
}

#[test]
fn a_bad_scenario_stops_run_before_anything_starts() {
    let (d, cfg) = config("triangle.toml", "max_robots = 34\n");
    let c = cfg.to_str().unwrap();
    for (text, line, what) in [
        ("[[event]]\nat = 1.0\naction = \"dance\"\n", ":3:", "unknown variant"),
        ("[[event]]\nat = 1.0\naction = \"add\"\ncount = 5\n", ":4:", "maximum"),
        ("[[event]]\nat = 1.0\naction = \"freeze\"\ninert = true\nduration = 1.0\n", ":4:", "inert"),
    ] {
        let s = scenario(d.path(), text);
        let out = swarm().args(["run", c, "--scenario", s.to_str().unwrap()]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("scenario.toml") && err.contains(line) && err.contains(what), "{err}");
    }
}

/// A restart when every slot is taken (`max_robots` defaults to `robots`):
/// the new process registers beside its dead, not yet cleaned, predecessor,
/// and the run stays `swarm sim`'s twin. (Found by review: 4 runs in 10 lost
/// the robot when the command topic had no room for both.)
#[test]
fn a_restart_with_no_spare_slot_keeps_the_robot() {
    let (d, cfg) = config("triangle.toml", "");
    let sc = scenario(d.path(), "seed = 5\n[[event]]\nat = 1.0\naction = \"restart\"\ncount = 1\n");
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let sim = sim_checksum(&cfg, &["--robots", "8", "--duration", "2", "--scenario", s]);
    for _ in 0..5 {
        let (v, pid) = run_json(&["run", c, "--json", "--robots", "8", "--duration", "2", "--scenario", s]);
        assert_clean(&v, pid);
        assert_eq!(v["robots_lost"], 0, "{v}");
        assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ");
    }
}

/// Two events of one tick pick the same robot (an inert kill, then a
/// restart; two kills): the second finds it gone and does nothing, in both
/// executors alike, and no process is left waiting for a stop.
#[test]
fn events_of_one_tick_do_not_act_twice_on_a_robot() {
    let (d, cfg) = config("triangle.toml", "max_robots = 12\n");
    let sc = scenario(
        d.path(),
        "seed = 5\n[[event]]\nat = 1.0\naction = \"kill\"\ncount = 1\ninert = true\nselect = \"centroid\"\n\
         [[event]]\nat = 1.0\naction = \"restart\"\ncount = 1\nselect = \"centroid\"\n\
         [[event]]\nat = 1.5\naction = \"kill\"\ncount = 1\nselect = \"boundary\"\n\
         [[event]]\nat = 1.5\naction = \"kill\"\ncount = 1\nselect = \"boundary\"\n",
    );
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let (v, pid) = run_json(&["run", c, "--json", "--robots", "8", "--duration", "2", "--scenario", s]);
    assert_clean(&v, pid);
    // The restart and the second boundary kill found their robot gone.
    assert_eq!(v["robots_killed"], 2, "{v}");
    assert_eq!(v["robots"], 6, "{v}");
    let sim = sim_checksum(&cfg, &["--robots", "8", "--duration", "2", "--scenario", s]);
    assert_eq!(v["checksum"].as_str().unwrap(), sim, "run and sim differ");
}

/// SIGINT while the robots are still starting stops the run in order
/// (exit 130), like a SIGINT later on.
#[test]
fn sigint_during_startup_stops_in_order() {
    let (_d, cfg) = config("triangle.toml", "");
    let sup = Supervisor::spawn(&["run", cfg.to_str().unwrap(), "--json", "--robots", "30", "--duration", "5"]);
    let pid = sup.pid();
    // As soon as physics is up, before the 30 robots are (so this polls
    // often, not every 20 ms as `wait_until` does).
    let until = std::time::Instant::now() + common::HANG_GUARD;
    while children_of(pid).is_empty() {
        assert!(std::time::Instant::now() < until, "physics never started");
        std::thread::sleep(Duration::from_millis(1));
    }
    Command::new("kill").args(["-INT", &pid.to_string()]).status().unwrap();
    let out = sup.wait();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json_of(&out);
    assert_eq!(v["processes_alive_at_end"], 0, "{v}");
    assert!(namespace_leftovers(pid).is_empty(), "{:?}", namespace_leftovers(pid));
}

/// Physics' open descriptors, once it runs.
fn descriptors_of(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

/// A process's anonymous resident memory (its heap, not the shared memory
/// it maps), KiB.
fn anonymous_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("RssAnon:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// Churn (5 robots added and 5 killed every 0.1 s, realtime): physics drops
/// an ended robot's ports and latency histogram, and a scenario event's
/// histogram once its window closes, so neither its descriptors nor its heap
/// grow with the joins. (Each join takes a new slot; before, physics held
/// about 3 descriptors and the mappings of every ended robot to the run's
/// end, +30 % here, and some 250 KB of heap per event and 35 KB per robot
/// that ever ran, +17 MB here.)
#[test]
fn churn_grows_neither_physics_descriptors_nor_its_heap() {
    let (d, cfg) = config("triangle.toml", "max_robots = 600\n");
    let sc = scenario(
        d.path(),
        "[[event]]\nat = 0.5\naction = \"add\"\ncount = 5\nevery = 0.1\ntimes = 50\n\n\
         [[event]]\nat = 0.55\naction = \"kill\"\ncount = 5\nevery = 0.1\ntimes = 50\n",
    );
    let out = d.path().join("run");
    let (o, s) = (out.to_str().unwrap(), sc.to_str().unwrap());
    let args = ["run", cfg.to_str().unwrap(), "--json", "--mode", "realtime", "--duration", "6", "--robots", "8"];
    let sup = Supervisor::spawn(&[&args[..], &["--scenario", s, "--out", o]].concat());
    let physics = physics_of(sup.pid());
    wait_until("the run's first ticks", || ticking(&out));
    // The churn runs from 0.5 s to 5.5 s: one count early in it, one late.
    // Robots are joining and leaving at any moment, each with its own few
    // descriptors in physics: the fewest of five counts 0.1 s apart.
    let fewest = || (0..5).map(|_| (std::thread::sleep(Duration::from_millis(100)), descriptors_of(physics)).1).min();
    // Early is past the slots opened at the start (8 + 32: the 40th join
    // comes at 1.3 s), when each join opens its slot's ports.
    std::thread::sleep(Duration::from_millis(1800));
    let (early, early_kib) = (fewest().unwrap(), anonymous_kib(physics));
    std::thread::sleep(Duration::from_millis(2000));
    let (late, late_kib) = (fewest().unwrap(), anonymous_kib(physics));
    eprintln!("physics' descriptors {early} -> {late}, heap {early_kib} -> {late_kib} KiB");
    let o = sup.wait();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["robots_added"].as_u64().unwrap() >= 100, "{v}");
    // Joins past the slots opened at the start (8 + 32) get their ports.
    assert_eq!(v["robots_lost"], 0, "{v}");
    // About 125 joins come between the counts: a descriptor kept per ended
    // robot would add as many. The count itself moves between levels as
    // slots are opened ahead of the next joins (221, 233 and 241-249 seen,
    // early or late alike).
    assert!(late <= early + 40, "physics' descriptors grew from {early} to {late} with the churn");
    assert!(early_kib > 0, "no RssAnon in /proc/{physics}/status");
    assert!(late_kib <= early_kib + 4096, "physics' heap grew from {early_kib} to {late_kib} KiB with the churn");
}
