//! `--serve`: `swarm sim` paced to real time with the live interface
//! (`swarm-serve`) at its tick boundary; `swarm run` hands the address to its
//! physics process, which runs the same interface at the same boundary.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use swarm_experiment::config::Experiment;
use swarm_experiment::error::InputError;
use swarm_experiment::in_process::simulate_live;
use swarm_experiment::observer::{Observer, Outcome, Recorder};
use swarm_formation::Brain;

/// `--serve`'s address, checked.
pub fn address(s: &str) -> Result<SocketAddr, InputError> {
    s.parse().map_err(|_| {
        InputError::new(None, format!("--serve takes an address like 127.0.0.1:8080 (port 0: any free one), got {s:?}"))
    })
}

/// Whether `addr` can be listened on now (`swarm run` checks before any
/// process starts; physics listens on it again, at once).
/// Warns when the page would be reachable from other machines.
pub fn can_listen(addr: SocketAddr) -> Result<(), InputError> {
    std::net::TcpListener::bind(addr)
        .map_err(|e| InputError::new(None, format!("--serve: cannot listen on {addr}: {e}")))?;
    if !addr.ip().is_loopback() {
        eprintln!("warning: serving on {addr}, reachable from other machines; control still needs the token");
    }
    Ok(())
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
    can_listen(addr)?;
    let opts = swarm_serve::Options { addr, run_dir: dir.to_path_buf(), paced: true };
    let (server, mut live) = swarm_serve::start(exp, &opts).map_err(|e| InputError::new(None, e.to_string()))?;
    let interrupted = Arc::new(AtomicBool::new(false));
    // A second Ctrl-C while the run ends kills the process as usual.
    let _ = signal_hook::flag::register_conditional_shutdown(signal_hook::consts::SIGINT, 1, interrupted.clone());
    let _ = signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted.clone());
    live.stop_on(interrupted);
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
