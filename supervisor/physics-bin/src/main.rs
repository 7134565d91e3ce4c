//! `swarm-physics`: the physics process of one `swarm run`. Started by the
//! supervisor, not by hand: `swarm-physics --prefix P --root DIR --parent PID
//! --report FILE [--out DIR] [--serve ADDR | --foxglove ADDR]`, with the run's secret (a line
//! of hex), the resolved experiment (JSON, one line) and, with hosts, what
//! their frames' keys derive from (JSON, one line) on stdin.
//! It prints `ready` once every service exists; with `--serve`, the live
//! page's URL first (`serve URL`); with `--foxglove`, the Foxglove
//! server's (`foxglove URL`).
//!
//! Thin: the physics library runs the loop; this hands it the run
//! directory's writers, the live page and the drawn shapes' files
//! ([`ends`]). A SIGINT or SIGTERM sent to physics is handed to the
//! supervisor, which stops the run in order (physics writing its report) as
//! it does for one sent to itself. Exit codes: 0 the run ended, 1 it failed,
//! 2 bad arguments.

mod ends;

use clap::Parser;
use ends::{DrawnFiles, Foxgloving, RunFiles, Serving};
use std::io::Read;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use swarm_experiment::config::Experiment;
use swarm_hosts::peer::{PeerPlan, Peers};
use swarm_physics::ends::{Ends, Foreign, Hosts, LiveView, RunDir, ShapeSink};
use swarm_physics::{RunError, run};
use swarm_transport::{Namespace, Secret, sys};

/// The physics process of one `swarm run`.
#[derive(Parser, Debug)]
#[command(
    name = "swarm-physics",
    about = "The physics process of one `swarm run`",
    after_help = "swarm-physics is started by `swarm run`, with the run's secret and experiment on stdin."
)]
struct Args {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The run's iceoryx2 root folder.
    #[arg(long)]
    root: String,
    /// The supervisor's pid: physics ends when it does.
    #[arg(long)]
    parent: u32,
    /// Where physics writes its report (JSON).
    #[arg(long)]
    report: PathBuf,
    /// The run directory, made ready by the supervisor.
    #[arg(long)]
    out: Option<PathBuf>,
    /// `swarm run --serve`: the live page's address (needs the run directory).
    #[arg(long, requires = "out")]
    serve: Option<SocketAddr>,
    /// `swarm run --foxglove`: the Foxglove server's address.
    #[arg(long, conflicts_with = "serve")]
    foxglove: Option<SocketAddr>,
}

/// Starting and running the physics process.
#[derive(Debug, thiserror::Error)]
enum PhysicsError {
    /// Closing inherited descriptors, or tying physics' life to its parent.
    #[error(transparent)]
    Process(Foreign),
    #[error("stdin: {0}")]
    Stdin(#[source] std::io::Error),
    #[error("stdin: expected the run's secret, then the experiment")]
    NoSecret,
    #[error(transparent)]
    Secret(Foreign),
    #[error(transparent)]
    Experiment(Foreign),
    #[error(transparent)]
    Serve(Foreign),
    #[error("stdin: the hosts' plan: {0}")]
    HostPlan(serde_json::Error),
    #[error(transparent)]
    Hosts(#[from] swarm_hosts::peer::PeersError),
    #[error("the hosts' doorbell: {0}")]
    Doorbell(#[from] sys::DoorbellError),
    #[error("signal handler: {0}")]
    Signals(#[source] std::io::Error),
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Reads the run's secret, the experiment the supervisor resolved and,
/// with hosts, their plan (stdin, to its end).
fn experiment() -> Result<(Secret, Experiment, Option<PeerPlan>), PhysicsError> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).map_err(PhysicsError::Stdin)?;
    let (secret, rest) = text.split_once('\n').ok_or(PhysicsError::NoSecret)?;
    let secret = Secret::from_hex(secret).map_err(|e| PhysicsError::Secret(e.into()))?;
    let (exp, plan) = match rest.split_once('\n') {
        Some((exp, plan)) if !plan.trim().is_empty() => {
            (exp, Some(serde_json::from_str(plan).map_err(PhysicsError::HostPlan)?))
        }
        _ => (rest, None),
    };
    let exp = Experiment::from_wire(exp).map_err(|e| PhysicsError::Experiment(e.into()))?;
    Ok((secret, exp, plan))
}

/// The links to the run's hosts, each one peer.
fn hosts(exp: &Experiment, plan: &PeerPlan) -> Result<Hosts, PhysicsError> {
    let bell = sys::Doorbell::new()?;
    let max = exp.runtime.max_robots.max(exp.run.robots);
    let link = Peers::connect(plan, &bell, max, exp.robot.max_neighbours)?;
    Ok(Hosts { link: Box::new(link), bell })
}

/// SIGINT and SIGTERM no longer end physics on the spot (the run would end
/// without a report): each is handed to the supervisor, whose stop reaches
/// the loop at the next tick's boundary. If the supervisor is gone, physics
/// dies with it anyway (`die_with_parent`).
fn hand_signals_to(parent: u32) -> Result<(), PhysicsError> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]).map_err(PhysicsError::Signals)?;
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                sys::signal(parent, sig);
            }
        })
        .map_err(PhysicsError::Signals)?;
    Ok(())
}

fn physics(args: &Args) -> Result<(), PhysicsError> {
    sys::close_inherited_fds().map_err(|e| PhysicsError::Process(e.into()))?;
    sys::die_with_parent(args.parent).map_err(|e| PhysicsError::Process(e.into()))?;
    hand_signals_to(args.parent)?;
    let (secret, exp, plan) = experiment()?;
    let hosts = plan.map(|p| hosts(&exp, &p)).transpose()?;
    let ns = Namespace::from_parts(&args.prefix, &args.root);
    let mut run_dir = args.out.clone().map(RunFiles::new);
    // The live page listens before any robot starts (lockstep is paced to
    // real time while a person watches; realtime keeps its own clock).
    let mut serving = match (args.serve, &args.out) {
        (Some(addr), Some(dir)) => Some(Serving::start(&exp, addr, dir).map_err(PhysicsError::Serve)?),
        _ => None,
    };
    let mut foxglove =
        args.foxglove.map(|addr| Foxgloving::start(&exp, addr)).transpose().map_err(PhysicsError::Serve)?;
    // The robots' spec is beside physics' report, in the run's private folder.
    let shapes = args.report.parent().map(|dir| Box::new(DrawnFiles::new(dir)) as Box<dyn ShapeSink>);
    let ends = Ends {
        run_dir: run_dir.as_mut().map(|d| d as &mut dyn RunDir),
        live: match (serving.as_mut(), foxglove.as_mut()) {
            (Some(s), _) => Some(s as &mut dyn LiveView),
            (None, Some(f)) => Some(f as &mut dyn LiveView),
            (None, None) => None,
        },
        shapes,
        hosts,
    };
    run(&exp, &secret, &ns, &args.report, ends)?;
    Ok(())
}

fn main() -> ExitCode {
    // Bad arguments: clap says what is wrong and exits 2.
    let args = Args::parse();
    match physics(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("physics: {e}");
            ExitCode::FAILURE
        }
    }
}
