//! `swarm-agent`: one robot process. Started by `swarm run`, not by hand:
//! `swarm-agent --spec FILE --prefix P --root DIR --parent PID
//! [--misbehave crash@T|nan@T|hang@T|forge@T]`. It reads its slot, initial
//! heading and token (`SLOT HEADING_BITS TOKEN`) on stdin: at once, or,
//! for a standby process, when it is wanted.

use std::process::ExitCode;
use std::sync::Arc;
use swarm_formation::spec::RobotSpec;
use swarm_transport::Namespace;
use swarm_transport::agent::{AgentArgs, Misbehave, prepare, run};

fn parse() -> Result<AgentArgs, String> {
    let mut it = std::env::args().skip(1);
    let (mut spec, mut prefix, mut root, mut parent, mut misbehave) = (None, None, None, None, None);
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
    let shapes = Arc::new(spec.gray_shapes()?);
    run(args, |heading| spec.brain(heading, shapes))
}
