//! `swarm-fanout`: the raw iceoryx2 fan-out baseline.
//!
//! One binary, two roles:
//!
//! * `swarm-fanout bench --n N[,N..] --ticks T [--prefix P] [--variant ...] [--json]` is the
//!   leader. For every N and variant it creates a private iceoryx2 namespace (unique
//!   `global.prefix`, own root path under /tmp), creates all services sized for N, spawns N
//!   followers (this same executable), waits until all are ready, then runs a lockstep loop:
//!   publish the tick message(s) + notify, sleep on a WaitSet until all N replies of that tick
//!   arrived, repeat. At the end it tells the followers to exit, collects their CPU usage,
//!   reaps them and removes every file and shared-memory object of the namespace.
//! * `swarm-fanout follow ...` is a follower (spawned by the leader, not meant for humans).
//! * `swarm-fanout clean --prefix P` removes leftovers (/dev/shm/P*, /tmp/P*/) of crashed runs.
//!
//! `--pace-ms MS` turns the lockstep loop into the realtime one: a tick every MS ms of wall time,
//! replies counted until the next tick is due, each follower's round trip measured (`rt_us`).
//!
//! Variants (how the leader reaches the followers):
//! * `shared`: one tick pub-sub service with N subscribers + one event service with N
//!   listeners; every follower receives the same sample.
//! * `per`: N pub-sub services (`sfo/sense/i`, 1 subscriber each) + N event services
//!   (`sfo/sense_ev/i`, 1 listener each): every follower gets its own message.
//! * `keyed`: N pub-sub services as in `per`, but one event service with N listeners; the
//!   leader wakes each follower with `Notifier::notify_single_listener(ListenerKey)`.
//!
//! Replies: one shared reply pub-sub service (N publishers, 1 subscriber) + one shared reply
//! event service (N notifiers, 1 listener); with `--reply per` one reply service per follower
//! and the follower index as event id, so the leader reads exactly the subscribers that notified.
//!
//! Nobody busy-polls: every process sleeps in `WaitSet::wait_and_process_once_with_timeout`.
//! The timeouts only matter when something went wrong: iceoryx2 0.10 can lose a wake-up (a
//! listener's shared notification state sticks at NOTIFIED with no datagram queued, so every
//! later notify is skipped). After the timeout (leader 100 ms without progress, follower
//! `--heal-ms` idle) the process calls `Listener::try_wait`, which resets that state, and reads
//! its subscriber(s) anyway. The leader also re-notifies followers that have not answered.

use std::cell::Cell;
use std::fmt::Write as _;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::{ListenerKey, Notifier};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

type Svc = ipc::Service;

/// `Tick::kind` values.
const KIND_TICK: u32 = 0;
const KIND_EXIT: u32 = 1;
/// `Reply::tick` of the "I am ready" message.
const READY: u64 = u64::MAX;
/// `Reply::tick` of the "bye, here is my CPU usage" message.
const BYE: u64 = u64::MAX - 1;
/// `Tick::target` in the shared variant (the message is for everybody).
const ALL: u32 = u32::MAX;

/// Leader -> follower. Small, fixed size, written straight into the loaned sample.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("swarm_fanout::Tick")]
pub struct Tick {
    pub tick: u64,
    pub kind: u32,
    /// Follower index this message is for (`per`/`keyed`) or `ALL` (`shared`).
    pub target: u32,
    pub data: [f64; 4],
}

/// Follower -> leader.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("swarm_fanout::Reply")]
pub struct Reply {
    pub tick: u64,
    pub index: u32,
    /// Open file descriptors of the follower (measured on tick 2 and when ready).
    pub fds: u32,
    /// Times the follower found a tick only after its heal timeout (lost wake-up).
    pub heals: u32,
    pub _pad: u32,
    /// tick reply: `[tick.data[0], index, 2 * tick.data[2], ok]`, ok = 1.0 if the tick was
    /// meant for us; BYE: `[cpu_us, voluntary csw, involuntary csw, measured ticks]`.
    pub data: [f64; 4],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Variant {
    Shared,
    Per,
    Keyed,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Variant::Shared => "shared",
            Variant::Per => "per",
            Variant::Keyed => "keyed",
        }
    }
    fn parse(s: &str) -> Result<Self> {
        match s {
            "shared" => Ok(Variant::Shared),
            "per" => Ok(Variant::Per),
            "keyed" => Ok(Variant::Keyed),
            _ => bail!("unknown variant {s:?} (shared|per|keyed)"),
        }
    }
    /// one pub-sub service per follower?
    fn per_follower_data(self) -> bool {
        self != Variant::Shared
    }
    /// one event service per follower?
    fn per_follower_event(self) -> bool {
        self == Variant::Per
    }
    fn tick_service(self, index: usize) -> String {
        if self.per_follower_data() { format!("sfo/sense/{index}") } else { "sfo/tick".to_string() }
    }
    fn tick_event(self, index: usize) -> String {
        if self.per_follower_event() { format!("sfo/sense_ev/{index}") } else { "sfo/tick_ev".to_string() }
    }
}

const REPLY_SERVICE: &str = "sfo/reply";
const REPLY_EVENT: &str = "sfo/reply_ev";

// ---------------------------------------------------------------------------------------------
// small helpers

/// iceoryx2's semantic-string errors are not `std::error::Error`; turn any Debug error into anyhow.
fn sem<T, E: std::fmt::Debug>(r: std::result::Result<T, E>, what: &str) -> Result<T> {
    r.map_err(|e| anyhow!("{what}: {e:?}"))
}

fn service_name(s: &str) -> Result<ServiceName> {
    sem(ServiceName::new(s), "service name")
}

/// The iceoryx2 config of one run: its own prefix and root path, no automatic dead-node scans
/// (unless `scan`, to measure what they cost).
fn make_config(prefix: &str, root: &str, scan: bool) -> Result<Config> {
    let mut config = Config::default();
    config.global.prefix = sem(FileName::new(prefix.as_bytes()), "invalid prefix")?;
    config.global.set_root_path(&sem(Path::new(root.as_bytes()), "invalid root path")?);
    // Every node creation / service open / node drop would otherwise list all nodes of the
    // namespace and probe each one (O(N) per process => O(N^2) at startup).
    config.global.node.cleanup_dead_nodes_on_creation = scan;
    config.global.node.cleanup_dead_nodes_on_destruction = scan;
    config.global.service.cleanup_dead_nodes_on_open = scan;
    Ok(config)
}

fn count_fds() -> u32 {
    // read_dir itself holds one descriptor while iterating
    std::fs::read_dir("/proc/self/fd").map(|d| d.count().saturating_sub(1) as u32).unwrap_or(0)
}

#[derive(Debug, Clone, Copy, Default)]
struct Usage {
    cpu_us: f64,
    nvcsw: f64,
    nivcsw: f64,
}

impl Usage {
    fn since(self, earlier: Usage) -> Usage {
        Usage {
            cpu_us: self.cpu_us - earlier.cpu_us,
            nvcsw: self.nvcsw - earlier.nvcsw,
            nivcsw: self.nivcsw - earlier.nivcsw,
        }
    }
}

