//! The command line. Every flag keeps the name and meaning of the hand parser it replaced:
//! `swarm bench`, `scripts/bench-run.sh` and `scripts/bench-fanout.sh` call it unchanged.
//! Raw flags become resolved values here (a period, a list of variants, `Option` for "never").

use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::wire::Variant;

#[derive(Parser, Debug)]
#[command(
    name = "swarm-fanout",
    about = "Raw iceoryx2 fan-out baseline: one tick to N sleeping processes, one reply each",
    arg_required_else_help = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Cmd,
}

#[derive(Subcommand, Debug)]
pub enum Cmd {
    /// Lead: spawn N followers per (variant, N), tick them, report rates and percentiles.
    Bench(BenchArgs),
    /// Internal: one follower, started by `bench`.
    #[command(hide = true)]
    Follow(FollowArgs),
    /// Remove /dev/shm/P*, /dev/shm/P*/ and /tmp/P*/ (after a crashed run).
    Clean(CleanArgs),
    /// A host of `bench --hosts`: a Zenoh router on ENDPOINT; each host frame it hears is one
    /// lockstep tick fanned out to its followers (as many as the first frame names), answered
    /// once every follower replied. Says `listening on ENDPOINT`; ends when stdin closes.
    Host(HostArgs),
}

impl Cmd {
    pub fn name(&self) -> &'static str {
        match self {
            Cmd::Bench(_) => "bench",
            Cmd::Follow(_) => "follow",
            Cmd::Clean(_) => "clean",
            Cmd::Host(_) => "host",
        }
    }
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Follower counts, N[,N...].
    #[arg(long = "n", value_name = "N", required = true, value_delimiter = ',', value_parser = positive)]
    pub ns: Vec<usize>,
    /// Measured ticks per run.
    #[arg(long, value_name = "T", value_parser = positive)]
    pub ticks: usize,
    /// Unmeasured ticks first.
    #[arg(long, value_name = "W", default_value_t = 20)]
    pub warmup: usize,
    /// Run every (variant, N) R times, interleaved; report the median run.
    #[arg(long, value_name = "R", default_value_t = 1, value_parser = positive)]
    pub repeat: usize,
    /// Base of the per-run iceoryx2 prefix, 1..24 chars of [A-Za-z0-9_-] (default sfo<pid>).
    #[arg(long, value_name = "P", value_parser = prefix)]
    pub prefix: Option<String>,
    /// shared | per | keyed | per-sem | both (= shared,per) | all (= shared,per,keyed),
    /// comma-separated. per-sem: per with each tick event on a semaphore instead of a unix
    /// datagram socket; its followers sleep in sem_wait and ignore --heal-ms.
    #[arg(long = "variant", value_name = "V", default_value = "both", value_parser = variants)]
    pub variants: Variants,
    /// The followers' scheduling policy.
    #[arg(long, value_enum, default_value_t = Sched::Other)]
    pub sched: Sched,
    /// The leader's scheduling policy.
    #[arg(long, value_enum, default_value_t = Sched::Other)]
    pub leader_sched: Sched,
    /// Followers re-check for missed ticks after MS idle.
    #[arg(long, value_name = "MS", default_value_t = 200)]
    pub heal_ms: u64,
    /// Keep iceoryx2's automatic dead-node scans on (to measure them).
    #[arg(long)]
    pub scan: bool,
    /// Where the per-run root folder is created.
    #[arg(long, value_name = "DIR", default_value = "/tmp")]
    pub root_base: String,
    /// SIGKILL follower 0 before tick K, clean its dead node, go on with N-1 (0 = never).
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub kill_at: u64,
    /// Paced instead of lockstep: a tick every MS ms of wall time (10 = 100 Hz), in (0, 10000];
    /// replies of a tick count until the next tick starts (as `swarm run --mode realtime`);
    /// reports every follower's round trip (rt_us); SFO_DEBUG=1 names the followers that
    /// missed each tick.
    #[arg(long = "pace-ms", value_name = "MS", value_parser = pace)]
    pub pace: Option<Duration>,
    /// shared (one reply service, N publishers) | per (one reply service per follower; the
    /// reply event id names the follower).
    #[arg(long, value_name = "R", value_enum, default_value_t = Replies::Shared)]
    pub reply: Replies,
    /// Robots on hosts too (`tcp/HOST:PORT` of `swarm-fanout host`s, placement order): each N
    /// is placed as `swarm run --hosts` places robots (N/(H+1) here, round robin); the leader
    /// fans out to its share and sends each host one frame a tick over Zenoh, the bytes of a
    /// run's host frame with every sense of that host's robots, and waits for its answer (a
    /// command per robot) after the host's own fan-out. Lockstep only.
    #[arg(long, value_name = "E1[,E2...]", value_delimiter = ',', conflicts_with = "pace")]
    pub hosts: Vec<String>,
    /// With --hosts: the bytes of each sense in a host's frame, its message in the table not
    /// counted (default: the largest sense of 12 neighbours; at most 1 MiB). hosts-bench passes
    /// what the run's own frames held, so the baseline sends the run's bytes.
    #[arg(long, value_name = "B", requires = "hosts", value_parser = clap::value_parser!(u64).range(1..=1 << 20))]
    pub sense_bytes: Option<u64>,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Print the table header first.
    #[arg(long)]
    pub header: bool,
}

