//! `swarm-relay`: stands in for one remote robot beside physics. Started by
//! `swarm run`, not by hand: `swarm-relay --host ENDPOINT --run RUN --prefix P
//! --root DIR --parent PID --files DIR --ready-timeout-ms MS`, with the slot's
//! activation (`SLOT HEADING_BITS TOKEN`) on stdin, as an agent gets it.

use std::process::ExitCode;
use std::time::Duration;
use swarm_hosts::relay::{RelayArgs, run};
use swarm_transport::{Namespace, sys};

fn parse() -> Result<RelayArgs, String> {
    let mut it = std::env::args().skip(1);
    let mut v: [Option<String>; 7] = Default::default();
    const FLAGS: [&str; 7] = ["--host", "--run", "--prefix", "--root", "--parent", "--files", "--ready-timeout-ms"];
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let i = FLAGS.iter().position(|f| *f == flag).ok_or_else(|| format!("unknown option {flag}"))?;
        v[i] = Some(value);
    }
    let [Some(host), Some(run), Some(prefix), Some(root), Some(parent), Some(files), Some(ms)] = v else {
        return Err("missing options (swarm-relay is started by `swarm run`)".into());
    };
    Ok(RelayArgs {
        host,
        run,
        namespace: Namespace::from_parts(&prefix, &root),
        parent: parent.parse().map_err(|_| "--parent takes a pid")?,
        files: files.into(),
        ready_timeout: Duration::from_millis(ms.parse().map_err(|_| "--ready-timeout-ms takes milliseconds")?),
    })
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("swarm-relay: {e}");
            return ExitCode::from(2);
        }
    };
    let started = sys::close_inherited_fds().and_then(|()| sys::die_with_parent(args.parent));
    match started.and_then(|()| run(&args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-relay {}: {e}", std::process::id());
            ExitCode::FAILURE
        }
    }
}
