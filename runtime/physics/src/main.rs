//! `swarm-physics`: the physics process of one `swarm run`. Started by the
//! supervisor, not by hand: `swarm-physics --prefix P --root DIR --parent PID
//! --report FILE [--out DIR] [--serve ADDR]`, with the run's secret (a line
//! of hex) and the resolved experiment (JSON) on stdin.
//! It prints `ready` once every service exists; with `--serve`, the live
//! page's URL first (`serve URL`).

use std::io::Read;
use std::process::ExitCode;
use swarm_experiment::config::Experiment;
use swarm_physics::{PhysicsArgs, run};
use swarm_transport::{Namespace, Secret, sys};

fn parse() -> Result<PhysicsArgs, String> {
    let mut it = std::env::args().skip(1);
    let (mut prefix, mut root, mut parent, mut report, mut out, mut serve) = (None, None, None, None, None, None);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--prefix" => prefix = Some(value),
            "--root" => root = Some(value),
            "--parent" => parent = Some(value.parse().map_err(|_| "--parent takes a pid")?),
            "--report" => report = Some(value.into()),
            "--out" => out = Some(value.into()),
            "--serve" => serve = Some(value.parse().map_err(|_| format!("--serve takes an address, got {value:?}"))?),
            other => return Err(format!("unknown option {other}")),
        }
    }
    let need = |what: &str| format!("missing {what} (swarm-physics is started by `swarm run`)");
    Ok(PhysicsArgs {
        out,
        namespace: Namespace::from_parts(
            &prefix.ok_or_else(|| need("--prefix"))?,
            &root.ok_or_else(|| need("--root"))?,
        ),
        parent: parent.ok_or_else(|| need("--parent"))?,
        report: report.ok_or_else(|| need("--report"))?,
        serve,
    })
}

/// Reads the run's secret and the experiment the supervisor resolved
/// (stdin, to its end).
fn experiment() -> Result<(Secret, Experiment), String> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).map_err(|e| format!("stdin: {e}"))?;
    let (secret, exp) = text.split_once('\n').ok_or("stdin: expected the run's secret, then the experiment")?;
    Ok((Secret::from_hex(secret).map_err(|e| e.to_string())?, Experiment::from_wire(exp)?))
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("swarm-physics: {e}");
            return ExitCode::from(2);
        }
    };
    let started =
        sys::close_inherited_fds().and_then(|()| sys::die_with_parent(args.parent)).map_err(|e| e.to_string());
    match started.and_then(|()| experiment()).and_then(|(secret, exp)| run(&args, &exp, secret)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("physics: {e}");
            ExitCode::FAILURE
        }
    }
}