impl BenchArgs {
    /// The `idx`-th run of this invocation (1-based), its namespace named after `base`: e.g.
    /// prefix "sfo1234_3p_", root "/tmp/sfo1234_3p/".
    pub fn run(&self, base: &str, idx: usize, n: usize, variant: Variant) -> Run {
        let tag = format!("{base}_{idx}{}", &variant.name()[..1]);
        Run {
            variant,
            n,
            ticks: self.ticks,
            warmup: self.warmup,
            prefix: format!("{tag}_"),
            root: format!("{}/{tag}/", self.root_base.trim_end_matches('/')),
            sched: self.sched,
            heal_ms: self.heal_ms,
            scan: self.scan,
            kill_at: (self.kill_at > 0).then_some(self.kill_at),
            reply_per: self.reply == Replies::Per,
            pace: self.pace,
        }
    }
}

/// `swarm-fanout host`'s arguments.
#[derive(Args, Debug)]
pub struct HostArgs {
    /// Where it listens (`tcp/HOST:PORT`).
    pub endpoint: String,
    /// How it wakes its followers (one variant).
    #[arg(long, value_enum, default_value_t = Variant::Per)]
    pub variant: Variant,
    /// Its iceoryx2 prefix, 1..24 chars of [A-Za-z0-9_-] (default sfh<pid>).
    #[arg(long, value_name = "P", value_parser = prefix)]
    pub prefix: Option<String>,
    /// Where its root folder is created.
    #[arg(long, value_name = "DIR", default_value = "/tmp")]
    pub root_base: String,
    /// Its followers' scheduling policy.
    #[arg(long, value_enum, default_value_t = Sched::Other)]
    pub sched: Sched,
    /// Followers re-check for missed ticks after MS idle.
    #[arg(long, value_name = "MS", default_value_t = 200)]
    pub heal_ms: u64,
}

impl HostArgs {
    /// The run of its `n` followers: lockstep, as many ticks as frames come.
    pub fn run(&self, n: usize) -> Run {
        let tag = self.prefix.clone().unwrap_or_else(|| format!("sfh{}", std::process::id()));
        Run {
            variant: self.variant,
            n,
            ticks: 0,
            warmup: 0,
            prefix: format!("{tag}_"),
            root: format!("{}/{tag}/", self.root_base.trim_end_matches('/')),
            sched: self.sched,
            heal_ms: self.heal_ms,
            scan: false,
            kill_at: None,
            reply_per: false,
            pace: None,
        }
    }
}

/// One (variant, N) run, resolved from `bench`'s arguments.
pub struct Run {
    pub variant: Variant,
    pub n: usize,
    pub ticks: usize,
    pub warmup: usize,
    pub prefix: String,
    pub root: String,
    /// scheduling policy of the followers
    pub sched: Sched,
    /// followers look for missed ticks after this long without a wake-up
    pub heal_ms: u64,
    /// keep iceoryx2's automatic dead-node scans on (default off)
    pub scan: bool,
    /// SIGKILL follower 0 before this tick and continue with the others
    pub kill_at: Option<u64>,
    /// one reply service per follower + event ids as follower index (instead of one shared)
    pub reply_per: bool,
    /// paced: a tick every this long on the wall clock (None = lockstep)
    pub pace: Option<Duration>,
}

#[derive(Args, Debug)]
pub struct FollowArgs {
    #[arg(long)]
    pub leader_pid: u32,
    #[arg(long)]
    pub index: usize,
    #[arg(long)]
    pub warmup: u64,
    #[arg(long, value_enum)]
    pub variant: Variant,
    #[arg(long)]
    pub prefix: String,
    #[arg(long)]
    pub root: String,
    #[arg(long, value_enum, default_value_t = Sched::Other)]
    pub sched: Sched,
    #[arg(long, default_value_t = 200)]
    pub heal_ms: u64,
    #[arg(long)]
    pub scan: bool,
    #[arg(long)]
    pub reply_per: bool,
}

