//! `swarm-fanout host`: a host of `bench --hosts`. A Zenoh router (`swarm_hosts::rtt::Echo`)
//! hears the leader's host frames; the first one names how many followers this host has, and
//! they are started then. Each frame is one lockstep round: the tick to every follower, every
//! reply in, then the frame's answer (a command per robot) back, as a host's bridge answers
//! once its robots have. Ends when stdin closes: followers told to exit, namespace removed.

use anyhow::{Result, bail};
use iceoryx2::prelude::*;
use swarm_hosts::rtt::Echo;
use swarm_transport::sys;

use crate::args::HostArgs;
use crate::leader::{Rounds, run_one};

/// The most followers a host starts (a frame naming more is not believed).
const MOST: u64 = 20_000;

pub fn host(a: HostArgs) -> Result<()> {
    set_log_level_from_env_or(LogLevel::Warn);
    sys::raise_nofile(u64::MAX);
    let echo = Echo::listen(&a.endpoint)?;
    println!("listening on {}", a.endpoint);
    let Some(first) = echo.next() else {
        echo.close();
        return Ok(());
    };
    if first.robots == 0 || first.robots > MOST {
        echo.close();
        bail!("the first frame names {} robots: this host takes 1 to {MOST}", first.robots);
    }
    let run = a.run(first.robots as usize);
    let done = run_one(&run, Rounds::Frames { echo: &echo, first });
    echo.close();
    let r = done?;
    eprintln!(
        "swarm-fanout host: {} followers, {:.1} rounds/s, {} killed, {} files and {} shm objects left",
        run.n, r.ticks_per_s, r.killed, r.leftover_files, r.leftover_shm
    );
    Ok(())
}
