//! The bench's subprocesses: each measured swarm or fan-out runs to its
//! end with its output kept, or is sampled for memory in the middle.

use super::Unmeasured;
use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A measured subprocess: killed if the bench lets go of it early.
struct Running {
    child: Child,
    out: Option<std::thread::JoinHandle<String>>,
    err: Option<std::thread::JoinHandle<String>>,
}

pub(super) struct Finished {
    status: ExitStatus,
    pub stdout: String,
    stderr: String,
}

impl Running {
    fn spawn(cmd: &mut Command) -> Result<Running, Unmeasured> {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| Unmeasured::Start { program: format!("{:?}", cmd.get_program()), error: e.to_string() })?;
        let drain = |mut r: Box<dyn Read + Send>| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = r.read_to_string(&mut s);
                s
            })
        };
        let out = child.stdout.take().map(|o| drain(Box::new(o)));
        let err = child.stderr.take().map(|e| drain(Box::new(e)));
        Ok(Running { child, out, err })
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn exited(&mut self) -> bool {
        !matches!(self.child.try_wait(), Ok(None))
    }

    fn finish(mut self) -> Result<Finished, Unmeasured> {
        let status = self.child.wait().map_err(|e| Unmeasured::Wait(e.to_string()))?;
        let text = |h: Option<std::thread::JoinHandle<String>>| h.and_then(|h| h.join().ok()).unwrap_or_default();
        Ok(Finished { status, stdout: text(self.out.take()), stderr: text(self.err.take()) })
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The last meaningful line a failed process wrote.
pub(super) fn last_words(f: &Finished) -> String {
    let line = f.stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim();
    let line = line.strip_prefix("error: ").unwrap_or(line);
    match f.status.code() {
        Some(c) => format!("exit {c}: {line}"),
        None => format!("{}: {line}", f.status),
    }
}

pub(super) fn parse_json<T: serde::de::DeserializeOwned>(f: &Finished) -> Result<T, Unmeasured> {
    if !f.status.success() {
        return Err(Unmeasured::Failed(last_words(f)));
    }
    serde_json::from_str(f.stdout.trim())
        .map_err(|e| Unmeasured::Unreadable { error: e.to_string(), last: last_words(f) })
}

/// Processes whose parent is `parent` and whose name (`comm`) is `name`.
fn children_named(parent: u32, name: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return out };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid …; comm may hold spaces and parentheses
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let comm = &stat[open + 1..close];
        let mut rest = stat[close + 1..].split_whitespace();
        let state = rest.next().unwrap_or("");
        if comm == name && state != "Z" && rest.next().and_then(|p| p.parse::<u32>().ok()) == Some(parent) {
            out.push(pid);
        }
    }
    out
}

/// (Rss, Pss) of a process, KiB, from /proc/PID/smaps_rollup.
fn rss_pss(pid: u32) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some((field("Rss:")?, field("Pss:")?))
}

pub(super) fn run_to_end(cmd: &mut Command) -> Result<Finished, Unmeasured> {
    Running::spawn(cmd)?.finish()
}

/// (Rss, Pss) in KiB of the processes sampled in the middle of a run.
pub(super) struct Sampled {
    pub procs: Vec<(u64, u64)>,
    pub physics: Option<(u64, u64)>,
    /// Seconds from the first such process to the sample.
    pub at_s: f64,
}

/// Runs `cmd` to its end; once `count` of its children named `comm` exist
/// and `after` has passed since the first appeared, reads their memory (and
/// that of a physics child) once.
pub(super) fn run_sampled(
    cmd: &mut Command,
    comm: &str,
    count: usize,
    after: Duration,
) -> Result<(Finished, Option<Sampled>), Unmeasured> {
    let mut child = Running::spawn(cmd)?;
    let mut got = None;
    let mut first: Option<Instant> = None;
    while !child.exited() {
        std::thread::sleep(Duration::from_millis(10));
        let kids = children_named(child.pid(), comm);
        if first.is_none() && !kids.is_empty() {
            first = Some(Instant::now());
        }
        if let Some(f) = first
            && kids.len() >= count
            && f.elapsed() >= after
        {
            let at_s = f.elapsed().as_secs_f64();
            let procs = kids.iter().filter_map(|&p| rss_pss(p)).collect();
            let physics = children_named(child.pid(), "swarm-physics").into_iter().next().and_then(rss_pss);
            got = Some(Sampled { procs, physics, at_s });
            break;
        }
    }
    Ok((child.finish()?, got))
}

/// Drops a run directory's recording (the bench keeps the summary, metrics
/// and latency histograms; recordings of long realtime probes are large).
pub(super) fn trim(dir: &Path) {
    let _ = std::fs::remove_file(dir.join("recording.bin"));
}
