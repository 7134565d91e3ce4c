//! `swarm-agent`: one robot process. Started by `swarm run`, not by hand:
//! `swarm-agent --spec FILE --prefix P --root DIR --parent PID
//! [--misbehave crash@T|nan@T|hang@T|forge@T] [--slot N] [--wake socket|semaphore]`. It reads its slot,
//! initial heading, seed and token (`SLOT HEADING_BITS SEED TOKEN`) on stdin: at once,
//! or, for a standby process, when it is wanted (a standby told `--slot`
//! opens that slot's topics while it waits).

use clap::Parser;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use swarm_core::Behaviour;
use swarm_core::message::{Command, Sense};
use swarm_formation::Brain;
use swarm_formation::gray::GrayShape;
use swarm_formation::spec::{RobotSpec, drawn_path};
use swarm_transport::Namespace;
use swarm_transport::agent::{AgentArgs, AgentError, Misbehave, prepare, run};
use swarm_transport::ports::Wake;
use swarm_transport::sys::StartError;

/// The command line, as the supervisor (and a host's bridge) writes it.
#[derive(Parser, Debug)]
#[command(name = "swarm-agent", about = "One robot process: started by `swarm run`, not by hand")]
struct Cli {
    /// The robot spec the run wrote (JSON).
    #[arg(long, value_name = "FILE")]
    spec: PathBuf,
    /// The run's iceoryx2 prefix.
    #[arg(long, value_name = "P")]
    prefix: String,
    /// The run's iceoryx2 root folder.
    #[arg(long, value_name = "DIR")]
    root: String,
    /// The supervisor's pid: the robot dies with it.
    #[arg(long, value_name = "PID")]
    parent: u32,
    /// Misbehave on purpose (tests of the runtime's defences).
    #[arg(long, value_name = "crash@T|nan@T|hang@T|forge@T")]
    misbehave: Option<Misbehave>,
    /// A standby's likely slot: its topics are opened while it waits.
    #[arg(long, value_name = "N")]
    slot: Option<usize>,
    /// How its slot wakes it: the kind of its sense wake-up's event.
    #[arg(long, value_name = "socket|semaphore", default_value = "socket")]
    wake: Wake,
}

impl Cli {
    fn resolve(self) -> AgentArgs {
        AgentArgs {
            spec: self.spec,
            namespace: Namespace::from_parts(&self.prefix, &self.root),
            parent: self.parent,
            misbehave: self.misbehave,
            slot: self.slot,
            wake: self.wake,
        }
    }
}

/// Exit codes: 0 done (physics said stop), 1 the robot failed, 2 bad
/// arguments (clap's).
fn main() -> ExitCode {
    let args = Cli::parse().resolve();
    match serve(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-agent {}: {e}", std::process::id());
            ExitCode::FAILURE
        }
    }
}

/// Why the robot could not serve.
#[derive(Debug, thiserror::Error)]
enum ServeError {
    #[error(transparent)]
    Start(#[from] StartError),
    #[error("{}: {source}", .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{}: {source}", .path.display())]
    Spec { path: PathBuf, source: serde_json::Error },
    /// The spec's shapes, in the spec's own words.
    #[error("{0}")]
    Shapes(String),
    #[error(transparent)]
    Agent(#[from] AgentError),
}

/// The robot: its spec (law, shapes and parameters) read before it is
/// needed, so a standby process joins without reading a file; the brain is
/// the one the spec's law names.
fn serve(args: &AgentArgs) -> Result<(), ServeError> {
    prepare(args)?;
    let path = || args.spec.clone();
    let text = std::fs::read_to_string(&args.spec).map_err(|source| ServeError::Read { path: path(), source })?;
    let spec: RobotSpec = serde_json::from_str(&text).map_err(|source| ServeError::Spec { path: path(), source })?;
    let shapes = Arc::new(spec.gray_shapes().map_err(|e| ServeError::Shapes(e.to_string()))?);
    let dir = args.spec.parent().unwrap_or(Path::new(".")).to_path_buf();
    run(args, move |heading| Learning {
        brain: Brain::from_spec(&spec, heading, shapes.clone()),
        spec,
        dir,
        shapes,
        unreadable: None,
    })?;
    Ok(())
}

/// The brain, and the shapes a person draws while the run goes on: physics
/// writes each beside the spec before the first sense whose target names it
/// (`spec::drawn_path`), and a robot reads the ones it does not know when it
/// meets such a target.
struct Learning {
    brain: Brain,
    spec: RobotSpec,
    dir: PathBuf,
    shapes: Arc<Vec<GrayShape>>,
    /// The target whose shapes could not be read: not tried again while it
    /// lasts (the brain goes on with the last shape it knows, as for any
    /// unknown target); a new target tries again.
    unreadable: Option<usize>,
}

/// A drawn shape's file is a grid of at most this many bytes.
const MAX_SHAPE_BYTES: u64 = 4 << 20;

impl Learning {
    fn learn(&mut self, target: usize) {
        let mut shapes = self.shapes.as_ref().clone();
        while shapes.len() <= target {
            let path = drawn_path(&self.dir, shapes.len());
            let mut text = String::new();
            let read = std::fs::File::open(&path)
                .and_then(|f| f.take(MAX_SHAPE_BYTES).read_to_string(&mut text))
                .map_err(|e| e.to_string())
                .and_then(|_| self.spec.gray_shape(&text).map_err(|e| e.to_string()));
            match read {
                Ok(shape) => shapes.push(shape),
                Err(e) => {
                    eprintln!("swarm-agent {}: target {target}: {}: {e}", std::process::id(), path.display());
                    self.unreadable = Some(target);
                    break;
                }
            }
        }
        if shapes.len() > self.shapes.len() {
            self.shapes = Arc::new(shapes);
            self.brain.learn_shapes(self.shapes.clone());
        }
    }
}

impl Behaviour for Learning {
    fn act(&mut self, sense: &Sense) -> Command {
        let target = sense.target as usize;
        if target >= self.shapes.len() && self.unreadable != Some(target) {
            self.learn(target);
        }
        self.brain.act(sense)
    }
}
