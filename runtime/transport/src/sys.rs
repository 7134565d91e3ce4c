//! The few operating-system calls the processes of a run need, through
//! rustix. libc is left for the two calls rustix does not wrap:
//! `close_range` ([`close_inherited_fds`]) and `sched_setscheduler`
//! ([`set_fifo`], [`raise_thread`]); each `unsafe` block is one of those on
//! plain values, or a descriptor borrowed for one `poll`.
#![allow(unsafe_code)]

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};
use rustix::event::{EventfdFlags, PollFd, PollFlags, Timespec};
use rustix::fd::{AsFd, BorrowedFd, OwnedFd};
use rustix::io::Errno;
use rustix::process::{Pid, Resource, Rlimit, Signal, WaitOptions};
use rustix::time::{Itimerspec, TimerfdClockId, TimerfdFlags, TimerfdTimerFlags};
use std::io;

/// What a spawned process does first failed ([`close_inherited_fds`],
/// [`die_with_parent`]: one error, as callers chain the two).
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("close_range: {0}")]
    CloseRange(#[source] io::Error),
    #[error("prctl(PR_SET_PDEATHSIG): {0}")]
    DeathSignal(#[source] io::Error),
    #[error("parent {parent} is gone (parent is now {now})")]
    ParentGone { parent: u32, now: u32 },
}

/// The kernel's random source failed ([`random_bytes`]).
#[derive(Debug, thiserror::Error)]
#[error("getrandom: {0}")]
pub struct RandomError(#[source] io::Error);

/// Sleeping on descriptors failed ([`sleep_on`]).
#[derive(Debug, thiserror::Error)]
pub enum SleepError {
    #[error("sleep_on: {given} descriptors, at most {max}")]
    TooMany { given: usize, max: usize },
    #[error("poll: {0}")]
    Poll(#[source] io::Error),
    #[error("poll: descriptor {0} is not open")]
    NotOpen(i32),
}

/// A [`Timer`] could not be made or armed.
#[derive(Debug, thiserror::Error)]
pub enum TimerError {
    #[error("timerfd_create: {0}")]
    Create(#[source] io::Error),
    #[error("timerfd_settime: {0}")]
    Arm(#[source] io::Error),
}

/// A [`Doorbell`] or its [`Ringer`] could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DoorbellError {
    #[error("eventfd: {0}")]
    Create(#[source] io::Error),
    #[error("dup eventfd: {0}")]
    Dup(#[source] io::Error),
}

/// CLOCK_MONOTONIC in nanoseconds: one clock shared by every process on the
/// host, so timestamps carried in messages compare across processes.
pub fn monotonic_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of the calling thread, ns (CLOCK_THREAD_CPUTIME_ID).
pub fn thread_cpu_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of each of this process's live threads so far (user + system,
/// s), summed by thread name (`/proc/self/task/*/comm`), and under
/// `"process"` the whole process's, threads that ended included
/// (CLOCK_PROCESS_CPUTIME_ID, ns). A thread's is its `sched` file's
/// `se.sum_exec_runtime` (ns) where the kernel has one, else its `stat`
/// (clock ticks, 10 ms: too coarse for what a thread spends over a short
/// run). A file that does not read is left out.
pub fn threads_cpu_s() -> std::collections::BTreeMap<String, f64> {
    let mut out = std::collections::BTreeMap::new();
    let process = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    out.insert("process".to_string(), process.tv_sec as f64 + process.tv_nsec as f64 / 1e9);
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return out };
    for task in tasks.flatten() {
        let dir = task.path();
        let Ok(comm) = std::fs::read_to_string(dir.join("comm")) else { continue };
        let sched = || std::fs::read_to_string(dir.join("sched")).ok().and_then(|s| sched_cpu_s(&s));
        let stat = || std::fs::read_to_string(dir.join("stat")).ok().and_then(|s| stat_cpu_s(&s));
        if let Some(s) = sched().or_else(stat) {
            *out.entry(comm.trim().to_string()).or_insert(0.0) += s;
        }
    }
    out
}

/// `se.sum_exec_runtime` of a `/proc/.../sched` file (ms, to the ns), s.
fn sched_cpu_s(sched: &str) -> Option<f64> {
    let line = sched.lines().find(|l| l.trim_start().starts_with("se.sum_exec_runtime"))?;
    let ms: f64 = line.split_once(':')?.1.trim().parse().ok()?;
    ms.is_finite().then_some(ms / 1e3)
}

/// utime + stime of a `/proc/.../stat` line, s. The fields after the
/// name's closing parenthesis start at field 3 (state); utime and stime are
/// fields 14 and 15, in clock ticks.
fn stat_cpu_s(stat: &str) -> Option<f64> {
    let (_, rest) = stat.rsplit_once(')')?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |k: usize| fields.get(k - 3).and_then(|v| v.parse::<u64>().ok());
    Some((ticks(14)? + ticks(15)?) as f64 / rustix::param::clock_ticks_per_second() as f64)
}

/// Asks the kernel to SIGKILL this process when its parent dies, then checks
/// the parent is still `parent` (it may have died before the request).
pub fn die_with_parent(parent: u32) -> Result<(), StartError> {
    rustix::process::set_parent_process_death_signal(Some(Signal::KILL))
        .map_err(|e| StartError::DeathSignal(e.into()))?;
    let now = std::os::unix::process::parent_id();
    if now != parent {
        return Err(StartError::ParentGone { parent, now });
    }
    Ok(())
}

/// Closes every descriptor above stderr. iceoryx2 0.10 opens its files
/// without O_CLOEXEC, so a child inherits its parent's; call this first thing
/// in a spawned process, before it opens anything.
pub fn close_inherited_fds() -> Result<(), StartError> {
    // SAFETY: close_range only closes descriptors; nothing in this process
    // uses one above 2 yet.
    let rc = unsafe { libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, 0u32) };
    if rc != 0 {
        return Err(StartError::CloseRange(io::Error::last_os_error()));
    }
    Ok(())
}

/// Raises the soft RLIMIT_NOFILE to at least `want` (up to the hard limit).
/// Returns the soft limit now in force and the hard limit (`u64::MAX`: none).
pub fn raise_nofile(want: u64) -> (u64, u64) {
    let lim = rustix::process::getrlimit(Resource::Nofile);
    let (soft, hard) = (lim.current.unwrap_or(u64::MAX), lim.maximum.unwrap_or(u64::MAX));
    if soft >= want {
        return (soft, hard);
    }
    let raised = want.min(hard);
    let new = Rlimit { current: (raised != u64::MAX).then_some(raised), maximum: lim.maximum };
    match rustix::process::setrlimit(Resource::Nofile, new) {
        Ok(()) => (raised, hard),
        Err(_) => (soft, hard),
    }
}

/// This process's effective user id.
pub fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

/// `n` bytes from the kernel's random source (getrandom(2)).
pub fn random_bytes<const N: usize>() -> Result<[u8; N], RandomError> {
    let mut buf = [0u8; N];
    let mut got = 0;
    while got < N {
        match rustix::rand::getrandom(&mut buf[got..], rustix::rand::GetRandomFlags::empty()) {
            Ok(n) => got += n,
            Err(Errno::INTR) => {}
            Err(e) => return Err(RandomError(e.into())),
        }
    }
    Ok(buf)
}

/// A random u64 (see [`random_bytes`]).
pub fn random_u64() -> Result<u64, RandomError> {
    random_bytes::<8>().map(u64::from_le_bytes)
}

/// The pid as rustix takes it (`None`: 0 or past `i32::MAX`, no process's).
fn pid(pid: u32) -> Option<Pid> {
    i32::try_from(pid).ok().and_then(Pid::from_raw)
}

/// Does a process with this pid exist (a zombie counts)?
pub fn process_exists(p: u32) -> bool {
    pid(p).is_some_and(|p| matches!(rustix::process::test_kill_process(p), Ok(()) | Err(Errno::PERM)))
}

/// Puts the calling thread (a single-threaded process: the process) under
/// SCHED_FIFO at `priority` (1–99). Needs CAP_SYS_NICE or an RLIMIT_RTPRIO.
pub fn set_fifo(priority: i32) -> io::Result<()> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: plain syscall on the calling thread with a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Sets this process's nice value (below 0 needs CAP_SYS_NICE or an
/// RLIMIT_NICE).
pub fn set_nice(nice: i32) -> io::Result<()> {
    // `None` is the calling process (on Linux: the calling thread).
    rustix::process::setpriority_process(None, nice).map_err(io::Error::from)
}

/// Raises the calling thread alone to nice `nice` (below 0 needs
/// CAP_SYS_NICE or an RLIMIT_NICE) with SCHED_RESET_ON_FORK: the processes
/// and threads it starts from then on run at the default again.
pub fn raise_thread(nice: i32) -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread (0) with a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER | libc::SCHED_RESET_ON_FORK, &param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    // On Linux, PRIO_PROCESS with 0 is the calling thread, not its process.
    set_nice(nice)
}

/// Sends `signal` (a named signal: SIGKILL, SIGSTOP...) to `pid`.
pub fn signal(p: u32, signal: i32) -> bool {
    let (Some(p), Some(s)) = (pid(p), Signal::from_named_raw(signal)) else { return false };
    rustix::process::kill_process(p, s).is_ok()
}

/// Sends `signal` to every process of process group `pgid`.
pub fn signal_group(pgid: u32, signal: i32) -> bool {
    let (Some(p), Some(s)) = (pid(pgid), Signal::from_named_raw(signal)) else { return false };
    rustix::process::kill_process_group(p, s).is_ok()
}

/// Waits for any child; `block` = false returns `None` at once if none has
/// exited. Returns (pid, exit status as `waitpid` reports it).
pub fn wait_any(block: bool) -> Option<(u32, i32)> {
    let options = if block { WaitOptions::empty() } else { WaitOptions::NOHANG };
    let (pid, status) = rustix::process::wait(options).ok()??;
    Some((pid.as_raw_nonzero().get() as u32, status.as_raw()))
}

/// A readable account of a `waitpid` status.
pub fn describe_status(status: i32) -> String {
    use std::os::unix::process::ExitStatusExt;
    let s = std::process::ExitStatus::from_raw(status);
    match (s.code(), s.signal()) {
        (Some(code), _) => format!("exited with code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        (None, None) => format!("status {status}"),
    }
}

/// The most descriptors [`sleep_on`] watches.
const MAX_SLEEP_FDS: usize = 32;

/// Sleeps until one of `fds` is readable or `timeout` passes (rounded up to
/// whole milliseconds, as poll(2) takes it); says which are readable, bit k
/// for `fds[k]` (at most 32). A sleep a caught signal interrupts (EINTR)
/// reads as a timeout: callers read their sources either way. (SIGSTOP/SIGCONT
/// without a handler only pause it: the kernel restarts the poll.)
///
/// One system call a sleep: an iceoryx2 `WaitSet` pays an `epoll_wait`,
/// an `fcntl` per ready descriptor (checking it is still open) and an
/// allocation, and a robot sleeps once per tick.
pub fn sleep_on(fds: &[&dyn FileDescriptorBased], timeout: std::time::Duration) -> Result<u32, SleepError> {
    if fds.len() > MAX_SLEEP_FDS {
        return Err(SleepError::TooMany { given: fds.len(), max: MAX_SLEEP_FDS });
    }
    let ms = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as i64;
    let timeout = Timespec { tv_sec: ms / 1000, tv_nsec: ms % 1000 * 1_000_000 };
    let Some(&last) = fds.last() else {
        // Nothing to watch: a plain sleep.
        return match rustix::event::poll(&mut [], Some(&timeout)) {
            Ok(_) | Err(Errno::INTR) => Ok(0),
            Err(e) => Err(SleepError::Poll(e.into())),
        };
    };
    let borrow = |f: &dyn FileDescriptorBased| {
        // SAFETY: the descriptor is borrowed for the poll alone; its owner
        // (behind `fds`) outlives the call and keeps it open meanwhile.
        unsafe { BorrowedFd::borrow_raw(f.file_descriptor().native_handle()) }
    };
    // A fixed array, no allocation: the slots past `fds.len()` repeat the
    // last descriptor and are not polled.
    let mut polled: [PollFd; MAX_SLEEP_FDS] =
        std::array::from_fn(|k| PollFd::from_borrowed_fd(borrow(*fds.get(k).unwrap_or(&last)), PollFlags::IN));
    let polled = &mut polled[..fds.len()];
    match rustix::event::poll(polled, Some(&timeout)) {
        Ok(_) => {}
        Err(Errno::INTR) => return Ok(0),
        Err(e) => return Err(SleepError::Poll(e.into())),
    }
    let mut ready = 0;
    for (k, (p, f)) in polled.iter().zip(fds).enumerate() {
        let revents = p.revents();
        if revents.intersects(PollFlags::IN | PollFlags::ERR | PollFlags::HUP) {
            ready |= 1 << k;
        }
        if revents.contains(PollFlags::NVAL) {
            // SAFETY: the number alone, for the message.
            return Err(SleepError::NotOpen(unsafe { f.file_descriptor().native_handle() }));
        }
    }
    Ok(ready)
}

/// An owned descriptor and the non-owning view of it that iceoryx2's
/// `WaitSet` takes (the `OwnedFd` closes it, once).
#[derive(Debug)]
struct Shared {
    own: OwnedFd,
    view: FileDescriptor,
}

impl Shared {
    fn new(own: OwnedFd) -> io::Result<Shared> {
        use std::os::fd::AsRawFd;
        let view = FileDescriptor::non_owning_new(own.as_raw_fd())
            .ok_or_else(|| io::Error::other("not an open descriptor"))?;
        Ok(Shared { own, view })
    }
}

/// A CLOCK_MONOTONIC timer [`sleep_on`] (or a `WaitSet`) can sleep on:
/// their own timeouts are whole milliseconds, rounded up, so a realtime tick
/// that slept on them would start up to a millisecond late, every tick.
#[derive(Debug)]
pub struct Timer(Shared);

impl Timer {
    pub fn new() -> Result<Timer, TimerError> {
        let flags = TimerfdFlags::NONBLOCK | TimerfdFlags::CLOEXEC;
        let fd =
            rustix::time::timerfd_create(TimerfdClockId::Monotonic, flags).map_err(|e| TimerError::Create(e.into()))?;
        Ok(Timer(Shared::new(fd).map_err(TimerError::Create)?))
    }

    /// Arms the timer for [`monotonic_ns`] time `ns` (in the past: at once).
    /// Re-arming clears an expiry nobody read, so the descriptor is readable
    /// exactly when the newest deadline has passed.
    pub fn fire_at(&self, ns: u64) -> Result<(), TimerError> {
        let ns = ns.max(1);
        let value = Itimerspec {
            it_interval: Timespec { tv_sec: 0, tv_nsec: 0 },
            it_value: Timespec { tv_sec: (ns / 1_000_000_000) as i64, tv_nsec: (ns % 1_000_000_000) as i64 },
        };
        rustix::time::timerfd_settime(&self.0.own, TimerfdTimerFlags::ABSTIME, &value)
            .map_err(|e| TimerError::Arm(e.into()))?;
        Ok(())
    }
}

impl FileDescriptorBased for Timer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0.view
    }
}

impl SynchronousMultiplexing for Timer {}

/// Could this process execute `path` (access(2) with X_OK, following links)?
pub fn executable(path: &std::path::Path) -> bool {
    rustix::fs::access(path, rustix::fs::Access::EXEC_OK).is_ok()
}

/// An eventfd a `WaitSet` can sleep on beside its iceoryx2 events, rung
/// from any thread through a [`Ringer`] (a Zenoh callback hands data to the
/// thread that owns the iceoryx2 ports, which are not `Send`).
#[derive(Debug)]
pub struct Doorbell(Shared);

/// Rings a [`Doorbell`]: its own duplicate of the descriptor, so it stays
/// valid whichever of the two is dropped first.
#[derive(Debug)]
pub struct Ringer(OwnedFd);

impl Doorbell {
    pub fn new() -> Result<Doorbell, DoorbellError> {
        let fd = rustix::event::eventfd(0, EventfdFlags::NONBLOCK | EventfdFlags::CLOEXEC)
            .map_err(|e| DoorbellError::Create(e.into()))?;
        Ok(Doorbell(Shared::new(fd).map_err(DoorbellError::Create)?))
    }

    /// A ringer for another thread.
    pub fn ringer(&self) -> Result<Ringer, DoorbellError> {
        let dup = rustix::io::fcntl_dupfd_cloexec(&self.0.own, 3).map_err(|e| DoorbellError::Dup(e.into()))?;
        Ok(Ringer(dup))
    }

    /// Takes the rings so far (the descriptor is readable again only after
    /// the next one).
    pub fn clear(&self) {
        let mut v = [0u8; 8];
        // Non-blocking: nothing to take (EAGAIN) is as good as taken.
        let _ = rustix::io::read(&self.0.own, &mut v);
    }
}

impl Ringer {
    pub fn ring(&self) {
        // An eventfd never blocks a non-blocking writer short of 2^64 - 1
        // unread rings.
        let _ = rustix::io::write(self.0.as_fd(), &1u64.to_ne_bytes());
    }
}

impl FileDescriptorBased for Doorbell {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0.view
    }
}

impl SynchronousMultiplexing for Doorbell {}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thread's CPU from its `sched` file, to the nanosecond; a file
    /// without the line (or with junk in it) reads nothing.
    #[test]
    fn a_threads_sched_file_reads_as_its_cpu_to_the_nanosecond() {
        let file = "tx-0 (4242, #threads: 9)\n---\nse.exec_start   :  5.0\nse.sum_exec_runtime   :   118.387308\nnr_switches : 3\n";
        assert_eq!(sched_cpu_s(file).map(|s| (s * 1e9).round()), Some(118_387_308.0));
        assert_eq!(sched_cpu_s("se.exec_start : 5.0\n"), None);
        assert_eq!(sched_cpu_s("se.sum_exec_runtime : many\n"), None);
        assert_eq!(sched_cpu_s("se.sum_exec_runtime : inf\n"), None);
    }

    /// The nice value field of a `/proc/<pid>/stat` line.
    fn nice_of(stat: &str) -> i32 {
        let after = stat.rsplit_once(')').expect("a stat line").1;
        after.split_whitespace().nth(16).and_then(|n| n.parse().ok()).expect("a nice field")
    }

    /// The supervisor's raised threads start every robot process; those
    /// must run at the default, or the joining robots would outrank the
    /// others (and physics' share of the cores).
    #[test]
    fn a_raised_thread_starts_processes_at_the_default_nice() {
        std::thread::spawn(|| {
            if raise_thread(-5).is_err() {
                eprintln!("skipped: raising the nice value is not permitted here");
                return;
            }
            let own = std::fs::read_to_string("/proc/thread-self/stat").expect("own stat");
            assert_eq!(nice_of(&own), -5, "the thread itself is raised");
            let child = std::process::Command::new("cat").arg("/proc/self/stat").output().expect("cat runs");
            assert_eq!(nice_of(&String::from_utf8_lossy(&child.stdout)), 0, "its child runs at the default");
        })
        .join()
        .expect("the test thread");
    }

    #[test]
    fn a_doorbell_wakes_a_sleep_until_cleared_and_a_timer_fires_at_its_deadline() {
        let bell = Doorbell::new().unwrap();
        let ringer = bell.ringer().unwrap();
        let timer = Timer::new().unwrap();
        let short = std::time::Duration::from_millis(1);
        assert_eq!(sleep_on(&[&bell, &timer], short).unwrap(), 0, "nothing rang");
        ringer.ring();
        drop(ringer);
        assert_eq!(sleep_on(&[&bell, &timer], short).unwrap(), 0b01, "the bell rang, even with its ringer gone");
        bell.clear();
        assert_eq!(sleep_on(&[&bell, &timer], short).unwrap(), 0, "cleared");
        timer.fire_at(monotonic_ns()).unwrap();
        let long = std::time::Duration::from_secs(60);
        assert_eq!(sleep_on(&[&bell, &timer], long).unwrap(), 0b10, "a deadline past fires at once");
        timer.fire_at(monotonic_ns() + 3_600_000_000_000).unwrap();
        assert_eq!(sleep_on(&[&bell, &timer], short).unwrap(), 0, "re-arming clears the expiry nobody read");
    }

    #[test]
    fn statuses_read_as_exits_and_signals() {
        assert_eq!(describe_status(3 << 8), "exited with code 3");
        assert_eq!(describe_status(9), "killed by signal 9");
        assert_eq!(describe_status(0x137f), format!("status {}", 0x137f), "stopped");
    }

    #[test]
    fn a_child_is_reaped_with_its_status_and_signals_reach_only_live_processes() {
        let mut child = std::process::Command::new("sleep").arg("60").spawn().unwrap();
        let pid = child.id();
        assert!(process_exists(pid));
        assert!(!signal(pid, 0), "0 is not a named signal");
        assert!(signal(pid, libc::SIGKILL));
        let status = child.wait().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(describe_status(status.into_raw()), "killed by signal 9");
        assert!(!process_exists(pid), "reaped");
        assert!(!signal(0, libc::SIGKILL) && !signal(u32::MAX, libc::SIGKILL), "no process's pid");
    }

    #[test]
    fn random_draws_differ_and_the_soft_limit_only_rises() {
        assert_ne!(random_u64().unwrap(), random_u64().unwrap());
        let (soft, hard) = raise_nofile(0);
        assert!(soft <= hard);
        assert_eq!(raise_nofile(soft), (soft, hard), "already enough: unchanged");
    }

    #[test]
    fn every_live_thread_is_counted_by_its_name() {
        let (busy, ready) = std::sync::mpsc::channel::<()>();
        let (go, stop) = std::sync::mpsc::channel::<()>();
        let probe = std::thread::Builder::new()
            .name("cpu-probe".into())
            .spawn(move || {
                // 50 ms of this thread's own CPU, however loaded the machine.
                let mut x = 0u64;
                while thread_cpu_ns() < 50_000_000 {
                    x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(1));
                }
                busy.send(()).unwrap();
                let _ = stop.recv();
            })
            .unwrap();
        ready.recv().unwrap();
        let cpu = threads_cpu_s();
        go.send(()).unwrap();
        probe.join().unwrap();
        assert!(cpu.get("cpu-probe").is_some_and(|s| *s > 0.0), "{cpu:?}");
        // Both are the kernel's runtime to the nanosecond, and the probe was
        // asleep while they were read: the process holds all of it. (Its
        // `stat` utime and stime, each cut to a clock tick, once read 40 ms
        // for a probe's 50.)
        assert!(cpu["process"] + 1e-6 >= cpu["cpu-probe"], "{cpu:?}");
    }
}
