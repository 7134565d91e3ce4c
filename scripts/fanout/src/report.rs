//! What one run measured, and how it is printed: a table row, or the JSON object `swarm bench`
//! reads (supervisor/src/bench.rs `RawFigures`: keep its keys and meanings).
//!
//! Percentiles come from the runtime's own HDR histograms (`swarm_core::latency::Durations`:
//! nanoseconds, 3 significant digits, reported in µs), so `swarm bench` compares the run's
//! latencies with these through one estimator.

use std::fmt::Display;
use std::fmt::Write as _;
use std::time::Duration;

use swarm_core::latency::{Durations, HopStats};

use crate::wire::Variant;

/// The figures of one (variant, N) run.
#[derive(Default, Debug, Clone)]
pub struct RunResult {
    pub ticks_per_s: f64,
    /// Tick latency (tick sent -> all replies in, or its deadline when paced), µs.
    pub tick: HopStats,
    /// Exact mean of the tick latency, µs.
    pub mean_us: f64,
    pub spawn_ms: f64,
    pub startup_ms: f64,
    pub shutdown_ms: f64,
    /// leader CPU (user+sys) per tick
    pub leader_cpu_us: f64,
    /// leader voluntary context switches (= sleeps/wake-ups) per tick
    pub leader_wakes: f64,
    /// mean follower CPU per tick
    pub follower_cpu_us: f64,
    /// mean follower involuntary context switches per tick (preempted)
    pub follower_preempt: f64,
    pub leader_fds: u32,
    pub follower_fds_ready: u32,
    pub follower_fds: u32,
    pub bad_replies: u64,
    /// samples not delivered / listeners not notified (summed over ticks)
    pub short_deliveries: u64,
    pub short_notifies: u64,
    /// ticks that followers found only after their heal timeout (lost wake-ups)
    pub follower_heals: u64,
    /// see `replies::Stalls`
    pub stall_slices: u64,
    pub found_without_wakeup: u64,
    pub kicks: u64,
    pub byes: usize,
    pub killed: usize,
    pub dead_nodes_cleaned: u64,
    /// --kill-at: dead nodes Node::list found, and how long kill + waitpid + cleanup took
    pub kill_dead_found: u64,
    pub kill_cleanup_ms: f64,
    pub kill_reap_ms: f64,
    pub kill_list_ms: f64,
    pub kill_listed_nodes: u64,
    pub leftover_files: usize,
    pub leftover_shm: usize,
    /// paced: per-follower round trip (tick sent to that follower -> its reply read), µs
    pub rt: HopStats,
    /// paced: how late each tick started against its wall-clock schedule, µs
    pub jitter: HopStats,
    /// paced: replies that arrived after their tick's deadline (the next tick's start)
    pub late_replies: u64,
    /// paced: (follower, tick) pairs without a reply by the deadline
    pub missed_replies: u64,
    /// `--hosts`: followers on the hosts (the rest of N are here)
    pub remote: usize,
    /// `--hosts`: bytes of the frame to the first host
    pub host_frame_bytes: usize,
    /// `--hosts`: each host frame sent -> its answer back (the host's fan-out included), µs
    pub host_rtt: HopStats,
}

/// Tick latencies: percentiles from the HDR histogram, the mean exact.
#[derive(Default)]
pub struct TickTimes {
    hist: Durations,
    sum_ns: u64,
    count: u64,
}

impl TickTimes {
    pub fn record(&mut self, d: Duration) {
        let ns = d.as_nanos() as u64;
        self.hist.record(ns);
        self.sum_ns += ns;
        self.count += 1;
    }

    pub fn stats(&self) -> HopStats {
        self.hist.stats()
    }

    /// The mean in µs (of whole nanoseconds, as before the histogram).
    pub fn mean_us(&self) -> f64 {
        self.sum_ns.checked_div(self.count).map_or(0.0, |ns| ns as f64 / 1000.0)
    }
}

pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// A JSON object written field by field, numbers with a fixed number of decimals.
struct Obj(String);