#[derive(Args, Debug)]
pub struct CleanArgs {
    /// What the leftovers' names start with (at least 4 characters, not iox2...).
    #[arg(long)]
    pub prefix: String,
}

/// A scheduling policy (`sched_setscheduler`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Sched {
    Other,
    /// SCHED_BATCH: no wakeup preemption.
    Batch,
    /// SCHED_IDLE.
    Idle,
    /// SCHED_FIFO at priority 10, as `swarm run`'s physics asks for (reset
    /// on fork: followers the leader spawns run at the default).
    Fifo,
}

impl Sched {
    pub fn name(self) -> &'static str {
        match self {
            Sched::Other => "other",
            Sched::Batch => "batch",
            Sched::Idle => "idle",
            Sched::Fifo => "fifo",
        }
    }
}

/// How the followers reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Replies {
    Shared,
    Per,
}

impl Replies {
    pub fn name(self) -> &'static str {
        match self {
            Replies::Shared => "shared",
            Replies::Per => "per",
        }
    }
}

/// The variants of `--variant`, in order, `both` and `all` expanded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Variants(pub Vec<Variant>);

fn variants(s: &str) -> Result<Variants, String> {
    let mut v = Vec::new();
    for part in s.split(',') {
        match part {
            "both" => v.extend([Variant::Shared, Variant::Per]),
            "all" => v.extend([Variant::Shared, Variant::Per, Variant::Keyed]),
            p => v.push(
                Variant::from_str(p, false).map_err(|_| format!("unknown variant {p:?} (shared|per|keyed|per-sem)"))?,
            ),
        }
    }
    Ok(Variants(v))
}

fn positive(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) => Err("must be > 0".into()),
        Ok(v) => Ok(v),
        Err(e) => Err(format!("{s:?}: {e}")),
    }
}

fn prefix(s: &str) -> Result<String, String> {
    if s.is_empty() || s.len() > 24 || !s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') {
        return Err("must be 1..24 chars of [A-Za-z0-9_-]".into());
    }
    Ok(s.to_string())
}

