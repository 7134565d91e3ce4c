//! `swarm-agent`: one robot process. Started by `swarm run`, not by hand:
//! `swarm-agent --spec FILE (--slot N --heading BITS | --standby) --prefix P
//! --root DIR --parent PID [--misbehave crash@T|nan@T|hang@T]`. A standby
//! process reads `SLOT HEADING_BITS` on stdin when it is wanted.

use std::process::ExitCode;
use swarm_agent::process::{AgentArgs, Misbehave, run};
use swarm_runtime::transport::Namespace;

fn parse() -> Result<AgentArgs, String> {
    let mut it = std::env::args().skip(1);
    let (mut spec, mut slot, mut heading, mut prefix, mut root, mut parent, mut misbehave) =
        (None, None, None, None, None, None, None);
    let mut standby = false;
    while let Some(flag) = it.next() {
        if flag == "--standby" {
            standby = true;
            continue;
        }
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--spec" => spec = Some(value.into()),
            "--slot" => slot = Some(value.parse().map_err(|_| "--slot takes a number")?),
            "--heading" => {
                heading = Some(f64::from_bits(u64::from_str_radix(&value, 16).map_err(|_| "--heading takes hex bits")?))
            }
            "--prefix" => prefix = Some(value),
            "--root" => root = Some(value),
            "--parent" => parent = Some(value.parse().map_err(|_| "--parent takes a pid")?),
            "--misbehave" => {
                misbehave = Some(Misbehave::parse(&value).ok_or("--misbehave takes crash@T, nan@T or hang@T")?)
            }
            other => return Err(format!("unknown option {other}")),
        }
    }
    let need = |what: &str| format!("missing {what} (swarm-agent is started by `swarm run`)");
    Ok(AgentArgs {
        spec: spec.ok_or_else(|| need("--spec"))?,
        slot: if standby { None } else { Some(slot.ok_or_else(|| need("--slot or --standby"))?) },
        heading: heading.unwrap_or(0.0),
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
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-agent (slot {:?}): {e}", args.slot);
            ExitCode::FAILURE
        }
    }
}
