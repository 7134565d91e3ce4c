//! `swarm host`: the daemon on a machine that runs robots for runs started
//! elsewhere. It is a Zenoh router on its `--listen` endpoint; a run's
//! supervisor offers it robots, signed with the host key both sides were
//! given (`--key`), and each accepted run gets a [`bridge`] thread of its
//! own. It starts only its own `swarm-agent` (the `--agent` its own command
//! line names), never a program named over the network. Every robot it
//! starts dies with it (parent-death signal); a run's namespace goes when
//! the run ends, its supervisor goes, or (for a daemon that was killed) at
//! the daemon's next start.

pub mod bridge;
mod fault;
mod robots;

use crate::protocol::{self, Answer, Offer, OfferBody, ParseError};
use crate::{Mailbox, SessionError, ZenohError, zenoh_err};
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use swarm_transport::namespace::PrivateDirError;
use swarm_transport::{Namespace, Secret, sys};
use zenoh::Wait;
use zenoh::query::Query;

/// How the daemon was started.
#[derive(Clone, Debug)]
pub struct HostArgs {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub key: Secret,
    /// The robot program: its own swarm-agent.
    pub agent: PathBuf,
    /// Other robot programs it runs when a run asks for them by these
    /// words (`--allow-agent`), found as `execvp` finds them.
    pub allowed: Vec<Allowed>,
    /// Robots it runs at most, over every run it holds.
    pub max_robots: usize,
}

/// A robot program a host runs when asked for by its words.
#[derive(Clone, Debug, PartialEq)]
pub struct Allowed {
    pub argv: Vec<String>,
    pub exe: PathBuf,
}

/// What a run's bridge is told by Zenoh's threads and the reaper.
pub enum ToBridge {
    /// A frame from physics, and when it came (this host's clock).
    Frame {
        bytes: Vec<u8>,
        at_ns: u64,
    },
    Exited {
        pid: u32,
    },
    /// A frame or query refused before it got here (counted).
    Rejected,
    Fault(Query),
    /// The supervisor's end (a query to answer), or the supervisor gone.
    End(Option<Query>),
}

/// Which run's bridge each robot process belongs to, for the reaper.
pub type Routes = Arc<Mutex<HashMap<u32, Arc<Mailbox<ToBridge>>>>>;

/// Spawns `cmd` with its exit routed to `inbox` (registered before the
/// reaper can see it end).
fn spawn_routed(
    routes: &Routes,
    cmd: &mut std::process::Command,
    inbox: &Arc<Mailbox<ToBridge>>,
) -> std::io::Result<std::process::Child> {
    let mut r = routes.lock().map_err(|_| std::io::Error::other("routes poisoned"))?;
    let child = cmd.spawn()?;
    r.insert(child.id(), inbox.clone());
    Ok(child)
}

/// The reaper: sleeps on its channel until a robot was started, then in
/// `waitpid` until the daemon has no child left.
fn reaper(routes: Routes) -> mpsc::Sender<()> {
    let (tx, rx) = mpsc::channel::<()>();
    std::thread::spawn(move || {
        while rx.recv().is_ok() {
            while let Some((pid, _status)) = sys::wait_any(true) {
                let to = routes.lock().ok().and_then(|mut r| r.remove(&pid));
                if let Some(inbox) = to {
                    inbox.post_always(ToBridge::Exited { pid });
                }
            }
        }
    });
    tx
}

fn answer(q: &Query, a: &Answer) {
    let text = serde_json::to_string(a).unwrap_or_default();
    let _ = q.reply(protocol::OFFER_KEY, text).wait();
}

/// Why the daemon could not serve ([`serve`]).
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Root(#[from] PrivateDirError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("signals: {0}")]
    Signals(std::io::Error),
}

/// Runs the daemon until SIGINT or SIGTERM (the runs it holds end in order)
/// or until it is killed. `ready` is told once it listens.
pub fn serve(args: HostArgs, ready: impl FnOnce()) -> Result<(), ServeError> {
    // A runtime root it cannot use is said now, not at a run's offer.
    swarm_transport::private_dir(&swarm_transport::runs_root())?;
    // What a killed daemon left here goes first.
    for (prefix, n) in Namespace::sweep(&swarm_transport::runs_root()) {
        eprintln!("swarm host: removed {n} shared-memory objects of a run a dead daemon held ({prefix})");
    }
    let session = Arc::new(crate::open_router(&args.listen, &args.connect)?);
    let routes: Routes = Arc::default();
    let reap = reaper(routes.clone());
    let (tx, rx) = mpsc::channel::<Option<Query>>();
    let offers = tx.clone();
    let _queryable = session
        .declare_queryable(protocol::OFFER_KEY)
        .callback(move |q| {
            let _ = offers.send(Some(q));
        })
        .wait()
        .map_err(zenoh_err("offer queryable"))?;
    let mut signals =
        signal_hook::iterator::Signals::new([libc::SIGINT, libc::SIGTERM]).map_err(ServeError::Signals)?;
    std::thread::spawn(move || {
        if signals.forever().next().is_some() {
            let _ = tx.send(None);
        }
    });
    ready();
    let mut held = Held::default();
    while let Ok(Some(q)) = rx.recv() {
        held.finished();
        let body = match check_offer(&args, &q, &held) {
            Ok(b) => b,
            Err(why) => {
                eprintln!("swarm host: refused a run: {why}");
                answer(&q, &Answer::Refused(why.to_string()));
                continue;
            }
        };
        held.seen.insert((body.run.clone(), body.tag));
        let (grants, run) = (body.grants.len(), body.run.clone());
        let bargs = bridge::BridgeArgs {
            offer: body,
            session: session.clone(),
            agent: args.agent.clone(),
            allowed: args.allowed.clone(),
            key: args.key,
            routes: routes.clone(),
            reaper: reap.clone(),
        };
        // The bridge thread owns the run's iceoryx2 ports (which are not
        // `Send`) and the robots it starts (their parent-death signal is
        // this thread's end).
        let thread = std::thread::spawn(move || bridge::run(bargs, q));
        held.runs.push(Holding { run, grants, thread });
    }
    // Signalled: every run's bridge ends (its supervisor learns it when its
    // robots' liveliness tokens go).
    for inbox in routes.lock().map(|r| r.values().cloned().collect::<Vec<_>>()).unwrap_or_default() {
        inbox.post(ToBridge::End(None));
    }
    for h in held.runs {
        let _ = h.thread.join();
    }
    Ok(())
}

