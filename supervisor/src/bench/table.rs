//! The bench's outputs: `bench.csv` rows and the table on stdout.

use super::*;
use std::fmt::Write as _;
use std::path::Path;

// Output

/// One figure of `bench.csv`.
pub(super) struct Row {
    section: &'static str,
    n: Option<usize>,
    metric: &'static str,
    value: Option<f64>,
    note: String,
}

/// A CSV field: one line, quoted if it holds a comma or a quote.
pub(super) fn csv_field(s: &str) -> String {
    let s = s.replace(['\n', '\r'], " ");
    if s.contains([',', '"']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s }
}

/// Every figure of the report as rows; a figure that could not be measured
/// has no value and says why in `note`.
pub(super) fn why<T>(e: &Result<T, Unmeasured>) -> String {
    e.as_ref().err().map(Unmeasured::to_string).unwrap_or_default()
}

/// The rows of `bench.csv` as they are put.
#[derive(Default)]
pub(super) struct Rows(Vec<Row>);

impl Rows {
    fn put(&mut self, section: &'static str, n: Option<usize>, metric: &'static str, value: Option<f64>, note: &str) {
        self.0.push(Row { section, n, metric, value: value.filter(|v| v.is_finite()), note: note.to_string() })
    }
}

pub(super) fn rows(r: &Report) -> Vec<Row> {
    let mut out = Rows::default();
    scaling_rows(&mut out, r);
    capacity_rows(&mut out, r);
    latency_rows(&mut out, r);
    membership_rows(&mut out, r);
    memory_rows(&mut out, r);
    meta_rows(&mut out, r);
    out.0
}

/// The lockstep scaling, size by size.
fn scaling_rows(out: &mut Rows, r: &Report) {
    for s in &r.scaling {
        let n = Some(s.n);
        let (run, raw) = (s.run.as_ref().ok(), s.raw.as_ref().ok());
        let (rn, bn) = (why(&s.run), why(&s.raw));
        let nf = s.n as f64;
        let range = s.pair_range();
        let measured = s.pair_ratios().len();
        out.put("lockstep", n, "ticks", Some(s.ticks as f64), "");
        out.put("lockstep", n, "pairs", Some(measured as f64), "alternating (fan-out, run) pairs measured");
        let failed = s.failures();
        let first = failed.first().map_or("", |e| e.as_str());
        out.put("lockstep", n, "failed_pairs", Some((s.runs.len() - measured) as f64), first);
        out.put("lockstep", n, "run_ticks_per_s", run.map(|r| r.ticks_per_s), &rn);
        out.put("lockstep", n, "run_robot_ticks_per_s", run.map(|r| r.ticks_per_s * nf), &rn);
        out.put("lockstep", n, "sim_ticks_per_s", Some(s.sim.0), "");
        out.put("lockstep", n, "sim_robot_ticks_per_s", Some(s.sim.0 * nf), "");
        out.put("lockstep", n, "raw_ticks_per_s", raw.map(|r| r.ticks_per_s), &bn);
        out.put("lockstep", n, "raw_robot_ticks_per_s", raw.map(|r| r.ticks_per_s * nf), &bn);
        out.put(
            "lockstep",
            n,
            "run_vs_raw",
            s.ratio(),
            "run (wake = semaphore) / raw per-sem, median of the pairs' ratios",
        );
        let sem = s.semaphore();
        let sn = why(&sem);
        out.put("lockstep", n, "raw_sem_ticks_per_s", sem.as_ref().ok().map(|r| r.ticks_per_s), &sn);
        out.put("lockstep", n, "raw_sem_vs_raw", s.semaphore_ratio(), "per-sem/per, median of the pairs' ratios");
        let socket = s.socket_run();
        let kn = why(&socket);
        out.put("lockstep", n, "socket_run_ticks_per_s", socket.as_ref().ok().map(|r| r.ticks_per_s), &kn);
        let sock = "run (wake = socket) / raw per, median of the pairs' ratios";
        out.put("lockstep", n, "socket_run_vs_raw", s.socket_ratio(), sock);
        let cost = s.robot_us();
        let what = "physics' loop-thread CPU per robot-tick, median over the rounds";
        out.put("lockstep", n, "socket_run_robot_us", cost.map(|c| c.0), &format!("{what} (wake = socket: before)"));
        out.put("lockstep", n, "run_robot_us", cost.map(|c| c.1), &format!("{what} (wake = semaphore: after)"));
        out.put("lockstep", n, "run_vs_raw_pair_min", range.map(|r| r.0), "");
        out.put("lockstep", n, "run_vs_raw_pair_max", range.map(|r| r.1), "");
        out.put("lockstep", n, "run_vs_sim", run.map(|a| a.ticks_per_s / s.sim.0), "");
        out.put("lockstep", n, "run_tick_p50_us", run.and_then(|r| r.tick).map(|t| t.p50), &rn);
        out.put("lockstep", n, "run_tick_p99_us", run.and_then(|r| r.tick).map(|t| t.p99), &rn);
        out.put("lockstep", n, "raw_tick_p50_us", raw.map(|r| r.tick.p50), &bn);
        out.put("lockstep", n, "raw_tick_p99_us", raw.map(|r| r.tick.p99), &bn);
        out.put("lockstep", n, "run_deadline_misses", run.map(|r| r.deadline_misses), &rn);
        out.put("lockstep", n, "run_startup_s", run.map(|r| r.startup_s), &rn);
        out.put("lockstep", n, "raw_startup_s", raw.map(|r| r.startup_s), &bn);
        let same = s.same_bits().map(|b| b as u8 as f64);
        out.put("lockstep", n, "same_bits", same, if same.is_none() { "only without deadline misses" } else { "" });
    }
}

