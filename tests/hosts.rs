//! Robots on several hosts, over loopback. Each test starts its own `swarm
//! host` daemons on free ports, each with its own runtime root (so their
//! namespaces never meet), and guards that kill every daemon's process group
//! and remove what it left, even when a test fails.

use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

mod common;
use common::{SIGKILL, free_port, repo, stderr, swarm, ticking, wait_until};

/// A `swarm host` daemon in a process group of its own.
struct Host {
    child: Child,
    endpoint: String,
    /// Its runtime root (`None` once handed to the daemon that replaced it).
    runtime: Option<tempfile::TempDir>,
    /// Daemons this one replaced in the same runtime root: what they left
    /// is this one's to sweep, and this guard's to remove.
    earlier: Vec<u32>,
}

impl Host {
    /// A daemon on a free port (another one if a process took it first).
    fn start(key: &Path, extra: &[&str]) -> Host {
        Host::start_on(key, extra, None)
    }

    /// A daemon whose operator set `ZENOH_RUNTIME` (`Some`) or did not.
    fn start_on(key: &Path, extra: &[&str], zenoh_runtime: Option<&str>) -> Host {
        // On tmpfs, as the default root is: a host makes (and syncs) a file
        // per service of a run there, slow enough on a disk to matter.
        let runtime = tempfile::tempdir_in("/dev/shm").or_else(|_| tempfile::tempdir()).unwrap();
        let mut tries = 0;
        loop {
            let endpoint = format!("tcp/127.0.0.1:{}", free_port());
            match Host::spawn(&endpoint, key, extra, runtime.path(), zenoh_runtime) {
                Ok(child) => return Host { child, endpoint, runtime: Some(runtime), earlier: Vec::new() },
                Err(why) if common::address_in_use(&why) && tries < 5 => tries += 1,
                Err(why) => panic!("swarm host on {endpoint}: {why}"),
            }
        }
    }

    /// Starts `swarm host --listen endpoint` and waits until it listens; what
    /// it said on stderr if it did not.
    fn spawn(
        endpoint: &str,
        key: &Path,
        extra: &[&str],
        runtime: &Path,
        zenoh_runtime: Option<&str>,
    ) -> Result<Child, String> {
        let log = runtime.join("host.log");
        let mut cmd = swarm();
        match zenoh_runtime {
            Some(r) => cmd.env("ZENOH_RUNTIME", r),
            None => cmd.env_remove("ZENOH_RUNTIME"),
        };
        let mut child = cmd
            .args(["host", "--listen", endpoint, "--key"])
            .arg(key)
            .args(extra)
            .env("SWARM_RUNTIME_DIR", runtime.join("iox"))
            .process_group(0)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("swarm host runs");
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        if line.starts_with("listening on") {
            return Ok(child);
        }
        let _ = child.kill();
        let _ = child.wait();
        Err(format!("said {line:?}, and on stderr: {}", std::fs::read_to_string(&log).unwrap_or_default()))
    }

    /// A new daemon in place of this one, which has died: the same endpoint
    /// and runtime root.
    fn restart(mut self, key: &Path) -> Host {
        let mut earlier = std::mem::take(&mut self.earlier);
        earlier.push(self.pid());
        let runtime = self.runtime.take().unwrap();
        let endpoint = self.endpoint.clone();
        drop(self);
        let child = Host::spawn(&endpoint, key, &[], runtime.path(), None)
            .unwrap_or_else(|why| panic!("swarm host again on {endpoint}: {why}"));
        Host { child, endpoint, runtime: Some(runtime), earlier }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// What this daemon's runs (and those of the daemons it replaced) left:
    /// namespaces in its runtime root and shared-memory objects their pids
    /// name.
    fn leftovers(&self) -> Vec<String> {
        let Some(runtime) = &self.runtime else { return Vec::new() };
        let mut out = Vec::new();
        for pid in self.earlier.iter().copied().chain([self.pid()]) {
            let tag = format!("sw{pid}x");
            for dir in [Path::new("/dev/shm"), &runtime.path().join("iox")] {
                for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                    let name = e.file_name().to_string_lossy().into_owned();
                    if name.starts_with(&tag) {
                        out.push(format!("{}/{name}", dir.display()));
                    }
                }
            }
        }
        out
    }

    /// Processes of the daemon's group besides itself (its robots).
    fn robots(&self) -> usize {
        common::group_members(self.pid()).into_iter().filter(|&p| p != self.pid()).count()
    }
}

/// Nothing of the run is left on `hosts`: no shared memory, no robot.
fn all_clean(hosts: &[&Host]) {
    for host in hosts {
        assert!(host.leftovers().is_empty(), "{:?}", host.leftovers());
        assert_eq!(host.robots(), 0, "a host's robots end with the run");
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // killpg(2) itself: this machine's /usr/bin/kill reads `-PGID` as a
        // signal number and kills every process it may (pid -1).
        swarm_transport::sys::signal_group(self.pid(), SIGKILL);
        let _ = self.child.wait();
        for p in self.leftovers() {
            let _ = std::fs::remove_file(&p);
            let _ = std::fs::remove_dir_all(&p);
        }
    }
}

