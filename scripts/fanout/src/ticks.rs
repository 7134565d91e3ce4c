//! The measured tick loop: lockstep (tick k+1 once every reply to tick k is in), or paced on
//! the wall clock (`--pace-ms`: what `swarm run --mode realtime` does). Warm-up ticks first,
//! unmeasured; `--kill-at` SIGKILLs follower 0 on the way, as the supervisor's `kill` does.

use std::process::Child;
use std::time::{Duration, Instant};

use anyhow::Result;
use iceoryx2::prelude::*;
use swarm_core::latency::Durations;

use crate::args::Run;
use crate::broadcast::Broadcast;
use crate::namespace::cleanup_dead_nodes;
use crate::replies::{ReplyWaiter, Stalls};
use crate::report::{RunResult, TickTimes, ms};
use crate::sys::{Usage, count_fds};
use crate::wire::{KIND_TICK, Reply, Svc};
use swarm_hosts::rtt::{Echo, Heard};

/// How long the first tick waits for the hosts: each starts its followers on its first frame.
const HOSTS_START: Duration = Duration::from_secs(120);

/// What the ticks measured, beyond what goes straight into `RunResult`.
#[derive(Default)]
struct Tally {
    tick: TickTimes,
    /// paced: per-follower round trips, ns
    rt: Durations,
    /// paced: tick start against its schedule, ns
    jitter: Durations,
    bad: u64,
    fds_max: u32,
    /// paced: the replies read by one pump
    batch: Vec<Reply>,
}

/// Run the warm-up and measured ticks; fills the rate, latency and CPU figures of `out`.
/// With `hosts`, each lockstep tick's frames go to the hosts first, then the fan-out here,
/// and the tick ends once both answered (the first tick waits for the hosts' followers to
/// start).
#[allow(clippy::too_many_arguments)]
pub fn run(
    run: &Run,
    config: &Config,
    waiter: &ReplyWaiter<'_, '_, '_>,
    fan: &mut Broadcast,
    children: &mut [Child],
    stalls: &mut Stalls,
    out: &mut RunResult,
    mut hosts: Option<&mut swarm_hosts::rtt::Leader>,
) -> Result<()> {
    let mut tally = Tally { batch: Vec::with_capacity(run.n), ..Default::default() };
    let mut t_measure = Instant::now();
    let mut u_measure = Usage::now();
    let t_start = Instant::now();
    for k in 1..=(run.warmup + run.ticks) as u64 {
        if k == run.warmup as u64 + 1 {
            out.leader_fds = count_fds();
            t_measure = Instant::now();
            u_measure = Usage::now();
        }
        if run.kill_at == Some(k) {
            kill_first(config, run.variant.by_semaphore(), fan, children, out)?;
        }
        let measuring = k > run.warmup as u64;
        match run.pace {
            Some(pace) => paced(k, Schedule { start: t_start, pace }, measuring, waiter, fan, &mut tally, out)?,
            None => {
                let t0 = Instant::now();
                if let Some(h) = hosts.as_deref_mut() {
                    h.send(k)?;
                }
                fan.send_all(k, KIND_TICK)?;
                let kick = |replied: &[bool]| fan.kick(replied);
                waiter.wait(k, &fan.alive, Duration::from_secs(10), children, false, stalls, &kick, |r| {
                    if !r.answers(k) {
                        tally.bad += 1;
                    }
                    tally.fds_max = tally.fds_max.max(r.fds);
                })?;
                if let Some(h) = hosts.as_deref_mut() {
                    h.wait(k, if k == 1 { HOSTS_START } else { Duration::from_secs(10) })?;
                }
                if measuring {
                    tally.tick.record(t0.elapsed());
                }
            }
        }
    }
    out.rt = tally.rt.stats();
    out.jitter = tally.jitter.stats();
    let total = t_measure.elapsed();
    let lu = Usage::now().since(u_measure);
    let t = run.ticks as f64;
    out.ticks_per_s = t / total.as_secs_f64();
    out.leader_cpu_us = lu.cpu_us / t;
    out.leader_wakes = lu.nvcsw / t;
    out.bad_replies = tally.bad;
    out.follower_fds = tally.fds_max;
    out.tick = tally.tick.stats();
    out.mean_us = tally.tick.mean_us();
    Ok(())
}