#[allow(unsafe_code)]
fn usage_self() -> Usage {
    // SAFETY: getrusage only writes the struct we pass; all-zero is a valid rusage.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return Usage::default();
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 * 1e6 + t.tv_usec as f64;
    Usage { cpu_us: tv(ru.ru_utime) + tv(ru.ru_stime), nvcsw: ru.ru_nvcsw as f64, nivcsw: ru.ru_nivcsw as f64 }
}

/// Raise RLIMIT_NOFILE's soft limit to the hard limit; returns (old soft, new soft).
#[allow(unsafe_code)]
fn raise_nofile_limit() -> (u64, u64) {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit only read/write the rlimit struct we pass.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 {
            return (0, 0);
        }
        let old = lim.rlim_cur;
        lim.rlim_cur = lim.rlim_max;
        if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
            return (old, old);
        }
        (old, lim.rlim_cur)
    }
}

/// Follower: get SIGKILLed when the leader (the thread that spawned us) dies, and make sure it
/// did not die before the prctl took effect.
#[allow(unsafe_code)]
fn die_with_parent(leader_pid: u32) -> Result<()> {
    // SAFETY: PR_SET_PDEATHSIG takes a plain signal number, no pointers.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        bail!("prctl(PR_SET_PDEATHSIG): {}", std::io::Error::last_os_error());
    }
    let ppid = std::os::unix::process::parent_id();
    if ppid != leader_pid {
        bail!("leader {leader_pid} already gone (parent is now {ppid})");
    }
    Ok(())
}

/// iceoryx2 0.10 opens its files and shm objects without O_CLOEXEC, so a spawned child
/// inherits every descriptor of the leader (node monitor, port tags, data segments, sockets...).
/// Close them all in the child before it builds its own node.
#[allow(unsafe_code)]
fn close_inherited_fds() -> Result<()> {
    // SAFETY: close_range(3, ~0, 0) only closes descriptors; at this point (first thing in
    // the follower) nothing in this process uses a descriptor >= 3.
    let rc = unsafe { libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, 0u32) };
    if rc != 0 {
        bail!("close_range: {}", std::io::Error::last_os_error());
    }
    Ok(())
}

/// Optionally switch this process to SCHED_BATCH (no wakeup preemption) or SCHED_IDLE.
#[allow(unsafe_code)]
fn set_sched(policy: &str) -> Result<()> {
    let pol = match policy {
        "other" => return Ok(()),
        "batch" => libc::SCHED_BATCH,
        "idle" => libc::SCHED_IDLE,
        _ => bail!("unknown scheduling policy {policy:?} (other|batch|idle)"),
    };
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling process with a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, pol, &param) };
    if rc != 0 {
        bail!("sched_setscheduler({policy}): {}", std::io::Error::last_os_error());
    }
    Ok(())
}

struct Args {
    rest: Vec<String>,
}

impl Args {
    fn flag(&mut self, name: &str) -> bool {
        if let Some(p) = self.rest.iter().position(|a| a == name) {
            self.rest.remove(p);
            true
        } else {
            false
        }
    }
    fn opt(&mut self, name: &str) -> Result<Option<String>> {
        if let Some(p) = self.rest.iter().position(|a| a == name) {
            if p + 1 >= self.rest.len() {
                bail!("{name} needs a value");
            }
            let v = self.rest.remove(p + 1);
            self.rest.remove(p);
            Ok(Some(v))
        } else {
            Ok(None)
        }
    }
    fn req(&mut self, name: &str) -> Result<String> {
        self.opt(name)?.ok_or_else(|| anyhow!("missing {name}"))
    }
    fn num<T: std::str::FromStr>(&mut self, name: &str, default: T) -> Result<T>
    where
        T::Err: std::error::Error + Send + Sync + 'static,
    {
        match self.opt(name)? {
            Some(v) => v.parse().with_context(|| format!("{name} {v:?}")),
            None => Ok(default),
        }
    }
    fn finish(self) -> Result<()> {
        if !self.rest.is_empty() {
            bail!("unexpected arguments: {:?}", self.rest);
        }
        Ok(())
    }
}

const USAGE: &str = "usage:
  swarm-fanout bench --n N[,N...] --ticks T [options]
      --warmup W          unmeasured ticks first (default 20)
      --repeat R          run every (variant, N) R times, interleaved; report the median run
      --prefix P          base of the per-run iceoryx2 prefix (default sfo<pid>)
      --variant V[,V..]   shared | per | keyed | both (= shared,per, default) | all
      --sched S           followers' scheduling policy: other (default) | batch | idle
      --leader-sched S    the leader's policy
      --heal-ms MS        followers re-check for missed ticks after MS idle (default 200)
      --scan              keep iceoryx2's automatic dead-node scans on (to measure them)
      --root-base DIR     where the per-run root folder is created (default /tmp)
      --kill-at K         SIGKILL follower 0 before tick K, clean its dead node, go on with N-1
      --pace-ms MS        paced instead of lockstep: a tick every MS ms of wall time (10 = 100 Hz),
                          replies of a tick count until the next tick starts (as `swarm run
                          --mode realtime`); reports every follower's round trip (rt_us);
                          SFO_DEBUG=1 names the followers that missed each tick
      --reply R           shared (one reply service, N publishers; default) | per (one reply
                          service per follower; the reply event id names the follower)
      --json              one JSON object instead of the table
      --header            print the table header first
  swarm-fanout clean --prefix P    remove /dev/shm/P*, /dev/shm/P*/ and /tmp/P*/ (after a crashed run)
  swarm-fanout follow ...          (internal: started by bench)";

fn main() {
    let mut argv: Vec<String> = std::env::args().skip(1).collect();
    if argv.is_empty() {
        eprintln!("{USAGE}");
        std::process::exit(2);
    }
    let cmd = argv.remove(0);
    let args = Args { rest: argv };
    let res = match cmd.as_str() {
        "bench" => bench(args),
        "follow" => follow(args),
        "clean" => clean_cmd(args),
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => Err(anyhow!("unknown command {other:?}\n{USAGE}")),
    };
    if let Err(e) = res {
        eprintln!("swarm-fanout {cmd}: error: {e:#}");
        std::process::exit(1);
    }
}

// ---------------------------------------------------------------------------------------------
// follower