/// The capacity probes and what they found.
fn capacity_rows(out: &mut Rows, r: &Report) {
    for (section, probes) in [("capacity_probe", &r.probes), ("raw_capacity_probe", &r.raw_probes)] {
        for p in probes {
            let n = Some(p.n);
            let run = p.run.as_ref().ok();
            let e = why(&p.run);
            out.put(section, n, "window_s", Some(r.plan.window), "");
            out.put(section, n, "robot_ticks", run.map(|r| r.robot_ticks), &e);
            out.put(section, n, "deadline_misses", run.map(|r| r.misses), &e);
            out.put(section, n, "miss_rate", run.map(|r| r.miss_rate()), &e);
            out.put(section, n, "loop_p50_us", run.and_then(|r| r.loop_).map(|l| l.p50), &e);
            out.put(section, n, "loop_p99_us", run.and_then(|r| r.loop_).map(|l| l.p99), &e);
            out.put(section, n, "jitter_p99_us", run.and_then(|r| r.jitter).map(|l| l.p99), &e);
            out.put(section, n, "passed", Some(p.passed() as u8 as f64), "");
        }
    }
    for (section, probes) in [("capacity", &r.probes), ("raw_capacity", &r.raw_probes)] {
        let (lo, hi) = capacity_of(probes);
        let at = probes.iter().find(|p| p.n == lo && lo > 0).and_then(|p| p.run.as_ref().ok());
        let none = if lo == 0 { "no size passed" } else { "" };
        out.put(section, Some(lo), "capacity", Some(lo as f64), none);
        out.put(section, Some(lo), "first_failed", hi.map(|h| h as f64), if hi.is_none() { "none failed" } else { "" });
        out.put(section, Some(lo), "loop_p99_us", at.and_then(|r| r.loop_).map(|l| l.p99), none);
        out.put(section, Some(lo), "miss_rate", at.map(|r| r.miss_rate()), none);
    }
    let (lo, _) = capacity_of(&r.probes);
    let (raw_lo, _) = capacity_of(&r.raw_probes);
    out.put("capacity", Some(lo), "target", Some(raw_lo as f64), "the raw fan-out's capacity");
    out.put("capacity", Some(lo), "met", Some((lo >= raw_lo) as u8 as f64), "");
}