fn key(dir: &Path) -> PathBuf {
    let k = dir.join("host.key");
    std::fs::write(&k, "00112233445566778899aabbccddeeff\n").unwrap();
    k
}

/// The triangle, test-friendly: absolute shape path, a generous deadline.
fn triangle(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/paper/triangle.toml")).unwrap();
    let shapes = repo().join("configs/shapes");
    let text = text.replace("\"../shapes", &format!("\"{}", shapes.display()));
    let path = dir.join("triangle.toml");
    std::fs::write(&path, format!("{text}\n[runtime]\ndeadline_ms = 5000.0\n")).unwrap();
    path
}

/// `swarm ARGS` with a runtime root of its own.
fn run_in(dir: &Path, args: &[&str]) -> Output {
    swarm().args(args).env("SWARM_RUNTIME_DIR", dir.join("iox-run")).output().expect("swarm runs")
}

/// `swarm ARGS` started as [`run_in`] runs it, in a process group of its own
/// (for a [`Group`] guard), its output piped.
fn start_in(dir: &Path, args: &[&str]) -> Child {
    swarm()
        .args(args)
        .env("SWARM_RUNTIME_DIR", dir.join("iox-run"))
        .process_group(0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("swarm runs")
}

fn json(o: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}\n{}", stderr(o)))
}

/// Two hosts and this machine split a triangle run three ways in lockstep and end with `swarm sim`'s checksum; nothing is left anywhere.
#[test]
fn three_ways_over_two_hosts_in_lockstep_is_swarm_sim() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let cfg = cfg.to_str().unwrap();
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let hosts = format!("{},{}", a.endpoint, b.endpoint);
    let out = dir.path().join("run");
    let o = run_in(
        dir.path(),
        &[
            "run",
            cfg,
            "--duration",
            "1",
            "--json",
            "--quiet",
            "--hosts",
            &hosts,
            "--host-key",
            key.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let run = json(&o);
    let sim = json(&run_in(
        dir.path(),
        &["sim", cfg, "--duration", "1", "--json", "--quiet", "--out", dir.path().join("sim").to_str().unwrap()],
    ));
    assert_eq!(run["checksum"], sim["checksum"], "lockstep across hosts is swarm sim");
    eprintln!("checksum {} (run over two hosts and sim)", run["checksum"]);
    assert_eq!(run["deadline_misses"], 0);
    assert_eq!(run["robots_lost"], 0);
    assert_eq!(run["processes_alive_at_end"], 0);
    assert_eq!(run["shm_objects_left"], 0);
    let h = run["hosts"].as_array().expect("hosts in --json");
    assert_eq!(h.len(), 2);
    for (k, want) in [(0, 11), (1, 10)] {
        assert_eq!(h[k]["endpoint"], [&a, &b][k].endpoint.as_str());
        assert_eq!(h[k]["robots"], want);
        assert_eq!(h[k]["processes_spawned"], want);
        assert_eq!(h[k]["processes_alive_at_end"], 0);
        assert!(h[k]["network_us"]["count"].as_u64().unwrap() > 0, "{}", h[k]);
        eprintln!("host {k}: network p50 {} µs p99 {} µs", h[k]["network_us"]["p50"], h[k]["network_us"]["p99"]);
    }
    all_clean(&[&a, &b]);
}

/// The daemon runs Zenoh on one runtime, as physics does (`rx` and `app`
/// handed over to `tx`: no `app-*` thread), unless its operator chose one.
#[test]
fn a_host_runs_zenoh_on_one_runtime_unless_its_operator_chose_one() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let environ = |pid: u32| {
        let raw = std::fs::read(format!("/proc/{pid}/environ")).unwrap();
        raw.split(|&b| b == 0)
            .find_map(|v| v.strip_prefix(b"ZENOH_RUNTIME=").map(|v| String::from_utf8_lossy(v).into_owned()))
    };
    let app_threads = |pid: u32| {
        std::fs::read_dir(format!("/proc/{pid}/task"))
            .unwrap()
            .flatten()
            .filter(|t| std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.starts_with("app-")))
            .count()
    };
    let own = Host::start_on(&key, &[], None);
    assert_eq!(environ(own.pid()).as_deref(), Some(swarm_hosts::ZENOH_RUNTIME), "the daemon's own runtime");
    assert_eq!(app_threads(own.pid()), 0, "callbacks run on tx's thread");
    // The robots it starts do not inherit it (a robot program's Zenoh gets
    // Zenoh's default, as on physics' machine).
    let cfg = triangle(dir.path());
    let (cfg, key_path) = (cfg.to_str().unwrap(), key.to_str().unwrap());
    let args = ["run", cfg, "--mode", "realtime", "--duration", "2", "--json", "--quiet"];
    let run = start_in(dir.path(), &[&args[..], &["--hosts", &own.endpoint, "--host-key", key_path]].concat());
    let _run = Group(run.id());
    wait_until("the host's robots", || own.robots() >= 10);
    for pid in common::group_members(own.pid()).into_iter().filter(|&p| p != own.pid()) {
        let Ok(raw) = std::fs::read(format!("/proc/{pid}/environ")) else { continue };
        let inherited =
            raw.split(|&b| b == 0).any(|v| v.starts_with(b"ZENOH_RUNTIME=") || v.starts_with(b"SWARM_HOST_"));
        assert!(!inherited, "robot {pid} inherited the daemon's Zenoh runtime");
    }
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let chosen = Host::start_on(&key, &[], Some("()"));
    assert_eq!(environ(chosen.pid()).as_deref(), Some("()"), "the operator's runtime stays");
    assert!(app_threads(chosen.pid()) > 0, "Zenoh's default has an app pool");
}