fn pace(s: &str) -> Result<Duration, String> {
    match s.parse::<f64>() {
        Ok(ms) if ms.is_finite() && ms > 0.0 && ms <= 10_000.0 => Ok(Duration::from_secs_f64(ms / 1000.0)),
        _ => Err(format!("takes a period in milliseconds in (0, 10000], got {s:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bench(args: &[&str]) -> Result<BenchArgs, clap::Error> {
        let argv = ["swarm-fanout", "bench"].iter().chain(args);
        Cli::try_parse_from(argv).map(|c| match c.command {
            Cmd::Bench(b) => b,
            other => panic!("parsed as {other:?}"),
        })
    }

    #[test]
    fn defaults_are_the_hand_parsers() {
        let b = bench(&["--n", "10", "--ticks", "5"]).unwrap();
        assert_eq!(b.ns, [10]);
        assert_eq!((b.ticks, b.warmup, b.repeat, b.heal_ms), (5, 20, 1, 200));
        assert_eq!(b.variants, Variants(vec![Variant::Shared, Variant::Per]));
        assert_eq!((b.sched, b.leader_sched, b.reply), (Sched::Other, Sched::Other, Replies::Shared));
        assert_eq!((b.prefix.as_deref(), b.pace), (None, None));
        let run = b.run("sfo1", 3, 10, Variant::Per);
        assert_eq!((run.prefix.as_str(), run.root.as_str()), ("sfo1_3p_", "/tmp/sfo1_3p/"));
        assert_eq!((run.kill_at, run.reply_per, run.sched), (None, false, Sched::Other));
        assert!(!b.scan && !b.json && !b.header);
    }

    /// The hosts' baseline is lockstep: a period with it is a bad command line (exit 2); a
    /// sense size is for hosts, from 1 byte.
    #[test]
    fn hosts_take_lockstep_only_and_a_sense_size_needs_hosts() {
        let b = bench(&["--n", "6", "--ticks", "5", "--hosts", "tcp/127.0.0.1:1,tcp/127.0.0.1:2"]).unwrap();
        assert_eq!(b.hosts, ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]);
        let sized = bench(&["--n", "6", "--ticks", "5", "--hosts", "tcp/127.0.0.1:1", "--sense-bytes", "190"]).unwrap();
        assert_eq!(sized.sense_bytes, Some(190));
        assert!(bench(&["--n", "6", "--ticks", "5", "--sense-bytes", "190"]).is_err(), "a sense size needs hosts");
        assert!(bench(&["--n", "6", "--ticks", "5", "--hosts", "tcp/127.0.0.1:1", "--sense-bytes", "0"]).is_err());
        let e = bench(&["--n", "6", "--ticks", "5", "--hosts", "tcp/127.0.0.1:1", "--pace-ms", "10"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict);
        assert_eq!(e.exit_code(), 2);
    }

    /// What `swarm bench` passes (supervisor/src/bench.rs `Bench::fanout`).
    #[test]
    fn swarm_bench_invocation_parses() {
        let b = bench(&[
            "--n",
            "200",
            "--ticks",
            "500",
            "--variant",
            "per",
            "--json",
            "--root-base",
            "/dev/shm",
            "--prefix",
            "bf123k4",
            "--pace-ms",
            "10",
        ])
        .unwrap();
        assert_eq!((b.ns.as_slice(), b.ticks, b.json), ([200usize].as_slice(), 500, true));
        assert_eq!(b.variants, Variants(vec![Variant::Per]));
        assert_eq!(b.prefix.as_deref(), Some("bf123k4"));
        assert_eq!(b.pace, Some(Duration::from_millis(10)));
    }

    #[test]
    fn lists_expand_and_trim() {
        let b =
            bench(&["--n", "10, 50,100", "--ticks", "1", "--variant", "all,per", "--root-base", "/dev/shm/"]).unwrap();
        assert_eq!(b.ns, [10, 50, 100]);
        assert_eq!(b.variants, Variants(vec![Variant::Shared, Variant::Per, Variant::Keyed, Variant::Per]));
        assert_eq!(b.run("x", 1, 10, Variant::Keyed).root, "/dev/shm/x_1k/");
    }

    /// `all` stays the three socket variants it always meant; the semaphore one is asked for.
    #[test]
    fn per_sem_is_named_and_not_in_all() {
        let b = bench(&["--n", "10", "--ticks", "1", "--variant", "per,per-sem"]).unwrap();
        assert_eq!(b.variants, Variants(vec![Variant::Per, Variant::PerSem]));
        let b = bench(&["--n", "10", "--ticks", "1", "--variant", "all"]).unwrap();
        assert!(!b.variants.0.contains(&Variant::PerSem));
        let argv = ["swarm-fanout", "follow", "--index", "0", "--warmup", "1", "--variant", "per-sem"];
        let argv = argv.iter().chain(&["--prefix", "p_1p_", "--root", "/tmp/p_1p/", "--leader-pid", "1"]);
        let Cmd::Follow(f) = Cli::try_parse_from(argv).unwrap().command else { panic!("not follow") };
        assert_eq!(f.variant, Variant::PerSem);
    }

    #[test]
    fn bad_values_are_refused() {
        for bad in [
            &["--n", "0", "--ticks", "1"][..],
            &["--n", "1", "--ticks", "0"],
            &["--n", "1", "--ticks", "1", "--repeat", "0"],
            &["--n", "1", "--ticks", "1", "--variant", "wide"],
            &["--n", "1", "--ticks", "1", "--pace-ms", "0"],
            &["--n", "1", "--ticks", "1", "--pace-ms", "10001"],
            &["--n", "1", "--ticks", "1", "--pace-ms", "NaN"],
            &["--n", "1", "--ticks", "1", "--prefix", "a/b"],
            &["--n", "1", "--ticks", "1", "--prefix", "abcdefghijklmnopqrstuvwxy"],
            &["--n", "1", "--ticks", "1", "--reply", "both"],
            &["--n", "1", "--ticks", "1", "--sched", "deadline"],
            &["--ticks", "1"],
        ] {
            assert!(bench(bad).is_err(), "{bad:?} was accepted");
        }
    }

    /// What the leader passes to each follower (leader::spawn).
    #[test]
    fn follower_invocation_parses() {
        let argv = [
            "swarm-fanout",
            "follow",
            "--index",
            "3",
            "--warmup",
            "20",
            "--variant",
            "keyed",
            "--prefix",
            "p_1k_",
            "--root",
            "/tmp/p_1k/",
            "--leader-pid",
            "42",
            "--sched",
            "batch",
            "--heal-ms",
            "50",
            "--scan",
            "--reply-per",
        ];
        let Cmd::Follow(f) = Cli::try_parse_from(argv).unwrap().command else { panic!("not follow") };
        assert_eq!((f.index, f.warmup, f.variant, f.leader_pid), (3, 20, Variant::Keyed, 42));
        assert_eq!((f.sched, f.heal_ms, f.scan, f.reply_per), (Sched::Batch, 50, true, true));
    }
}