/// The realtime latency at `--robots`.
fn latency_rows(out: &mut Rows, r: &Report) {
    let l = &r.latency;
    let n = Some(l.n);
    let (run, raw) = (l.run.as_ref().ok(), l.raw.as_ref().ok());
    let (rn, bn) = (why(&l.run), why(&l.raw));
    let rl = run.and_then(|r| r.loop_);
    let bl = raw.and_then(|r| r.rt);
    out.put("latency", n, "run_loop_p50_us", rl.map(|x| x.p50), &rn);
    out.put("latency", n, "run_loop_p99_us", rl.map(|x| x.p99), &rn);
    out.put("latency", n, "run_loop_max_us", rl.map(|x| x.max), &rn);
    out.put("latency", n, "raw_loop_p50_us", bl.map(|x| x.p50), &bn);
    out.put("latency", n, "raw_loop_p99_us", bl.map(|x| x.p99), &bn);
    out.put("latency", n, "raw_loop_max_us", bl.map(|x| x.max), &bn);
    let ratio = rl.zip(bl).map(|(a, b)| a.p99 / b.p99);
    out.put("latency", n, "p99_ratio", ratio, "");
    out.put("latency", n, "target", Some(TARGET_P99_RATIO), "");
    out.put("latency", n, "met", ratio.map(|x| (x <= TARGET_P99_RATIO) as u8 as f64), "");
    out.put("latency", n, "run_miss_rate", run.map(|r| r.miss_rate()), &rn);
    out.put("latency", n, "raw_miss_rate", raw.map(|r| r.miss_rate(l.n)), &bn);
    let miss_pp = run.zip(raw).map(|(a, b)| 100.0 * (a.miss_rate() - b.miss_rate(l.n)));
    out.put("latency", n, "miss_pp_over_raw", miss_pp, "");
    out.put("latency", n, "miss_met", miss_pp.map(|x| (x <= TARGET_MISS_PP) as u8 as f64), "");
    out.put("latency", n, "run_jitter_p99_us", run.and_then(|r| r.jitter).map(|j| j.p99), &rn);
    out.put("latency", n, "raw_jitter_p99_us", raw.and_then(|r| r.jitter).map(|j| j.p99), &bn);
}

/// Join and kill.
fn membership_rows(out: &mut Rows, r: &Report) {
    let m = &r.membership;
    let n = Some(m.n);
    let (f, e) = (m.figures.as_ref().ok(), why(&m.figures));
    out.put("membership", n, "join_count", f.map(|x| x.0.count), &e);
    out.put("membership", n, "join_p50_us", f.map(|x| x.0.p50), &e);
    out.put("membership", n, "join_max_us", f.map(|x| x.0.max), &e);
    out.put("membership", n, "kill_count", f.map(|x| x.1.count), &e);
    out.put("membership", n, "kill_cleanup_p50_us", f.map(|x| x.1.p50), &e);
    out.put("membership", n, "kill_cleanup_max_us", f.map(|x| x.1.max), &e);
    let kill_target = TARGET_KILL_CLEANUP_TICKS * r.dt * 1e6;
    out.put("membership", n, "kill_cleanup_target_us", Some(kill_target), "");
    out.put(
        "membership",
        n,
        "kill_cleanup_met",
        f.map(|x| (x.1.count > 0.0 && x.1.p50 <= kill_target) as u8 as f64),
        &e,
    );
}

