//! `swarm-fanout bench`: every (N, repeat, variant) as one run with its own namespace, then a
//! table row per (variant, N) (its median run) or one JSON object with every run.

use anyhow::{Context, Result, bail};
use iceoryx2::prelude::*;
use swarm_transport::sys;

use crate::args::{BenchArgs, Run};
use crate::leader::{Rounds, run_one};
use crate::report::{self, Entry, Header, Row, RunResult};
use crate::sys::set_sched;
use swarm_hosts::rtt::{Leader, Per};

/// `run` with its robots placed over this machine and `hosts`, each sense in a host's frame
/// `sense` bytes (or the largest of 12 neighbours): its followers here are its share; the hosts'
/// round trips are in the result.
fn on_hosts(hosts: &[String], sense: Option<u64>, run: &mut Run) -> Result<RunResult> {
    let sense = sense.map_or(swarm_hosts::codec::max_sense_bytes(12), |b| b as usize);
    let mut leader = Leader::connect(hosts, run.n, sense, Per::Host)?;
    let remote = leader.placed;
    if remote >= run.n {
        bail!("{} robots over {} hosts leave none here", run.n, hosts.len());
    }
    run.n -= remote;
    let mut r = run_one(run, Rounds::Ticks(Some(&mut leader)))?;
    r.remote = remote;
    r.host_frame_bytes = leader.frame_bytes();
    r.host_rtt = leader.close();
    Ok(r)
}

pub fn bench(a: BenchArgs) -> Result<()> {
    let base = a.prefix.clone().unwrap_or_else(|| format!("sfo{}", std::process::id()));
    let variants = &a.variants.0;
    set_log_level_from_env_or(LogLevel::Warn);
    set_sched(a.leader_sched)?;
    // the leader holds several descriptors per follower: raise the soft limit to the hard one
    // (raise_nofile(0) changes nothing and reports the limit before)
    let (nofile_soft_before, _) = sys::raise_nofile(0);
    let (nofile_soft, _) = sys::raise_nofile(u64::MAX);

    if a.header && !a.json {
        println!("{}", report::row_header());
    }
    let mut all: Vec<(Run, usize, RunResult)> = Vec::new();
    let mut idx = 0usize;
    for &n in &a.ns {
        let mut group: Vec<(Run, usize, RunResult)> = Vec::new();
        for rep in 0..a.repeat {
            for &variant in variants {
                idx += 1;
                let mut run = a.run(&base, idx, n, variant);
                let r = if a.hosts.is_empty() {
                    run_one(&run, Rounds::Ticks(None))
                } else {
                    on_hosts(&a.hosts, a.sense_bytes, &mut run)
                };
                let r = r.with_context(|| format!("{} n={n}", variant.name()))?;
                if r.bad_replies > 0 {
                    bail!("{} n={n}: {} replies carried wrong payloads", variant.name(), r.bad_replies);
                }
                group.push((run, rep, r));
            }
        }
        for &variant in variants {
            let mut runs: Vec<&(Run, usize, RunResult)> = group.iter().filter(|g| g.0.variant == variant).collect();
            runs.sort_by(|x, y| x.2.ticks_per_s.total_cmp(&y.2.ticks_per_s));
            let (med, _, r) = runs[runs.len() / 2];
            let spread = (runs[0].2.ticks_per_s, runs[runs.len() - 1].2.ticks_per_s);
            if !a.json {
                let row =
                    Row { variant, reply_per: med.reply_per, n: med.n + r.remote, ticks: med.ticks, result: r, spread };
                println!("{}", report::row(&row));
            }
        }
        all.extend(group);
    }
    if a.json {
        let header = Header {
            prefix: &base,
            ticks: a.ticks,
            warmup: a.warmup,
            repeat: a.repeat,
            sched: a.sched.name(),
            leader_sched: a.leader_sched.name(),
            reply: a.reply.name(),
            nofile_soft_before,
            nofile_soft,
        };
        let entries: Vec<Entry> = all
            .iter()
            .map(|(run, rep, r)| Entry {
                variant: run.variant,
                n: run.n + r.remote,
                rep: *rep,
                pace: run.pace,
                result: r,
            })
            .collect();
        println!("{}", report::json(&header, &entries));
    }
    Ok(())
}
