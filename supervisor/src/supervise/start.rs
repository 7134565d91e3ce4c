//! A run's start: the robots' spec, the hosts' offer, physics, the helper
//! threads and the robots; then the loop, and what it leaves for the end.

use super::control::Control;
use super::robots::{Launcher, POOL, Robots};
use super::serving::{Serving, Stopping};
use super::teardown::{self, Counted, GroupGuard};
use super::threads::{self, Dead, Inputs, Senders, StopRequests};
use super::{Run, RunError, RunSummary, fail, hosts};
use crate::serve::Viewer;
use crossbeam_channel::{Receiver, bounded, unbounded};
use signal_hook::iterator::Signals;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use swarm_experiment::config::{Experiment, Mode, Priority};
use swarm_experiment::error::InputError;
use swarm_experiment::scenario::Action;
use swarm_experiment::start::{robot_params, start};
use swarm_shape::spec::RobotSpec;
use swarm_transport::{self as transport, sys};

/// Realtime: the request thread and the loop that hands a joining robot its
/// activation run at this nice value where permitted (reset on fork: the
/// processes they start run at the default). A join's request otherwise
/// waits behind the robots the tick has just woken (4.7 ms median at 200
/// robots, 100 Hz) and its READY risks missing the tick.
const SERVE_NICE: i32 = -10;

/// Whether the supervisor raises its serving threads: realtime, where
/// physics itself may be raised (`physics_priority` not `normal`).
fn raises(exp: &Experiment) -> bool {
    exp.runtime.mode == Mode::Realtime && exp.runtime.physics_priority != Priority::Normal
}

/// Raises the calling thread (the supervisor's loop) when `raise`, and says
/// what both raised threads got: the request thread's result arrives on
/// `request_thread` (it asked as it started, before it subscribed).
fn raise_loop(raise: bool, mode: Mode, request_thread: &Receiver<std::io::Result<()>>) -> String {
    if !raise {
        return if mode == Mode::Lockstep { "normal (lockstep)".into() } else { "normal".into() };
    }
    let this = sys::raise_thread(SERVE_NICE);
    let other = request_thread.recv_timeout(Duration::from_secs(1)).unwrap_or(Ok(()));
    match this.and(other) {
        Ok(()) => format!("nice {SERVE_NICE}"),
        Err(e) => format!("normal (nice {SERVE_NICE} refused: {e})"),
    }
}

/// The helper threads that end before the namespace goes (a scan must not
/// race the removal of the services).
struct Helpers {
    requests: JoinHandle<()>,
    stop_requests: StopRequests,
    cleaner: JoinHandle<()>,
}

impl Helpers {
    fn join(self) {
        self.stop_requests.stop();
        let _ = self.cleaner.join();
        let _ = self.requests.join();
    }
}