/// Memory.
fn memory_rows(out: &mut Rows, r: &Report) {
    let m = &r.memory;
    let n = Some(m.n);
    let (a, b) = (m.agents.as_ref().ok(), m.raw.as_ref().ok());
    let (ae, be) = (why(&m.agents), why(&m.raw));
    out.put("memory", n, "agents_sampled", a.map(|x| x.processes as f64), &ae);
    out.put("memory", n, "sampled_at_s", a.map(|_| m.sampled_at_s), &ae);
    out.put("memory", n, "agent_rss_mean_kib", a.map(|x| x.rss_mean), &ae);
    out.put("memory", n, "agent_rss_max_kib", a.map(|x| x.rss_max), &ae);
    out.put("memory", n, "agent_pss_mean_kib", a.map(|x| x.pss_mean), &ae);
    out.put("memory", n, "agent_pss_max_kib", a.map(|x| x.pss_max), &ae);
    out.put("memory", n, "physics_rss_kib", m.physics.as_ref().map(|x| x.rss_mean), "");
    out.put("memory", n, "physics_pss_kib", m.physics.as_ref().map(|x| x.pss_mean), "");
    out.put("memory", n, "raw_followers_sampled", b.map(|x| x.processes as f64), &be);
    out.put("memory", n, "raw_rss_mean_kib", b.map(|x| x.rss_mean), &be);
    out.put("memory", n, "raw_pss_mean_kib", b.map(|x| x.pss_mean), &be);
    out.put("memory", n, "raw_pss_max_kib", b.map(|x| x.pss_max), &be);
    out.put("memory", n, "target_pss_kib", Some(TARGET_PSS_MIB * 1024.0), "");
    out.put("memory", n, "met", a.map(|x| (x.pss_mean < TARGET_PSS_MIB * 1024.0) as u8 as f64), &ae);
}

/// The machine and the bench itself.
fn meta_rows(out: &mut Rows, r: &Report) {
    out.put("meta", None, "cores", Some(cores() as f64), "");
    out.put("meta", None, "quick", Some(r.plan.quick as u8 as f64), "");
    out.put("meta", None, "dt_s", Some(r.dt), "");
    out.put("meta", None, "wall_s", Some(r.wall_s), "");
    out.put("meta", None, "load_start", Some(r.load.0), "1-minute load average");
    out.put("meta", None, "load_end", Some(r.load.1), "1-minute load average");
}

pub(super) fn write_csv(path: &Path, rows: &[Row]) -> Result<(), WriteResultsError> {
    let mut s = String::from("section,n,metric,value,note\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            r.section,
            r.n.map_or(String::new(), |n| n.to_string()),
            r.metric,
            r.value.map_or(String::new(), |v| format!("{v}")),
            csv_field(&r.note)
        );
    }
    std::fs::write(path, s).map_err(|source| WriteResultsError::Csv { path: path.to_path_buf(), source })
}

pub(super) fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find_map(|l| l.strip_prefix("model name").map(|v| v.trim_start_matches([' ', '\t', ':']).to_string()))
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn f0(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("n/a".into(), |v| format!("{v:.0}"))
}

fn f1(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("n/a".into(), |v| format!("{v:.1}"))
}

fn f2(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map_or("n/a".into(), |v| format!("{v:.2}"))
}

fn verdict(met: Option<bool>) -> &'static str {
    match met {
        Some(true) => "met",
        Some(false) => "NOT met",
        None => "n/a",
    }
}

/// The table `swarm bench` prints.
pub fn table(r: &Report) -> String {
    let p = &r.plan;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "swarm bench{} — {}, {} cores ({}), {:.0} s wall, load average {:.1} at the start, {:.1} at the end",
        if p.quick { " --quick" } else { "" },
        p.config.display(),
        cores(),
        cpu_model(),
        r.wall_s,
        r.load.0,
        r.load.1
    );
    let _ = writeln!(t, "results: {}", r.dir.join("bench.csv").display());
    let _ = writeln!(
        t,
        "scheduling: swarm run's physics asks for physics_priority (its physics_sched); the fan-out leader runs {} in lockstep, {} paced",
        r.leader_sched.lockstep, r.leader_sched.paced
    );

    scaling_table(&mut t, r);
    realtime_table(&mut t, r);
    membership_table(&mut t, r);
    memory_table(&mut t, r);
    t
}