/// A process on a host that claims a remote robot's slot with a guessed
/// token (`swarm-agent --misbehave forge@300`: the slot's sense topic is
/// the robot's, so it publishes commands unasked, every 0.5 ms, and never
/// wakes the bridge) gets nothing taken: the bridge reads every robot's
/// topic once a tick, answered ones too, and counts and drops each forged
/// command. The run ends as `swarm sim` does.
#[test]
fn an_impostor_on_a_host_cannot_act_for_a_remote_robot() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let host = Host::start(&key, &[]);
    let out = dir.path().join("run");
    let (cfg, key_path, out_path) = (cfg.to_str().unwrap(), key.to_str().unwrap(), out.to_str().unwrap());
    // Long enough for the impostor to start and try (lockstep runs as fast
    // as the robots answer).
    let length = ["--duration", "120", "--robots", "8"];
    let args = ["run", cfg, "--json", "--quiet", "--hosts", &host.endpoint, "--host-key", key_path, "--out", out_path];
    let run = start_in(dir.path(), &[&args[..], &length[..]].concat());
    let _run = Group(run.id());
    wait_until("the run's first ticks", || ticking(&out));
    // The run's namespace on the host, and slot 3, which runs there (slot s
    // at place s mod 2).
    let runs = host.runtime.as_ref().unwrap().path().join("iox");
    let tag = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|name| name.starts_with("sw") && !name.contains('.'))
        .expect("the run's namespace on the host");
    let mut forger =
        common::impostor(&runs, &runs.join(&tag), &tag).process_group(0).stderr(Stdio::piped()).spawn().unwrap();
    let _forger = Group(forger.id());
    common::claim(&mut forger, 3, 0x1234);
    let o = run.wait_with_output().unwrap();
    let forged = forger.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let err = String::from_utf8_lossy(&forged.stderr);
    eprintln!("the host rejected {} commands", v["hosts"][0]["rejected"]);
    assert!(
        v["hosts"][0]["rejected"].as_u64().unwrap() > 0,
        "the forger's commands were counted: {err} {}",
        v["hosts"]
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(v["robots_lost"], 0, "{v}");
    assert_eq!(v["deadline_misses"], 0, "{v}");
    assert_eq!(v["invalid_commands"], 0, "nothing forged was taken: {v}");
    let sim_out = dir.path().join("sim");
    let sim = json(&run_in(
        dir.path(),
        &[&["sim", cfg, "--json", "--quiet", "--out", sim_out.to_str().unwrap()][..], &length[..]].concat(),
    ));
    assert_eq!(v["checksum"], sim["checksum"], "the forger changed nothing");
    all_clean(&[&host]);
}

/// Bad hosts: an endpoint that is not one, a host nobody listens on, a host with another key, a host too small: exit 2, naming
/// the host, before any robot starts.
#[test]
fn bad_hosts_exit_2_naming_the_host() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let cfg = cfg.to_str().unwrap();
    let k = key.to_str().unwrap();
    let o = run_in(dir.path(), &["run", cfg, "--hosts", "127.0.0.1:7447", "--host-key", k]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("tcp/HOST:PORT"), "{}", stderr(&o));
    let nobody = format!("tcp/127.0.0.1:{}", free_port());
    let o = run_in(dir.path(), &["run", cfg, "--hosts", &nobody, "--host-key", k]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("host {nobody}: cannot reach")), "{}", stderr(&o));
    let other = dir.path().join("other.key");
    std::fs::write(&other, "ffeeddccbbaa99887766554433221100\n").unwrap();
    let small = Host::start(&key, &["--max-robots", "3"]);
    let stranger = Host::start(&other, &[]);
    let o = run_in(dir.path(), &["run", cfg, "--hosts", &stranger.endpoint, "--host-key", k]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains(&format!("host {}: refused the run: the offer is not signed", stranger.endpoint)),
        "{}",
        stderr(&o)
    );
    let o = run_in(dir.path(), &["run", cfg, "--hosts", &small.endpoint, "--host-key", k]);
    assert_eq!(o.status.code(), Some(2));
    let too_small = format!("host {}: refused the run: it takes 3 more robots", small.endpoint);
    assert!(stderr(&o).contains(&too_small), "{}", stderr(&o));
    let o = run_in(dir.path(), &["run", cfg, "--hosts", &small.endpoint]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("host_key"), "{}", stderr(&o));
    // A drawn shape cannot reach robots on other hosts: refused before any
    // host is asked.
    let drawn = dir.path().join("drawn.toml");
    std::fs::write(&drawn, "[[event]]\nat = 1.0\naction = \"shape\"\ngrid = [\"##\", \"##\"]\n").unwrap();
    let args = ["run", cfg, "--hosts", &small.endpoint, "--host-key", k, "--scenario", drawn.to_str().unwrap()];
    let o = run_in(dir.path(), &args);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("drawn.toml") && err.contains("not those on other hosts"), "{err}");
    // No robot started anywhere.
    assert_eq!(small.robots() + stranger.robots(), 0);
    assert!(small.leftovers().is_empty() && stranger.leftovers().is_empty());
}

