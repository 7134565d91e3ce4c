//! Robots written in Python (`python/swarm_robot`), run by `swarm run` as
//! one process each beside, or instead of, `swarm-agent`: their message
//! layouts are the Rust ones, the triangle forms with 32 of them, a mixed
//! swarm and a scenario's every action account for every process, a
//! program that is missing stops the run before anything starts, and a
//! Python robot that sends garbage is counted and contained. Python walkers
//! broadcasting under their own kind do not disturb the formation robots,
//! and a payload too long or without a kind is counted and dropped.
//!
//! The tests that run Python robots need `python3` with `iceoryx2==0.10.0`
//! and `numpy` (`.ci/run` installs them); without them they print
//! `skipped: ...` and check nothing, except on CI (CI=true), where that is a
//! failure. The robots run the working tree's package (PYTHONPATH=python/).

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};

mod common;
use common::{kill_run, remove_namespace, repo, skip_without_tool, stderr, swarm};

/// Whether this machine can run Python robots; prints why not.
fn python_ready(test: &str) -> bool {
    let out = Command::new("python3").args(["-c", "import iceoryx2, numpy"]).output();
    let why = match out {
        Err(e) => format!("no python3 ({e})"),
        Ok(o) if !o.status.success() => {
            format!("python3 lacks iceoryx2 or numpy: {}", String::from_utf8_lossy(&o.stderr).trim())
        }
        Ok(_) => return true,
    };
    skip_without_tool(test, &why, "`pip install iceoryx2==0.10.0 numpy ./python`");
    false
}

/// A shipped config made test-friendly (absolute shapes, a lockstep
/// deadline generous for a loaded machine), with `runtime` lines added.
fn config(name: &str, runtime: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("configs/paper").join(name)).unwrap();
    let text = text.replace("\"../shapes", &format!("\"{}", repo().join("configs/shapes").display()));
    let path = dir.path().join(name);
    std::fs::write(&path, format!("{text}\n[runtime]\ndeadline_ms = 5000.0\n{runtime}")).unwrap();
    (dir, path)
}

/// A `swarm` run of its own: killed with its process group, and its
/// namespace removed, however the test ends.
struct Run {
    child: Option<Child>,
}