/// Part 1: lockstep scaling.
fn scaling_table(t: &mut String, r: &Report) {
    let p = &r.plan;
    let _ = writeln!(
        t,
        "\n1. lockstep scaling (at least {} s simulated and {} robot-ticks per run; {} alternating rounds: ticks/s are \
         each side's median, each ratio the median of the rounds' ratios; run = swarm run (robots woken by semaphore, the \
         default), sim = in-process, sem = the iceoryx2 fan-out woken through semaphores (per-sem), run/sem their ratio; \
         sock = swarm run --wake socket, raw = the fan-out woken through sockets (per), sock/raw their ratio; us_sock and \
         us_sem = physics' loop-thread CPU per robot-tick, woken by socket and by semaphore)",
        p.seconds, p.robot_ticks, p.pairs
    );
    let _ = writeln!(
        t,
        "{:>5} {:>6} {:>10} {:>13} {:>10} {:>10} {:>8} {:>10} {:>8} {:>10} {:>10} {:>7} {:>9} {:>9} {:>11} {:>10} {:>8} {:>7} {:>7} {:>7}",
        "N",
        "ticks",
        "run_tick/s",
        "run_robot_t/s",
        "sim_tick/s",
        "sem_tick/s",
        "run/sem",
        "pairs",
        "run/sim",
        "run_p99us",
        "raw_p99us",
        "misses",
        "startup_s",
        "same_bits",
        "sock_tick/s",
        "raw_tick/s",
        "sock/raw",
        "sem/raw",
        "us_sock",
        "us_sem"
    );
    for s in &r.scaling {
        let run = s.run.as_ref().ok();
        let raw = s.raw.as_ref().ok();
        let same = match (s.same_bits(), run) {
            (Some(true), _) => "yes",
            (Some(false), _) => "NO",
            (None, Some(_)) => "-",
            (None, None) => "n/a",
        };
        let range = s.pair_range().map_or("n/a".into(), |(lo, hi)| format!("{lo:.2}-{hi:.2}"));
        let _ = writeln!(
            t,
            "{:>5} {:>6} {:>10} {:>13} {:>10} {:>10} {:>8} {:>10} {:>8} {:>10} {:>10} {:>7} {:>9} {:>9} {:>11} {:>10} {:>8} {:>7} {:>7} {:>7}",
            s.n,
            s.ticks,
            f0(run.map(|x| x.ticks_per_s)),
            f0(run.map(|x| x.ticks_per_s * s.n as f64)),
            f0(Some(s.sim.0)),
            f0(s.semaphore().ok().map(|x| x.ticks_per_s)),
            f2(s.ratio()),
            range,
            f2(run.map(|a| a.ticks_per_s / s.sim.0)),
            f0(run.and_then(|x| x.tick).map(|x| x.p99)),
            f0(raw.map(|x| x.tick.p99)),
            f0(run.map(|x| x.deadline_misses)),
            f2(run.map(|x| x.startup_s)),
            same,
            f0(s.socket_run().ok().map(|x| x.ticks_per_s)),
            f0(raw.map(|x| x.ticks_per_s)),
            f2(s.socket_ratio()),
            f2(s.semaphore_ratio()),
            f1(s.robot_us().map(|c| c.0)),
            f1(s.robot_us().map(|c| c.1)),
        );
        for e in s.failures() {
            let _ = writeln!(t, "      n/a: {e}");
        }
    }
    let ratios: Vec<Option<f64>> = r.scaling.iter().map(Scaling::ratio).collect();
    let lowest = ratios.iter().copied().try_fold(f64::INFINITY, |m, x| x.map(|x| m.min(x)));
    let _ = writeln!(
        t,
        "   lowest run/sem {} — target ≥ {TARGET_LOCKSTEP_RATIO} at every N: {}",
        f2(lowest.filter(|x| x.is_finite())),
        verdict(lowest.filter(|x| x.is_finite()).map(|x| x >= TARGET_LOCKSTEP_RATIO))
    );
    let ratios: Vec<Option<f64>> = r.scaling.iter().map(Scaling::socket_ratio).collect();
    let lowest = ratios.iter().copied().try_fold(f64::INFINITY, |m, x| x.map(|x| m.min(x)));
    let _ = writeln!(
        t,
        "   lowest sock/raw {} (the socket's, against per) — target ≥ {TARGET_LOCKSTEP_RATIO} at every N: {}",
        f2(lowest.filter(|x| x.is_finite())),
        verdict(lowest.filter(|x| x.is_finite()).map(|x| x >= TARGET_LOCKSTEP_RATIO))
    );
}

