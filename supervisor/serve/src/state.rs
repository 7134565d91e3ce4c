//! What the server's and the tick's sides share: the token, the frame queue,
//! the action queue and its checker, counters and the status the page reads.

use crate::gate::Gate;
use crate::listener::Connections;
use crate::request::Checker;
use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex, MutexGuard};
use swarm_experiment::config::Experiment;
use swarm_experiment::scenario::Event;

/// Frames in flight per client: past that a client loses the oldest.
pub const FRAME_QUEUE: usize = 16;
/// Actions accepted but not yet applied: past that a request gets 503.
pub const ACTION_QUEUE: usize = 64;

/// How to serve.
#[derive(Clone, Debug)]
pub struct Options {
    pub addr: SocketAddr,
    /// Where `live-scenario.toml` goes.
    pub run_dir: PathBuf,
    /// Sleep so simulated time keeps to wall time.
    pub paced: bool,
}

/// An accepted action, on its way to the tick boundary.
pub struct Queued {
    pub id: u64,
    pub event: Event,
}

/// An action as it took effect.
#[derive(Clone, Debug, Serialize)]
pub struct Applied {
    pub id: u64,
    pub action: &'static str,
    pub tick: u64,
    pub time: f64,
}

/// A shape's black cells, in its padded cell coordinates, and ρ_cen.
#[derive(Clone, Debug, Serialize)]
pub struct Cells {
    pub width: usize,
    pub height: usize,
    pub centre: [i64; 2],
    pub black: Vec<[u16; 2]>,
}

/// What `/api/state` tells the page.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Status {
    pub config: String,
    pub robots: usize,
    pub max_robots: usize,
    pub dt: f64,
    pub duration: f64,
    pub tick: u64,
    pub ended: bool,
    pub shapes: Vec<Cells>,
    pub applied: Vec<Applied>,
}

#[derive(Default)]
pub struct Counters {
    pub accepted: AtomicU64,
    /// Requests refused with a 4xx or 503.
    pub rejected: AtomicU64,
    /// Frames a slow client did not get.
    pub frames_lost: AtomicU64,
    pub frames_sent: AtomicU64,
}

pub struct Shared {
    pub gate: Gate,
    pub frames: tokio::sync::broadcast::Sender<Utf8Bytes>,
    pub control: SyncSender<Queued>,
    pub checker: Mutex<Checker>,
    pub counters: Counters,
    /// The server's listener counts into these.
    pub connections: Arc<Connections>,
    pub status: Mutex<Status>,
}

impl Shared {
    pub fn new(exp: &Experiment, token: String, addr: SocketAddr) -> (Shared, Receiver<Queued>) {
        let (frames, _) = tokio::sync::broadcast::channel(FRAME_QUEUE);
        let (control, rx) = sync_channel(ACTION_QUEUE);
        let status = Status {
            config: exp.origin.config_path.display().to_string(),
            robots: exp.run.robots,
            max_robots: exp.runtime.max_robots,
            dt: exp.run.dt,
            duration: exp.run.duration,
            ..Status::default()
        };
        let shared = Shared {
            gate: Gate::new(token, addr),
            frames,
            control,
            checker: Mutex::new(Checker::new(exp)),
            counters: Counters::default(),
            connections: Arc::default(),
            status: Mutex::new(status),
        };
        (shared, rx)
    }

    /// The status, even if a thread panicked holding it (it is plain data).
    pub fn status(&self) -> MutexGuard<'_, Status> {
        self.status.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn checker(&self) -> MutexGuard<'_, Checker> {
        self.checker.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The kernel's random bytes could not be read for the control token.
#[derive(Debug, thiserror::Error)]
#[error("cannot read /dev/urandom for the token: {0}")]
pub struct TokenError(#[source] std::io::Error);

/// A fresh random token: 16 bytes from the kernel, in hex.
pub fn token() -> Result<String, TokenError> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut b)).map_err(TokenError)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}
