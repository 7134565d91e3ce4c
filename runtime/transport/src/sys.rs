//! The few operating-system calls the processes of a run need. Each `unsafe`
//! block is one libc call on plain values.
#![allow(unsafe_code)]

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

/// CLOCK_MONOTONIC in nanoseconds: one clock shared by every process on the
/// host, so timestamps carried in messages compare across processes.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass and nothing else.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Asks the kernel to SIGKILL this process when its parent dies, then checks
/// the parent is still `parent` (it may have died before the request).
pub fn die_with_parent(parent: u32) -> Result<(), String> {
    // SAFETY: PR_SET_PDEATHSIG takes a signal number, no pointers.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        return Err(format!("prctl(PR_SET_PDEATHSIG): {}", std::io::Error::last_os_error()));
    }
    let now = std::os::unix::process::parent_id();
    if now != parent {
        return Err(format!("parent {parent} is gone (parent is now {now})"));
    }
    Ok(())
}

/// Closes every descriptor above stderr. iceoryx2 0.10 opens its files
/// without O_CLOEXEC, so a child inherits its parent's; call this first thing
/// in a spawned process, before it opens anything.
pub fn close_inherited_fds() -> Result<(), String> {
    // SAFETY: close_range only closes descriptors; nothing in this process
    // uses one above 2 yet.
    let rc = unsafe { libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, 0u32) };
    if rc != 0 {
        return Err(format!("close_range: {}", std::io::Error::last_os_error()));
    }
    Ok(())
}

/// Raises the soft RLIMIT_NOFILE to at least `want` (up to the hard limit).
/// Returns the soft limit now in force and the hard limit.
pub fn raise_nofile(want: u64) -> (u64, u64) {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit read and write only the struct we pass.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 {
            return (0, 0);
        }
        if lim.rlim_cur < want {
            let old = lim.rlim_cur;
            lim.rlim_cur = want.min(lim.rlim_max);
            if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                return (old, lim.rlim_max);
            }
        }
    }
    (lim.rlim_cur, lim.rlim_max)
}

/// This process's effective user id.
pub fn euid() -> u32 {
    // SAFETY: geteuid takes nothing and cannot fail.
    unsafe { libc::geteuid() }
}

/// `n` bytes from the kernel's random source (getrandom(2)).
pub fn random_bytes<const N: usize>() -> Result<[u8; N], String> {
    let mut buf = [0u8; N];
    let mut got = 0;
    while got < N {
        // SAFETY: getrandom writes at most the `N - got` bytes we give it.
        let rc = unsafe { libc::getrandom(buf[got..].as_mut_ptr().cast(), N - got, 0) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(format!("getrandom: {e}"));
            }
        } else {
            got += rc as usize;
        }
    }
    Ok(buf)
}

/// A random u64 (see [`random_bytes`]).
pub fn random_u64() -> Result<u64, String> {
    random_bytes::<8>().map(u64::from_le_bytes)
}