impl Run {
    fn start(args: &[&str]) -> Run {
        let child = swarm()
            .args(args)
            .env("PYTHONPATH", repo().join("python"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("swarm runs");
        Run { child: Some(child) }
    }

    fn finish(mut self) -> Output {
        let child = self.child.take().unwrap();
        let pid = child.id();
        let out = child.wait_with_output().unwrap();
        remove_namespace(pid);
        out
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            kill_run(&mut c);
        }
    }
}

/// `swarm run ARGS --json`: its summary, after checking it ended clean.
fn run_json(args: &[&str]) -> serde_json::Value {
    let out = Run::start(&[args, &["--json"]].concat()).finish();
    let err = stderr(&out);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {err}"));
    assert_eq!(v["processes_alive_at_end"], 0, "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
    v
}

/// The size of a field's type, without a value of the struct.
fn field_size<T, F>(_: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

/// One line of `python3 python/swarm_robot/messages.py` for type `T`.
macro_rules! rust_layout {
    ($t:ty, $name:literal, $($field:tt as $pyname:literal),+) => {{
        use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
        let fields: Vec<String> = vec![$(format!(
            "{}:{}:{}",
            $pyname,
            std::mem::offset_of!($t, $field),
            field_size(|m: &$t| &m.$field)
        )),+];
        format!(
            "{} {} {} {} {}",
            $name,
            TypeDetail::new::<$t>(TypeVariant::FixedSize).type_name(),
            std::mem::size_of::<$t>(),
            std::mem::align_of::<$t>(),
            fields.join(" ")
        )
    }};
}

/// The ctypes mirrors in `python/swarm_robot/messages.py` have the Rust
/// messages' iceoryx2 type names, sizes, alignments and fields (names and
/// offsets): a Rust message that changes fails here, naming its field.
#[test]
fn python_messages_match_the_rust_layouts() {
    use swarm_core::message::{Command as Cmd, Neighbour, Payload, Reference};
    use swarm_transport::{CmdMsg, SenseHeader};
    let rust = [
        rust_layout!(Payload, "Payload", 0 as "words"),
        rust_layout!(Neighbour, "Neighbour", position as "position", velocity as "velocity", payload as "payload",
            kind as "kind", _pad as "_pad"),
        rust_layout!(Reference, "Reference", position as "position", velocity as "velocity", accel as "accel",
            heading as "heading", turn_rate as "turn_rate", turn_accel as "turn_accel"),
        rust_layout!(Cmd, "Command", accel as "accel", payload as "payload", kind as "kind", _pad as "_pad"),
        rust_layout!(SenseHeader, "SenseHeader", tick as "tick", time as "time", dt as "dt", sent_ns as "sent_ns",
            kind as "kind", robots as "robots", target as "target", informed as "informed", wake as "wake",
            has_goal as "has_goal", reference as "reference", position as "position", velocity as "velocity",
            goal as "goal"),
        rust_layout!(CmdMsg, "CmdMsg", tick as "tick", slot as "slot", kind as "kind", woke_ns as "woke_ns",
            sent_ns as "sent_ns", compute_ns as "compute_ns", command as "command", proof as "proof", pid as "pid",
            node as "node", wake_node as "wake_node"),
    ];
    // messages.py needs nothing but python3's ctypes.
    let out = match Command::new("python3").arg(repo().join("python/swarm_robot/messages.py")).output() {
        Ok(o) => o,
        Err(e) => {
            skip_without_tool(
                "python_messages_match_the_rust_layouts",
                &format!("no python3 ({e})"),
                "install python3",
            );
            return;
        }
    };
    assert!(out.status.success(), "{}", stderr(&out));
    let python: Vec<String> = String::from_utf8_lossy(&out.stdout).lines().map(str::to_string).collect();
    assert_eq!(python.len(), rust.len(), "{python:?}");
    for (r, p) in rust.iter().zip(&python) {
        assert_eq!(p, r, "python (left) and Rust (right) differ");
    }
    // The kinds' numbers, too.
    let text = std::fs::read_to_string(repo().join("python/swarm_robot/messages.py")).unwrap();
    use swarm_transport::{CmdKind, SenseKind};
    for (name, v) in [
        ("SENSE_TICK", u32::from(SenseKind::Tick)),
        ("SENSE_STOP", u32::from(SenseKind::Stop)),
        ("CMD_TICK", u32::from(CmdKind::Tick)),
        ("CMD_READY", u32::from(CmdKind::Ready)),
    ] {
        assert!(text.contains(&format!("\n{name} = {v}\n")), "{name} is not {v} in messages.py");
    }
    assert!(text.contains(&format!("PAYLOAD_WORDS = {}\n", swarm_core::PAYLOAD_WORDS)));
}

/// The Python package reads the activation line as `swarm_transport`
/// writes it (the robot's own seed included, handed to `make` as
/// `spec["seed"]`), and names kinds as `swarm_core::Kind::named` does, so
/// its formation robots and the Rust ones read each other.
#[test]
fn python_reads_its_seed_and_names_kinds_as_rust_does() {
    if !python_ready("python_reads_its_seed_and_names_kinds_as_rust_does") {
        return;
    }
    let me = swarm_transport::Activation {
        slot: 5,
        heading: -0.75,
        seed: swarm_transport::robot_seed(1, 5),
        token: 0xfeed_beef_dead_0001,
    };
    let code = format!(
        "import io\nfrom swarm_robot.agent import Activation\nfrom swarm_robot import formation, kind\n\
         a = Activation.read(io.StringIO({:?}))\nprint(a.slot, a.heading, a.seed, a.token)\n\
         print(formation.KIND, kind('swarm_robot/walker'), kind(''))",
        me.line()
    );
    let out = Command::new("python3").args(["-c", &code]).env("PYTHONPATH", repo().join("python")).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], format!("5 -0.75 {} {}", me.seed, me.token), "{text}");
    use swarm_core::Kind;
    let kinds = [swarm_shape::interpretation::KIND, Kind::named("swarm_robot/walker"), Kind::named("")];
    assert_eq!(lines[1], kinds.map(|k| k.get().to_string()).join(" "), "{text}");
}

/// The paper's triangle with 32 Python robots (`swarm_robot.formation`, a
/// numpy port of the law) forms as 32 `swarm-agent`s do: 100 % entering,
/// about when `swarm sim` converges. Bits differ (numpy sums in another
/// order), so the check is a tolerance, not a checksum.
#[test]
fn a_python_triangle_forms() {
    if !python_ready("a_python_triangle_forms") {
        return;
    }
    let (_d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let v = run_json(&["run", c, "--duration", "5", "--agent", "python3 -m swarm_robot formation"]);
    let sim = swarm().args(["sim", c, "--duration", "5", "--json", "--quiet"]).output().unwrap();
    let sim: serde_json::Value = serde_json::from_slice(&sim.stdout).unwrap();
    assert_eq!(v["programs"][0]["program"], "python3 -m swarm_robot formation", "{v}");
    assert_eq!(v["programs"][0]["robot_processes"], 32, "{v}");
    assert_eq!((v["robots_lost"].as_u64(), v["deadline_misses"].as_u64()), (Some(0), Some(0)), "{v}");
    assert_eq!(v["entering_rate"], 1.0, "{v}");
    let (conv, want) = (v["convergence_time_s"].as_f64().unwrap(), sim["convergence_time_s"].as_f64().unwrap());
    assert!((conv - want).abs() <= 0.3, "converged at {conv} s, swarm sim at {want} s");
    let coverage = v["coverage_rate"].as_f64().unwrap();
    assert!((coverage - sim["coverage_rate"].as_f64().unwrap()).abs() <= 0.05, "coverage {coverage}: {sim}");
    assert_eq!(v["invalid_commands"], 0, "{v}");
}

/// 28 `swarm-agent`s and 4 Python robots in one swarm
/// (`[[runtime.agents]]`): every process is accounted for, per program.
#[test]
fn a_mixed_swarm_accounts_for_every_process() {
    if !python_ready("a_mixed_swarm_accounts_for_every_process") {
        return;
    }
    let mix = "[[runtime.agents]]\nprogram = [\"python3\", \"-m\", \"swarm_robot.formation\"]\ncount = 4\n";
    let (_d, cfg) = config("triangle.toml", mix);
    let v = run_json(&["run", cfg.to_str().unwrap(), "--duration", "2"]);
    let programs = v["programs"].as_array().unwrap();
    let count = |i: usize, k: &str| programs[i][k].as_u64().unwrap();
    assert_eq!(programs[0]["program"], "python3 -m swarm_robot.formation", "{v}");
    assert_eq!(programs[1]["program"], "swarm-agent", "{v}");
    assert_eq!((count(0, "robots_at_start"), count(0, "robot_processes")), (4, 4), "{v}");
    assert_eq!((count(1, "robots_at_start"), count(1, "robot_processes")), (28, 28), "{v}");
    assert_eq!((v["robots"].as_u64(), v["robots_lost"].as_u64()), (Some(32), Some(0)), "{v}");
    assert_eq!(v["processes_spawned"], 33, "{v}");
    assert_eq!(v["deadline_misses"], 0, "{v}");
}

/// 4 Python walkers (`swarm_robot.walker`) among 28 formation robots
/// broadcast how many robots they sense, under their own kind: the formation
/// robots negotiate as well as 32 formation robots alone do (`swarm sim` of
/// the same config; within 0.2 m, the bar). The same walkers sending
/// the same words as interpretations (`--kind swarm/interpretation`) ruin the
/// negotiation (measured before kinds existed: 4.96 m against 0.0017 m), so
/// their words do reach the formation robots, and the kind alone keeps them
/// out.
#[test]
fn a_mixed_swarm_with_walkers_forms_as_the_formation_robots_alone() {
    if !python_ready("a_mixed_swarm_with_walkers_forms_as_the_formation_robots_alone") {
        return;
    }
    let walkers = |kind: &str| {
        format!("[[runtime.agents]]\nprogram = [\"python3\", \"-m\", \"swarm_robot.walker\"{kind}]\ncount = 4\n")
    };
    let error = |v: &serde_json::Value| v["negotiation_error_m"].as_f64().unwrap_or(f64::INFINITY);
    let (_d, cfg) = config("triangle.toml", &walkers(""));
    let c = cfg.to_str().unwrap();
    let mixed = run_json(&["run", c, "--duration", "10"]);
    let alone = swarm().args(["sim", c, "--duration", "10", "--json", "-q"]).output().unwrap();
    let alone: serde_json::Value = serde_json::from_slice(&alone.stdout).unwrap();
    assert_eq!(mixed["programs"][0]["robot_processes"], 4, "{mixed}");
    assert_eq!((mixed["invalid_commands"].as_u64(), mixed["robots_lost"].as_u64()), (Some(0), Some(0)), "{mixed}");
    let (got, want) = (error(&mixed), error(&alone));
    assert!(got <= want + 0.2, "mixed swarm: negotiation error {got} m, the formation robots alone {want} m: {mixed}");
    // The walkers are no part of the shape: entering judges the 28 alone.
    assert_eq!((mixed["shape_robots"].as_u64(), alone["shape_robots"].as_u64()), (Some(28), Some(32)), "{mixed}");
    let (_e, cfg) = config("triangle.toml", &walkers(", \"--kind\", \"swarm/interpretation\""));
    let posing = run_json(&["run", cfg.to_str().unwrap(), "--duration", "10"]);
    assert!(error(&posing) > want + 1.0, "walkers posing as interpretations: {} m: {posing}", error(&posing));
}

/// Walkers alone: no robot's law broadcasts interpretations, so the shape
/// metrics judge nobody (`shape_robots` 0), and the text summary says they do
/// not apply rather than give an entering rate of a shape nobody forms.
#[test]
fn a_swarm_of_walkers_alone_is_judged_by_no_shape() {
    if !python_ready("a_swarm_of_walkers_alone_is_judged_by_no_shape") {
        return;
    }
    let (_d, cfg) = config("triangle.toml", "agent = [\"python3\", \"-m\", \"swarm_robot.walker\"]\n");
    let c = cfg.to_str().unwrap();
    let v = run_json(&["run", c, "--robots", "4", "--duration", "1"]);
    assert_eq!((v["shape_robots"].as_u64(), v["robots"].as_u64()), (Some(0), Some(4)), "{v}");
    let out = Run::start(&["run", c, "--robots", "4", "--duration", "1"]).finish();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("do not apply") && !text.contains("entering rate"), "{text}");
}

/// A Python robot whose payload is longer than 12 words, and one that
/// broadcasts without naming a kind: neither payload is sent, each tick's is
/// counted as an invalid command (2 robots x 100 ticks), and both robots
/// move and stay in the run.
#[test]
fn a_python_payload_too_long_or_without_a_kind_is_counted_and_dropped() {
    if !python_ready("a_python_payload_too_long_or_without_a_kind_is_counted_and_dropped") {
        return;
    }
    let robot = |code: &str| format!("[[runtime.agents]]\nprogram = [\"python3\", \"-c\", \"{code}\"]\ncount = 1\n");
    let long = "import swarm_robot; swarm_robot.main(lambda s: ((0.5, 0.0), [1.0] * 13), kind='long')";
    let nameless = "import swarm_robot; swarm_robot.main(lambda s: ((0.5, 0.0), [1.0]))";
    let (_d, cfg) = config("triangle.toml", &(robot(long) + &robot(nameless)));
    let v = run_json(&["run", cfg.to_str().unwrap(), "--robots", "4", "--duration", "1"]);
    assert_eq!(v["invalid_commands"], 200, "{v}");
    assert_eq!((v["robots"].as_u64(), v["robots_lost"].as_u64(), v["ticks"].as_u64()), (Some(4), Some(0), Some(100)));
}

/// Every scenario action (join from the standby pool, kill, freeze with
/// SIGSTOP, restart, remove) on a swarm of Python robots alone.
#[test]
fn every_scenario_action_works_on_python_robots() {
    if !python_ready("every_scenario_action_works_on_python_robots") {
        return;
    }
    let (_d, cfg) = config("triangle.toml", "max_robots = 12\n");
    let sc = repo().join("tests/scenarios/each-action.toml");
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let agent = "python3 -m swarm_robot.formation";
    let v = run_json(&["run", c, "--robots", "8", "--duration", "6", "--scenario", s, "--agent", agent]);
    assert_eq!(v["robots_lost"], 0, "scenario kills are not losses: {v}");
    assert_eq!((v["robots_added"].as_u64(), v["robots_killed"].as_u64()), (Some(2), Some(3)), "{v}");
    assert_eq!(v["robots"], 7, "8 + 2 - 2 killed (one inert) - 1 removed: {v}");
    // 8 robots, 2 added, 1 restarted, every one a Python process.
    assert_eq!(v["robot_processes"], 11, "{v}");
    assert_eq!(v["programs"][0]["robot_processes"], 11, "{v}");
    assert_eq!(v["membership"]["join_us"]["count"], 2, "{v}");
}

/// A shape drawn during the run reaches Python robots too (joiners
/// included): they read it beside their spec and form it about as well as
/// `swarm sim`'s brains do (Python's floating point is not Rust's, so not
/// to the bit).
#[test]
fn python_robots_learn_a_drawn_shape() {
    if !python_ready("python_robots_learn_a_drawn_shape") {
        return;
    }
    let (_d, cfg) = config("triangle.toml", "max_robots = 12\n");
    let sc = repo().join("tests/scenarios/drawn-shape.toml");
    let (c, s) = (cfg.to_str().unwrap(), sc.to_str().unwrap());
    let agent = "python3 -m swarm_robot.formation";
    let out = Run::start(&["run", c, "--robots", "8", "--duration", "6", "--scenario", s, "--agent", agent, "--json"])
        .finish();
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("swarm_robot.formation: target"), "a robot could not read the drawn shape: {err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sim = serde_json::from_slice::<serde_json::Value>(
        &swarm()
            .args(["sim", c, "--robots", "8", "--duration", "6", "--scenario", s, "--json", "-q"])
            .output()
            .unwrap()
            .stdout,
    )
    .unwrap();
    // Robots still forming the triangle enter and cover a cup far less
    // (measured: entering 0.7, coverage 0.45, against 1.0 and 1.0).
    for figure in ["entering_rate", "coverage_rate"] {
        let (py, rs) = (v[figure].as_f64().unwrap(), sim[figure].as_f64().unwrap());
        assert!(
            rs > 0.9 && py > rs - 0.15,
            "Python robots form the drawn shape: {figure} {py} against sim's {rs}: {v}"
        );
    }
}

