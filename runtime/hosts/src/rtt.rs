//! The raw Zenoh round trip the hosts benchmark (`scripts/hosts-bench.py`)
//! measures a run's network hops against: what Zenoh alone costs to carry
//! one sense-sized frame to each remote robot's host and a command-sized one
//! back, per
//! lockstep tick, with nothing else in the way (no relay, no iceoryx2, no
//! robot). Placed as a run places robots ([`crate::client::place`]): the
//! robots "here" send nothing. Echoes are routers, as `swarm host` is; the
//! leader is a client of each, as a relay is (but one session per host,
//! where a run has one per robot: the best case).

use crate::{SessionError, ZenohError, zenoh_err};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_core::latency::{Durations, HopStats};
use zenoh::Wait;

/// A frame's first 16 bytes: its slot and tick, little-endian.
fn stamp(frame: &mut [u8], slot: u64, tick: u64) {
    frame[..8].copy_from_slice(&slot.to_le_bytes());
    frame[8..16].copy_from_slice(&tick.to_le_bytes());
}

fn read_stamp(frame: &[u8]) -> Option<(u64, u64)> {
    let slot = u64::from_le_bytes(frame.get(..8)?.try_into().ok()?);
    let tick = u64::from_le_bytes(frame.get(8..16)?.try_into().ok()?);
    Some((slot, tick))
}

/// Why an echo ended early ([`echo`]).
#[derive(Debug, thiserror::Error)]
pub enum EchoError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("stdin: {0}")]
    Stdin(std::io::Error),
}

/// Why the leader did not measure ([`lead`]).
#[derive(Debug, thiserror::Error)]
pub enum LeadError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("tick {0}: no echo in 10 s")]
    NoEcho(u64),
}

/// Echoes every `rtt/<slot>/sense` frame back on `rtt/<slot>/cmd` until
/// its stdin closes. Says `listening on ENDPOINT` once it does.
pub fn echo(listen: &str) -> Result<(), EchoError> {
    let session = std::sync::Arc::new(crate::open_router(&[listen.to_string()], &[])?);
    let out = session.clone();
    let _sub = session
        .declare_subscriber("rtt/*/sense")
        .callback(move |s| {
            // Answered as a host answers a sense: with a command-sized frame.
            let key = s.key_expr().as_str().replace("/sense", "/cmd");
            let mut reply = vec![0u8; crate::codec::CMD_BYTES.max(16)];
            let sense = s.payload().to_bytes();
            let n = sense.len().min(16);
            reply[..n].copy_from_slice(&sense[..n]);
            let _ = out.put(key, reply).express(true).congestion_control(zenoh::qos::CongestionControl::Block).wait();
        })
        .wait()
        .map_err(zenoh_err("echo subscriber"))?;
    println!("listening on {listen}");
    let mut sink = String::new();
    while std::io::stdin().read_line(&mut sink).map_err(EchoError::Stdin)? > 0 {}
    Ok(())
}

/// What the leader measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RttFigures {
    pub robots: usize,
    pub hosts: usize,
    /// Robots whose frames crossed the network (the rest are "here").
    pub remote: usize,
    pub frame_bytes: usize,
    pub ticks: u64,
    pub ticks_per_s: f64,
    /// Each frame: sent -> its echo back, µs.
    pub rtt_us: HopStats,
}

/// `ticks` lockstep ticks: a frame of `bytes` to every remote robot's
/// host, then wait for every echo.
pub fn lead(hosts: &[String], robots: usize, ticks: u64, bytes: usize) -> Result<RttFigures, LeadError> {
    let (tx, rx) = mpsc::channel::<(u64, u64, Instant)>();
    let mut sessions = Vec::new();
    let mut subs = Vec::new();
    for h in hosts {
        let s = crate::open_client(h)?;
        let tx = tx.clone();
        subs.push(
            s.declare_subscriber("rtt/*/cmd")
                .callback(move |sample| {
                    if let Some((slot, tick)) = read_stamp(&sample.payload().to_bytes()) {
                        let _ = tx.send((slot, tick, Instant::now()));
                    }
                })
                .wait()
                .map_err(zenoh_err("echo subscriber"))?,
        );
        sessions.push(s);
    }
    let remote: Vec<(usize, usize)> =
        (0..robots).filter_map(|s| crate::client::place(s, hosts.len()).map(|k| (s, k))).collect();
    let publishers = remote
        .iter()
        .map(|&(s, k)| {
            sessions[k]
                .declare_publisher(format!("rtt/{s}/sense"))
                .express(true)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(zenoh_err("sense publisher"))
        })
        .collect::<Result<Vec<_>, ZenohError>>()?;
    // Every echo's route is in place before the clock starts.
    std::thread::sleep(Duration::from_millis(500));
    let mut frame = vec![0u8; bytes.max(16)];
    let mut sent_at = vec![Instant::now(); robots];
    let mut rtt = Durations::default();
    let started = Instant::now();
    for tick in 0..ticks {
        for (p, &(s, _)) in publishers.iter().zip(&remote) {
            stamp(&mut frame, s as u64, tick);
            sent_at[s] = Instant::now();
            p.put(frame.clone()).wait().map_err(zenoh_err("send"))?;
        }
        let mut got = 0;
        while got < remote.len() {
            let (slot, t, at) = rx.recv_timeout(Duration::from_secs(10)).map_err(|_| LeadError::NoEcho(tick))?;
            if t == tick && (slot as usize) < robots {
                rtt.record(at.duration_since(sent_at[slot as usize]).as_nanos() as u64);
                got += 1;
            }
        }
    }
    let took = started.elapsed().as_secs_f64();
    drop(publishers);
    drop(subs);
    for s in sessions {
        let _ = s.close().wait();
    }
    Ok(RttFigures {
        robots,
        hosts: hosts.len(),
        remote: remote.len(),
        frame_bytes: frame.len(),
        ticks,
        ticks_per_s: ticks as f64 / took.max(1e-9),
        rtt_us: rtt.stats(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_reads_back_and_a_short_frame_does_not() {
        let mut f = vec![0u8; 40];
        stamp(&mut f, 7, 123);
        assert_eq!(read_stamp(&f), Some((7, 123)));
        assert_eq!(read_stamp(&f[..15]), None);
    }
}