/// What the supervisor does on `kill`: SIGKILL, waitpid, then remove the dead node's stale
/// resources (its ports stay registered in the services until then).
/// `semaphores`: the run's tick events are `SemSvc`'s (see `namespace::cleanup_dead_nodes`).
fn kill_first(
    config: &Config,
    semaphores: bool,
    fan: &mut Broadcast,
    children: &mut [Child],
    out: &mut RunResult,
) -> Result<()> {
    let t = Instant::now();
    children[0].kill()?;
    children[0].wait()?;
    fan.alive[0] = false;
    out.kill_reap_ms = ms(t.elapsed());
    // a listing pass alone, to see what Node::list costs at this N
    let tl = Instant::now();
    let mut listed = 0u64;
    let _ = Node::<Svc>::list(config, |_| {
        listed += 1;
        CallbackProgression::Continue
    });
    out.kill_list_ms = ms(tl.elapsed());
    out.kill_listed_nodes = listed;
    let (found, cleaned) = cleanup_dead_nodes(config, semaphores);
    out.kill_dead_found = found;
    out.dead_nodes_cleaned += cleaned;
    out.kill_cleanup_ms = ms(t.elapsed());
    Ok(())
}

/// The wall-clock schedule of paced ticks: tick k is due at `start + (k-1)·pace`.
#[derive(Clone, Copy)]
struct Schedule {
    start: Instant,
    pace: Duration,
}

impl Schedule {
    fn due(self, k: u64) -> Instant {
        self.start + self.pace.mul_f64((k - 1) as f64)
    }
}

/// One paced tick k: it starts when due (at once when behind), its replies count until the
/// next tick is due, later ones are late.
fn paced(
    k: u64,
    schedule: Schedule,
    measuring: bool,
    waiter: &ReplyWaiter<'_, '_, '_>,
    fan: &mut Broadcast,
    tally: &mut Tally,
    out: &mut RunResult,
) -> Result<()> {
    let scheduled = schedule.due(k);
    let deadline = scheduled + schedule.pace;
    let now = Instant::now();
    if now < scheduled {
        std::thread::sleep(scheduled - now);
    }
    let t0 = Instant::now();
    if measuring {
        tally.jitter.record(t0.saturating_duration_since(scheduled).as_nanos() as u64);
    }
    fan.send_all(k, KIND_TICK)?;
    let n = fan.alive.len();
    let mut answered: Vec<bool> = fan.alive.iter().map(|a| !a).collect();
    let mut pending = answered.iter().filter(|a| !**a).count();
    // Read the replies at least once per tick, even when sending alone took past the
    // deadline (as physics does): what is there by then counts as on time.
    let mut drained = false;
    loop {
        let now = Instant::now();
        let done = pending == 0 || now >= deadline;
        if done && drained {
            break;
        }
        drained = true;
        // bounded sleeps, then drain whatever is there: a lost wake-up costs at most 20 ms
        let slice = if done { Duration::ZERO } else { (deadline - now).min(Duration::from_millis(20)) };
        waiter.pump(slice, &mut tally.batch)?;
        let received = Instant::now();
        for r in &tally.batch {
            let i = r.index as usize;
            if r.tick == k && i < n && !answered[i] {
                answered[i] = true;
                pending -= 1;
                if !r.answers(k) {
                    tally.bad += 1;
                }
                tally.fds_max = tally.fds_max.max(r.fds);
                if measuring {
                    tally.rt.record(received.saturating_duration_since(fan.sent[i]).as_nanos() as u64);
                }
            } else if r.tick < k && measuring {
                out.late_replies += 1;
            }
        }
    }
    if measuring && pending > 0 && std::env::var_os("SFO_DEBUG").is_some() {
        let who: Vec<usize> = (0..n).filter(|&i| !answered[i]).collect();
        eprintln!("tick {k}: missed {who:?} at {:?}", t0.duration_since(schedule.start));
    }
    if measuring {
        out.missed_replies += pending as u64;
        tally.tick.record(t0.elapsed());
    }
    Ok(())
}

/// A host's rounds (`swarm-fanout host`): one for `first` and for every frame after it, until
/// the echo hears no more; each is tick `frame.tick` to every follower, then the frame's answer.
pub fn frames(
    echo: &Echo,
    first: Heard,
    waiter: &ReplyWaiter<'_, '_, '_>,
    fan: &mut Broadcast,
    children: &mut [Child],
    stalls: &mut Stalls,
    out: &mut RunResult,
) -> Result<()> {
    let started = Instant::now();
    let mut rounds = 0u64;
    let mut frame = first;
    loop {
        let k = frame.tick;
        fan.send_all(k, KIND_TICK)?;
        let kick = |replied: &[bool]| fan.kick(replied);
        waiter.wait(k, &fan.alive, Duration::from_secs(10), children, false, stalls, &kick, |_| {})?;
        echo.answer(&frame)?;
        rounds += 1;
        match echo.next() {
            Some(next) => frame = next,
            None => break,
        }
    }
    out.ticks_per_s = rounds as f64 / started.elapsed().as_secs_f64().max(1e-9);
    Ok(())
}