/// Part 2: realtime capacity and loop latency.
fn realtime_table(t: &mut String, r: &Report) {
    let p = &r.plan;
    let hz = 1.0 / r.dt;
    let _ = writeln!(
        t,
        "\n2. realtime capacity at {hz:.0} Hz (≥ {:.1} % of robot-ticks within dt = {} s; {} s per probe)",
        100.0 * ON_TIME,
        r.dt,
        p.window
    );
    let _ = writeln!(
        t,
        "{:>5} {:>5} {:>10} {:>12} {:>12} {:>12} {:>7}",
        "exec", "N", "missed_%", "loop_p50us", "loop_p99us", "jitter_p99us", "passed"
    );
    for (name, probes) in [("run", &r.probes), ("raw", &r.raw_probes)] {
        for pr in probes {
            let run = pr.run.as_ref().ok();
            let _ = writeln!(
                t,
                "{:>5} {:>5} {:>10} {:>12} {:>12} {:>12} {:>7}",
                name,
                pr.n,
                run.map_or("n/a".into(), |x| format!("{:.3}", 100.0 * x.miss_rate())),
                f0(run.and_then(|x| x.loop_).map(|x| x.p50)),
                f0(run.and_then(|x| x.loop_).map(|x| x.p99)),
                f0(run.and_then(|x| x.jitter).map(|x| x.p99)),
                if pr.passed() { "yes" } else { "no" }
            );
            if let Err(e) = &pr.run {
                let _ = writeln!(t, "      n/a: {e}");
            }
        }
    }
    for (name, probes) in [("swarm run", &r.probes), ("raw fan-out", &r.raw_probes)] {
        let (lo, hi) = capacity_of(probes);
        let at = probes.iter().find(|q| q.n == lo && lo > 0).and_then(|q| q.run.as_ref().ok());
        let _ = writeln!(
            t,
            "   capacity of {name:<11} {:>5} robots (first failed: {}){}",
            lo,
            hi.map_or("none".into(), |h| h.to_string()),
            at.and_then(|x| x.loop_).map_or(String::new(), |x| format!(", loop p99 there {:.0} µs", x.p99)),
        );
    }
    let (lo, _) = capacity_of(&r.probes);
    let (raw_lo, _) = capacity_of(&r.raw_probes);
    let _ = writeln!(t, "   target: at least the raw fan-out's ({raw_lo}): {}", verdict(Some(lo >= raw_lo)));
    let l = &r.latency;
    let (run, raw) = (l.run.as_ref().ok(), l.raw.as_ref().ok());
    let (rl, bl) = (run.and_then(|x| x.loop_), raw.and_then(|x| x.rt));
    let ratio = rl.zip(bl).map(|(a, b)| a.p99 / b.p99);
    let _ = writeln!(t, "   loop latency at N = {}, {hz:.0} Hz realtime, µs (raw = fan-out paced every dt):", l.n);
    let _ = writeln!(t, "   {:>6} {:>9} {:>9} {:>9} {:>10} {:>12}", "", "p50", "p99", "max", "missed_%", "jitter_p99");
    for (name, lat, miss, jit) in [
        ("run", rl, run.map(|x| x.miss_rate()), run.and_then(|x| x.jitter)),
        ("raw", bl, raw.map(|x| x.miss_rate(l.n)), raw.and_then(|x| x.jitter)),
    ] {
        let _ = writeln!(
            t,
            "   {:>6} {:>9} {:>9} {:>9} {:>10} {:>12}",
            name,
            f0(lat.map(|x| x.p50)),
            f0(lat.map(|x| x.p99)),
            f0(lat.map(|x| x.max)),
            miss.map_or("n/a".into(), |m| format!("{:.3}", 100.0 * m)),
            f0(jit.map(|x| x.p99))
        );
    }
    for e in [l.run.as_ref().err(), l.raw.as_ref().err()].into_iter().flatten() {
        let _ = writeln!(t, "      n/a: {e}");
    }
    let _ = writeln!(
        t,
        "   p99 run/raw = {} — target ≤ {TARGET_P99_RATIO}: {}",
        f2(ratio),
        verdict(ratio.map(|x| x <= TARGET_P99_RATIO))
    );
    let miss_pp = run.zip(raw).map(|(a, b)| 100.0 * (a.miss_rate() - b.miss_rate(l.n)));
    let _ = writeln!(
        t,
        "   missed run − raw = {} percentage points — target ≤ {TARGET_MISS_PP}: {}",
        miss_pp.map_or("n/a".into(), |x| format!("{x:+.3}")),
        verdict(miss_pp.map(|x| x <= TARGET_MISS_PP))
    );
}