fn follow(mut a: Args) -> Result<()> {
    let leader_pid: u32 = a.req("--leader-pid")?.parse()?;
    // first thing: never outlive the leader, and drop the descriptors inherited from it
    die_with_parent(leader_pid)?;
    close_inherited_fds()?;
    set_log_level_from_env_or(LogLevel::Warn);

    let index: usize = a.req("--index")?.parse()?;
    let warmup: u64 = a.req("--warmup")?.parse()?;
    let variant = Variant::parse(&a.req("--variant")?)?;
    let prefix = a.req("--prefix")?;
    let root = a.req("--root")?;
    let sched = a.opt("--sched")?.unwrap_or_else(|| "other".into());
    let heal = Duration::from_millis(a.num("--heal-ms", 200u64)?);
    let scan = a.flag("--scan");
    let reply_per = a.flag("--reply-per");
    a.finish()?;
    set_sched(&sched)?;

    let config = make_config(&prefix, &root, scan)?;
    let node = NodeBuilder::new()
        .name(&sem(NodeName::new(&format!("f{index}")), "node name")?)
        .config(&config)
        .create::<Svc>()
        .context("follower node")?;

    // Opening needs no sizes: only what a builder call sets is verified against the existing
    // service (and must be <= what the creator chose). The payload type must match.
    let tick_svc = node
        .service_builder(&service_name(&variant.tick_service(index))?)
        .publish_subscribe::<Tick>()
        .open()
        .context("open tick service")?;
    let tick_ev =
        node.service_builder(&service_name(&variant.tick_event(index))?).event().open().context("open tick event")?;
    let reply_name = if reply_per { format!("sfo/cmd/{index}") } else { REPLY_SERVICE.to_string() };
    let reply_svc = node
        .service_builder(&service_name(&reply_name)?)
        .publish_subscribe::<Reply>()
        .open()
        .context("open reply service")?;
    let reply_ev = node.service_builder(&service_name(REPLY_EVENT)?).event().open().context("open reply event")?;

    let port_name = sem(PortName::new(&format!("f{index}")), "port name")?;
    let sub = tick_svc.subscriber_builder().create().context("subscriber")?;
    // the name lets the leader find this listener in Notifier::for_each_listener (keyed)
    let listener = tick_ev.listener_builder().name(&port_name).create().context("listener")?;
    let publisher = reply_svc.publisher_builder().create().context("publisher")?;
    // with per-follower reply services the event id tells the leader whose reply to read
    let event_id = EventId::new(if reply_per { index } else { 0 });
    let notifier = reply_ev.notifier_builder().default_event_id(event_id).create().context("notifier")?;
    drop((tick_svc, tick_ev, reply_svc, reply_ev)); // ports keep their service alive

    let waitset = WaitSetBuilder::new().create::<Svc>().context("waitset")?;
    let guard = waitset.attach_notification(&listener).context("attach listener")?;

    let send = |reply: Reply| -> Result<()> {
        let sample = sem(publisher.loan_uninit(), "loan_uninit")?;
        sem(sample.write_payload(reply).send(), "send")?;
        sem(notifier.notify(), "notify")?;
        Ok(())
    };

    send(Reply { tick: READY, index: index as u32, fds: count_fds(), heals: 0, _pad: 0, data: [0.0; 4] })
        .context("ready")?;

    let mut st = FollowerState::default();
    // Handle what is there: consume the notification(s) first, then the samples (a sample is
    // always sent before its notify, so nothing is missed in this order).
    let process = |st: &mut FollowerState| -> Result<usize> {
        sem(listener.try_wait(|_| {}), "listener.try_wait")?;
        let mut got = 0;
        while let Some(sample) = sem(sub.receive(), "receive")? {
            let tick = *sample.payload();
            drop(sample); // give the chunk back before replying
            got += 1;
            let reply = if tick.kind == KIND_EXIT {
                let u = st.measure_from.map(|from| usage_self().since(from)).unwrap_or_default();
                st.exit = true;
                Reply {
                    tick: BYE,
                    index: index as u32,
                    fds: st.fds,
                    heals: st.heals,
                    _pad: 0,
                    data: [u.cpu_us, u.nvcsw, u.nivcsw, st.measured as f64],
                }
            } else {
                if tick.tick == warmup + 1 {
                    st.measure_from = Some(usage_self());
                }
                if st.measure_from.is_some() {
                    st.measured += 1;
                }
                if tick.tick == 2 {
                    st.fds = count_fds();
                }
                let ok = tick.target == ALL || tick.target as usize == index;
                Reply {
                    tick: tick.tick,
                    index: index as u32,
                    fds: st.fds,
                    heals: st.heals,
                    _pad: 0,
                    data: [tick.data[0], index as f64, 2.0 * tick.data[2], if ok { 1.0 } else { 0.0 }],
                }
            };
            send(reply)?;
            if st.exit {
                break;
            }
        }
        Ok(got)
    };
    loop {
        let mut woke = false;
        let mut err: Option<anyhow::Error> = None;
        let run = waitset.wait_and_process_once_with_timeout(
            |id: WaitSetAttachmentId<Svc>| {
                if id.has_event_from(&guard) {
                    woke = true;
                    if let Err(e) = process(&mut st) {
                        err = Some(e);
                        return CallbackProgression::Stop;
                    }
                    if st.exit {
                        return CallbackProgression::Stop;
                    }
                }
                CallbackProgression::Continue
            },
            heal,
        );
        if let Some(e) = err {
            return Err(e);
        }
        if st.exit {
            return Ok(());
        }
        match run {
            // SIGINT/SIGTERM (e.g. Ctrl-C on the whole process group): leave quietly and cleanly
            Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
            // AllEventsHandled (also after the timeout), or Interrupt = EINTR: any caught signal,
            // and also SIGSTOP+SIGCONT (freeze/thaw) or a ptrace attach make epoll_wait fail with
            // EINTR. Not a reason to stop; a real SIGINT/SIGTERM comes back as TerminationRequest.
            Ok(_) => {}
            Err(e) => return Err(anyhow!("waitset: {e:?}")),
        }
        if !woke {
            // Nothing woke us for `heal`. iceoryx2 0.10's listener can go deaf (its shared
            // notification state stuck at NOTIFIED with no datagram queued, so every notifier
            // skips the wake-up): try_wait() inside process() resets it. Count it if it mattered.
            let interrupted = matches!(run, Ok(WaitSetRunResult::Interrupt));
            if process(&mut st)? > 0 && !interrupted {
                st.heals += 1;
            }
            if st.exit {
                return Ok(());
            }
        }
    }
}

#[derive(Default)]
struct FollowerState {
    fds: u32,
    exit: bool,
    measure_from: Option<Usage>,
    measured: u64,
    /// samples found only after a timeout (their notification never woke us)
    heals: u32,
}

// ---------------------------------------------------------------------------------------------
// leader

struct Run {
    variant: Variant,
    n: usize,
    ticks: usize,
    warmup: usize,
    prefix: String,
    root: String,
    /// scheduling policy of the followers
    sched: String,
    /// followers look for missed ticks after this long without a wake-up
    heal_ms: u64,
    /// keep iceoryx2's automatic dead-node scans on (default off)
    scan: bool,
    /// SIGKILL follower 0 before this tick (0 = never) and continue with the others
    kill_at: u64,
    /// one reply service per follower + event ids as follower index (instead of one shared)
    reply_per: bool,
    /// paced: a tick every this long on the wall clock (None = lockstep)
    pace: Option<Duration>,
}

