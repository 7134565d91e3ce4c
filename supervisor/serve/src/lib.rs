//! The live interface of a run (`swarm sim --serve`): a local web server with
//! one page that shows the swarm as it runs and takes a person's actions
//! (kill, add, freeze, link loss, a partition line, a drawn shape, the
//! reference) as scenario events.
//!
//! Two sides, joined only by queues that never block the tick:
//! - [`Live`], on the tick's thread, is the loop's [`Hook`]: at each tick
//!   boundary it paces the run to real time, takes the actions queued since
//!   (they go through the scenario `Driver` like scripted events) and writes
//!   them to the run directory as `live-scenario.toml`, with the ticks they
//!   took effect at; after the tick it publishes a frame (positions, the
//!   shape placed at the mean interpretation, entering and coverage) into a
//!   bounded broadcast queue, where a slow browser loses frames (counted),
//!   not the swarm's time.
//! - [`Server`], on a thread of its own: axum on a current-thread tokio
//!   runtime. It serves the page (embedded, no CDN), streams frames over a
//!   WebSocket and checks each action like a scenario file is checked before
//!   queueing it; control needs the printed token. It holds at most
//!   [`MAX_CONNECTIONS`] connections (more are closed at once) and waits
//!   out a failed `accept` (descriptors exhausted): a flood of connections
//!   neither ends it nor takes more than [`DESCRIPTORS`] descriptors.
//!
//! ```no_run
//! # fn main() -> Result<(), swarm_serve::StartError> {
//! # let exp: swarm_experiment::config::Experiment = todo!();
//! let opts = swarm_serve::Options { addr: "127.0.0.1:0".parse().unwrap(), run_dir: "runs/x".into(), paced: true };
//! let (server, live) = swarm_serve::start(&exp, &opts)?;
//! eprintln!("{}", server.url());
//! // drive_with(&exp, .., Some(&mut live), ..); then:
//! server.stop();
//! # drop(live); Ok(()) }
//! ```
//!
//! [`Hook`]: swarm_experiment::drive::Hook
#![deny(unsafe_code)]

pub mod foxglove;
mod gate;
mod http;
mod listener;
mod live;
mod request;
mod state;

pub use listener::{DESCRIPTORS, MAX_CONNECTIONS};
pub use live::{LIVE_SCENARIO, Live};
pub use request::ActionError;
pub use state::{Options, TokenError};

use state::Shared;
use std::net::SocketAddr;
use std::sync::Arc;
use std::thread::JoinHandle;
use swarm_experiment::config::Experiment;

/// The web server's thread; [`Server::stop`] ends it.
pub struct Server {
    addr: SocketAddr,
    token: String,
    thread: ServerThread,
}

/// A server's thread and the bell that ends it: rung and joined when it is
/// dropped, so a server never outlives what owns it.
struct ServerThread {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl ServerThread {
    /// Starts `serve` on a thread named `name`, handing it the bell's other end.
    fn spawn(
        name: &str,
        serve: impl FnOnce(tokio::sync::oneshot::Receiver<()>) + Send + 'static,
    ) -> Result<ServerThread, StartError> {
        let (stop, stopped) = tokio::sync::oneshot::channel();
        let thread =
            std::thread::Builder::new().name(name.into()).spawn(move || serve(stopped)).map_err(StartError::Thread)?;
        Ok(ServerThread { stop: Some(stop), thread: Some(thread) })
    }
}

impl Drop for ServerThread {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Paces a run to the wall clock: simulated time `t` is due `t` after the
/// first boundary (or never waited for, unpaced).
pub(crate) struct Pacer {
    paced: bool,
    started: Option<std::time::Instant>,
}

impl Pacer {
    pub(crate) fn new(paced: bool) -> Pacer {
        Pacer { paced, started: None }
    }

    /// Sleeps until simulated `time` is due on the wall clock.
    pub(crate) fn pace(&mut self, time: f64) {
        let started = *self.started.get_or_insert_with(std::time::Instant::now);
        if self.paced
            && let Some(wait) =
                (started + std::time::Duration::from_secs_f64(time)).checked_duration_since(std::time::Instant::now())
        {
            std::thread::sleep(wait);
        }
    }
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("cannot listen on {addr}: {source}")]
    Listen { addr: SocketAddr, source: std::io::Error },
    #[error(transparent)]
    Token(#[from] state::TokenError),
    #[error("cannot start the server's thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// Binds `opts.addr` and starts the server on its own thread; hands back the
/// tick's side ([`Live`]). Fails if the address cannot be bound.
pub fn start(exp: &Experiment, opts: &Options) -> Result<(Server, Live), StartError> {
    let listen = |addr: SocketAddr| move |source| StartError::Listen { addr, source };
    let listener = std::net::TcpListener::bind(opts.addr).map_err(listen(opts.addr))?;
    let addr = listener.local_addr().map_err(listen(opts.addr))?;
    listener.set_nonblocking(true).map_err(listen(addr))?;
    let token = state::token()?;
    let (shared, control) = Shared::new(exp, token.clone(), addr);
    let shared = Arc::new(shared);
    let live = Live::new(exp, opts, shared.clone(), control);
    let thread = ServerThread::spawn("serve", move |stopped| http::serve(listener, shared, stopped))?;
    Ok((Server { addr, token, thread }, live))
}

impl Server {
    /// Where the server listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The run's control token (also in [`Server::url`]).
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The page's address with the token (in the fragment, which browsers
    /// never send to a server or in a Referer).
    pub fn url(&self) -> String {
        format!("http://{}/#token={}", self.addr, self.token)
    }

    /// Ends the server: open connections are dropped, the thread joined.
    pub fn stop(self) {
        drop(self.thread);
    }
}