/// A host SIGKILLed mid-run is noticed (its robots' liveliness
/// tokens go with its sessions), its robots count as lost, and the run goes
/// on to its end with the other host's and this machine's robots.
#[test]
fn a_killed_host_loses_its_robots_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let hosts = format!("{},{}", a.endpoint, b.endpoint);
    let out = dir.path().join("run");
    let (cfg, key_path, out_path) = (cfg.to_str().unwrap(), key.to_str().unwrap(), out.to_str().unwrap());
    let args = ["run", cfg, "--mode", "realtime", "--duration", "4", "--json", "--quiet", "--hosts", &hosts];
    let run = start_in(dir.path(), &[&args[..], &["--host-key", key_path, "--out", out_path]].concat());
    let guard = Group(run.id());
    // Once b runs its robots and the run ticks with them, kill b (its
    // robots die with it).
    wait_until("host 2's 10 robots", || b.robots() >= 10);
    wait_until("the run's first ticks", || ticking(&out));
    let killed = std::time::Instant::now();
    let killed_ns = swarm_transport::sys::monotonic_ns();
    swarm_transport::sys::signal(b.pid(), SIGKILL);
    let o = run.wait_with_output().unwrap();
    drop(guard);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    eprintln!("host killed {:.1} s before the run ended", killed.elapsed().as_secs_f64());
    assert_eq!(v["robots_lost"], 10, "b's robots are lost, no other: {}", stderr(&o));
    let lost = &v["hosts"][1]["lost_ns"];
    assert_eq!(v["hosts"][1]["robots_lost"], 10);
    let ms = |i: usize| (lost[i].as_u64().unwrap().saturating_sub(killed_ns)) as f64 / 1e6;
    eprintln!("host kill known to physics after {:.1} ms", ms(0));
    assert_eq!(v["processes_alive_at_end"], 0);
    assert_eq!(v["hosts"][1]["processes_spawned"], serde_json::Value::Null, "b never answered the end");
    assert_eq!(v["hosts"][0]["processes_alive_at_end"], 0);
    assert!(a.leftovers().is_empty(), "{:?}", a.leftovers());
    assert_eq!(b.robots(), 0, "a dead host's robots die with it");
}

/// The triangle on this machine and `hosts` (in `[runtime]`, so that
/// `swarm sim` places its robots the same way to emulate host faults),
/// with `extra` lines of `[runtime]`.
fn triangle_on(dir: &Path, hosts: &[&Host], key: &Path, extra: &str) -> String {
    let endpoints: Vec<&str> = hosts.iter().map(|h| h.endpoint.as_str()).collect();
    triangle_at(dir, &endpoints, key, extra)
}

/// [`triangle_on`] hosts at `endpoints`, whether or not a daemon listens.
fn triangle_at(dir: &Path, endpoints: &[&str], key: &Path, extra: &str) -> String {
    let text = std::fs::read_to_string(triangle(dir)).unwrap();
    let list: Vec<String> = endpoints.iter().map(|e| format!("{e:?}")).collect();
    let text = format!("{text}hosts = [{}]\nhost_key = {:?}\n{extra}\n", list.join(", "), key.display().to_string());
    let path = dir.join("triangle-hosts.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

/// `swarm run` and then `swarm sim` of `cfg` with scenario `sc` for
/// `seconds`, each with `--json` and a run directory of its own.
fn run_and_sim(dir: &Path, cfg: &str, sc: &str, seconds: &str) -> (serde_json::Value, serde_json::Value) {
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, sc).unwrap();
    let go = |cmd: &str| {
        let out = dir.join(cmd);
        let (sc, out) = (scenario.to_str().unwrap(), out.to_str().unwrap());
        let o = run_in(dir, &[cmd, cfg, "--duration", seconds, "--json", "--quiet", "--scenario", sc, "--out", out]);
        assert!(o.status.success(), "{cmd}: {}", stderr(&o));
        json(&o)
    };
    (go("run"), go("sim"))
}

/// Every process action of a scenario on robots of hosts (the counts make
/// it near certain that each hits robots there: two of every three robots
/// are on a host; two freezes of every robot in one tick nest): physics
/// orders them in the host's frame, its bridge
/// carries them out and tells physics what became of each robot. Lockstep
/// ends with `swarm sim`'s checksum, no robot is lost and nothing is left.
#[test]
fn kills_freezes_restarts_removals_and_joins_of_remote_robots_are_swarm_sims() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let cfg = triangle_on(dir.path(), &[&a, &b], &key, "max_robots = 40");
    let sc = "seed = 5\n\
              [[event]]\nat = 0.2\naction = \"add\"\ncount = 6\nplace = \"edge\"\n\
              [[event]]\nat = 0.3\naction = \"kill\"\ncount = 3\n\
              [[event]]\nat = 0.4\naction = \"freeze\"\ncount = 4\nduration = 0.2\n\
              [[event]]\nat = 0.45\naction = \"freeze\"\npercent = 100\nduration = 0.05\n\
              [[event]]\nat = 0.45\naction = \"freeze\"\npercent = 100\nduration = 0.1\n\
              [[event]]\nat = 0.5\naction = \"restart\"\ncount = 3\n\
              [[event]]\nat = 0.7\naction = \"remove\"\ncount = 3\n";
    let (run, sim) = run_and_sim(dir.path(), &cfg, sc, "1");
    assert_eq!(run["checksum"], sim["checksum"], "process actions on remote robots in lockstep are swarm sim's");
    assert_eq!((run["robots_lost"].as_u64(), run["processes_alive_at_end"].as_u64()), (Some(0), Some(0)));
    assert_eq!(run["shm_objects_left"], 0);
    let h = &run["hosts"];
    let spawned = h[0]["processes_spawned"].as_u64().unwrap() + h[1]["processes_spawned"].as_u64().unwrap();
    eprintln!("hosts: {} robot processes started; events: {}", spawned, run["events"]);
    assert!(spawned > 21, "the hosts started the joins or restarts placed there too: {spawned}");
    for k in 0..2 {
        // Two freezes of one robot in one tick are two orders, in two frames.
        assert_eq!((h[k]["frames_refused"].as_u64(), h[k]["rejected"].as_u64()), (Some(0), Some(0)), "{}", h[k]);
    }
    for e in run["events"].as_array().unwrap().iter().filter(|e| e["action"] != "add") {
        assert!(e["detection_s"].as_f64().is_some_and(|d| d >= 0.0), "every fault detected: {e}");
    }
    all_clean(&[&a, &b]);
}

