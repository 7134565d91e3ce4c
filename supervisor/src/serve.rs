//! `--serve` and `--foxglove`: `swarm sim` paced to real time with the live
//! page or the Foxglove server (`swarm-serve`) at its tick boundary; `swarm
//! run` hands the address to its physics process, which runs the same
//! interface at the same boundary.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use swarm_experiment::config::Experiment;
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate_live;
use swarm_experiment::observer::{Observer, Outcome, Recorder};
use swarm_formation::Brain;

/// Who watches a run live: the page (`--serve`) or the Foxglove app
/// (`--foxglove`), on its address.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Viewer {
    Page(SocketAddr),
    Foxglove(SocketAddr),
}

impl Viewer {
    pub fn addr(self) -> SocketAddr {
        match self {
            Viewer::Page(a) | Viewer::Foxglove(a) => a,
        }
    }

    fn flag(self) -> &'static str {
        match self {
            Viewer::Page(_) => "--serve",
            Viewer::Foxglove(_) => "--foxglove",
        }
    }

    /// The viewer a command line asks for (clap refuses both at once),
    /// its address checked.
    pub fn of(serve: Option<&str>, foxglove: Option<&str>) -> Result<Option<Viewer>, InputError> {
        match (serve, foxglove) {
            (Some(s), _) => address("--serve", s).map(|a| Some(Viewer::Page(a))),
            (None, Some(s)) => address("--foxglove", s).map(|a| Some(Viewer::Foxglove(a))),
            (None, None) => Ok(None),
        }
    }

    /// Whether the address can be listened on now (`swarm run` checks
    /// before any process starts; physics listens on it again, at once).
    /// Warns when it would be reachable from other machines.
    pub fn can_listen(self) -> Result<(), InputError> {
        let addr = self.addr();
        std::net::TcpListener::bind(addr)
            .map_err(|e| InputError::new(None, format!("{}: cannot listen on {addr}: {e}", self.flag())))?;
        if !addr.ip().is_loopback() {
            let what = match self {
                Viewer::Page(_) => "control still needs the token",
                Viewer::Foxglove(_) => "a viewer still needs the token",
            };
            eprintln!("warning: {} on {addr}, reachable from other machines; {what}", self.flag());
        }
        Ok(())
    }
}

/// A flag's address, checked.
fn address(flag: &str, s: &str) -> Result<SocketAddr, InputError> {
    s.parse().map_err(|_| {
        InputError::new(None, format!("{flag} takes an address like 127.0.0.1:8765 (port 0: any free one), got {s:?}"))
    })
}

/// SIGINT sets the flag returned (a second one kills the process as usual).
fn interrupted() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let _ = signal_hook::flag::register_conditional_shutdown(signal_hook::consts::SIGINT, 1, flag.clone());
    let _ = signal_hook::flag::register(signal_hook::consts::SIGINT, flag.clone());
    flag
}

/// Runs `exp` in process, paced, served live to the Foxglove app on `addr`
/// (its `ws://` URL printed). Ctrl-C ends the run at the next boundary. The
/// address is checked before the run starts.
pub fn foxglove(
    exp: &Experiment,
    addr: SocketAddr,
    recorder: Box<dyn Recorder>,
    progress: impl FnMut(f64),
) -> Result<(Outcome, Observer), InputError> {
    Viewer::Foxglove(addr).can_listen()?;
    let opts = swarm_serve::foxglove::Options { addr, paced: true, latency: false };
    let (server, mut viewer) =
        swarm_serve::foxglove::start(exp, &opts).map_err(|e| InputError::new(None, format!("--foxglove: {e}")))?;
    viewer.stop_on(interrupted());
    eprintln!("foxglove: {}", server.url());
    let done = simulate_live::<Brain>(exp, recorder, &mut viewer, progress);
    let (sent, lost, refused) = server.counters();
    server.stop();
    eprintln!("foxglove: {sent} messages sent, {lost} a slow client lost, {refused} connections refused");
    Ok(done)
}

/// Serves the page on `addr` and runs `exp` in process, paced, with every
/// action a person takes applied at a tick boundary and written to
/// `dir/live-scenario.toml`. Ctrl-C ends the run at the next boundary (as a
/// recorded stop). The address is checked before the run starts.
pub fn sim(
    exp: &Experiment,
    addr: SocketAddr,
    dir: &Path,
    recorder: Box<dyn Recorder>,
    progress: impl FnMut(f64),
) -> Result<(Outcome, Observer), InputError> {
    Viewer::Page(addr).can_listen()?;
    let opts = swarm_serve::Options { addr, run_dir: dir.to_path_buf(), paced: true };
    let (server, mut live) = swarm_serve::start(exp, &opts).map_err(|e| InputError::new(None, e.to_string()))?;
    live.stop_on(interrupted());
    eprintln!("live view: {}", server.url());
    eprintln!("actions are recorded in {}", dir.join(swarm_serve::LIVE_SCENARIO).display());
    let done = simulate_live::<Brain>(exp, recorder, &mut live, progress);
    server.stop();
    let (accepted, rejected, lost) = live.counters();
    eprintln!("live view: {accepted} actions applied, {rejected} requests refused, {lost} frames a slow client lost");
    if let Some(e) = live.write_error() {
        eprintln!("error: writing the live session: {e}");
    }
    Ok(done)
}