/// Does a process with this pid exist (a zombie counts)?
pub fn process_exists(pid: u32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Puts the calling thread (a single-threaded process: the process) under
/// SCHED_FIFO at `priority` (1–99). Needs CAP_SYS_NICE or an RLIMIT_RTPRIO.
pub fn set_fifo(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: plain syscall on the calling thread with a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Sets this process's nice value (below 0 needs CAP_SYS_NICE or an
/// RLIMIT_NICE).
pub fn set_nice(nice: i32) -> std::io::Result<()> {
    // SAFETY: setpriority takes plain integers; 0 is the calling process.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Raises the calling thread alone to nice `nice` (below 0 needs
/// CAP_SYS_NICE or an RLIMIT_NICE) with SCHED_RESET_ON_FORK: the processes
/// and threads it starts from then on run at the default again.
pub fn raise_thread(nice: i32) -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread (0) with a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER | libc::SCHED_RESET_ON_FORK, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // On Linux, PRIO_PROCESS with 0 is the calling thread, not its process.
    set_nice(nice)
}

/// Sends `signal` to `pid`.
pub fn signal(pid: u32, signal: i32) -> bool {
    // SAFETY: kill takes plain integers.
    unsafe { libc::kill(pid as libc::pid_t, signal) == 0 }
}

/// Sends `signal` to every process of process group `pgid`.
pub fn signal_group(pgid: u32, signal: i32) -> bool {
    // SAFETY: killpg takes plain integers.
    unsafe { libc::killpg(pgid as libc::pid_t, signal) == 0 }
}

/// Waits for any child; `block` = false returns `None` at once if none has
/// exited. Returns (pid, exit status as `waitpid` reports it).
pub fn wait_any(block: bool) -> Option<(u32, i32)> {
    let mut status = 0;
    // SAFETY: waitpid writes the status int we pass.
    let pid = unsafe { libc::waitpid(-1, &mut status, if block { 0 } else { libc::WNOHANG }) };
    if pid > 0 { Some((pid as u32, status)) } else { None }
}

/// A readable account of a `waitpid` status.
pub fn describe_status(status: i32) -> String {
    if libc::WIFEXITED(status) {
        format!("exited with code {}", libc::WEXITSTATUS(status))
    } else if libc::WIFSIGNALED(status) {
        format!("killed by signal {}", libc::WTERMSIG(status))
    } else {
        format!("status {status}")
    }
}

/// Sleeps until one of `fds` is readable or `timeout` passes (poll(2),
/// rounded up to whole milliseconds); says which are readable, bit k for
/// `fds[k]` (at most 32). A sleep a caught signal interrupts (EINTR) reads
/// as a timeout: callers read their sources either way. (SIGSTOP/SIGCONT
/// without a handler only pause it: the kernel restarts the poll.)
///
/// One system call a sleep: an iceoryx2 `WaitSet` pays an `epoll_wait`,
/// an `fcntl` per ready descriptor (checking it is still open) and an
/// allocation, and a robot sleeps once per tick.
pub fn sleep_on(fds: &[&dyn FileDescriptorBased], timeout: std::time::Duration) -> Result<u32, String> {
    let mut polled = [libc::pollfd { fd: -1, events: 0, revents: 0 }; 32];
    if fds.len() > polled.len() {
        return Err(format!("sleep_on: {} descriptors, at most {}", fds.len(), polled.len()));
    }
    for (p, f) in polled.iter_mut().zip(fds) {
        // SAFETY: the descriptor is borrowed for the poll alone; its owner outlives the call.
        p.fd = unsafe { f.file_descriptor().native_handle() };
        p.events = libc::POLLIN;
    }
    let ms = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as libc::c_int;
    // SAFETY: poll reads and writes the first `fds.len()` entries of the array we own.
    let rc = unsafe { libc::poll(polled.as_mut_ptr(), fds.len() as libc::nfds_t, ms) };
    if rc < 0 {
        let e = std::io::Error::last_os_error();
        return if e.raw_os_error() == Some(libc::EINTR) { Ok(0) } else { Err(format!("poll: {e}")) };
    }
    let mut ready = 0;
    for (k, p) in polled.iter().take(fds.len()).enumerate() {
        if p.revents & (libc::POLLIN | libc::POLLERR | libc::POLLHUP) != 0 {
            ready |= 1 << k;
        }
        if p.revents & libc::POLLNVAL != 0 {
            return Err(format!("poll: descriptor {} is not open", p.fd));
        }
    }
    Ok(ready)
}

/// A CLOCK_MONOTONIC timer [`sleep_on`] (or a `WaitSet`) can sleep on:
/// their own timeouts are whole milliseconds, rounded up, so a realtime tick
/// that slept on them would start up to a millisecond late, every tick.
#[derive(Debug)]
pub struct Timer {
    fd: FileDescriptor,
    raw: i32,
}

impl Timer {
    pub fn new() -> Result<Timer, String> {
        // SAFETY: timerfd_create takes plain flags and returns a new descriptor.
        let raw = unsafe { libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_NONBLOCK | libc::TFD_CLOEXEC) };
        let fd =
            FileDescriptor::new(raw).ok_or_else(|| format!("timerfd_create: {}", std::io::Error::last_os_error()))?;
        Ok(Timer { fd, raw })
    }

    /// Arms the timer for [`monotonic_ns`] time `ns` (in the past: at once).
    /// Re-arming clears an expiry nobody read, so the descriptor is readable
    /// exactly when the newest deadline has passed.
    pub fn fire_at(&self, ns: u64) -> Result<(), String> {
        let ns = ns.max(1);
        let value = libc::itimerspec {
            it_interval: libc::timespec { tv_sec: 0, tv_nsec: 0 },
            it_value: libc::timespec {
                tv_sec: (ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (ns % 1_000_000_000) as libc::c_long,
            },
        };
        // SAFETY: timerfd_settime reads the itimerspec we pass; the old value is not asked for.
        let rc = unsafe { libc::timerfd_settime(self.raw, libc::TFD_TIMER_ABSTIME, &value, std::ptr::null_mut()) };
        if rc != 0 {
            return Err(format!("timerfd_settime: {}", std::io::Error::last_os_error()));
        }
        Ok(())
    }
}

impl FileDescriptorBased for Timer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for Timer {}

/// Could this process execute `path` (access(2) with X_OK, following links)?
pub fn executable(path: &std::path::Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(path.as_os_str().as_bytes()) else { return false };
    // SAFETY: access reads the NUL-terminated path we pass and nothing else.
    unsafe { libc::access(c.as_ptr(), libc::X_OK) == 0 }
}
/// An eventfd a `WaitSet` can sleep on beside its iceoryx2 events, rung
/// from any thread through a [`Ringer`] (a Zenoh callback hands data to the
/// thread that owns the iceoryx2 ports, which are not `Send`).
#[derive(Debug)]
pub struct Doorbell {
    fd: FileDescriptor,
    raw: i32,
}

/// Rings a [`Doorbell`]: its own duplicate of the descriptor, so it stays
/// valid whichever of the two is dropped first.
#[derive(Debug)]
pub struct Ringer(std::os::fd::OwnedFd);

impl Doorbell {
    pub fn new() -> Result<Doorbell, String> {
        // SAFETY: eventfd takes plain flags and returns a new descriptor.
        let raw = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        let fd = FileDescriptor::new(raw).ok_or_else(|| format!("eventfd: {}", std::io::Error::last_os_error()))?;
        Ok(Doorbell { fd, raw })
    }

    /// A ringer for another thread.
    pub fn ringer(&self) -> Result<Ringer, String> {
        use std::os::fd::FromRawFd;
        // SAFETY: fcntl(F_DUPFD_CLOEXEC) returns a new descriptor or -1.
        let dup = unsafe { libc::fcntl(self.raw, libc::F_DUPFD_CLOEXEC, 3) };
        if dup < 0 {
            return Err(format!("dup eventfd: {}", std::io::Error::last_os_error()));
        }
        // SAFETY: `dup` is a fresh descriptor that nothing else owns.
        Ok(Ringer(unsafe { std::os::fd::OwnedFd::from_raw_fd(dup) }))
    }

    /// Takes the rings so far (the descriptor is readable again only after
    /// the next one).
    pub fn clear(&self) {
        let mut v = 0u64;
        // SAFETY: read writes at most the 8 bytes of `v`; non-blocking.
        unsafe { libc::read(self.raw, (&mut v as *mut u64).cast(), 8) };
    }
}

impl Ringer {
    pub fn ring(&self) {
        use std::os::fd::AsRawFd;
        let one = 1u64;
        // SAFETY: write reads the 8 bytes of `one`; an eventfd never blocks
        // a non-blocking writer short of 2^64 - 1 unread rings.
        unsafe { libc::write(self.0.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }
}

impl FileDescriptorBased for Doorbell {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for Doorbell {}

#[cfg(test)]
mod tests {
    /// The nice value field of a `/proc/<pid>/stat` line.
    fn nice_of(stat: &str) -> i32 {
        let after = stat.rsplit_once(')').expect("a stat line").1;
        after.split_whitespace().nth(16).and_then(|n| n.parse().ok()).expect("a nice field")
    }

    /// Issue 13: the supervisor's raised threads start every robot process;
    /// those must run at the default, or the joining robots would outrank
    /// the others (and physics' share of the cores).
    #[test]
    fn issue_13_a_raised_thread_starts_processes_at_the_default_nice() {
        std::thread::spawn(|| {
            if super::raise_thread(-5).is_err() {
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
}