/// A Zenoh client without the host key on a host's router: it learns the
/// run from the frames it sees, replays every frame it saw both ways and
/// sends frames of its own (garbage, and a genuine frame with one bit
/// flipped) as physics and as the host. Every one is refused and counted at
/// whichever end it reached; the run keeps `swarm sim`'s checksum (the
/// audit's forged commands over Zenoh changed it).
#[test]
fn forged_and_replayed_frames_are_refused_and_the_run_is_swarm_sims() {
    use zenoh::Wait;
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let cfg = cfg.to_str().unwrap();
    let host = Host::start(&key, &[]);
    let forger = swarm_hosts::open_client(&host.endpoint).unwrap();
    // Each frame seen: its key and its bytes.
    type Seen = std::sync::Arc<std::sync::Mutex<Vec<(String, Vec<u8>)>>>;
    let seen: Seen = Default::default();
    let saw = seen.clone();
    let _spy = forger
        .declare_subscriber("swarm/*/frames/**")
        .callback(move |s| saw.lock().unwrap().push((s.key_expr().to_string(), s.payload().to_bytes().into_owned())))
        .wait()
        .unwrap();
    let out = dir.path().join("run");
    let (key_path, out_path) = (key.to_str().unwrap(), out.to_str().unwrap());
    let args = ["run", cfg, "--duration", "20", "--json", "--quiet", "--hosts", &host.endpoint];
    let run = start_in(dir.path(), &[&args[..], &["--host-key", key_path, "--out", out_path]].concat());
    let guard = Group(run.id());
    wait_until("frames both ways", || {
        let s = seen.lock().unwrap();
        let way = |w: &str| s.iter().filter(|(k, _)| k.ends_with(w)).count();
        way("to-host") >= 10 && way("to-physics") >= 10
    });
    let frames: Vec<(String, Vec<u8>)> = seen.lock().unwrap().iter().take(40).cloned().collect();
    let mut forged = 0;
    for (k, bytes) in &frames {
        let mut flipped = bytes.clone();
        let at = flipped.len() / 2;
        flipped[at] ^= 1;
        for payload in [bytes.clone(), flipped, vec![0x5a; 200], Vec::new()] {
            // Blocking, not dropped when its queue is full (Zenoh's default
            // for a put): every frame forged reaches an end to be counted.
            let put = forger.put(k.as_str(), payload);
            put.congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
            forged += 1;
        }
    }
    let o = run.wait_with_output().unwrap();
    drop(guard);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let sim = json(&run_in(dir.path(), &["sim", cfg, "--duration", "20", "--json", "--quiet"]));
    assert_eq!(v["checksum"], sim["checksum"], "forged frames change nothing");
    let h = &v["hosts"][0];
    let (at_physics, at_host) = (h["frames_refused"].as_u64().unwrap(), h["rejected"].as_u64().unwrap());
    eprintln!("{forged} frames forged or replayed: {at_physics} refused by physics, {at_host} by the host");
    assert!(at_physics > 0 && at_host > 0, "each end refused what reached it: {h}");
    assert_eq!(at_physics + at_host, forged, "every forged frame refused, none taken: {h}");
    assert_eq!((v["robots_lost"].as_u64(), v["rejected_commands"].as_u64()), (Some(0), Some(0)));
    assert!(host.leftovers().is_empty(), "{:?}", host.leftovers());
}

