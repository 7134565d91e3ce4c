//! `swarm-fanout`: the raw iceoryx2 fan-out baseline.
//!
//! One binary, two roles:
//!
//! * `swarm-fanout bench --n N[,N..] --ticks T [--prefix P] [--variant ...] [--json]` is the
//!   leader. For every N and variant it creates a private iceoryx2 namespace (unique
//!   `global.prefix`, own root path under /tmp), creates all services sized for N, spawns N
//!   followers (this same executable), waits until all are ready, then runs a lockstep loop:
//!   publish the tick message(s) + notify, sleep on a WaitSet until all N replies of that tick
//!   arrived, repeat. At the end it tells the followers to exit, collects their CPU usage,
//!   reaps them and removes every file and shared-memory object of the namespace.
//! * `swarm-fanout follow ...` is a follower (spawned by the leader, not meant for humans).
//! * `swarm-fanout clean --prefix P` removes leftovers (/dev/shm/P*, /tmp/P*/) of crashed runs.
//! * `swarm-fanout host ENDPOINT` is a host of `bench --hosts`: what `swarm run --hosts` does
//!   with the same wiring and nothing else. The leader fans out to the robots placed here and
//!   sends each host a frame a tick over Zenoh (a host frame's bytes); the host fans it out to
//!   its own followers and answers once every one replied (`host`).
//!
//! `--pace-ms MS` turns the lockstep loop into the realtime one: a tick every MS ms of wall time,
//! replies counted until the next tick is due, each follower's round trip measured (`rt_us`).
//!
//! Variants (how the leader reaches the followers):
//! * `shared`: one tick pub-sub service with N subscribers + one event service with N
//!   listeners; every follower receives the same sample.
//! * `per`: N pub-sub services (`sfo/sense/i`, 1 subscriber each) + N event services
//!   (`sfo/sense_ev/i`, 1 listener each): every follower gets its own message.
//! * `keyed`: N pub-sub services as in `per`, but one event service with N listeners; the
//!   leader wakes each follower with `Notifier::notify_single_listener(ListenerKey)`.
//! * `per-sem`: `per` with each event service of `semaphore::Service` (`ipc::Service` but for
//!   its event: a semaphore in shared memory, `sem_post` to wake, instead of a unix datagram
//!   socket, one `sendto` a wake). Leader and followers hold a second node of that type for
//!   these events alone; everything else is `per`'s. Asked for by name (`all` is the other
//!   three), to compare with `per` in one invocation: `--variant per,per-sem`.
//!
//! Replies: one shared reply pub-sub service (N publishers, 1 subscriber) + one shared reply
//! event service (N notifiers, 1 listener); with `--reply per` one reply service per follower
//! and the follower index as event id, so the leader reads exactly the subscribers that notified.
//!
//! Nobody busy-polls: every process sleeps in `WaitSet::wait_and_process_once_with_timeout`,
//! but a `per-sem` follower: a semaphore has no descriptor to poll, so it sleeps in
//! `Listener::blocking_wait` (sem_wait, a futex), without a timeout and without the heal below
//! (which that wait does not need, see `follower::sleep_on_semaphore`).
//! The timeouts only matter when something went wrong: iceoryx2 0.10 can lose a wake-up (a
//! listener's shared notification state sticks at NOTIFIED with no datagram queued, so every
//! later notify is skipped). After the timeout (leader 100 ms without progress, follower
//! `--heal-ms` idle) the process calls `Listener::try_wait`, which resets that state, and reads
//! its subscriber(s) anyway. The leader also re-notifies followers that have not answered.
//!
//! Modules: `args` (the command line), `wire` (messages, service names, config), `bench` (the
//! runs of one invocation), `leader` (one run: services, spawn, shutdown), `ticks` (the tick
//! loop), `host` (a host's rounds), `broadcast` (ticks out), `replies` (replies in), `follower`, `report` (figures, JSON,
//! table), `namespace` (clean-up), `semaphore` (the service type of `per-sem`'s events), `sys`
//! (the libc calls `swarm_transport::sys` does not have).
//! Exit codes: 0 ok, 1 a run failed, 2 bad command line.

use std::process::ExitCode;

use clap::Parser;

mod args;
mod bench;
mod broadcast;
mod follower;
mod host;
mod leader;
mod namespace;
mod replies;
mod report;
mod sys;
mod ticks;
mod wire;

use args::{Cli, Cmd};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let name = cli.command.name();
    let res = match cli.command {
        Cmd::Bench(a) => bench::bench(a),
        Cmd::Follow(a) => follower::follow(a),
        Cmd::Clean(a) => namespace::clean(a),
        Cmd::Host(a) => host::host(a),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-fanout {name}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
