//! What the end-to-end tests share: the binary, waits on conditions, free
//! ports, the processes a run started and what a killed run left.

#![allow(dead_code)] // each test crate uses some of these

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// The `swarm` binary, run from a scratch folder so default run directories
/// (`runs/…`) do not pile up in the source tree.
pub fn swarm() -> Command {
    let scratch = std::env::temp_dir().join("swarm-test-runs");
    let _ = std::fs::create_dir_all(&scratch);
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarm"));
    c.current_dir(scratch);
    c
}

/// The repository (the tests are the supervisor crate's).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `swarm ARGS`, run to the end.
pub fn run(args: &[&str]) -> Output {
    swarm().args(args).output().expect("swarm runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2, no panic, nothing on stdout, a message naming `place` and saying `what`.
pub fn rejects(args: &[&str], place: &str, what: &str) {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(place) && err.contains(what), "{args:?}: expected {place:?} and {what:?} in {err}");
    assert!(o.stdout.is_empty());
}

/// A tool `test` needs is missing (`why`). On CI (`CI=true`) that fails the
/// test, saying what `.ci/run` must install (`fix`); elsewhere the test says
/// it skipped, and its caller returns without checking anything.
pub fn skip_without_tool(test: &str, why: &str, fix: &str) {
    assert!(std::env::var("CI").as_deref() != Ok("true"), "{test}: {why}; .ci/run must {fix}");
    eprintln!("skipped: {test}: {why} ({fix} to run it)");
}

/// How long a wait on a condition may take before the test fails: a guard
/// against a hang on a loaded machine, never a measure of speed.
pub const HANG_GUARD: Duration = Duration::from_secs(60);

/// Polls `ready` until it gives a value, which it returns; fails the test
/// naming `what` after [`HANG_GUARD`].
pub fn wait_for<T>(what: &str, ready: impl FnMut() -> Option<T>) -> T {
    poll(ready).unwrap_or_else(|| panic!("waited {HANG_GUARD:?} for {what}"))
}

/// Polls `ready` every 20 ms until it gives a value or [`HANG_GUARD`] has
/// passed; never panics (guards call it while a failed test unwinds).
fn poll<T>(mut ready: impl FnMut() -> Option<T>) -> Option<T> {
    let until = Instant::now() + HANG_GUARD;
    loop {
        if let Some(v) = ready() {
            return Some(v);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// [`wait_for`] a condition.
pub fn wait_until(what: &str, mut ready: impl FnMut() -> bool) {
    wait_for(what, || ready().then_some(()))
}

/// A TCP port on 127.0.0.1 that nobody listens on now: bound with port 0,
/// read and let go. Another process may take it before the program a test
/// hands it to does; such a test starts the program again on another port
/// when it says the address is in use (see [`address_in_use`]).
pub fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a port from the OS");
    listener.local_addr().expect("its address").port()
}

/// Whether a program's error output says its listen address was taken.
pub fn address_in_use(stderr: &str) -> bool {
    stderr.contains("in use")
}

/// Whether the run writing its run directory to `dir` is past its start:
/// `metrics.csv` holds a row (it is written as the ticks run, flushed at
/// least twice a second), so every robot was ready and the loop ticks.
pub fn ticking(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("metrics.csv")).is_ok_and(|t| t.lines().nth(1).is_some())
}

/// `/proc/PID/stat` after the command's closing parenthesis: state, ppid,
/// pgrp, ...
fn stat_fields(pid: u32) -> Option<Vec<String>> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    Some(stat.rsplit_once(')')?.1.split_whitespace().map(str::to_string).collect())
}

/// Whether `pid` is a process that has not yet ended (a zombie has).
pub fn alive(pid: u32) -> bool {
    stat_fields(pid).is_some_and(|f| f.first().is_some_and(|s| s != "Z" && s != "X"))
}

/// Live processes whose field `at` of `/proc/PID/stat` (after the command)
/// is `value`.
fn processes_where(at: usize, value: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Some(f) = stat_fields(pid) else { continue };
        let live = f.first().is_some_and(|s| s != "Z" && s != "X");
        if live && f.get(at).and_then(|v| v.parse::<u32>().ok()) == Some(value) {
            out.push(pid);
        }
    }
    out
}