/// A scenario `host` event with a bad key, a fault it does not
/// know, no duration, or a host the run does not have exits 2 with the
/// file, line and column, before anything starts (no host is contacted).
#[test]
fn bad_host_events_exit_2_with_their_place() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, key) = (triangle(dir.path()), key(dir.path()));
    let (cfg, k) = (cfg.to_str().unwrap(), key.to_str().unwrap());
    let sc = dir.path().join("s.toml");
    let nobody = format!("tcp/127.0.0.1:{}", free_port());
    let event = |keys: &str| format!("[[event]]\nat = 0.5\naction = \"host\"\n{keys}\n");
    let cases = [
        (event("host = 1\nfault = \"partition\"\nduration = 1.0"), false, "s.toml:4:8:", "this run has no hosts"),
        (event("host = 2\nfault = \"kill\""), true, "s.toml:4:8:", "host 2: this run has 1 host(s)"),
        (event("host = 0\nfault = \"kill\""), true, "s.toml:4:8:", "this machine is not one"),
        (event("host = 1\nfault = \"reboot\""), true, "s.toml:5:9:", "unknown variant `reboot`"),
        (
            event("host = 1\nfault = \"partition\""),
            true,
            "s.toml:3:10:",
            "a host `partition` needs a positive `duration`",
        ),
        (event("host = 1\nfault = \"delay\"\nduration = 1.0\ndelay_ms = -5"), true, "s.toml:7:12:", "`delay_ms` is in"),
        (event("host = 1\nfault = \"kill\"\ncount = 3"), true, "s.toml:6:", "does not belong to a `host` event"),
    ];
    for (text, with_host, place, what) in cases {
        std::fs::write(&sc, &text).unwrap();
        let mut args = vec!["run", cfg, "--scenario", sc.to_str().unwrap()];
        if with_host {
            // Nobody listens there: the scenario is refused before any host is asked.
            args.extend(["--hosts", &nobody, "--host-key", k]);
        }
        let o = run_in(dir.path(), &args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{text}: {err}");
        assert!(err.contains(place) && err.contains(what), "{text}: expected {place:?} and {what:?} in {err}");
        assert!(!err.contains("panicked") && !err.contains("cannot reach"), "{err}");
    }
}

/// A scenario `host` partition heals: in lockstep, host 2's
/// link is cut for 40 ticks (its robots are asked, the host drops their
/// senses: 40 misses each, their last commands held), then its robots
/// answer again; host 1's commands are held 30 ms for 20 ticks, which
/// lockstep waits for. The run ends with `swarm sim`'s checksum (sim does
/// not ask a cut robot and holds its command alike); nothing is left.
#[test]
fn a_scenario_host_partition_heals_as_in_swarm_sim() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let cfg = triangle_on(dir.path(), &[&a, &b], &key, "");
    let sc = "[[event]]\nat = 0.2\naction = \"host\"\nhost = 1\nfault = \"delay\"\ndelay_ms = 30\nduration = 0.2\n\
              [[event]]\nat = 0.3\naction = \"host\"\nhost = 2\nfault = \"partition\"\nduration = 0.4\n";
    let (run, sim) = run_and_sim(dir.path(), &cfg, sc, "1");
    assert_eq!(run["checksum"], sim["checksum"], "a healed partition in lockstep is swarm sim's");
    assert_eq!(run["deadline_misses"], 10 * 40, "host 2's 10 robots missed the 40 cut ticks, no one else any");
    let h = &run["hosts"];
    assert_eq!(h[1]["network_us"]["count"], 10 * 60, "host 2's robots answered every tick but the cut ones");
    assert_eq!(h[0]["network_us"]["count"], 11 * 100);
    assert!(h[0]["network_us"]["p90"].as_f64().unwrap() >= 30_000.0, "the delay is on host 1's hop: {}", h[0]);
    let ev = run["events"].as_array().unwrap();
    for e in ev {
        eprintln!("{} in force {:.1} ms after physics asked", e["action"], e["detection_s"].as_f64().unwrap() * 1e3);
    }
    assert_eq!((run["robots_lost"].as_u64(), run["processes_alive_at_end"].as_u64()), (Some(0), Some(0)));
    assert_eq!(run["shm_objects_left"], 0);
    let csv = std::fs::read_to_string(dir.path().join("run/events.csv")).unwrap();
    assert!(csv.contains("host_start,10,host 2: partition,ok"), "{csv}");
    assert_eq!(csv.matches("host_end").count(), 2, "{csv}");
    assert_eq!(csv, std::fs::read_to_string(dir.path().join("sim/events.csv")).unwrap());
    all_clean(&[&a, &b]);
}

