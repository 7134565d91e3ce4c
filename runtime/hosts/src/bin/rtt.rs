//! `swarm-zenoh-rtt`: the raw Zenoh round trip of the hosts benchmark.
//!
//!   swarm-zenoh-rtt echo ENDPOINT                        # until stdin closes
//!   swarm-zenoh-rtt lead --hosts E1[,E2...] --robots N --ticks T [--bytes B]
//!
//! `lead` prints one JSON object. Bad arguments: exit 2.

use std::process::ExitCode;

fn lead(args: &[String]) -> Result<(), String> {
    let (mut hosts, mut robots, mut ticks, mut bytes) = (Vec::new(), None, None, None);
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let v = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let n = || v.parse::<u64>().map_err(|_| format!("{flag} takes a whole number, not {v:?}"));
        match flag.as_str() {
            "--hosts" => hosts = v.split(',').map(str::to_string).collect(),
            "--robots" => robots = Some(n()?),
            "--ticks" => ticks = Some(n()?),
            "--bytes" => bytes = Some(n()?),
            _ => return Err(format!("unknown option {flag}")),
        }
    }
    let (Some(robots), Some(ticks)) = (robots, ticks) else { return Err("lead needs --robots and --ticks".into()) };
    if hosts.is_empty() || robots == 0 || robots > 100_000 || ticks == 0 {
        return Err("lead needs --hosts, and --robots and --ticks above 0 (robots at most 100000)".into());
    }
    let bytes = bytes.unwrap_or(swarm_hosts::codec::max_sense_bytes(12) as u64).min(1 << 20) as usize;
    let f = swarm_hosts::rtt::lead(&hosts, robots as usize, ticks, bytes).map_err(|e| format!("run: {e}"))?;
    println!("{}", serde_json::to_string(&f).map_err(|e| format!("run: {e}"))?);
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let done = match args.first().map(String::as_str) {
        Some("echo") if args.len() == 2 => swarm_hosts::rtt::echo(&args[1]).map_err(|e| format!("run: {e}")),
        Some("lead") => lead(&args[1..]),
        _ => Err("usage: swarm-zenoh-rtt echo ENDPOINT | lead --hosts E,.. --robots N --ticks T [--bytes B]".into()),
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.starts_with("run: ") => {
            eprintln!("swarm-zenoh-rtt: {}", &e[5..]);
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("swarm-zenoh-rtt: {e}");
            ExitCode::from(2)
        }
    }
}
