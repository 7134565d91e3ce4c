//! `swarm-agent`: one robot process. Started by `swarm run`, not by hand:
//! `swarm-agent --spec FILE --prefix P --root DIR --parent PID
//! [--misbehave crash@T|nan@T|hang@T|forge@T] [--slot N]`. It reads its slot,
//! initial heading and token (`SLOT HEADING_BITS TOKEN`) on stdin: at once,
//! or, for a standby process, when it is wanted (a standby told `--slot`
//! opens that slot's topics while it waits).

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
use swarm_transport::agent::{AgentArgs, Misbehave, prepare, run};

fn parse() -> Result<AgentArgs, String> {
    let mut it = std::env::args().skip(1);
    let (mut spec, mut prefix, mut root, mut parent, mut misbehave, mut slot) = (None, None, None, None, None, None);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--spec" => spec = Some(value.into()),
            "--prefix" => prefix = Some(value),
            "--root" => root = Some(value),
            "--parent" => parent = Some(value.parse().map_err(|_| "--parent takes a pid")?),
            "--misbehave" => {
                misbehave = Some(Misbehave::parse(&value).ok_or("--misbehave takes crash@T, nan@T, hang@T or forge@T")?)
            }
            "--slot" => slot = Some(value.parse().map_err(|_| "--slot takes a slot number")?),
            other => return Err(format!("unknown option {other}")),
        }
    }
    let need = |what: &str| format!("missing {what} (swarm-agent is started by `swarm run`)");
    Ok(AgentArgs {
        spec: spec.ok_or_else(|| need("--spec"))?,
        namespace: Namespace::from_parts(
            &prefix.ok_or_else(|| need("--prefix"))?,
            &root.ok_or_else(|| need("--root"))?,
        ),
        parent: parent.ok_or_else(|| need("--parent"))?,
        misbehave,
        slot,
    })
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("swarm-agent: {e}");
            return ExitCode::from(2);
        }
    };
    match serve(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-agent {}: {e}", std::process::id());
            ExitCode::FAILURE
        }
    }
}

/// The robot: its spec (law, shapes and parameters) read before it is
/// needed, so a standby process joins without reading a file; the brain is
/// the one the spec's law names.
fn serve(args: &AgentArgs) -> Result<(), String> {
    prepare(args)?;
    let text = std::fs::read_to_string(&args.spec).map_err(|e| format!("{}: {e}", args.spec.display()))?;
    let spec: RobotSpec = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", args.spec.display()))?;
    let shapes = Arc::new(spec.gray_shapes().map_err(|e| e.to_string())?);
    let dir = args.spec.parent().unwrap_or(Path::new(".")).to_path_buf();
    run(args, move |heading| Learning {
        brain: spec.brain(heading, shapes.clone()),
        spec,
        dir,
        shapes,
        unreadable: None,
    })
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
