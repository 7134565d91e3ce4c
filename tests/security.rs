//! `swarm run` among other users and processes: the runtime root is private, the stale sweep
//! removes only runs that are provably dead, a run admits only its own
//! robots, and dead robots' nodes are cleaned by their id. Each test gives
//! its runs a runtime root of their own (`SWARM_RUNTIME_DIR`), and a guard
//! kills what it started even when it fails.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{SIGKILL, free_port, repo, swarm, ticking, wait_for, wait_until};

/// A scratch folder that others can read (an unprivileged user runs from it)
/// with the triangle config in it, shape paths absolute.
fn setup(name: &str) -> (tempfile::TempDir, PathBuf) {
    setup_with(name, "")
}

fn setup_with(name: &str, runtime: &str) -> (tempfile::TempDir, PathBuf) {
    // Short: a runtime root beneath it has at most 27 bytes.
    let dir = tempfile::Builder::new().prefix(&format!("s{}", &name[..2])).tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let text = std::fs::read_to_string(repo().join("configs/paper/triangle.toml")).unwrap();
    let shapes = repo().join("configs/shapes");
    let text = text.replace("\"../shapes", &format!("\"{}", shapes.display()));
    let path = dir.path().join("triangle.toml");
    std::fs::write(&path, format!("{text}\n[runtime]\ndeadline_ms = 5000.0\n{runtime}")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    (dir, path)
}

/// Kills a process's group, reaps it and removes its run's namespace (if it
/// is a `swarm run`) when dropped.
struct Guard(Option<Child>);

impl Guard {
    fn spawn(mut cmd: Command) -> Guard {
        use std::os::unix::process::CommandExt;
        Guard(Some(cmd.process_group(0).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("starts")))
    }

    fn wait(mut self) -> Output {
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            // The group is the child's own (process_group(0)); killpg(2)
            // itself, not /usr/bin/kill, which may read `-PGID` as a signal.
            swarm_transport::sys::signal_group(c.id(), SIGKILL);
            let _ = c.wait();
            // A run killed so cannot remove its namespace: its guard does.
            common::remove_namespace(c.id());
        }
    }
}

fn run_cmd(runs: &Path, cfg: &Path, extra: &[&str]) -> Command {
    let mut c = swarm();
    c.env("SWARM_RUNTIME_DIR", runs).args(["run", cfg.to_str().unwrap(), "--json"]).args(extra);
    c
}

fn json(o: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {err}", o.status);
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_else(|e| panic!("{e}: {err}"))
}

fn sim_checksum(cfg: &Path, extra: &[&str]) -> String {
    let out = swarm().args(["sim", cfg.to_str().unwrap(), "--json"]).args(extra).output().unwrap();
    json(&out)["checksum"].as_str().unwrap().to_string()
}