/// A scenario `host` kill SIGKILLs the daemon and its robots;
/// its robots leave the world at that tick (as a `kill` does, so lockstep
/// stays `swarm sim`'s) and physics learns it from the host's liveliness
/// (the event's `detection_s`). Robots added later that the placement gives
/// the dead host run on this machine; the run completes, nothing is left
/// but what the dead daemon held, which its next start sweeps.
#[test]
fn a_scenario_host_kill_loses_its_robots_and_later_ones_run_here() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let cfg = triangle_on(dir.path(), &[&a, &b], &key, "max_robots = 36");
    // Slots 32, 33, 34 go to host 2 (dead: here instead), here, host 1.
    let sc = "[[event]]\nat = 0.3\naction = \"host\"\nhost = 2\nfault = \"kill\"\n\
              [[event]]\nat = 0.5\naction = \"add\"\ncount = 3\nplace = \"edge\"\n";
    let (run, sim) = run_and_sim(dir.path(), &cfg, sc, "1");
    assert_eq!(run["checksum"], sim["checksum"]);
    assert_eq!((run["robots_killed"].as_u64(), run["robots_added"].as_u64()), (Some(10), Some(3)));
    assert_eq!((run["robots_lost"].as_u64(), run["deadline_misses"].as_u64()), (Some(0), Some(0)));
    let h = &run["hosts"];
    assert_eq!(h[1]["processes_spawned"], serde_json::Value::Null, "the killed host never answered the end");
    assert_eq!(h[0]["processes_spawned"], 12, "host 1 took slot 34 too");
    assert_eq!(h[1]["robots_lost"], 10, "physics learnt it of all 10 at once");
    let detected = run["events"][0]["detection_s"].as_f64().unwrap();
    eprintln!("host kill: all its 10 robots known gone {:.1} ms after the kill went out", detected * 1e3);
    assert!(detected > 0.0);
    assert_eq!((run["processes_alive_at_end"].as_u64(), run["shm_objects_left"].as_u64()), (Some(0), Some(0)));
    assert!(a.leftovers().is_empty(), "{:?}", a.leftovers());
    assert_eq!(b.robots(), 0, "its robots died with it");
    let csv = std::fs::read_to_string(dir.path().join("run/events.csv")).unwrap();
    assert!(csv.contains("host_start,10,host 2: kill,ok"), "{csv}");
    // A daemon started again in its place sweeps what the killed one held.
    let b = b.restart(&key);
    assert!(b.leftovers().is_empty(), "{:?}", b.leftovers());
}