impl Obj {
    fn new() -> Obj {
        Obj("{".to_string())
    }
    fn raw(&mut self, key: &str, value: impl Display) -> &mut Obj {
        if self.0.len() > 1 {
            self.0.push(',');
        }
        let _ = write!(self.0, "\"{key}\":{value}");
        self
    }
    /// A string that needs no escaping (names, validated prefixes).
    fn str(&mut self, key: &str, value: &str) -> &mut Obj {
        self.raw(key, format_args!("\"{value}\""))
    }
    fn num(&mut self, key: &str, value: f64, decimals: usize) -> &mut Obj {
        self.raw(key, format_args!("{value:.decimals$}"))
    }
    fn done(&mut self) -> String {
        self.0.push('}');
        std::mem::take(&mut self.0)
    }
}

fn pcts_json(p: &HopStats) -> String {
    Obj::new()
        .raw("count", p.count)
        .num("p50", p.p50, 1)
        .num("p90", p.p90, 1)
        .num("p99", p.p99, 1)
        .num("p999", p.p999, 1)
        .num("max", p.max, 1)
        .done()
}

/// What the whole `bench` invocation reports besides its runs.
pub struct Header<'a> {
    pub prefix: &'a str,
    pub ticks: usize,
    pub warmup: usize,
    pub repeat: usize,
    pub sched: &'a str,
    pub leader_sched: &'a str,
    pub reply: &'a str,
    pub nofile_soft_before: u64,
    pub nofile_soft: u64,
}

/// One measured run as the JSON report lists it.
pub struct Entry<'a> {
    pub variant: Variant,
    pub n: usize,
    pub rep: usize,
    pub pace: Option<Duration>,
    pub result: &'a RunResult,
}

pub fn json(h: &Header, runs: &[Entry]) -> String {
    let runs: Vec<String> = runs.iter().map(run_json).collect();
    Obj::new()
        .str("prefix", h.prefix)
        .raw("ticks", h.ticks)
        .raw("warmup", h.warmup)
        .raw("repeat", h.repeat)
        .str("sched", h.sched)
        .str("leader_sched", h.leader_sched)
        .str("reply", h.reply)
        .raw("nofile_soft_before", h.nofile_soft_before)
        .raw("nofile_soft", h.nofile_soft)
        .raw("runs", format_args!("[{}]", runs.join(",")))
        .done()
}

fn run_json(e: &Entry) -> String {
    let r = e.result;
    Obj::new()
        .str("variant", e.variant.name())
        .raw("n", e.n)
        .raw("rep", e.rep)
        .num("ticks_per_s", r.ticks_per_s, 1)
        .num("mean_us", r.mean_us, 1)
        .num("p50_us", r.tick.p50, 1)
        .num("p99_us", r.tick.p99, 1)
        .num("max_us", r.tick.max, 1)
        .num("spawn_ms", r.spawn_ms, 1)
        .num("startup_ms", r.startup_ms, 1)
        .num("shutdown_ms", r.shutdown_ms, 1)
        .num("leader_cpu_us_per_tick", r.leader_cpu_us, 1)
        .num("leader_wakes_per_tick", r.leader_wakes, 2)
        .num("follower_cpu_us_per_tick", r.follower_cpu_us, 1)
        .num("follower_preempt_per_tick", r.follower_preempt, 3)
        .raw("leader_fds", r.leader_fds)
        .raw("follower_fds_ready", r.follower_fds_ready)
        .raw("follower_fds", r.follower_fds)
        .raw("bad_replies", r.bad_replies)
        .raw("short_deliveries", r.short_deliveries)
        .raw("short_notifies", r.short_notifies)
        .raw("follower_heals", r.follower_heals)
        .raw("stall_slices", r.stall_slices)
        .raw("found_without_wakeup", r.found_without_wakeup)
        .raw("kicks", r.kicks)
        .raw("byes", r.byes)
        .raw("killed", r.killed)
        .raw("dead_nodes_cleaned", r.dead_nodes_cleaned)
        .raw("kill_dead_found", r.kill_dead_found)
        .num("kill_cleanup_ms", r.kill_cleanup_ms, 2)
        .num("kill_reap_ms", r.kill_reap_ms, 2)
        .num("kill_list_ms", r.kill_list_ms, 2)
        .raw("kill_listed_nodes", r.kill_listed_nodes)
        .raw("leftover_files", r.leftover_files)
        .raw("leftover_shm", r.leftover_shm)
        .raw("pace_ms", e.pace.map_or("null".to_string(), |p| format!("{:.3}", p.as_secs_f64() * 1000.0)))
        .raw("rt_us", pcts_json(&r.rt))
        .raw("jitter_us", pcts_json(&r.jitter))
        .raw("late_replies", r.late_replies)
        .raw("missed_replies", r.missed_replies)
        .raw("remote", r.remote)
        .raw("host_frame_bytes", r.host_frame_bytes)
        .raw("host_rtt_us", pcts_json(&r.host_rtt))
        .done()
}