impl Run<'_> {
    pub(super) fn supervise(&self, signals: Signals) -> Result<RunSummary, RunError> {
        let Run { exp, ns, .. } = *self;
        // Every robot is told the same spec: the parameters, the shapes and
        // the common start, if any (so a joining robot is told it too).
        let begin = start(exp);
        let (spec_path, spec_text) = self.write_spec(begin.shape_at)?;
        // Every host takes the run before physics or any robot starts.
        let remote = hosts::offer(exp, &spec_text)?;
        let me = std::process::id().to_string();
        let root = format!("{}", ns.root.display());
        // Physics first: it creates every service, sized for the maximum.
        let plan = remote.as_ref().map(|h| h.links.peer_plan());
        let mut physics = self.start_physics(&me, &root, plan.as_ref())?;
        let pgid = physics.id();
        // Whatever way this function ends, nothing of the run outlives it.
        let _group = GroupGuard(pgid);
        let (to, inputs) = threads::channels();
        threads::watch(&to, physics.stdout.take().expect("piped"), signals);
        let mut signal = wait_ready(&inputs, exp)?;
        // Physics' node made iceoryx2's global segment world-writable.
        ns.tighten();
        let raise = raises(exp);
        let (raised_tx, raised) = bounded(1);
        let requests = self.start_requests(&to, raise, raised_tx)?;
        let control = Control::open(ns)?;
        let slot_program = exp.agents.assign(exp.runtime.max_robots.max(exp.run.robots));
        // Each robot's stderr goes to the run directory, where there is one.
        let (keeper, kept) = match self.out.map(super::stderr::keeper).transpose() {
            Ok(k) => k.unzip(),
            Err(e) => {
                eprintln!("the robots' stderr is not kept in the run directory: {e}");
                (None, None)
            }
        };
        let launcher = Launcher {
            programs: &self.binaries.agents,
            slot_program: &slot_program,
            spec: &spec_path,
            prefix: &ns.prefix,
            root: &root,
            parent: &me,
            pgid,
            misbehave: self.misbehave,
            secret: self.secret,
            seed: exp.run.seed,
            hosts: remote.as_ref(),
            stderr: keeper,
        };
        let spawn_ns = sys::monotonic_ns();
        let robots = self.start_robots(&launcher, &control, &begin.headings, pgid);
        if signal.is_some() {
            control.stop();
        }
        let (clean_tx, clean_rx) = unbounded::<Vec<Dead>>();
        let cleaner = self.start_cleaner(&to, clean_rx)?;
        let helpers = Helpers { requests: requests.0, stop_requests: requests.1, cleaner };
        let faults = remote.as_ref().map(|h| hosts::FaultWorkers::start(h, &to.hosts));
        let mut serving = Serving::new(&control, &launcher, robots, signal.is_some(), clean_tx, faults);
        let supervisor_sched = raise_loop(raise, exp.runtime.mode, &raised);
        serving.serve(&inputs);
        signal = signal.or(serving.signal);
        let Serving {
            mut robots, physics_status, cleanup, scans, clean_tx, by_id, node_scans, stopping, fates, ..
        } = serving;
        let physics_killed = stopping == Stopping::Killed;
        drop(clean_tx);
        helpers.join();
        // Standby processes hear the hang-up.
        robots.pool.iter_mut().for_each(Vec::clear);
        let alive = teardown::teardown(pgid, robots.children.clone(), &inputs.exits);
        // Every process has ended: their stderr pipes close.
        drop(launcher);
        let stderr = kept.map(|k| k.collect(Duration::from_secs(2))).unwrap_or_default();
        drop(control);
        drop(to);
        let counted = Counted {
            robots,
            alive,
            spawn_ns,
            supervisor_sched,
            signal,
            physics_killed,
            cleanup,
            scans,
            by_id,
            node_scans,
            fates,
            stderr,
        };
        let host_figures = |physics: &[_]| remote.as_ref().map(|h| hosts::finish(h, exp, physics)).unwrap_or_default();
        self.summary(physics_status, counted, host_figures)
    }

    /// Writes the robots' spec into the run's private files: its path and
    /// its text (for the hosts' offer).
    fn write_spec(&self, shape_at: Option<[f64; 2]>) -> Result<(PathBuf, String), RunError> {
        let exp = self.exp;
        let spec = RobotSpec::new(
            &robot_params(exp, shape_at),
            &exp.formation.law,
            exp.formation.gray_levels,
            &exp.formation.grids,
        );
        let spec_path = self.files.join("robot.json");
        let text = serde_json::to_string(&spec).map_err(fail)?;
        let mut file = transport::create_private(&spec_path).map_err(fail)?;
        file.write_all(text.as_bytes()).map_err(|e| fail(format!("{}: {e}", spec_path.display())))?;
        let spec_text = std::fs::read_to_string(&spec_path).map_err(fail)?;
        Ok((spec_path, spec_text))
    }

    /// The scenario's process actions arrive on the request topic; a thread
    /// of its own sleeps on it and hands them over. Requests are not kept
    /// for late subscribers: it is subscribed before this returns, so
    /// before any robot (and so any scenario tick) starts.
    fn start_requests(
        &self,
        to: &Senders,
        raise: bool,
        raised: crossbeam_channel::Sender<std::io::Result<()>>,
    ) -> Result<(JoinHandle<()>, StopRequests), RunError> {
        let (stop, bell) = threads::stop_bell().map_err(fail)?;
        let (subscribed_tx, subscribed) = bounded::<()>(1);
        let (tx, ns) = (to.requests.clone(), self.ns.clone());
        let thread = std::thread::Builder::new()
            .name("requests".into())
            .spawn(move || {
                if raise {
                    let _ = raised.send(sys::raise_thread(SERVE_NICE));
                }
                if let Err(e) = threads::forward_requests(&ns, &tx, &bell, &subscribed_tx) {
                    let _ = tx.send(Err(e));
                }
            })
            .map_err(|e| fail(format!("request thread: {e}")))?;
        let _ = subscribed.recv_timeout(Duration::from_secs(10));
        Ok((thread, stop))
    }

    /// The cleaner thread: dead robots' iceoryx2 resources, off the loop.
    fn start_cleaner(&self, to: &Senders, batches: Receiver<Vec<Dead>>) -> Result<JoinHandle<()>, RunError> {
        let (tx, ns) = (to.cleaned.clone(), self.ns.clone());
        std::thread::Builder::new()
            .name("cleaner".into())
            .spawn(move || {
                if let Err(e) = threads::clean_dead(&ns, &batches, &tx) {
                    let _ = tx.send(Err(e));
                }
            })
            .map_err(|e| fail(format!("cleaner thread: {e}")))
    }

    /// Starts the first robots, then the standby pool robots that join
    /// later come from, so a join is not a process start (a person at the
    /// page may add some at any time).
    fn start_robots(&self, launcher: &Launcher, control: &Control, headings: &[f64], pgid: u32) -> Robots {
        let exp = self.exp;
        let mut robots = Robots::new(pgid, self.binaries.agents.len());
        // Physics starts the robots placed on hosts (an order in each
        // host's first frame).
        let here = |slot: &usize| launcher.hosts.is_none_or(|h| h.host_of(*slot).is_none());
        for (slot, heading) in headings.iter().enumerate().filter(|(slot, _)| here(slot)) {
            if let Err(e) = robots.start(launcher, slot, *heading) {
                eprintln!("robot {slot} could not start: {e}");
                control.gone(slot, sys::monotonic_ns(), None);
            }
        }
        // A person on the page may add robots at any time.
        let joins = matches!(self.serve, Some(Viewer::Page(_)))
            || exp.scenario.as_ref().is_some_and(|sc| {
                sc.events.iter().any(|e| matches!(e.action, Action::Add { .. } | Action::Restart { .. }))
            });
        robots.set_pool(if joins { POOL } else { 0 }, &exp.agents.quotas);
        robots.refill(launcher, POOL);
        robots
    }

    /// Starts the physics process in a process group of its own (so a
    /// terminal's Ctrl-C reaches only the supervisor, which then stops the
    /// run in order) and hands it the resolved experiment on stdin.
    fn start_physics(
        &self,
        me: &str,
        root: &str,
        hosts: Option<&swarm_hosts::peer::PeerPlan>,
    ) -> Result<std::process::Child, RunError> {
        let mut cmd = Command::new(&self.binaries.physics);
        cmd.args(["--prefix", &self.ns.prefix, "--root", root, "--parent", me])
            .arg("--report")
            .arg(self.files.join("physics.json"));
        if let Some(o) = self.out {
            cmd.arg("--out").arg(o);
        }
        if hosts.is_some() && std::env::var_os("ZENOH_RUNTIME").is_none() {
            cmd.env("ZENOH_RUNTIME", swarm_hosts::ZENOH_RUNTIME);
        }
        match self.serve {
            Some(Viewer::Page(addr)) => cmd.arg("--serve").arg(addr.to_string()),
            Some(Viewer::Foxglove(addr)) => cmd.arg("--foxglove").arg(addr.to_string()),
            None => &mut cmd,
        };
        let wire = self
            .exp
            .to_wire()
            .map_err(|e| RunError::Input(InputError::new(Some(&self.exp.origin.config_path), e.to_string())))?;
        let mut wire = format!("{}\n{wire}", self.secret.to_hex());
        // With hosts, physics reaches them itself: what their frames' keys
        // derive from, on a line of its own.
        if let Some(plan) = hosts {
            wire.push('\n');
            wire.push_str(&serde_json::to_string(plan).map_err(fail)?);
        }
        let mut physics = cmd.process_group(0).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().map_err(fail)?;
        let mut stdin = physics.stdin.take().expect("piped");
        // Physics reads to the end: the pipe closes when `stdin` drops.
        if let Err(e) = stdin.write_all(wire.as_bytes()) {
            let _ = physics.kill();
            let _ = physics.wait();
            return Err(fail(format!("handing the experiment to physics: {e}")));
        }
        Ok(physics)
    }
}

/// Waits for physics to say its services exist. Returns the signal that came
/// meanwhile, if any (the run is then stopped as soon as it has started).
fn wait_ready(inputs: &Inputs, exp: &Experiment) -> Result<Option<i32>, RunError> {
    let deadline = crossbeam_channel::at(Instant::now() + Duration::from_secs_f64(exp.runtime.ready_timeout));
    let mut signal = None;
    loop {
        crossbeam_channel::select! {
            recv(inputs.ready) -> ready => match ready {
                Ok(true) => return Ok(signal),
                _ => return Err(fail("the physics process did not report ready")),
            },
            recv(inputs.exits) -> exit => {
                if let Ok(exit) = exit {
                    return Err(fail(format!(
                        "the physics process {} before the run started",
                        sys::describe_status(exit.status)
                    )));
                }
            }
            recv(inputs.signals) -> sig => {
                if let Ok(sig) = sig {
                    signal = Some(sig);
                }
            }
            recv(deadline) -> _ => {
                return Err(fail(format!(
                    "the physics process did not start within {} s (runtime.ready_timeout_s)",
                    exp.runtime.ready_timeout
                )));
            }
        }
    }
}