/// Live processes whose parent is `pid`.
pub fn children_of(pid: u32) -> Vec<u32> {
    processes_where(1, pid)
}

/// Live processes of process group `pgid`.
pub fn group_members(pgid: u32) -> Vec<u32> {
    processes_where(2, pgid)
}

/// `pid`'s live descendants, children first.
pub fn descendants_of(pid: u32) -> Vec<u32> {
    let mut out = children_of(pid);
    let mut k = 0;
    while k < out.len() {
        let more = children_of(out[k]);
        out.extend(more);
        k += 1;
    }
    out
}

pub const SIGKILL: i32 = 9;
pub const SIGSTOP: i32 = 19;

/// Waits until every process of `pids` has ended; false if one still runs
/// after [`HANG_GUARD`]. Never panics.
pub fn wait_gone(pids: &[u32]) -> bool {
    poll(|| pids.iter().all(|&p| !alive(p)).then_some(())).is_some()
}

/// Ends a `swarm` process the test started, however far it got: stops it
/// (so it starts nothing more), SIGKILLs it, reaps it, waits until every
/// process it had started is gone (they die with it by parent-death signal)
/// and removes its run's namespace. Never panics: guards call it while a
/// failed test unwinds.
pub fn kill_run(child: &mut Child) {
    let pid = child.id();
    if matches!(child.try_wait(), Ok(None)) {
        swarm_transport::sys::signal(pid, SIGSTOP);
        // With their start times: a pid the kernel hands out again is not theirs.
        let started: Vec<(u32, Option<String>)> =
            descendants_of(pid).into_iter().map(|p| (p, stat_fields(p).and_then(|f| f.get(19).cloned()))).collect();
        let _ = child.kill();
        let _ = child.wait();
        let ended = |(p, start): &(u32, Option<String>)| {
            !alive(*p) || stat_fields(*p).and_then(|f| f.get(19).cloned()) != *start
        };
        let _ = poll(|| started.iter().all(ended).then_some(()));
    }
    remove_namespace(pid);
}

/// Removes whatever a run of the swarm process `pid` left in shared memory
/// (its namespace is named after it), for a test that killed it.
pub fn remove_namespace(pid: u32) {
    for p in namespace_leftovers(pid) {
        let _ = std::fs::remove_file(&p);
        let _ = std::fs::remove_dir_all(&p);
    }
}

/// What the run of the swarm process `pid` has in shared memory and in the
/// runtime root.
pub fn namespace_leftovers(pid: u32) -> Vec<PathBuf> {
    let tag = format!("sw{pid}x");
    let mut out = Vec::new();
    for dir in [PathBuf::from("/dev/shm"), swarm_transport::runs_root()] {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if e.file_name().to_string_lossy().starts_with(&tag) {
                out.push(e.path());
            }
        }
    }
    out
}

/// A `swarm-agent --misbehave forge@300` that is not one of the run's
/// robots, to start by hand into the namespace `tag` (its folder `root`,
/// its files beside it in `runs`) and tell with [`claim`] which slot it
/// claims. Its stdin is piped.
pub fn impostor(runs: &Path, root: &Path, tag: &str) -> Command {
    let agent = Path::new(env!("CARGO_BIN_EXE_swarm")).with_file_name("swarm-agent");
    let mut cmd = Command::new(agent);
    cmd.arg("--spec")
        .arg(runs.join(format!("{tag}.files/robot.json")))
        .args(["--prefix", &format!("{tag}_"), "--root", root.to_str().unwrap()])
        .args(["--parent", &std::process::id().to_string(), "--misbehave", "forge@300"])
        .stdin(std::process::Stdio::piped());
    cmd
}

/// Tells an [`impostor`] it is `slot` with `token` (heading 0, seed 1).
pub fn claim(impostor: &mut Child, slot: usize, token: u64) {
    use std::io::Write;
    let line = swarm_transport::admission::Activation { slot, heading: 0.0, seed: 1, token }.line();
    impostor.stdin.take().unwrap().write_all(line.as_bytes()).unwrap();
}