pub fn row_header() -> String {
    format!(
        "{:<8} {:>4} {:>5} {:>8} {:>15} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6} {:>5} {:>5} {:>5} {:>4}",
        "variant",
        "N",
        "ticks",
        "ticks/s",
        "(min..max)",
        "mean_us",
        "p50_us",
        "p99_us",
        "max_us",
        "start_ms",
        "lcpu_us",
        "fcpu_us",
        "lwakes",
        "lfds",
        "ffds",
        "stall",
        "left"
    )
}

/// One table row: the median run of a (variant, N), with the spread of ticks/s over its repeats.
pub struct Row<'a> {
    pub variant: Variant,
    pub reply_per: bool,
    pub n: usize,
    pub ticks: usize,
    pub result: &'a RunResult,
    pub spread: (f64, f64),
}

pub fn row(w: &Row) -> String {
    let r = w.result;
    format!(
        "{:<8} {:>4} {:>5} {:>8.1} {:>15} {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>7.0} {:>7.1} {:>6.1} {:>5} {:>5} {:>5} {:>4}",
        format!("{}{}", w.variant.name(), if w.reply_per { "+r" } else { "" }),
        w.n,
        w.ticks,
        r.ticks_per_s,
        format!("({:.0}..{:.0})", w.spread.0, w.spread.1),
        r.mean_us,
        r.tick.p50,
        r.tick.p99,
        r.tick.max,
        r.startup_ms,
        r.leader_cpu_us,
        r.follower_cpu_us,
        r.leader_wakes,
        r.leader_fds,
        r.follower_fds,
        r.stall_slices,
        r.leftover_files + r.leftover_shm + r.killed
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys `swarm bench` reads (supervisor/src/bench.rs `RawFigures::of`), in the order the
    /// hand-written report had them.
    #[test]
    fn json_keeps_the_keys() {
        let r = RunResult { ticks_per_s: 1234.56, ..Default::default() };
        let h = Header {
            prefix: "p",
            ticks: 10,
            warmup: 2,
            repeat: 1,
            sched: "other",
            leader_sched: "other",
            reply: "shared",
            nofile_soft_before: 1024,
            nofile_soft: 4096,
        };
        let e = Entry { variant: Variant::Per, n: 3, rep: 0, pace: Some(Duration::from_millis(10)), result: &r };
        let s = json(&h, &[e]);
        assert!(s.starts_with(
            "{\"prefix\":\"p\",\"ticks\":10,\"warmup\":2,\"repeat\":1,\"sched\":\"other\",\"leader_sched\":\"other\",\
             \"reply\":\"shared\",\"nofile_soft_before\":1024,\"nofile_soft\":4096,\"runs\":[{\"variant\":\"per\",\
             \"n\":3,\"rep\":0,\"ticks_per_s\":1234.6,\"mean_us\":0.0,\"p50_us\":0.0,"
        ));
        assert!(s.ends_with(
            "\"pace_ms\":10.000,\"rt_us\":{\"count\":0,\"p50\":0.0,\"p90\":0.0,\"p99\":0.0,\"p999\":0.0,\"max\":0.0},\
             \"jitter_us\":{\"count\":0,\"p50\":0.0,\"p90\":0.0,\"p99\":0.0,\"p999\":0.0,\"max\":0.0},\
             \"late_replies\":0,\"missed_replies\":0,\"remote\":0,\"host_frame_bytes\":0,\
             \"host_rtt_us\":{\"count\":0,\"p50\":0.0,\"p90\":0.0,\"p99\":0.0,\"p999\":0.0,\"max\":0.0}}]}"
        ));
    }

    #[test]
    fn tick_mean_is_exact() {
        let mut t = TickTimes::default();
        for us in [100, 200, 600] {
            t.record(Duration::from_micros(us));
        }
        assert_eq!(t.mean_us(), 300.0);
        assert_eq!(t.stats().count, 3);
    }
}