/// The namespace folder of a live run in `runs` (waits for it), and its name.
fn live_namespace(runs: &Path, within: Duration) -> Option<(PathBuf, String)> {
    let until = Instant::now() + within;
    while Instant::now() < until {
        for e in std::fs::read_dir(runs).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("sw") && !name.contains('.') && runs.join(format!("{name}.files/robot.json")).exists() {
                return Some((e.path(), name));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .find(|l| l.starts_with("Uid:"))
        .is_some_and(|l| l.split_whitespace().nth(2) == Some("0"))
}

/// Another user pre-creates the runtime root, open to all,
/// with a link where the run would write. The run refuses it (exit 2, what
/// to do) before it writes anything; the link's target is untouched.
#[test]
fn a_runtime_root_that_others_can_use_is_refused() {
    let (dir, cfg) = setup("root");
    let runs = dir.path().join("rt");
    std::fs::create_dir(&runs).unwrap();
    std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o777)).unwrap();
    let victim = dir.path().join("victim");
    std::fs::write(&victim, "untouched").unwrap();
    std::os::unix::fs::symlink(&victim, runs.join("physics.json")).unwrap();
    if is_root() {
        // Owned by nobody, as if that user had made it first.
        assert!(Command::new("chown").args(["-h", "65534:65534"]).arg(&runs).status().unwrap().success());
    }
    let out = run_cmd(&runs, &cfg, &["--duration", "0.2", "--robots", "2"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&runs.display().to_string()) && err.contains("runtime directory"), "{err}");
    assert!(err.contains("SWARM_RUNTIME_DIR"), "says what to do: {err}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "untouched");
    assert_eq!(std::fs::read_dir(&runs).unwrap().count(), 1, "nothing was created in it");
}

/// An unprivileged user runs swarm beside root (each in
/// their own `/dev/shm/swarm-iox-<uid>`).
#[test]
fn an_unprivileged_user_runs_beside_root() {
    if !is_root() {
        eprintln!("not root: this test runs the swarm as `nobody` and needs root to switch to it");
        return;
    }
    let (dir, cfg) = setup("nobody");
    let runs = dir.path().join("root-rt");
    // Where nobody's run writes its run directory.
    let theirs_out = dir.path().join("nobody");
    std::fs::create_dir(&theirs_out).unwrap();
    std::fs::set_permissions(&theirs_out, std::fs::Permissions::from_mode(0o777)).unwrap();
    // Root's run, alive meanwhile.
    let rooted = Guard::spawn(run_cmd(&runs, &cfg, &["--duration", "3", "--robots", "4"]));
    assert!(live_namespace(&runs, Duration::from_secs(30)).is_some(), "root's run started");
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_swarm"))
        .args(["run", cfg.to_str().unwrap(), "--json", "--duration", "0.3", "--robots", "4"])
        .current_dir(&theirs_out)
        .env_remove("SWARM_RUNTIME_DIR");
    let nobody = c.output().expect("setpriv runs");
    let v = json(&nobody);
    assert_eq!(v["ticks"], 30, "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
    let theirs = Path::new("/dev/shm/swarm-iox-65534");
    let meta = std::fs::metadata(theirs).unwrap();
    assert_eq!(std::os::unix::fs::MetadataExt::uid(&meta), 65534);
    assert_eq!(meta.permissions().mode() & 0o777, 0o700);
    let _ = std::fs::remove_dir(theirs);
    json(&rooted.wait());
}

/// A run in another PID namespace sharing /dev/shm (its
/// supervisor's pid means nothing here) survives another run's stale
/// sweep, and ends as `swarm sim` does.
#[test]
fn a_run_in_another_pid_namespace_survives_the_sweep() {
    if !is_root() {
        eprintln!("not root: `unshare --pid` needs root");
        return;
    }
    let (dir, cfg) = setup("pidns");
    let runs = dir.path().join("rt");
    let mut inner = Command::new("unshare");
    inner
        .args(["--pid", "--fork", "--kill-child"])
        .arg(env!("CARGO_BIN_EXE_swarm"))
        .args(["run", cfg.to_str().unwrap(), "--json", "--duration", "4", "--robots", "8"])
        .env("SWARM_RUNTIME_DIR", &runs)
        .current_dir(dir.path());
    let inner = Guard::spawn(inner);
    let (root, _) = live_namespace(&runs, Duration::from_secs(30)).expect("the inner run started");
    // Its pid is its PID namespace's: not a process here, or another one.
    let sweeper = run_cmd(&runs, &cfg, &["--duration", "0.2", "--robots", "2"]).output().unwrap();
    let err = String::from_utf8_lossy(&sweeper.stderr);
    json(&sweeper);
    assert!(!err.contains("dead run"), "the sweep took the live run for dead: {err}");
    assert!(root.is_dir(), "the inner run's namespace is still there");
    let v = json(&inner.wait());
    assert_eq!(v["checksum"].as_str().unwrap(), sim_checksum(&cfg, &["--duration", "4", "--robots", "8"]), "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
}

/// A process of the same user, started by hand as a robot
/// with another robot's slot and a guessed token, publishes NaN commands
/// for it. Physics counts and drops every one: the run ends bit-identical
/// to `swarm sim`. (Before, it subscribed beside the robot and 98 of its
/// NaN commands were taken.)
#[test]
fn a_foreign_process_cannot_act_for_a_robot() {
    // The robots have subscribed (an impostor first in line would take the
    // robot's place: the robot is then lost, counted, and the run goes on):
    // the run ticks only once every robot said it is ready.
    let live = TickingRun::start("forge");
    let tag = &live.tag;
    // Nothing of the run is open to other users (iceoryx2 makes one segment
    // 0666; the supervisor takes that back).
    // Other tests' objects come and go meanwhile: only ours are looked at,
    // and one that is gone by the time it is looked at is not open to anyone.
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if !e.file_name().to_string_lossy().starts_with(&format!("{tag}_")) {
            continue;
        }
        if let Ok(meta) = e.metadata() {
            let mode = meta.permissions().mode();
            assert_eq!(mode & 0o077, 0, "{:?} is {:o}", e.path(), mode);
        }
    }
    // Slot 3, a guessed token.
    let forger = live.impostor(3, 0x1234);
    let TickingRun { cfg, run, .. } = live;
    let v = json(&run.wait());
    let forged = forger.wait();
    let err = String::from_utf8_lossy(&forged.stderr);
    assert!(v["rejected_commands"].as_u64().unwrap() > 0, "the forger's commands were counted: {err} {v}");
    assert_eq!(v["robots_lost"], 0, "{v}");
    assert_eq!(v["deadline_misses"], 0, "{v}");
    assert_eq!(v["checksum"].as_str().unwrap(), sim_checksum(&cfg, &TICKING_ARGS), "{v}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A lockstep run of 8 robots for 120 s simulated (long enough in wall time
/// for an impostor to start and try: lockstep runs as fast as the robots
/// answer, ~0.1 ms a tick here), once it ticks: the robots have subscribed
/// and said ready.
struct TickingRun {
    _dir: tempfile::TempDir,
    cfg: PathBuf,
    runs: PathBuf,
    run: Guard,
    /// The run's namespace folder and name.
    root: PathBuf,
    tag: String,
}

/// `swarm run`'s arguments of a [`TickingRun`] (and of its `swarm sim`).
const TICKING_ARGS: [&str; 4] = ["--duration", "120", "--robots", "8"];

impl TickingRun {
    fn start(name: &str) -> TickingRun {
        let (dir, cfg) = setup(name);
        let runs = dir.path().join("rt");
        let out = dir.path().join("run");
        let run = Guard::spawn(run_cmd(&runs, &cfg, &[&TICKING_ARGS[..], &["--out", out.to_str().unwrap()]].concat()));
        let (root, tag) = live_namespace(&runs, Duration::from_secs(30)).expect("the run started");
        wait_until("the run's first ticks", || ticking(&out));
        TickingRun { _dir: dir, cfg, runs, run, root, tag }
    }

    /// An impostor claiming `slot` with `token` in this run.
    fn impostor(&self, slot: usize, token: u64) -> Guard {
        impostor(&self.runs, &self.root, &self.tag, slot, token)
    }
}

/// A [`common::impostor`] in the run's namespace, told it is `slot` with
/// `token`.
fn impostor(runs: &Path, root: &Path, tag: &str, slot: usize, token: u64) -> Guard {
    let mut guard = Guard::spawn(common::impostor(runs, root, tag));
    common::claim(guard.0.as_mut().unwrap(), slot, token);
    guard
}

/// What every command of `slot` published in the last minute carries in its
/// `proof` field, read out of the run's shared memory (`/dev/shm/TAG_*`)
/// as a same-user process can read it (the audit found the slot's token
/// there, in every command, and took the slot with it). Distinct values.
fn proofs_in_shared_memory(tag: &str, slot: u32) -> Vec<u64> {
    use std::mem::{offset_of, size_of};
    use swarm_transport::{CmdKind, CmdMsg};
    let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let kinds = [u32::from(CmdKind::Ready), u32::from(CmdKind::Tick)];
    let now = swarm_transport::sys::monotonic_ns();
    let mut found = Vec::new();
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if !e.file_name().to_string_lossy().starts_with(&format!("{tag}_")) {
            continue;
        }
        let Ok(bytes) = std::fs::read(e.path()) else { continue };
        for at in (0..bytes.len().saturating_sub(size_of::<CmdMsg>())).step_by(8) {
            let m = &bytes[at..at + size_of::<CmdMsg>()];
            let sent = u64_at(m, offset_of!(CmdMsg, sent_ns));
            let proof = u64_at(m, offset_of!(CmdMsg, proof));
            if u32_at(m, offset_of!(CmdMsg, slot)) == slot
                && kinds.contains(&u32_at(m, offset_of!(CmdMsg, kind)))
                && sent <= now
                && now - sent < 60_000_000_000
                && proof != 0
                && !found.contains(&proof)
            {
                found.push(proof);
            }
        }
    }
    found
}

/// The audit's take-over by a process of the same user: it reads a robot's
/// commands out of the robot's publisher's data segment in /dev/shm and
/// claims the slot with what they hold. The message carries a proof bound to
/// the robot's own publisher, not the token, and the slot stays bound to
/// the robot while it lives: the impostor's READY and commands are refused
/// and counted, the robot keeps its slot, and the run is `swarm sim`'s.
/// (When every message carried the token, the impostor took the slot and
/// the run stalled.)
#[test]
fn a_same_user_process_that_copies_commands_out_of_shared_memory_cannot_take_the_slot() {
    let live = TickingRun::start("steal");
    // Slot 3's commands are in shared memory for anyone of this user to
    // read, once it has sent one.
    let copied = wait_for("slot 3's commands in shared memory", || {
        Some(proofs_in_shared_memory(&live.tag, 3)).filter(|p| !p.is_empty())
    });
    let thieves: Vec<Guard> = copied.iter().take(3).map(|&value| live.impostor(3, value)).collect();
    let TickingRun { cfg, run, .. } = live;
    let v = json(&run.wait());
    for thief in thieves {
        let err = String::from_utf8_lossy(&thief.wait().stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(v["rejected_commands"].as_u64().unwrap() > 0, "the impostors were counted: {v}");
    assert_eq!(v["robots_lost"], 0, "{v}");
    assert_eq!(v["invalid_commands"], 0, "no NaN of an impostor was taken: {v}");
    assert_eq!(v["checksum"].as_str().unwrap(), sim_checksum(&cfg, &TICKING_ARGS), "{v}");
}

/// A killed robot's node is removed by its id alone (no
/// scan of every node), and a restarted robot's new process takes the one
/// subscriber place its sense topic has once the old node is gone.
#[test]
fn killed_robots_are_cleaned_by_node_id() {
    let (dir, cfg) = setup_with("byid", "max_robots = 16\n");
    let runs = dir.path().join("rt");
    let scenario = dir.path().join("kills.toml");
    std::fs::write(
        &scenario,
        "[[event]]\nat = 1.0\naction = \"kill\"\ncount = 3\n\n\
         [[event]]\nat = 1.5\naction = \"restart\"\ncount = 2\n",
    )
    .unwrap();
    let args = ["--duration", "3", "--robots", "10", "--scenario", scenario.to_str().unwrap()];
    let v = json(&run_cmd(&runs, &cfg, &args).output().unwrap());
    let m = &v["membership"];
    assert!(m["nodes_cleaned_by_id"].as_u64().unwrap() >= 5, "3 kills and 2 restarts, each by its node id: {v}");
    assert_eq!(m["node_scans"], 0, "{v}");
    assert_eq!(v["robots_lost"], 0, "{v}");
    assert_eq!(v["checksum"].as_str().unwrap(), sim_checksum(&cfg, &args), "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
}

/// A runtime root whose path leaves no room for iceoryx2's socket names
/// beneath it (a socket's path has at most 108 bytes) is refused by `swarm
/// run` and by `swarm host` with exit 2 and what to do, before anything is
/// made in it (it failed inside iceoryx2 at the first event, a host's at
/// the first run it was offered).
#[test]
fn a_runtime_root_too_long_for_sockets_is_refused_with_exit_2() {
    let (dir, cfg) = setup("long");
    let runs = dir.path().join("a-runtime-root-far-too-long-for-sockets");
    let out = run_cmd(&runs, &cfg, &["--duration", "0.2", "--robots", "2"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("at most 27 fit") && err.contains("SWARM_RUNTIME_DIR"), "{err}");
    let key = dir.path().join("host.key");
    let out = swarm()
        .args(["host", "--listen", &format!("tcp/127.0.0.1:{}", free_port()), "--key"])
        .arg(&key)
        .env("SWARM_RUNTIME_DIR", &runs)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("at most 27 fit"), "{err}");
    assert!(!runs.exists(), "nothing was made");
}
