//! `swarm host`: the daemon that runs robots for runs started elsewhere.

use super::run::split_agent;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use swarm_experiment::config;
use swarm_experiment::error::InputError;

#[derive(Args, Debug)]
pub struct HostArgs {
    /// Where runs reach this host.
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Also connect to this Zenoh endpoint (a router between networks).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// The host key: a run's offer must be signed with it. Made (0600) if
    /// the file does not exist; give `swarm run --host-key` a copy.
    #[arg(long, value_name = "FILE")]
    pub key: PathBuf,
    /// Robots this host runs at most, over every run it holds.
    #[arg(long, default_value_t = 256)]
    pub max_robots: usize,
    /// The robot program (default: the swarm-agent beside this swarm). It
    /// is the only program the host starts: a run never names one.
    #[arg(long, value_name = "PATH")]
    pub agent: Option<PathBuf>,
    /// Also runs this robot program when a run asks for it by the same
    /// words (`swarm run --agent`, `[runtime] agent`): its words, split as a
    /// shell would. Repeat for more. No other program is ever started.
    #[arg(long, value_name = "WORDS")]
    pub allow_agent: Vec<String>,
}

/// Zenoh reads its runtime's shape from the environment once, at its first
/// use, and nothing else sets it: unless the operator chose one, the daemon
/// becomes itself again (the same process, the same arguments) with
/// `ZENOH_RUNTIME` set to [`swarm_hosts::ZENOH_RUNTIME`], before anything
/// else (and [`swarm_hosts::OWN_ZENOH_RUNTIME`], so the robots it starts
/// get neither). If that cannot be, it goes on with Zenoh's default, which works,
/// at more thread wake-ups per frame.
fn on_one_zenoh_runtime() {
    use std::os::unix::process::CommandExt;
    if std::env::var_os("ZENOH_RUNTIME").is_some() {
        return;
    }
    let Ok(exe) = std::env::current_exe() else { return };
    let mut args = std::env::args_os();
    let why = std::process::Command::new(exe)
        .arg0(args.next().unwrap_or_default())
        .args(args)
        .env("ZENOH_RUNTIME", swarm_hosts::ZENOH_RUNTIME)
        .env(swarm_hosts::OWN_ZENOH_RUNTIME, "1")
        .exec();
    eprintln!("swarm host: Zenoh's default runtime serves: cannot run again on one ({why})");
}

/// `swarm host`: runs until SIGINT or SIGTERM. Prints `listening on
/// ENDPOINT` once runs can reach it.
pub(super) fn host_cmd(a: &HostArgs) -> Result<ExitCode, InputError> {
    on_one_zenoh_runtime();
    for e in a.listen.iter().chain(&a.connect) {
        config::check_endpoint(e).map_err(|e| InputError::new(None, e))?;
    }
    if a.max_robots == 0 {
        return Err(InputError::new(None, "--max-robots must be at least 1"));
    }
    swarm_transport::private_dir(&swarm_transport::runs_root()).map_err(|e| InputError::new(None, e))?;
    if !a.key.exists() {
        let key = swarm_transport::Secret::fresh().map_err(|e| InputError::new(None, e))?;
        let mut f = swarm_transport::create_private(&a.key).map_err(|e| InputError::new(Some(&a.key), e))?;
        std::io::Write::write_all(&mut f, format!("{}\n", key.to_hex()).as_bytes())
            .map_err(|e| InputError::new(Some(&a.key), e.to_string()))?;
        eprintln!("swarm host: made a new host key in {}: give `swarm run --host-key` a copy", a.key.display());
    }
    let key = swarm_hosts::protocol::read_key(&a.key).map_err(|e| InputError::new(None, e))?;
    let agent = match &a.agent {
        Some(p) if p.is_file() => p.clone(),
        Some(p) => return Err(InputError::new(Some(p), "--agent: no such program")),
        None => crate::supervise::agent_binary()?,
    };
    let mut allowed = Vec::new();
    for words in &a.allow_agent {
        let argv = split_agent(words)?;
        let exe = crate::supervise::programs::find(&argv[0], std::env::var_os("PATH").as_deref())
            .map_err(|why| InputError::new(None, format!("--allow-agent `{words}`: {why}")))?;
        allowed.push(swarm_hosts::host::Allowed { argv, exe });
    }
    let args = swarm_hosts::host::HostArgs {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        key,
        agent,
        allowed,
        max_robots: a.max_robots,
    };
    let listen = a.listen.join(", ");
    match swarm_hosts::host::serve(args, || {
        out!("listening on {listen}");
        let _ = std::io::Write::flush(&mut std::io::stdout());
    }) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: swarm host: {e}");
            Ok(ExitCode::from(1))
        }
    }
}
