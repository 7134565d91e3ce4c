//! End-to-end test of `swarm bench`: a tiny suite (a few robots, fractions of
//! a second) must write every section of `bench.csv` with figures that agree
//! with each other. No wall-clock figure is asserted: speed is what the bench
//! reports, not what a test checks.
//!
//! The bench runs in a process group of its own; a guard kills the group
//! (the `swarm run` supervisors and fan-out leaders in it take their robots
//! and followers with them by parent-death signal) and removes what their
//! runs may have left, even when the test fails.

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

mod common;
use common::{repo, swarm};
use swarm_transport::{Namespace, sys};

struct Bench {
    child: Option<Child>,
    pid: u32,
}

impl Bench {
    fn spawn(args: &[&str]) -> Bench {
        let child = swarm()
            .arg("bench")
            .args(args)
            .process_group(0)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("swarm runs");
        let pid = child.id();
        Bench { child: Some(child), pid }
    }

    fn wait(&mut self) -> Output {
        self.child.take().unwrap().wait_with_output().unwrap()
    }

    /// What the bench's raw fan-outs may have left in /dev/shm.
    fn fanout_leftovers(&self) -> Vec<PathBuf> {
        let tag = swarm_supervisor::bench::fanout_tag(self.pid);
        std::fs::read_dir("/dev/shm")
            .map(|rd| {
                rd.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&tag)).map(|e| e.path()).collect()
            })
            .unwrap_or_default()
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            // Stopped first, so that nothing starts meanwhile; then what the
            // bench started (its supervisors' physics and robots too) is gone
            // before the sweep looks for dead runs.
            sys::signal_group(self.pid, common::SIGSTOP);
            let started = common::descendants_of(self.pid);
            sys::signal_group(self.pid, common::SIGKILL);
            let _ = c.wait();
            common::wait_gone(&started);
        }
        for p in self.fanout_leftovers() {
            let _ = std::fs::remove_file(&p);
            let _ = std::fs::remove_dir_all(&p);
        }
        // Namespaces of `swarm run` supervisors that are gone (what every run
        // also removes when it starts).
        Namespace::sweep(&swarm_transport::runs_root());
    }
}

/// `bench.csv` as (section, n, metric) -> (value, note).
type Figures = BTreeMap<(String, String, String), (Option<f64>, String)>;

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn read_csv(path: &Path) -> Figures {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("section,n,metric,value,note"));
    let mut out = Figures::new();
    for line in lines {
        let f = swarm_output::rundir::csv_fields(line);
        assert_eq!(f.len(), 5, "{line}");
        let value = (!f[3].is_empty()).then(|| f[3].parse::<f64>().unwrap_or_else(|e| panic!("{line}: {e}")));
        let key = (f[0].clone(), f[1].clone(), f[2].clone());
        assert!(out.insert(key, (value, f[4].clone())).is_none(), "a figure twice: {line}");
    }
    out
}

fn get(f: &Figures, section: &str, n: &str, metric: &str) -> Option<f64> {
    f.get(&(section.into(), n.into(), metric.into()))
        .unwrap_or_else(|| panic!("bench.csv has no {section},{n},{metric}"))
        .0
}