/// Part 3: join and kill.
fn membership_table(t: &mut String, r: &Report) {
    let p = &r.plan;
    let m = &r.membership;
    let _ = writeln!(
        t,
        "\n3. join and kill at N = {} ({} × add {CHURN} at the edge, kill {CHURN} at random; realtime)",
        m.n, p.rounds
    );
    match &m.figures {
        Ok((j, k)) => {
            let _ = writeln!(t, "   {:>28} {:>6} {:>10} {:>10}", "", "count", "p50_us", "max_us");
            let _ = writeln!(t, "   {:>28} {:>6} {:>10.0} {:>10.0}", "add → first command", j.count, j.p50, j.max);
            let _ =
                writeln!(t, "   {:>28} {:>6} {:>10.0} {:>10.0}", "SIGKILL → resources removed", k.count, k.p50, k.max);
            let met = j.count > 0.0 && j.p50 < TARGET_JOIN_US;
            let _ = writeln!(t, "   join p50 — target < {:.0} ms: {}", TARGET_JOIN_US / 1e3, verdict(Some(met)));
            let target = TARGET_KILL_CLEANUP_TICKS * r.dt * 1e6;
            let met = k.count > 0.0 && k.p50 <= target;
            let _ = writeln!(
                t,
                "   clean-up p50 — target ≤ {TARGET_KILL_CLEANUP_TICKS} ticks ({:.0} ms): {}",
                target / 1e3,
                verdict(Some(met))
            );
        }
        Err(e) => {
            let _ = writeln!(t, "   n/a: {e}");
        }
    }
}

/// Part 4: memory.
fn memory_table(t: &mut String, r: &Report) {
    let m = &r.memory;
    let _ = writeln!(
        t,
        "\n4. memory per process at N = {} (from /proc/PID/smaps_rollup, {:.1} s after the first robot started), MiB",
        m.n, m.sampled_at_s
    );
    let _ = writeln!(
        t,
        "   {:>22} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "", "procs", "PSS mean", "PSS max", "RSS mean", "RSS max"
    );
    let mib = |v: f64| format!("{:.2}", v / 1024.0);
    for (name, mem) in [
        ("agent (swarm-agent)", m.agents.as_ref().ok()),
        ("physics", m.physics.as_ref()),
        ("raw fan-out follower", m.raw.as_ref().ok()),
    ] {
        match mem {
            Some(x) => {
                let _ = writeln!(
                    t,
                    "   {:>22} {:>6} {:>9} {:>9} {:>9} {:>9}",
                    name,
                    x.processes,
                    mib(x.pss_mean),
                    mib(x.pss_max),
                    mib(x.rss_mean),
                    mib(x.rss_max)
                );
            }
            None => {
                let _ = writeln!(t, "   {name:>22}    n/a");
            }
        }
    }
    for e in [m.agents.as_ref().err(), m.raw.as_ref().err()].into_iter().flatten() {
        let _ = writeln!(t, "      n/a: {e}");
    }
    let _ = writeln!(
        t,
        "   agent PSS mean {} MiB — target < {TARGET_PSS_MIB} MiB: {}",
        m.agents.as_ref().map_or("n/a".into(), |a| mib(a.pss_mean)),
        verdict(m.agents.as_ref().ok().map(|a| a.pss_mean < TARGET_PSS_MIB * 1024.0))
    );
}