#[derive(Default, Debug, Clone)]
struct RunResult {
    ticks_per_s: f64,
    mean_us: f64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    spawn_ms: f64,
    startup_ms: f64,
    shutdown_ms: f64,
    /// leader CPU (user+sys) per tick
    leader_cpu_us: f64,
    /// leader voluntary context switches (= sleeps/wake-ups) per tick
    leader_wakes: f64,
    /// mean follower CPU per tick
    follower_cpu_us: f64,
    /// mean follower involuntary context switches per tick (preempted)
    follower_preempt: f64,
    leader_fds: u32,
    follower_fds_ready: u32,
    follower_fds: u32,
    bad_replies: u64,
    /// samples not delivered / listeners not notified (summed over ticks)
    short_deliveries: u64,
    short_notifies: u64,
    /// ticks that followers found only after their heal timeout (lost wake-ups)
    follower_heals: u64,
    /// see `Stalls`
    stall_slices: u64,
    found_without_wakeup: u64,
    kicks: u64,
    byes: usize,
    killed: usize,
    dead_nodes_cleaned: u64,
    /// --kill-at: dead nodes Node::list found, and how long kill + waitpid + cleanup took
    kill_dead_found: u64,
    kill_cleanup_ms: f64,
    kill_reap_ms: f64,
    kill_list_ms: f64,
    kill_listed_nodes: u64,
    leftover_files: usize,
    leftover_shm: usize,
    /// paced: per-follower round trip (tick sent to that follower -> its reply read), µs
    rt: Pcts,
    /// paced: how late each tick started against its wall-clock schedule, µs
    jitter: Pcts,
    /// paced: replies that arrived after their tick's deadline (the next tick's start)
    late_replies: u64,
    /// paced: (follower, tick) pairs without a reply by the deadline
    missed_replies: u64,
}

/// Percentiles of a sample of durations, µs.
#[derive(Default, Debug, Clone, Copy)]
struct Pcts {
    count: usize,
    p50: f64,
    p90: f64,
    p99: f64,
    p999: f64,
    max: f64,
}

impl Pcts {
    /// Of durations in ns (sorted in place).
    fn of(ns: &mut [u64]) -> Pcts {
        ns.sort_unstable();
        let us = |q: f64| percentile(ns, q) as f64 / 1000.0;
        Pcts {
            count: ns.len(),
            p50: us(0.50),
            p90: us(0.90),
            p99: us(0.99),
            p999: us(0.999),
            max: ns.last().map_or(0.0, |&m| m as f64 / 1000.0),
        }
    }

    fn json(&self) -> String {
        format!(
            "{{\"count\":{},\"p50\":{:.1},\"p90\":{:.1},\"p99\":{:.1},\"p999\":{:.1},\"max\":{:.1}}}",
            self.count, self.p50, self.p90, self.p99, self.p999, self.max
        )
    }
}

fn parse_variants(s: &str) -> Result<Vec<Variant>> {
    let mut v = Vec::new();
    for part in s.split(',') {
        match part {
            "both" => v.extend([Variant::Shared, Variant::Per]),
            "all" => v.extend([Variant::Shared, Variant::Per, Variant::Keyed]),
            p => v.push(Variant::parse(p)?),
        }
    }
    Ok(v)
}

fn bench(mut a: Args) -> Result<()> {
    let ns: Vec<usize> = a
        .req("--n")?
        .split(',')
        .map(|s| s.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .context("--n")?;
    let ticks: usize = a.req("--ticks")?.parse().context("--ticks")?;
    let warmup: usize = a.num("--warmup", 20)?;
    let repeat: usize = a.num("--repeat", 1)?;
    let base = a.opt("--prefix")?.unwrap_or_else(|| format!("sfo{}", std::process::id()));
    let variants = parse_variants(a.opt("--variant")?.as_deref().unwrap_or("both"))?;
    let sched = a.opt("--sched")?.unwrap_or_else(|| "other".into());
    let leader_sched = a.opt("--leader-sched")?.unwrap_or_else(|| "other".into());
    let heal_ms: u64 = a.num("--heal-ms", 200)?;
    let scan = a.flag("--scan");
    let kill_at: u64 = a.num("--kill-at", 0)?;
    let pace = match a.opt("--pace-ms")? {
        None => None,
        Some(v) => match v.parse::<f64>() {
            Ok(ms) if ms.is_finite() && ms > 0.0 && ms <= 10_000.0 => Some(Duration::from_secs_f64(ms / 1000.0)),
            _ => bail!("--pace-ms takes a period in milliseconds in (0, 10000], got {v:?}"),
        },
    };
    let reply_per = match a.opt("--reply")?.as_deref().unwrap_or("shared") {
        "shared" => false,
        "per" => true,
        other => bail!("--reply {other:?}: shared|per"),
    };
    let root_base = a.opt("--root-base")?.unwrap_or_else(|| "/tmp".into());
    let root_base = root_base.trim_end_matches('/').to_string();
    let json = a.flag("--json");
    let header = a.flag("--header");
    a.finish()?;
    if ns.contains(&0) || ticks == 0 || repeat == 0 {
        bail!("--n, --ticks and --repeat must be > 0");
    }
    if base.is_empty() || base.len() > 24 || !base.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        bail!("--prefix must be 1..24 chars of [A-Za-z0-9_-]");
    }

    set_log_level_from_env_or(LogLevel::Warn);
    set_sched(&leader_sched)?;
    let (old_nofile, nofile) = raise_nofile_limit();

    if header && !json {
        println!("{}", row_header());
    }
    let mut all: Vec<(Run, usize, RunResult)> = Vec::new();
    let mut idx = 0usize;
    for &n in &ns {
        let mut group: Vec<(Run, usize, RunResult)> = Vec::new();
        for rep in 0..repeat {
            for &variant in &variants {
                idx += 1;
                // e.g. prefix "sfo1234_3p_", root "/tmp/sfo1234_3p/"
                let tag = format!("{base}_{idx}{}", &variant.name()[..1]);
                let run = Run {
                    variant,
                    n,
                    ticks,
                    warmup,
                    prefix: format!("{tag}_"),
                    root: format!("{root_base}/{tag}/"),
                    scan,
                    sched: sched.clone(),
                    heal_ms,
                    kill_at,
                    reply_per,
                    pace,
                };
                let r = run_one(&run).with_context(|| format!("{} n={n}", variant.name()))?;
                if r.bad_replies > 0 {
                    bail!("{} n={n}: {} replies carried wrong payloads", variant.name(), r.bad_replies);
                }
                group.push((run, rep, r));
            }
        }
        for &variant in &variants {
            let mut runs: Vec<&(Run, usize, RunResult)> = group.iter().filter(|g| g.0.variant == variant).collect();
            runs.sort_by(|x, y| x.2.ticks_per_s.total_cmp(&y.2.ticks_per_s));
            let med = runs[runs.len() / 2];
            let spread = (runs[0].2.ticks_per_s, runs[runs.len() - 1].2.ticks_per_s);
            if !json {
                println!("{}", row(&med.0, &med.2, spread));
            }
        }
        all.extend(group);
    }
    if json {
        let mut s = String::new();
        write!(
            s,
            "{{\"prefix\":\"{base}\",\"ticks\":{ticks},\"warmup\":{warmup},\"repeat\":{repeat},\"sched\":\"{sched}\",\"leader_sched\":\"{leader_sched}\",\"reply\":\"{}\",\"nofile_soft_before\":{old_nofile},\"nofile_soft\":{nofile},\"runs\":[",
            if reply_per { "per" } else { "shared" }
        )?;
        for (i, (run, rep, r)) in all.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            write!(
                s,
                "{{\"variant\":\"{}\",\"n\":{},\"rep\":{rep},\"ticks_per_s\":{:.1},\"mean_us\":{:.1},\"p50_us\":{:.1},\"p99_us\":{:.1},\"max_us\":{:.1},\"spawn_ms\":{:.1},\"startup_ms\":{:.1},\"shutdown_ms\":{:.1},\"leader_cpu_us_per_tick\":{:.1},\"leader_wakes_per_tick\":{:.2},\"follower_cpu_us_per_tick\":{:.1},\"follower_preempt_per_tick\":{:.3},\"leader_fds\":{},\"follower_fds_ready\":{},\"follower_fds\":{},\"bad_replies\":{},\"short_deliveries\":{},\"short_notifies\":{},\"follower_heals\":{},\"stall_slices\":{},\"found_without_wakeup\":{},\"kicks\":{},\"byes\":{},\"killed\":{},\"dead_nodes_cleaned\":{},\"kill_dead_found\":{},\"kill_cleanup_ms\":{:.2},\"kill_reap_ms\":{:.2},\"kill_list_ms\":{:.2},\"kill_listed_nodes\":{},\"leftover_files\":{},\"leftover_shm\":{},\"pace_ms\":{},\"rt_us\":{},\"jitter_us\":{},\"late_replies\":{},\"missed_replies\":{}}}",
                run.variant.name(),
                run.n,
                r.ticks_per_s,
                r.mean_us,
                r.p50_us,
                r.p99_us,
                r.max_us,
                r.spawn_ms,
                r.startup_ms,
                r.shutdown_ms,
                r.leader_cpu_us,
                r.leader_wakes,
                r.follower_cpu_us,
                r.follower_preempt,
                r.leader_fds,
                r.follower_fds_ready,
                r.follower_fds,
                r.bad_replies,
                r.short_deliveries,
                r.short_notifies,
                r.follower_heals,
                r.stall_slices,
                r.found_without_wakeup,
                r.kicks,
                r.byes,
                r.killed,
                r.dead_nodes_cleaned,
                r.kill_dead_found,
                r.kill_cleanup_ms,
                r.kill_reap_ms,
                r.kill_list_ms,
                r.kill_listed_nodes,
                r.leftover_files,
                r.leftover_shm,
                run.pace.map_or("null".to_string(), |p| format!("{:.3}", p.as_secs_f64() * 1000.0)),
                r.rt.json(),
                r.jitter.json(),
                r.late_replies,
                r.missed_replies
            )?;
        }
        s.push_str("]}");
        println!("{s}");
    }
    Ok(())
}