/// A run a daemon holds: its id, the robots it may run, its bridge (which
/// says whether the run ended by its supervisor's end).
struct Holding {
    run: String,
    grants: usize,
    thread: std::thread::JoinHandle<bool>,
}

/// The runs a daemon holds, every offer (run id and tag) it ever took, and
/// the runs that are over.
#[derive(Default)]
struct Held {
    runs: Vec<Holding>,
    seen: HashSet<(String, u64)>,
    over: HashSet<String>,
}

impl Held {
    fn finished(&mut self) {
        let (done, live): (Vec<Holding>, Vec<Holding>) = self.runs.drain(..).partition(|h| h.thread.is_finished());
        self.runs = live;
        for h in done {
            if h.thread.join().unwrap_or(false) {
                self.over.insert(h.run);
            }
        }
    }
    fn robots(&self) -> usize {
        self.runs.iter().map(|h| h.grants).sum()
    }
    fn holds(&self, run: &str) -> bool {
        self.runs.iter().any(|h| h.run == run)
    }
}

/// Why a host refuses an offer ([`check_offer`]); said to the run's
/// supervisor in these words.
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    #[error(transparent)]
    Malformed(#[from] ParseError),
    #[error("the offer is not signed with this host's key (--key): give the run the same host key file")]
    Unsigned,
    #[error("run {0:?} is not a new run")]
    NotNew(String),
    #[error("run {0:?} is held here already")]
    Held(String),
    #[error("run {0:?} is over")]
    Over(String),
    #[error("the offer is stale (or this host's clock is off by minutes)")]
    Stale,
    #[error("max_neighbours {0} is out of range")]
    Neighbours(usize),
    #[error("robot {slot} runs program {program}, which the offer does not name")]
    UnnamedProgram { slot: usize, program: usize },
    #[error("it does not run the robot program `{0}` (start the host with --allow-agent '{0}')")]
    NotAllowed(String),
    #[error("it takes {free} more robots (--max-robots {max}), the run asks for {asked}")]
    Full { free: usize, max: usize, asked: usize },
}

/// An offer is taken if it is signed with this host's key, fresh, not seen
/// before, for a run this daemon does not hold, and fits.
fn check_offer(args: &HostArgs, q: &Query, held: &Held) -> Result<OfferBody, Refusal> {
    let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    let offer: Offer = protocol::parse(&bytes, "offer")?;
    if !protocol::verify(&args.key, offer.body.as_bytes(), &offer.mac) {
        return Err(Refusal::Unsigned);
    }
    let body: OfferBody = protocol::parse(offer.body.as_bytes(), "offer")?;
    // A run is offered again (a new tag) when its supervisor lost this
    // host: taken if this daemon no longer holds it. An offer seen before
    // is a replay.
    if !protocol::is_run_id(&body.run) || held.seen.contains(&(body.run.clone(), body.tag)) {
        return Err(Refusal::NotNew(body.run));
    }
    if held.holds(&body.run) {
        return Err(Refusal::Held(body.run));
    }
    if held.over.contains(&body.run) {
        return Err(Refusal::Over(body.run));
    }
    if protocol::now_s().abs_diff(body.issued_s) > protocol::OFFER_TTL_S {
        return Err(Refusal::Stale);
    }
    if body.max_neighbours == 0 || body.max_neighbours > swarm_core::message::MAX_NEIGHBOURS {
        return Err(Refusal::Neighbours(body.max_neighbours));
    }
    for g in &body.grants {
        match body.programs.get(g.program) {
            None if g.program == 0 => {}
            None => return Err(Refusal::UnnamedProgram { slot: g.slot, program: g.program }),
            Some(None) => {}
            Some(Some(argv)) if args.allowed.iter().any(|a| &a.argv == argv) => {}
            Some(Some(argv)) => return Err(Refusal::NotAllowed(argv.join(" "))),
        }
    }
    let free = args.max_robots.saturating_sub(held.robots());
    if body.grants.len() > free {
        return Err(Refusal::Full { free, max: args.max_robots, asked: body.grants.len() });
    }
    Ok(body)
}
