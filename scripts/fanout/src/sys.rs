//! The operating-system calls the fan-out needs beyond `swarm_transport::sys` (which it uses for
//! die-with-parent, closing inherited descriptors and RLIMIT_NOFILE): CPU usage and context
//! switches (getrusage) and the scheduling policy (sched_setscheduler), which only a benchmark
//! asks for. Each `unsafe` block is one libc call on plain values.
#![allow(unsafe_code)]

use anyhow::{Result, bail};

use crate::args::Sched;

/// CPU time and context switches of this process so far.
#[derive(Debug, Clone, Copy, Default)]
pub struct Usage {
    pub cpu_us: f64,
    pub nvcsw: f64,
    pub nivcsw: f64,
}

impl Usage {
    /// This process's user + system time and context switches (zero if getrusage fails).
    pub fn now() -> Usage {
        // SAFETY: all-zero is a valid rusage.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: getrusage only writes the struct we pass.
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
            return Usage::default();
        }
        let tv = |t: libc::timeval| t.tv_sec as f64 * 1e6 + t.tv_usec as f64;
        Usage { cpu_us: tv(ru.ru_utime) + tv(ru.ru_stime), nvcsw: ru.ru_nvcsw as f64, nivcsw: ru.ru_nivcsw as f64 }
    }

    pub fn since(self, earlier: Usage) -> Usage {
        Usage {
            cpu_us: self.cpu_us - earlier.cpu_us,
            nvcsw: self.nvcsw - earlier.nvcsw,
            nivcsw: self.nivcsw - earlier.nivcsw,
        }
    }
}

/// Open file descriptors of this process.
pub fn count_fds() -> u32 {
    // read_dir itself holds one descriptor while iterating
    std::fs::read_dir("/proc/self/fd").map(|d| d.count().saturating_sub(1) as u32).unwrap_or(0)
}

/// Switch this process to SCHED_BATCH (no wakeup preemption), SCHED_IDLE or SCHED_FIFO 10
/// (reset on fork); `Other` leaves it.
pub fn set_sched(policy: Sched) -> Result<()> {
    let (pol, priority) = match policy {
        Sched::Other => return Ok(()),
        Sched::Batch => (libc::SCHED_BATCH, 0),
        Sched::Idle => (libc::SCHED_IDLE, 0),
        Sched::Fifo => (libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, 10),
    };
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: plain syscall on the calling process with a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, pol, &param) };
    if rc != 0 {
        bail!("sched_setscheduler({}): {}", policy.name(), std::io::Error::last_os_error());
    }
    Ok(())
}