fn row_header() -> String {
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

fn row(run: &Run, r: &RunResult, spread: (f64, f64)) -> String {
    format!(
        "{:<8} {:>4} {:>5} {:>8.1} {:>15} {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>7.0} {:>7.1} {:>6.1} {:>5} {:>5} {:>5} {:>4}",
        format!("{}{}", run.variant.name(), if run.reply_per { "+r" } else { "" }),
        run.n,
        run.ticks,
        r.ticks_per_s,
        format!("({:.0}..{:.0})", spread.0, spread.1),
        r.mean_us,
        r.p50_us,
        r.p99_us,
        r.max_us,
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

/// One (variant, N) run: always reaps its children and removes its namespace, also on error.
fn run_one(run: &Run) -> Result<RunResult> {
    let mut config = make_config(&run.prefix, &run.root, run.scan)?;
    // The reply subscriber keeps the connection of a publisher that left with unread samples in
    // an "expired connections" buffer of this size (default 128): at shutdown all N followers send
    // BYE and leave, so it must hold N, otherwise BYEs are dropped with a huge warning.
    config.defaults.publish_subscribe.subscriber_expired_connection_buffer = run.n.max(128);
    let mut children: Vec<Child> = Vec::with_capacity(run.n);
    let mut result = RunResult::default();

    let res = drive(run, &config, &mut children, &mut result);

    // error path: nobody got the exit message, kill what is left
    for c in children.iter_mut() {
        if matches!(c.try_wait(), Ok(None)) {
            let _ = c.kill();
            result.killed += 1;
        }
        let _ = c.wait();
    }
    let (files, shm) = remove_namespace(&run.prefix, &run.root);
    result.leftover_files = files;
    result.leftover_shm = shm;
    res.map(|_| result)
}

/// How the leader reaches follower i.
enum Wake {
    /// one notifier per follower (per) or one for all (shared)
    Notifiers(Vec<Notifier<Svc>>),
    /// one notifier, one ListenerKey per follower (keyed)
    Keyed(Box<Notifier<Svc>>, Vec<ListenerKey>),
}

/// Everything that needs the leader's node and ports; they are dropped when this returns.
fn drive(run: &Run, config: &Config, children: &mut Vec<Child>, out: &mut RunResult) -> Result<()> {
    let n = run.n;
    let node = NodeBuilder::new()
        .name(&sem(NodeName::new("leader"), "node name")?)
        .config(config)
        .create::<Svc>()
        .context("leader node")?;

    // --- services, sized for N (whoever creates a service fixes its limits) ---
    let data_services = if run.variant.per_follower_data() { n } else { 1 };
    let event_services = if run.variant.per_follower_event() { n } else { 1 };
    let mut pubs: Vec<Publisher<Svc, Tick, ()>> = Vec::with_capacity(data_services);
    for i in 0..data_services {
        let subs = n / data_services; // N (shared) or 1
        let svc = node
            .service_builder(&service_name(&run.variant.tick_service(i))?)
            .publish_subscribe::<Tick>()
            .max_publishers(1)
            .max_subscribers(subs)
            .max_nodes(subs + 1)
            .subscriber_max_buffer_size(2)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .enable_safe_overflow(true) // never block on a dead/slow subscriber
            .create()
            .context("create tick service")?;
        pubs.push(svc.publisher_builder().max_loaned_samples(1).create().context("tick publisher")?);
    }
    let mut notifiers: Vec<Notifier<Svc>> = Vec::with_capacity(event_services);
    for i in 0..event_services {
        let listeners = n / event_services;
        let ev = node
            .service_builder(&service_name(&run.variant.tick_event(i))?)
            .event()
            .max_notifiers(1)
            .max_listeners(listeners)
            .max_nodes(listeners + 1)
            .create()
            .context("create tick event")?;
        notifiers.push(ev.notifier_builder().create().context("tick notifier")?);
    }
    // replies: one service with N publishers (shared), or one per follower (--reply per)
    let reply_services = if run.reply_per { n } else { 1 };
    let mut reply_subs: Vec<Subscriber<Svc, Reply, ()>> = Vec::with_capacity(reply_services);
    for i in 0..reply_services {
        let name = if run.reply_per { format!("sfo/cmd/{i}") } else { REPLY_SERVICE.to_string() };
        let pubs_here = n / reply_services;
        let svc = node
            .service_builder(&service_name(&name)?)
            .publish_subscribe::<Reply>()
            .max_publishers(pubs_here)
            .max_subscribers(1)
            .max_nodes(pubs_here + 1)
            .subscriber_max_buffer_size(2)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .context("create reply service")?;
        reply_subs.push(svc.subscriber_builder().create().context("reply subscriber")?);
    }
    let reply_ev = node
        .service_builder(&service_name(REPLY_EVENT)?)
        .event()
        .max_notifiers(n)
        .max_listeners(1)
        .max_nodes(n + 1)
        // event ids are follower indexes with --reply per (the default maximum is 255)
        .event_id_max_value(n.max(255))
        .create()
        .context("create reply event")?;
    let reply_listener: Listener<Svc> = reply_ev.listener_builder().create().context("reply listener")?;
    drop(reply_ev);

    let waitset = WaitSetBuilder::new().create::<Svc>().context("waitset")?;
    let guard = waitset.attach_notification(&reply_listener).context("attach reply listener")?;
    let waiter = ReplyWaiter {
        waitset: &waitset,
        guard: &guard,
        listener: &reply_listener,
        subs: &reply_subs,
        routed: run.reply_per,
    };

    // --- spawn ---
    let exe = std::env::current_exe().context("current_exe")?;
    let leader_pid = std::process::id().to_string();
    let warmup = run.warmup.to_string();
    let t_spawn = Instant::now();
    for i in 0..n {
        let child = Command::new(&exe)
            .arg("follow")
            .args(["--index", &i.to_string()])
            .args(["--warmup", &warmup])
            .args(["--variant", run.variant.name()])
            .args(["--prefix", &run.prefix])
            .args(["--root", &run.root])
            .args(["--leader-pid", &leader_pid])
            .args(["--sched", &run.sched])
            .args(["--heal-ms", &run.heal_ms.to_string()])
            .args(run.scan.then_some("--scan"))
            .args(run.reply_per.then_some("--reply-per"))
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("spawn follower {i}"))?;
        children.push(child);
    }
    out.spawn_ms = ms(t_spawn.elapsed());
    let mut fds_ready = 0u32;
    let mut stalls = Stalls::default();
    let alive: Vec<Cell<bool>> = (0..n).map(|_| Cell::new(true)).collect();
    let no_kick = |_: &[bool]| -> Result<u64> { Ok(0) };
    waiter.wait(READY, &alive, Duration::from_secs(60), children, false, &mut stalls, &no_kick, |r| {
        fds_ready = fds_ready.max(r.fds);
    })?;
    stalls = Stalls::default(); // startup waits are expected to stall
    out.startup_ms = ms(t_spawn.elapsed());
    out.follower_fds_ready = fds_ready;

    let wake = if run.variant == Variant::Keyed {
        // every listener is registered (the followers are ready): look up their keys by name
        let notifier = notifiers.pop().expect("one notifier");
        let mut keys: Vec<Option<ListenerKey>> = vec![None; n];
        notifier.for_each_listener(|monofier, details| {
            if let Some(i) = details.listener_name.as_str().strip_prefix('f').and_then(|s| s.parse::<usize>().ok())
                && i < n
            {
                keys[i] = Some(monofier.listener_key());
            }
            CallbackProgression::Continue
        });
        let keys: Option<Vec<ListenerKey>> = keys.into_iter().collect();
        Wake::Keyed(Box::new(notifier), keys.ok_or_else(|| anyhow!("not every follower's listener was found"))?)
    } else {
        Wake::Notifiers(notifiers)
    };
    // (samples delivered, listeners notified) short of the expected counts, summed over ticks
    let short = std::cell::Cell::new((0u64, 0u64));
    // when each follower's tick message went out (paced round trips)
    let sent: Vec<Cell<Instant>> = (0..n).map(|_| Cell::new(Instant::now())).collect();
    let send_all = |k: u64, kind: u32| -> Result<()> {
        let per_service = if data_services == 1 { alive.iter().filter(|a| a.get()).count() } else { 1 };
        for (i, p) in pubs.iter().enumerate() {
            if data_services > 1 && !alive[i].get() {
                continue; // a killed follower's service: nobody to wake
            }
            let now = Instant::now();
            if data_services == 1 {
                sent.iter().for_each(|c| c.set(now));
            } else {
                sent[i].set(now);
            }
            let target = if data_services == 1 { ALL } else { i as u32 };
            let sample = sem(p.loan_uninit(), "loan_uninit")?;
            let sample =
                sample.write_payload(Tick { tick: k, kind, target, data: [k as f64, target as f64, 0.5, 0.25] });
            // send() returns the number of subscribers that got the sample
            let delivered = sem(sample.send(), "send")?;
            // notify() returns the number of listeners it reached
            let notified = match &wake {
                Wake::Notifiers(nts) => sem(nts[i.min(nts.len() - 1)].notify(), "notify")?,
                Wake::Keyed(nt, keys) => {
                    sem(nt.notify_single_listener(&keys[i]), "notify_single_listener")?;
                    1
                }
            };
            // (at exit a follower may already be gone when its notification is sent)
            if kind == KIND_TICK && (delivered < per_service || notified < per_service) {
                let (a, b) = short.get();
                let (da, db) = (per_service - delivered.min(per_service), per_service - notified.min(per_service));
                if a + b < 5 {
                    eprintln!(
                        "warning: tick {k} service {i}: sample delivered to {delivered}, notification to {notified} of {per_service}"
                    );
                }
                short.set((a + da as u64, b + db as u64));
            }
        }
        Ok(())
    };
    // re-notify the followers that have not replied yet (only after a STALL_SLICE without progress)
    let kick = |replied: &[bool]| -> Result<u64> {
        let mut kicks = 0;
        match &wake {
            Wake::Notifiers(nts) if nts.len() == 1 => {
                sem(nts[0].notify(), "notify")?;
                kicks += 1;
            }
            Wake::Notifiers(nts) => {
                for (i, _) in replied.iter().enumerate().filter(|(_, r)| !**r) {
                    sem(nts[i].notify(), "notify")?;
                    kicks += 1;
                }
            }
            Wake::Keyed(nt, keys) => {
                for (i, _) in replied.iter().enumerate().filter(|(_, r)| !**r) {
                    sem(nt.notify_single_listener(&keys[i]), "notify_single_listener")?;
                    kicks += 1;
                }
            }
        }
        Ok(kicks)
    };

    // --- the tick loop: lockstep, or paced on the wall clock ---
    let mut lat = Vec::with_capacity(run.ticks);
    let mut bad = 0u64;
    let mut fds_max = 0u32;
    let mut t_measure = Instant::now();
    let mut u_measure = usage_self();
    let mut rtt: Vec<u64> = Vec::with_capacity(if run.pace.is_some() { run.ticks * n } else { 0 });
    let mut jitter: Vec<u64> = Vec::new();
    let mut batch: Vec<Reply> = Vec::with_capacity(n);
    let t_start = Instant::now();
    for k in 1..=(run.warmup + run.ticks) as u64 {
        if k == run.warmup as u64 + 1 {
            out.leader_fds = count_fds();
            t_measure = Instant::now();
            u_measure = usage_self();
        }
        if run.kill_at == k {
            // what the supervisor does on `kill`: SIGKILL, waitpid, then remove the dead node's
            // stale resources (its ports stay registered in the services until then)
            let t = Instant::now();
            children[0].kill()?;
            children[0].wait()?;
            alive[0].set(false);
            out.kill_reap_ms = ms(t.elapsed());
            // a listing pass alone, to see what Node::list costs at this N
            let tl = Instant::now();
            let mut listed = 0u64;
            let _ = Node::<Svc>::list(config, |_| {
                listed += 1;
                CallbackProgression::Continue
            });
            out.kill_list_ms = ms(tl.elapsed());
            out.kill_listed_nodes = listed;
            let (found, cleaned) = cleanup_dead_nodes(config);
            out.kill_dead_found = found;
            out.dead_nodes_cleaned += cleaned;
            out.kill_cleanup_ms = ms(t.elapsed());
        }
        let measuring = k > run.warmup as u64;
        if let Some(pace) = run.pace {
            // What `swarm run --mode realtime` does: tick k starts at t_start + (k-1)·pace (or at
            // once when behind), its replies count until tick k+1 is due, later ones are late.
            let scheduled = t_start + pace.mul_f64((k - 1) as f64);
            let deadline = scheduled + pace;
            let now = Instant::now();
            if now < scheduled {
                std::thread::sleep(scheduled - now);
            }
            let t0 = Instant::now();
            if measuring {
                jitter.push(t0.saturating_duration_since(scheduled).as_nanos() as u64);
            }
            send_all(k, KIND_TICK)?;
            let mut answered: Vec<bool> = alive.iter().map(|a| !a.get()).collect();
            let mut pending = answered.iter().filter(|a| !**a).count();
            // Read the replies at least once per tick, even when sending alone took past the
            // deadline (as physics does): what is there by then counts as on time.
            let mut drained = false;
            loop {
                let now = Instant::now();
                let done = pending == 0 || now >= deadline;
                if done && drained {
                    break;
                }
                drained = true;
                // bounded sleeps, then drain whatever is there: a lost wake-up costs at most 20 ms
                let slice = if done { Duration::ZERO } else { (deadline - now).min(Duration::from_millis(20)) };
                match waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, slice) {
                    Ok(WaitSetRunResult::TerminationRequest) => bail!("terminated by SIGINT/SIGTERM"),
                    Ok(_) => {}
                    Err(e) => bail!("waitset: {e:?}"),
                }
                sem(reply_listener.try_wait(|_| {}), "listener.try_wait")?;
                batch.clear();
                for sub in &reply_subs {
                    while let Some(s) = sem(sub.receive(), "receive")? {
                        batch.push(*s.payload());
                    }
                }
                let received = Instant::now();
                for r in &batch {
                    let i = r.index as usize;
                    if r.tick == k && i < n && !answered[i] {
                        answered[i] = true;
                        pending -= 1;
                        if r.data[0] != k as f64 || r.data[2] != 1.0 || r.data[3] != 1.0 {
                            bad += 1;
                        }
                        fds_max = fds_max.max(r.fds);
                        if measuring {
                            rtt.push(received.saturating_duration_since(sent[i].get()).as_nanos() as u64);
                        }
                    } else if r.tick < k && measuring {
                        out.late_replies += 1;
                    }
                }
            }
            if measuring && pending > 0 && std::env::var_os("SFO_DEBUG").is_some() {
                let who: Vec<usize> = (0..n).filter(|&i| !answered[i]).collect();
                eprintln!("tick {k}: missed {who:?} at {:?}", t0.duration_since(t_start));
            }
            if measuring {
                out.missed_replies += pending as u64;
                lat.push(t0.elapsed().as_nanos() as u64);
            }
            continue;
        }
        let t0 = Instant::now();
        send_all(k, KIND_TICK)?;
        waiter.wait(k, &alive, Duration::from_secs(10), children, false, &mut stalls, &kick, |r| {
            let ok = r.data[0] == k as f64 && r.data[2] == 1.0 && r.data[3] == 1.0;
            if !ok {
                bad += 1;
            }
            fds_max = fds_max.max(r.fds);
        })?;
        if measuring {
            lat.push(t0.elapsed().as_nanos() as u64);
        }
    }
    out.rt = Pcts::of(&mut rtt);
    out.jitter = Pcts::of(&mut jitter);
    let total = t_measure.elapsed();
    let lu = usage_self().since(u_measure);
    let t = run.ticks as f64;
    out.ticks_per_s = t / total.as_secs_f64();
    out.leader_cpu_us = lu.cpu_us / t;
    out.leader_wakes = lu.nvcsw / t;
    out.bad_replies = bad;
    out.follower_fds = fds_max;
    lat.sort_unstable();
    let us = |ns: u64| ns as f64 / 1000.0;
    out.mean_us = us(lat.iter().sum::<u64>() / lat.len() as u64);
    out.p50_us = us(percentile(&lat, 0.50));
    out.p99_us = us(percentile(&lat, 0.99));
    out.max_us = us(*lat.last().unwrap_or(&0));

    // --- shutdown: tell followers to exit, collect their CPU usage, reap them ---
    let t_stop = Instant::now();
    send_all(0, KIND_EXIT)?;
    let (mut cpu, mut preempt, mut byes, mut fheals) = (0.0, 0.0, 0usize, 0u64);
    let bye = waiter.wait(BYE, &alive, Duration::from_secs(10), children, true, &mut stalls, &kick, |r| {
        if r.data[3] > 0.0 {
            cpu += r.data[0] / r.data[3];
            preempt += r.data[2] / r.data[3];
        }
        byes += 1;
        fheals += r.heals as u64;
    });
    if let Err(e) = bye {
        eprintln!("warning: {e:#}");
    }
    out.byes = byes;
    out.follower_heals = fheals;
    (out.short_deliveries, out.short_notifies) = short.get();
    out.stall_slices = stalls.slices;
    out.found_without_wakeup = stalls.found_without_wakeup;
    out.kicks = stalls.kicks;
    if byes > 0 {
        out.follower_cpu_us = cpu / byes as f64;
        out.follower_preempt = preempt / byes as f64;
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for (i, c) in children.iter_mut().enumerate() {
        // the followers are on their way out; a short sleep-poll per child is fine here
        loop {
            match c.try_wait()? {
                Some(status) => {
                    if !status.success() && alive[i].get() {
                        eprintln!("follower {} exited with {status}", c.id());
                    }
                    break;
                }
                None if Instant::now() >= deadline => {
                    let _ = c.kill();
                    let _ = c.wait();
                    out.killed += 1;
                    break;
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }
    out.shutdown_ms = ms(t_stop.elapsed());
    if out.killed > 0 {
        // killed followers left dead nodes behind: remove their stale resources
        out.dead_nodes_cleaned += cleanup_dead_nodes(config).1;
    }
    Ok(())
}

struct ReplyWaiter<'a, 'w, 'g> {
    waitset: &'a WaitSet<Svc>,
    guard: &'a WaitSetGuard<'w, 'g, Svc>,
    listener: &'a Listener<Svc>,
    /// one reply subscriber, or one per follower (`routed`: the event id is the follower index)
    subs: &'a [Subscriber<Svc, Reply, ()>],
    routed: bool,
}

/// How long the leader sleeps without any reply before it checks for lost wake-ups, dead
/// followers and re-notifies the missing ones.
const STALL_SLICE: Duration = Duration::from_millis(100);

/// What happened while waiting for replies beyond the normal path.
#[derive(Debug, Default, Clone, Copy)]
struct Stalls {
    /// STALL_SLICE periods that passed without all replies
    slices: u64,
    /// replies found by draining the subscriber after a slice timed out (= replies whose
    /// notification never woke us: a lost wake-up on the reply path)
    found_without_wakeup: u64,
    /// re-notifications sent to followers that had not replied after a slice timed out
    kicks: u64,
}

impl ReplyWaiter<'_, '_, '_> {
    /// Sleep on the WaitSet until `n` replies with `tick == want` arrived. After every STALL_SLICE
    /// without completion it drains the subscriber without a notification, checks that no
    /// follower died, and calls `kick(missing)` (not polling: the normal path never times out).
    #[allow(clippy::too_many_arguments)]
    fn wait(
        &self,
        want: u64,
        alive: &[Cell<bool>],
        timeout: Duration,
        children: &mut [Child],
        exits_ok: bool,
        stalls: &mut Stalls,
        kick: &dyn Fn(&[bool]) -> Result<u64>,
        mut on_reply: impl FnMut(&Reply),
    ) -> Result<()> {
        let deadline = Instant::now() + timeout;
        let n = alive.len();
        let expected = alive.iter().filter(|a| a.get()).count();
        let mut got = 0usize;
        // killed followers count as replied
        let mut replied: Vec<bool> = alive.iter().map(|a| !a.get()).collect();
        let mut err: Option<anyhow::Error> = None;
        let mut ids: Vec<usize> = Vec::with_capacity(64);
        // take every available reply of this tick from one subscriber; returns how many
        let drain = |sub: &Subscriber<Svc, Reply, ()>,
                     replied: &mut [bool],
                     got: &mut usize,
                     on_reply: &mut dyn FnMut(&Reply)|
         -> Result<usize> {
            let mut found = 0;
            while let Some(s) = sem(sub.receive(), "receive")? {
                let r = *s.payload();
                let i = r.index as usize;
                if r.tick == want && i < n && !replied[i] {
                    replied[i] = true;
                    *got += 1;
                    found += 1;
                    on_reply(&r);
                }
            }
            Ok(found)
        };
        while got < expected {
            let now = Instant::now();
            if now >= deadline {
                let missing: Vec<usize> = (0..n).filter(|&i| !replied[i]).take(10).collect();
                bail!("timeout: {got}/{expected} replies for tick {want}, missing e.g. {missing:?} ({stalls:?})");
            }
            let slice = (deadline - now).min(STALL_SLICE);
            let res = self.waitset.wait_and_process_once_with_timeout(
                |id| {
                    if !id.has_event_from(self.guard) {
                        return CallbackProgression::Continue;
                    }
                    // consume the notifications (with routing: note who notified), then drain
                    ids.clear();
                    let routed = self.routed;
                    if let Err(e) = self.listener.try_wait(|ev| {
                        if routed {
                            ids.push(ev.id.as_value());
                        }
                    }) {
                        err = Some(anyhow!("listener.try_wait: {e:?}"));
                        return CallbackProgression::Stop;
                    }
                    let r = if routed {
                        ids.iter()
                            .filter_map(|&i| self.subs.get(i))
                            .try_for_each(|sub| drain(sub, &mut replied, &mut got, &mut on_reply).map(|_| ()))
                    } else {
                        drain(&self.subs[0], &mut replied, &mut got, &mut on_reply).map(|_| ())
                    };
                    if let Err(e) = r {
                        err = Some(e);
                        return CallbackProgression::Stop;
                    }
                    CallbackProgression::Continue
                },
                slice,
            );
            if let Some(e) = err.take() {
                return Err(e);
            }
            match res {
                // EINTR (SIGSTOP/SIGCONT, ptrace, any caught signal): just wait again; a real
                // SIGINT/SIGTERM comes back as TerminationRequest from the next call
                Ok(WaitSetRunResult::Interrupt) => {}
                Ok(WaitSetRunResult::TerminationRequest) => bail!("terminated by SIGINT/SIGTERM"),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            if got < expected && Instant::now() >= now + slice {
                stalls.slices += 1;
                // our listener may have gone deaf (see follow()): try_wait() resets it
                sem(self.listener.try_wait(|_| {}), "listener.try_wait")?;
                for sub in self.subs {
                    stalls.found_without_wakeup += drain(sub, &mut replied, &mut got, &mut on_reply)? as u64;
                }
                for (_, c) in children.iter_mut().enumerate().filter(|(i, _)| !exits_ok && alive[*i].get()) {
                    if let Some(status) = c.try_wait()? {
                        bail!(
                            "follower pid {} died early ({status}); {got}/{expected} replies for tick {want}",
                            c.id()
                        );
                    }
                }
                if got < expected {
                    stalls.kicks += kick(&replied)?;
                }
            }
        }
        Ok(())
    }
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// Remove the stale resources of every dead node of the namespace; returns (dead, cleaned).
fn cleanup_dead_nodes(config: &Config) -> (u64, u64) {
    let (mut dead, mut cleaned) = (0, 0);
    let listed = Node::<Svc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead += 1;
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => eprintln!("warning: could not clean a dead node: {e:?}"),
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        eprintln!("warning: Node::list: {e:?}");
    }
    (dead, cleaned)
}

/// Remove the run's namespace: /dev/shm/<prefix>* and the root folder. Returns how many files
/// and shm objects were still there (0 and 0 after a clean run).
fn remove_namespace(prefix: &str, root: &str) -> (usize, usize) {
    let mut shm = 0;
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(prefix) {
                // "<prefix><hash>_node.0_10_0.global_mgmt" (the node-id counter) is created
                // without ownership on purpose and outlives every node: remove it, it is no leak
                if !name.ends_with(".global_mgmt") {
                    shm += 1;
                    if shm <= 3 {
                        eprintln!("leftover shm: {}", e.path().display());
                    }
                }
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    if shm > 3 {
        eprintln!("... {shm} leftover shm objects in total");
    }
    fn count_files(p: &std::path::Path, seen: &mut usize) {
        let Ok(rd) = std::fs::read_dir(p) else {
            return;
        };
        for e in rd.flatten() {
            match e.file_type() {
                Ok(t) if t.is_dir() => count_files(&e.path(), seen),
                _ => {
                    *seen += 1;
                    if *seen <= 3 {
                        eprintln!("leftover file: {}", e.path().display());
                    }
                }
            }
        }
    }
    let root = std::path::Path::new(root);
    let mut files = 0;
    count_files(root, &mut files);
    if files > 3 {
        eprintln!("... {files} leftover files in total");
    }
    if std::env::var_os("SFO_KEEP").is_some() {
        eprintln!("SFO_KEEP set: leaving {}", root.display());
    } else {
        let _ = std::fs::remove_dir_all(root);
    }
    (files, shm)
}

fn clean_cmd(mut a: Args) -> Result<()> {
    let base = a.req("--prefix")?;
    a.finish()?;
    if base.len() < 4 || base.starts_with("iox2") {
        bail!("refusing to clean such a broad prefix {base:?}");
    }
    let mut removed = 0;
    // /dev/shm holds the shm objects, and the root folders of runs made with --root-base /dev/shm
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if !e.file_name().to_string_lossy().starts_with(&base) {
                continue;
            }
            let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
            let gone = if is_dir { std::fs::remove_dir_all(e.path()) } else { std::fs::remove_file(e.path()) };
            if gone.is_ok() {
                removed += 1;
            }
        }
    }
    if let Ok(rd) = std::fs::read_dir("/tmp") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(&base)
                && e.file_type().map(|t| t.is_dir()).unwrap_or(false)
                && std::fs::remove_dir_all(e.path()).is_ok()
            {
                removed += 1;
            }
        }
    }
    println!("removed {removed} entries with prefix {base}");
    Ok(())
}