fn need(f: &Figures, section: &str, n: &str, metric: &str) -> f64 {
    let v = get(f, section, n, metric).unwrap_or_else(|| {
        panic!("{section},{n},{metric} is n/a: {}", f[&(section.into(), n.into(), metric.into())].1)
    });
    assert!(v.is_finite(), "{section},{n},{metric} = {v}");
    v
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// Sizes of a section, as written.
fn sizes(f: &Figures, section: &str) -> Vec<String> {
    let mut v: Vec<String> = f.keys().filter(|k| k.0 == section).map(|k| k.1.clone()).collect();
    v.dedup();
    v
}

#[test]
fn a_tiny_bench_writes_every_section_and_its_figures_agree() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let config = repo().join("configs/paper/letter-g.toml");
    let mut b = Bench::spawn(&[
        "--quick",
        "--config",
        config.to_str().unwrap(),
        "--sizes",
        "4,8",
        "--seconds",
        "0.3",
        "--pairs",
        "3",
        // 4 robots then run 60 ticks (more than 0.3 s), 8 robots 30
        "--robot-ticks",
        "240",
        "--window",
        "0.5",
        "--probes",
        "2",
        "--capacity-start",
        "4",
        "--capacity-max",
        "8",
        "--robots",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    let o = b.wait();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {stderr}", o.status);
    let table = String::from_utf8_lossy(&o.stdout);
    for heading in ["1. lockstep scaling", "2. realtime capacity", "3. join and kill", "4. memory"] {
        assert!(table.contains(heading), "no {heading:?} in\n{table}");
    }
    assert_eq!(std::fs::read_to_string(out.join("bench.txt")).unwrap(), table);
    let f = read_csv(&out.join("bench.csv"));

    // 1. Every size, all three executors, and ratios that are what they say.
    assert_eq!(sizes(&f, "lockstep"), ["4", "8"]);
    for (n, ticks) in [("4", 60), ("8", 30)] {
        let nf: f64 = n.parse().unwrap();
        let run = need(&f, "lockstep", n, "run_ticks_per_s");
        let sim = need(&f, "lockstep", n, "sim_ticks_per_s");
        let raw = need(&f, "lockstep", n, "raw_ticks_per_s");
        for (v, what) in [(run, "run"), (sim, "sim"), (raw, "raw")] {
            assert!(v > 0.0, "{what} ticks/s at {n}: {v}");
        }
        assert!(close(need(&f, "lockstep", n, "run_robot_ticks_per_s"), run * nf));
        assert!(close(need(&f, "lockstep", n, "sim_robot_ticks_per_s"), sim * nf));
        assert!(close(need(&f, "lockstep", n, "raw_robot_ticks_per_s"), raw * nf));
        // The figures are the medians of the measured runs' own: swarm run's
        // summaries and the fan-out's reports, each pair's in the bench's
        // directory.
        let tags = ["", "-2", "-3"];
        let runs: Vec<f64> = tags
            .iter()
            .map(|t| {
                let summary = read_json(&out.join(format!("lockstep-{n}{t}/summary.json")));
                assert_eq!(summary["ticks"], ticks, "{n}{t}");
                summary["ticks_per_s"].as_f64().unwrap()
            })
            .collect();
        let raws: Vec<f64> = tags
            .iter()
            .map(|t| {
                read_json(&out.join(format!("raw-lockstep-{n}{t}.json")))["runs"][0]["ticks_per_s"].as_f64().unwrap()
            })
            .collect();
        let median = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            v[1]
        };
        assert!(close(run, median(&runs)), "{n}: {run} vs {runs:?}");
        assert!(close(raw, median(&raws)), "{n}: {raw} vs {raws:?}");
        assert_eq!(need(&f, "lockstep", n, "pairs"), 3.0);
        // run/raw: the median of the pairs' ratios, each pair back to back:
        // the run woken by semaphore against the fan-out woken alike (per-sem),
        // the run woken by socket against per.
        let tps = |file: String| read_json(&out.join(file))["runs"][0]["ticks_per_s"].as_f64().unwrap();
        let sems: Vec<f64> = tags.iter().map(|t| tps(format!("raw-sem-lockstep-{n}{t}.json"))).collect();
        let sockets: Vec<f64> = tags
            .iter()
            .map(|t| {
                read_json(&out.join(format!("lockstep-socket-{n}{t}/summary.json")))["ticks_per_s"].as_f64().unwrap()
            })
            .collect();
        let socket_pair: Vec<f64> = sockets.iter().zip(&raws).map(|(a, b)| a / b).collect();
        assert!(close(need(&f, "lockstep", n, "socket_run_vs_raw"), median(&socket_pair)), "{n}: {socket_pair:?}");
        assert!(close(need(&f, "lockstep", n, "socket_run_ticks_per_s"), median(&sockets)));
        let (before, after) = (need(&f, "lockstep", n, "socket_run_robot_us"), need(&f, "lockstep", n, "run_robot_us"));
        assert!(before > 0.0 && after > 0.0, "{n}: physics' cost per robot-tick, socket {before}, semaphore {after}");
        let pair: Vec<f64> = runs.iter().zip(&sems).map(|(a, b)| a / b).collect();
        assert!(close(need(&f, "lockstep", n, "run_vs_raw"), median(&pair)));
        assert!(close(need(&f, "lockstep", n, "run_vs_raw_pair_min"), pair.iter().copied().fold(f64::MAX, f64::min)));
        assert!(close(need(&f, "lockstep", n, "run_vs_raw_pair_max"), pair.iter().copied().fold(0.0, f64::max)));
        assert!(close(need(&f, "lockstep", n, "run_vs_sim"), run / sim));
        assert_eq!(need(&f, "lockstep", n, "ticks"), ticks as f64);
        // The bench's lockstep deadline is generous: no misses, so the run is
        // the in-process executor's, bit for bit.
        assert_eq!(need(&f, "lockstep", n, "run_deadline_misses"), 0.0, "{n}");
        assert_eq!(get(&f, "lockstep", n, "same_bits"), Some(1.0), "lockstep run at {n} differs from sim");
    }

    // 2. Probes within the bounds, passes as the rule says, capacity from them.
    for (probe, cap) in [("capacity_probe", "capacity"), ("raw_capacity_probe", "raw_capacity")] {
        let probed = sizes(&f, probe);
        assert!(!probed.is_empty() && probed.len() <= 2, "{probe}: {probed:?}");
        let mut best = 0.0f64;
        for n in &probed {
            let nf: f64 = n.parse().unwrap();
            assert!((1.0..=8.0).contains(&nf), "{probe} at {n}");
            let rate = need(&f, probe, n, "miss_rate");
            assert!((0.0..=1.0).contains(&rate));
            let ticks = need(&f, probe, n, "robot_ticks");
            assert!(close(rate, need(&f, probe, n, "deadline_misses") / ticks));
            let passed = need(&f, probe, n, "passed");
            assert_eq!(passed, if rate <= 0.001 { 1.0 } else { 0.0 }, "{probe} at {n}");
            if let Some(p50) = get(&f, probe, n, "loop_p50_us") {
                assert!(0.0 < p50, "{probe} at {n}: {p50}");
            }
            if passed == 1.0 {
                best = best.max(nf);
            }
        }
        let n = sizes(&f, cap);
        assert_eq!(n.len(), 1, "{cap}: {n:?}");
        assert_eq!(need(&f, cap, &n[0], "capacity"), best);
    }

    // The loop latency at --robots, against the paced fan-out.
    let (run, raw) = (
        ["p50", "p99", "max"].map(|q| need(&f, "latency", "8", &format!("run_loop_{q}_us"))),
        ["p50", "p99", "max"].map(|q| need(&f, "latency", "8", &format!("raw_loop_{q}_us"))),
    );
    for (what, [p50, _, _]) in [("run", run), ("raw", raw)] {
        assert!(0.0 < p50, "{what}: {p50}");
    }
    let ratio = need(&f, "latency", "8", "p99_ratio");
    assert!(ratio > 0.0 && close(ratio, run[1] / raw[1]));
    assert_eq!(need(&f, "latency", "8", "met"), (ratio <= 2.0) as u8 as f64);
    for m in ["run_miss_rate", "raw_miss_rate"] {
        assert!((0.0..=1.0).contains(&need(&f, "latency", "8", m)));
    }

    // 3. Join and kill: figures that agree, or n/a with the reason.
    match get(&f, "membership", "8", "join_p50_us") {
        Some(p50) => {
            assert!(need(&f, "membership", "8", "join_count") >= 1.0);
            assert!(p50 > 0.0 && need(&f, "membership", "8", "kill_cleanup_p50_us") > 0.0);
        }
        None => {
            let why = &f[&("membership".into(), "8".into(), "join_p50_us".into())].1;
            assert!(!why.is_empty(), "membership n/a without a reason");
            assert!(table.contains(&format!("n/a: {why}")), "{table}");
        }
    }

    // 4. Every agent sampled; PSS never above RSS, means never above maxima.
    assert_eq!(need(&f, "memory", "8", "agents_sampled"), 8.0);
    assert_eq!(need(&f, "memory", "8", "raw_followers_sampled"), 8.0);
    let pss = need(&f, "memory", "8", "agent_pss_mean_kib");
    assert!(0.0 < pss && pss <= need(&f, "memory", "8", "agent_pss_max_kib"));
    assert!(pss <= need(&f, "memory", "8", "agent_rss_mean_kib"));
    assert!(need(&f, "memory", "8", "agent_rss_mean_kib") <= need(&f, "memory", "8", "agent_rss_max_kib"));
    assert!(need(&f, "memory", "8", "physics_pss_kib") <= need(&f, "memory", "8", "physics_rss_kib"));
    let raw_pss = need(&f, "memory", "8", "raw_pss_mean_kib");
    assert!(0.0 < raw_pss && raw_pss <= need(&f, "memory", "8", "raw_rss_mean_kib"));

    assert!(need(&f, "meta", "", "wall_s") > 0.0);
    assert_eq!(need(&f, "meta", "", "quick"), 1.0);

    // Nothing of the fan-outs is left behind (the runs' own teardown is tested in run.rs).
    assert_eq!(b.fanout_leftovers(), Vec::<PathBuf>::new());
}

#[test]
fn bad_bench_input_exits_2_and_says_what_is_wrong() {
    let config = repo().join("configs/paper/letter-g.toml");
    let config = config.to_str().unwrap();
    for (args, says) in [
        (vec!["--config", config, "--sizes", "10,ten"], "--sizes"),
        (vec!["--config", config, "--sizes", "0"], "--sizes"),
        (vec!["--config", config, "--seconds", "0"], "--seconds"),
        (vec!["--config", config, "--window=-1"], "--window"),
        (vec!["--config", config, "--robots", "0"], "--robots"),
        (vec!["--config", "/nonexistent/bench.toml"], "cannot read config"),
    ] {
        let mut b = Bench::spawn(&args);
        let o = b.wait();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// A process group of the raw fan-out's (a host or a leader and their
/// followers), killed with what it left in /dev/shm when the test ends.
struct FanoutGroup {
    child: Child,
    tag: String,
}

impl FanoutGroup {
    fn spawn(args: &[&str], tag: &str) -> FanoutGroup {
        let exe = Path::new(env!("CARGO_BIN_EXE_swarm")).with_file_name("swarm-fanout");
        let child = std::process::Command::new(exe)
            .args(args)
            .args(["--prefix", tag, "--root-base", "/dev/shm"])
            .process_group(0)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("swarm-fanout runs");
        FanoutGroup { child, tag: tag.to_string() }
    }

    fn leftovers(&self) -> Vec<PathBuf> {
        let rd = std::fs::read_dir("/dev/shm").unwrap();
        rd.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&self.tag)).map(|e| e.path()).collect()
    }
}

impl Drop for FanoutGroup {
    fn drop(&mut self) {
        sys::signal_group(self.child.id(), common::SIGKILL);
        let _ = self.child.wait();
        for p in self.leftovers() {
            let _ = std::fs::remove_file(&p);
            let _ = std::fs::remove_dir_all(&p);
        }
    }
}

/// hosts-bench's raw baseline: the leader places robots as a run does (one
/// host: every other slot there), each tick's frame reaches the host's own
/// followers and comes back, and host and leader leave nothing behind.
#[test]
fn the_raw_fanout_over_a_host_places_robots_as_a_run_and_leaves_nothing() {
    use std::io::BufRead;
    let pid = std::process::id();
    let mut host = None;
    for _ in 0..5 {
        let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
        let mut h = FanoutGroup::spawn(&["host", &endpoint], &format!("tfh{pid}"));
        let mut line = String::new();
        std::io::BufReader::new(h.child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        if line.starts_with("listening on") {
            host = Some((h, endpoint));
            break;
        }
    }
    let (mut host, endpoint) = host.expect("a fan-out host listens on a free port");
    let mut lead = FanoutGroup::spawn(
        &["bench", "--n", "7", "--ticks", "30", "--variant", "per", "--hosts", &endpoint, "--json"],
        &format!("tfl{pid}"),
    );
    let (mut stdout, mut stderr) = (Vec::new(), String::new());
    std::io::Read::read_to_end(&mut lead.child.stdout.take().unwrap(), &mut stdout).unwrap();
    std::io::Read::read_to_string(&mut lead.child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(lead.child.wait().unwrap().success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&stdout).unwrap();
    let run = &report["runs"][0];
    assert_eq!((run["n"].as_u64(), run["remote"].as_u64()), (Some(7), Some(3)), "{run}");
    assert_eq!(run["host_rtt_us"]["count"].as_u64(), Some(20 + 30), "a frame each warm-up and measured tick");
    assert_eq!(run["bad_replies"].as_u64(), Some(0));
    assert_eq!(run["leftover_shm"].as_u64(), Some(0));
    drop(host.child.stdin.take());
    let status = host.child.wait().unwrap();
    assert!(status.success(), "the host ends in order when its stdin closes: {status}");
    assert_eq!(host.leftovers(), Vec::<PathBuf>::new(), "the host removes its namespace");
}