/// A host partition in realtime, 1 s of a 3 s run. Physics asks
/// for the cut and the heal at their ticks and waits for neither, so the
/// host cuts a few ms after the tick and the ticks it covers vary by a few:
/// the figures are bounds, not counts. Host 1's 11 robots miss most of the
/// 100 cut ticks, are not lost, and answer again after it.
#[test]
fn a_realtime_host_partition_heals() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let (a, b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let cfg = triangle_on(dir.path(), &[&a, &b], &key, "");
    let sc = dir.path().join("partition.toml");
    std::fs::write(&sc, "[[event]]\nat = 1.0\naction = \"host\"\nhost = 1\nfault = \"partition\"\nduration = 1.0\n")
        .unwrap();
    let out = dir.path().join("run");
    let o = run_in(
        dir.path(),
        &[
            "run",
            &cfg,
            "--mode",
            "realtime",
            "--duration",
            "3",
            "--json",
            "--quiet",
            "--scenario",
            sc.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let answered = v["hosts"][0]["network_us"]["count"].as_u64().unwrap();
    eprintln!("host 1's robots answered {answered} of 11 x 300 ticks; {} deadline misses in all", v["deadline_misses"]);
    assert!(answered <= 11 * (300 - 80), "the cut dropped most of its 100 ticks: {answered}");
    // Before the cut (ticks 0..100, and a few while it takes effect) at most
    // 11 x 105: any more came after the heal.
    assert!(answered > 11 * 105, "its robots answered again after the heal: {answered}");
    assert!(v["deadline_misses"].as_u64().unwrap() >= 11 * 80);
    assert_eq!((v["robots_lost"].as_u64(), v["processes_alive_at_end"].as_u64()), (Some(0), Some(0)));
    assert_eq!(v["shm_objects_left"], 0);
    all_clean(&[&a, &b]);
}

/// A host that comes back can take robots again: in realtime,
/// a scenario kills host 2 at 1 s; the test starts a new daemon at its
/// endpoint once the old one is dead; the supervisor, which saw the host's
/// liveliness token go, offers it the run again, and of the 6 robots added
/// at 6 s the two the placement gives host 2 (slots 32 and 35) run there.
#[test]
fn a_killed_host_that_comes_back_takes_robots_again() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let (a, mut b) = (Host::start(&key, &[]), Host::start(&key, &[]));
    let cfg = triangle_on(dir.path(), &[&a, &b], &key, "max_robots = 38");
    let sc = dir.path().join("back.toml");
    std::fs::write(
        &sc,
        "[[event]]\nat = 1.0\naction = \"host\"\nhost = 2\nfault = \"kill\"\n\
         [[event]]\nat = 6.0\naction = \"add\"\ncount = 6\nplace = \"edge\"\n",
    )
    .unwrap();
    let out = dir.path().join("run");
    let (sc, out_path) = (sc.to_str().unwrap(), out.to_str().unwrap());
    let args = ["run", &cfg, "--mode", "realtime", "--duration", "8", "--json", "--quiet", "--scenario", sc];
    let run = start_in(dir.path(), &[&args[..], &["--out", out_path]].concat());
    let guard = Group(run.id());
    wait_until("the scenario to kill host 2's daemon", || b.child.try_wait().unwrap().is_some());
    let b = b.restart(&key);
    let o = run.wait_with_output().unwrap();
    drop(guard);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = format!("host 2 ({}) took the run again", b.endpoint);
    assert!(stderr(&o).contains(&again), "{}", stderr(&o));
    let v = json(&o);
    let h = &v["hosts"][1];
    assert_eq!((h["went"].as_u64(), h["came_back"].as_u64()), (Some(1), Some(1)), "{h}");
    assert_eq!(h["processes_spawned"], 2, "the new daemon ran slots 32 and 35: {h}");
    assert_eq!(h["processes_alive_at_end"], 0);
    assert_eq!((v["robots_killed"].as_u64(), v["robots_added"].as_u64()), (Some(10), Some(6)));
    assert_eq!(v["robots_lost"], 0, "every added robot started, and none was lost");
    assert_eq!((v["processes_alive_at_end"].as_u64(), v["shm_objects_left"].as_u64()), (Some(0), Some(0)));
    assert_eq!(v["hosts"][0]["processes_spawned"], 13, "host 1 ran its 11, slots 34 and 37: {}", v["hosts"][0]);
    all_clean(&[&a, &b]);
}

/// Kills a process group when dropped, and removes what its leader's run
/// left ([`common::remove_namespace`]): a test that fails leaves no run.
struct Group(u32);

impl Drop for Group {
    fn drop(&mut self) {
        swarm_transport::sys::signal_group(self.0, SIGKILL);
        let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !common::group_members(self.0).is_empty() && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        common::remove_namespace(self.0);
    }
}

/// A host never runs a program named over the network other than
/// its own swarm-agent and those its own command line allows. A run whose
/// robots are another program (here swarm-agent behind a script that marks
/// where it ran) is refused, exit 2 naming the host and the program, by a
/// host that does not allow it; one started with `--allow-agent` runs its
/// robots with it, and the run is still `swarm sim`'s.
#[test]
fn a_host_runs_only_the_robot_programs_it_allows() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let marks = dir.path().join("marks");
    std::fs::create_dir(&marks).unwrap();
    let agent = Path::new(env!("CARGO_BIN_EXE_swarm")).with_file_name("swarm-agent");
    let script = dir.path().join("robot.sh");
    std::fs::write(
        &script,
        format!("#!/bin/sh\ntouch \"{}/$PPID-$$\"\nexec \"{}\" \"$@\"\n", marks.display(), agent.display()),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let words = script.to_str().unwrap();
    let marked = |by: Option<u32>| {
        let names: Vec<String> = std::fs::read_dir(&marks)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.iter().filter(|n| by.is_none_or(|p| n.starts_with(&format!("{p}-")))).count()
    };

    let plain = Host::start(&key, &[]);
    let cfg = triangle_on(dir.path(), &[&plain], &key, "");
    let o = run_in(dir.path(), &["run", &cfg, "--duration", "0.2", "--agent", words, "--json", "--quiet"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&plain.endpoint) && err.contains(&format!("does not run the robot program `{words}`")));
    assert!(err.contains("--allow-agent"), "says what to do: {err}");
    assert_eq!(marked(None), 0, "no robot started anywhere");
    drop(plain);

    let host = Host::start(&key, &["--allow-agent", words]);
    let cfg = triangle_on(dir.path(), &[&host], &key, "");
    let sim = json(&run_in(dir.path(), &["sim", &cfg, "--duration", "0.3", "--json", "--quiet"]));
    let out = dir.path().join("run-allowed");
    let o = run_in(
        dir.path(),
        &["run", &cfg, "--duration", "0.3", "--agent", words, "--json", "--quiet", "--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    assert_eq!(v["hosts"][0]["processes_spawned"], 16, "{}", v["hosts"][0]);
    assert_eq!(marked(Some(host.pid())), 16, "the host ran its 16 robots with the allowed program");
    assert_eq!(marked(None), 32, "and this machine its 16");
    assert_eq!(v["checksum"], sim["checksum"]);
    assert_eq!((v["processes_alive_at_end"].as_u64(), v["shm_objects_left"].as_u64()), (Some(0), Some(0)));
    assert!(host.leftovers().is_empty(), "{:?}", host.leftovers());
}

/// A run started the moment its host's daemon starts (its port may open
/// before it answers offers) waits for the daemon instead of failing with
/// "no answer", and is `swarm sim`'s.
#[test]
fn a_run_started_with_its_host_waits_for_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let key = key(dir.path());
    let runtime = tempfile::tempdir_in("/dev/shm").or_else(|_| tempfile::tempdir()).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = triangle_at(dir.path(), &[&endpoint], &key, "");
    let args = ["run", &cfg, "--duration", "1", "--json", "--quiet"];
    let run = start_in(dir.path(), &args);
    let _run_group = Group(run.id());
    let child = Host::spawn(&endpoint, &key, &[], runtime.path(), None).expect("the daemon starts");
    let host = Host { child, endpoint, runtime: Some(runtime), earlier: Vec::new() };
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sim = run_in(dir.path(), &["sim", &cfg, "--duration", "1", "--json", "--quiet"]);
    assert_eq!(json(&o)["checksum"], json(&sim)["checksum"]);
    all_clean(&[&host]);
}
