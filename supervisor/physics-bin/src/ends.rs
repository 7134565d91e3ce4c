//! The pieces physics is handed ([`swarm_physics::ends`]), made of the
//! crates above the runtime: the run directory's writers (`swarm-output`),
//! the live page (`swarm-serve`) and drawn shapes' files (`swarm-formation`).

use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use swarm_experiment::config::{Experiment, Mode};
use swarm_experiment::drive::Hook;
use swarm_experiment::freezes::Freezes;
use swarm_experiment::observer::Recorder;
use swarm_output::rundir::{RunWriter, write_latency_series};
use swarm_physics::ends::{Foreign, LiveView, RunDir, ShapeSink};
use swarm_physics::series::LatencyRow;
use swarm_shape::BinaryGrid;
use swarm_shape::spec::{drawn_path, rows_of};

/// The run directory: `swarm-output`'s writers.
pub struct RunFiles {
    dir: PathBuf,
}

impl RunFiles {
    pub fn new(dir: PathBuf) -> RunFiles {
        RunFiles { dir }
    }
}

impl RunDir for RunFiles {
    fn recorder(&mut self, exp: &Experiment, freezes: Freezes) -> Result<Box<dyn Recorder>, Foreign> {
        let mut writer = RunWriter::open(&self.dir, exp).map_err(|e| e.to_string())?;
        writer.freezes(freezes);
        Ok(Box::new(writer))
    }

    fn latency_series(&mut self, rows: &[LatencyRow]) -> Result<(), Foreign> {
        write_latency_series(&self.dir, rows).map_err(|e| Foreign::from(e.to_string()))
    }
}

/// The live page: `swarm-serve`'s server and the loop's side of it.
pub struct Serving {
    server: Option<swarm_serve::Server>,
    live: swarm_serve::Live,
}

impl Serving {
    /// Starts the server on `addr` for the run in `dir` and prints its URL
    /// (`serve URL`), which the supervisor shows.
    pub fn start(exp: &Experiment, addr: SocketAddr, dir: &Path) -> Result<Serving, Foreign> {
        let opts = swarm_serve::Options { addr, run_dir: dir.to_path_buf(), paced: exp.runtime.mode == Mode::Lockstep };
        let (server, live) = swarm_serve::start(exp, &opts).map_err(|e| e.to_string())?;
        println!("serve {}", server.url());
        Ok(Serving { server: Some(server), live })
    }
}

impl LiveView for Serving {
    fn hook(&mut self) -> &mut dyn Hook {
        &mut self.live
    }

    fn finish(&mut self, time: f64, stopped: bool) {
        self.live.finish(time, stopped);
        if let Some(server) = self.server.take() {
            server.stop();
        }
        let (accepted, rejected, lost) = self.live.counters();
        eprintln!(
            "live view: {accepted} actions applied, {rejected} requests refused, {lost} frames a slow client lost"
        );
        if let Some(e) = self.live.write_error() {
            eprintln!("error: writing the live session: {e}");
        }
    }
}

/// The Foxglove server: `swarm-serve`'s, and the loop's side of it.
pub struct Foxgloving {
    server: Option<swarm_serve::foxglove::Server>,
    viewer: swarm_serve::foxglove::Viewer,
}

impl Foxgloving {
    /// Starts the server on `addr` and prints its URL (`foxglove URL`),
    /// which the supervisor shows. Lockstep is paced to real time.
    pub fn start(exp: &Experiment, addr: SocketAddr) -> Result<Foxgloving, Foreign> {
        let opts = swarm_serve::foxglove::Options { addr, paced: exp.runtime.mode == Mode::Lockstep, latency: true };
        let (server, viewer) = swarm_serve::foxglove::start(exp, &opts).map_err(|e| e.to_string())?;
        println!("foxglove {}", server.url());
        Ok(Foxgloving { server: Some(server), viewer })
    }
}

impl LiveView for Foxgloving {
    fn hook(&mut self) -> &mut dyn Hook {
        &mut self.viewer
    }

    fn finish(&mut self, _time: f64, _stopped: bool) {
        if let Some(server) = self.server.take() {
            let (sent, lost, refused) = server.counters();
            server.stop();
            eprintln!("foxglove: {sent} messages sent, {lost} a slow client lost, {refused} connections refused");
        }
    }
}

/// Writing a drawn shape's file.
#[derive(Debug, thiserror::Error)]
enum WriteShapeError {
    #[error(transparent)]
    Create(Foreign),
    #[error("{0}")]
    Write(#[source] std::io::Error),
}

/// Drawn shapes as files beside the robots' spec (`drawn_path`), each
/// written whole and renamed into place: a robot that meets a target it
/// does not know reads it from there.
pub struct DrawnFiles {
    dir: PathBuf,
}

impl DrawnFiles {
    pub fn new(dir: &Path) -> DrawnFiles {
        DrawnFiles { dir: dir.to_path_buf() }
    }

    fn write(tmp: &Path, path: &Path, text: &str) -> Result<(), WriteShapeError> {
        let mut file = swarm_transport::create_private(tmp).map_err(|e| WriteShapeError::Create(e.into()))?;
        file.write_all(text.as_bytes()).map_err(WriteShapeError::Write)?;
        std::fs::rename(tmp, path).map_err(WriteShapeError::Write)
    }
}

impl ShapeSink for DrawnFiles {
    fn drawn(&mut self, index: usize, drawn: &BinaryGrid) -> bool {
        let path = drawn_path(&self.dir, index);
        let mut text = rows_of(drawn).join("\n");
        text.push('\n');
        if let Err(e) = DrawnFiles::write(&path.with_extension("new"), &path, &text) {
            eprintln!("physics: cannot write the drawn shape for the robots: {}: {e}", path.display());
            return false;
        }
        true
    }
}