/// A program that cannot run stops `swarm run` with exit 2 before any
/// process starts, naming it (and, from a config, where it is written).
#[test]
fn a_missing_program_exits_2_naming_it() {
    let (d, cfg) = config("triangle.toml", "");
    let c = cfg.to_str().unwrap();
    let check = |out: &Output, what: &[&str]| {
        let err = stderr(out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        for w in what {
            assert!(err.contains(w), "{w:?} not in: {err}");
        }
        assert!(!err.contains("robot 0"), "nothing started: {err}");
    };
    let out = Run::start(&["run", c, "--agent", "no-such-robot-program --fast"]).finish();
    check(&out, &["--agent", "`no-such-robot-program` was not found in any folder of PATH"]);
    let plain = d.path().join("robot.py");
    std::fs::write(&plain, "print('hi')\n").unwrap();
    let out = Run::start(&["run", c, "--agent", plain.to_str().unwrap()]).finish();
    check(&out, &["is not executable", "chmod +x"]);
    let text = std::fs::read_to_string(&cfg).unwrap();
    let line = text.lines().count() + 3;
    let mix = "[[runtime.agents]]\ncount = 2\nprogram = [\"./robots/none.py\"]\n";
    std::fs::write(&cfg, format!("{text}{mix}")).unwrap();
    let out = Run::start(&["run", c]).finish();
    check(&out, &[&format!("triangle.toml:{line}:11:"), "`./robots/none.py`", "was not found"]);
    let out = Run::start(&["run", c, "--agent", "python3 'unclosed"]).finish();
    check(&out, &["a quote is not closed"]);
}

/// A Python robot that publishes garbage (`swarm_robot.misbehave`, from
/// tick 10: a command of random bytes, then one with a NaN acceleration and
/// random payload) is counted, both ways, and the run goes on.
#[test]
fn a_python_robot_sending_garbage_is_counted() {
    if !python_ready("a_python_robot_sending_garbage_is_counted") {
        return;
    }
    let bad =
        "[[runtime.agents]]\nprogram = [\"python3\", \"-m\", \"swarm_robot.misbehave\", \"garbage@10\"]\ncount = 1\n";
    let (_d, cfg) = config("triangle.toml", bad);
    let v = run_json(&["run", cfg.to_str().unwrap(), "--robots", "6", "--duration", "2"]);
    assert_eq!(v["invalid_commands"], 190, "one per tick from tick 10: {v}");
    assert_eq!(v["rejected_commands"], 190, "the forged one of each tick: {v}");
    let invalid: Vec<_> = v["programs"].as_array().unwrap().iter().map(|p| p["invalid_commands"].as_u64()).collect();
    assert_eq!(invalid, [Some(190), Some(0)], "the misbehaving program's, not swarm-agent's: {v}");
    assert_eq!((v["robots"].as_u64(), v["robots_lost"].as_u64(), v["ticks"].as_u64()), (Some(6), Some(0), Some(200)));
    assert!(v["min_distance_m"].as_f64().unwrap().is_finite(), "{v}");
}

/// `swarm run ARGS --json --out DIR` that must fail (exit 1): its stderr,
/// and the summary it printed and wrote into DIR.
fn failing_run(args: &[&str], dir: &std::path::Path) -> (String, serde_json::Value) {
    let out = Run::start(&[args, &["--json", "--out", dir.to_str().unwrap()]].concat()).finish();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {err}"));
    let written = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    assert_eq!(serde_json::from_str::<serde_json::Value>(&written).unwrap(), v, "summary.json is what it printed");
    assert_eq!((v["processes_alive_at_end"].as_u64(), v["shm_objects_left"].as_u64()), (Some(0), Some(0)), "{v}");
    (err, v)
}

/// A robot program that starts but never says ready (here a shell that
/// sleeps) has its process stopped after `ready_timeout_s`: it never
/// started, so the run stops and fails (exit 1) naming it; the summary
/// lists its process, killed before its READY. The swarm-agent robots,
/// ready by then, are no failure.
#[test]
fn a_program_that_never_gets_ready_fails_the_run() {
    let mix = "ready_timeout_s = 1.0\n[[runtime.agents]]\nprogram = [\"sh\", \"-c\", \"exec sleep 30\", \"sleeper\"]\ncount = 1\n";
    let (d, cfg) = config("triangle.toml", mix);
    let (err, v) =
        failing_run(&["run", cfg.to_str().unwrap(), "--robots", "6", "--duration", "5"], &d.path().join("run"));
    let named = "the robot program `sh -c 'exec sleep 30' sleeper` never started: none of its 1 processes said READY; none of them wrote anything on stderr";
    assert!(err.contains(named), "{err}");
    assert!(v["ticks"].as_u64().unwrap() < 500, "the run stopped: {v}");
    assert_eq!(v["never_ready"].as_array().map(Vec::len), Some(1), "{v}");
    let failed = v["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{v}");
    assert_eq!(
        (failed[0]["ended"].as_str(), failed[0]["said_ready"].as_bool()),
        (Some("killed by signal 9"), Some(false))
    );
}

/// A robot program that exits at once, with a word on stderr, never
/// starts: the run stops and fails (exit 1) naming it with that word; the
/// summary lists its process and where its stderr is, which holds it.
#[test]
fn a_program_that_exits_at_once_fails_the_run_with_its_stderr() {
    let mix =
        "[[runtime.agents]]\nprogram = [\"sh\", \"-c\", \"echo cannot go on >&2; exit 3\", \"quitter\"]\ncount = 1\n";
    let (d, cfg) = config("triangle.toml", mix);
    let run_dir = d.path().join("run");
    let (err, v) = failing_run(&["run", cfg.to_str().unwrap(), "--robots", "6", "--duration", "5"], &run_dir);
    let named = "the robot program `sh -c 'echo cannot go on >&2; exit 3' quitter` never started: none of its 1 processes said READY";
    assert!(err.contains(named), "{err}");
    assert!(err.contains("begins:\n    cannot go on\n"), "its first line: {err}");
    assert_eq!(v["never_ready"].as_array().map(Vec::len), Some(1), "swarm-agent is not judged: {v}");
    let failed = v["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "the others were stopped, not failed: {v}");
    assert_eq!(failed[0]["ended"], "exited with code 3", "{v}");
    let slot = failed[0]["slot"].as_u64().unwrap();
    let path = run_dir.join("stderr").join(format!("robot-{slot}.txt"));
    assert_eq!(failed[0]["stderr"].as_str(), path.to_str(), "{v}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "cannot go on\n");
}

/// A Python robot whose script is missing (`python3 missing.py`: it starts
/// and exits at once) makes `swarm run` exit 1 naming the program, with
/// Python's own word on it shown once, not once a robot.
#[test]
fn a_missing_script_fails_the_run_naming_the_program() {
    let (d, cfg) = config("triangle.toml", "");
    let script = d.path().join("missing.py");
    let agent = format!("python3 {}", script.display());
    let (err, v) =
        failing_run(&["run", cfg.to_str().unwrap(), "--robots", "6", "--agent", &agent], &d.path().join("run"));
    assert!(
        err.contains(&format!("the robot program `{agent}` never started: none of its 6 processes said READY")),
        "{err}"
    );
    assert_eq!(err.matches("can't open file").count(), 1, "shown once: {err}");
    assert_eq!(v["failed_robots"].as_array().map(Vec::len), Some(6), "{v}");
    assert!(v["never_ready"][0]["first_lines"][0].as_str().unwrap().contains("can't open file"), "{v}");
}

/// A Python robot that raises in its `act` leaves the whole traceback (every
/// frame, the exception and its message) in its slot's stderr file; the
/// summary names it, and the figures are per program: the Python robot's
/// loss is its program's, not swarm-agent's.
#[test]
fn a_python_robot_that_raises_leaves_its_traceback_in_the_run_directory() {
    if !python_ready("a_python_robot_that_raises_leaves_its_traceback_in_the_run_directory") {
        return;
    }
    let (d, cfg) = config("triangle.toml", "");
    let script = d.path().join("buggy.py");
    let robot = "import swarm_robot\n\ndef deeper(tick):\n    raise ValueError(f\"my bug at tick {tick}\")\n\n\
                 def act(sense):\n    if sense.tick >= 20:\n        deeper(sense.tick)\n    return -sense.velocity, None\n\n\
                 if __name__ == \"__main__\":\n    swarm_robot.main(act)\n";
    std::fs::write(&script, robot).unwrap();
    let mix = format!("[[runtime.agents]]\nprogram = [\"python3\", \"{}\"]\ncount = 1\n", script.display());
    std::fs::write(&cfg, format!("{}{mix}", std::fs::read_to_string(&cfg).unwrap())).unwrap();
    let run_dir = d.path().join("run");
    let c = cfg.to_str().unwrap();
    let v = run_json(&["run", c, "--robots", "4", "--duration", "0.5", "--out", run_dir.to_str().unwrap()]);
    let failed = v["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{v}");
    assert_eq!(
        (failed[0]["ended"].as_str(), failed[0]["said_ready"].as_bool()),
        (Some("exited with code 1"), Some(true))
    );
    let slot = failed[0]["slot"].as_u64().unwrap();
    let text = std::fs::read_to_string(run_dir.join(format!("stderr/robot-{slot}.txt"))).unwrap();
    for part in ["Traceback (most recent call last):", "in act\n", "in deeper\n", "ValueError: my bug at tick 20"] {
        assert!(text.contains(part), "{part:?} not in: {text}");
    }
    let programs = v["programs"].as_array().unwrap();
    let of = |name: &str| programs.iter().find(|p| p["program"].as_str().is_some_and(|p| p.contains(name))).unwrap();
    let (py, rs) = (of("buggy.py"), of("swarm-agent"));
    assert_eq!((py["robots_lost"].as_u64(), rs["robots_lost"].as_u64()), (Some(1), Some(0)), "{v}");
    assert_eq!(rs["loop_us"]["count"].as_u64(), Some(3 * 50), "three robots, every tick: {v}");
    assert_eq!(py["compute_us"]["count"].as_u64(), Some(20), "ticks 0 to 19: {v}");
    assert_eq!(v["robots_lost"], 1, "{v}");
    // `swarm report` shows them per program.
    let out = swarm().args(["report", run_dir.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let md = std::fs::read_to_string(run_dir.join("report.md")).unwrap();
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| `")).collect();
    assert!(rows.iter().any(|r| r.contains("buggy.py") && r.contains("| 1 |")), "{md}");
    assert!(rows.iter().any(|r| r.contains("swarm-agent")), "{md}");
}

/// `pip install ./python` and `pip wheel ./python` build out of the source
/// tree: a copy of it stays as it was (no build/, no egg-info), and the
/// wheel is made.
#[test]
fn building_the_python_package_leaves_its_tree_clean() {
    let pip = Command::new("python3").args(["-m", "pip", "--version"]).output();
    if !pip.is_ok_and(|o| o.status.success()) {
        skip_without_tool("building_the_python_package_leaves_its_tree_clean", "no pip", "install python3-pip");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let tree = d.path().join("python");
    std::fs::create_dir_all(tree.join("swarm_robot")).unwrap();
    std::fs::copy(repo().join("python/pyproject.toml"), tree.join("pyproject.toml")).unwrap();
    for f in std::fs::read_dir(repo().join("python/swarm_robot")).unwrap().flatten() {
        if f.path().extension().is_some_and(|e| e == "py") {
            std::fs::copy(f.path(), tree.join("swarm_robot").join(f.file_name())).unwrap();
        }
    }
    let listing = |dir: &std::path::Path| {
        let mut names: Vec<String> =
            walk(dir).into_iter().map(|p| p.strip_prefix(dir).unwrap().display().to_string()).collect();
        names.sort();
        names
    };
    let before = listing(&tree);
    let wheels = d.path().join("wheels");
    let out = Command::new("python3")
        .args(["-m", "pip", "wheel", "--no-deps", "--disable-pip-version-check", "-q", "-w"])
        .arg(&wheels)
        .arg(&tree)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(listing(&tree), before, "the tree is as it was");
    let made: Vec<_> = std::fs::read_dir(&wheels).unwrap().flatten().map(|f| f.file_name()).collect();
    assert!(
        made.iter().any(|n| n.to_string_lossy().starts_with("swarm_robot-") && n.to_string_lossy().ends_with(".whl")),
        "{made:?}"
    );
}

/// Every file and folder under `dir`.
fn walk(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}
