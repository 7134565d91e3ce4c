//! One (variant, N) run of the leader: create the services sized for N, spawn N followers,
//! wait until they are ready, run the tick loop (`ticks`), tell them to exit, reap them and
//! remove the run's namespace.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::args::Run;
use crate::broadcast::{Broadcast, TickNotifiers, Wake};
use crate::namespace::{cleanup_dead_nodes, remove_namespace};
use crate::replies::{ReplyWaiter, Stalls};
use crate::report::{RunResult, ms};
use crate::ticks;
use crate::wire::{BYE, KIND_EXIT, READY, REPLY_EVENT, Reply, SemSvc, Svc, Tick, reply_service, sem, service_name};
use swarm_transport::semaphore;

/// What a run does once its followers are ready.
pub enum Rounds<'a> {
    /// `bench`'s measured ticks, and each tick's round trip to the hosts, if any.
    Ticks(Option<&'a mut swarm_hosts::rtt::Leader>),
    /// A host's: a round for `first` and each frame the echo hears after it.
    Frames { echo: &'a swarm_hosts::rtt::Echo, first: swarm_hosts::rtt::Heard },
}

/// One (variant, N) run: always reaps its children and removes its namespace, also on error.
pub fn run_one(run: &Run, rounds: Rounds) -> Result<RunResult> {
    let mut config = crate::wire::make_config(&run.prefix, &run.root, run.scan)?;
    // The reply subscriber keeps the connection of a publisher that left with unread samples in
    // an "expired connections" buffer of this size (default 128): at shutdown all N followers send
    // BYE and leave, so it must hold N, otherwise BYEs are dropped with a huge warning.
    config.defaults.publish_subscribe.subscriber_expired_connection_buffer = run.n.max(128);
    let mut children: Vec<Child> = Vec::with_capacity(run.n);
    let mut result = RunResult::default();

    let res = drive(run, &config, &mut children, &mut result, rounds);

    // error path: nobody got the exit message, kill what is left
    for c in children.iter_mut() {
        if matches!(c.try_wait(), Ok(None)) {
            let _ = c.kill();
            result.killed += 1;
        }
        let _ = c.wait();
    }
    let (files, shm) = remove_namespace(&run.prefix, &run.root);
    result.leftover_files = files;
    result.leftover_shm = shm;
    res.map(|_| result)
}

/// The leader's ports, each service sized for N (whoever creates a service fixes its limits).
struct Ports {
    pubs: Vec<Publisher<Svc, Tick, ()>>,
    notifiers: TickNotifiers,
    reply_subs: Vec<Subscriber<Svc, Reply, ()>>,
    reply_listener: Listener<Svc>,
}

/// The tick event services, each with the leader's notifier: on `node`'s service type, so the
/// same for the socket (`Svc`) and the semaphore (`SemSvc`) events.
fn tick_notifiers<S: Service>(node: &Node<S>, run: &Run) -> Result<Vec<Notifier<S>>> {
    let n = run.n;
    let event_services = if run.variant.per_follower_event() { n } else { 1 };
    let mut notifiers = Vec::with_capacity(event_services);
    for i in 0..event_services {
        let listeners = n / event_services;
        let ev = node
            .service_builder(&service_name(&run.variant.tick_event(i))?)
            .event()
            .max_notifiers(1)
            .max_listeners(listeners)
            .max_nodes(listeners + 1)
            .create()
            .context("create tick event")?;
        notifiers.push(ev.notifier_builder().create().context("tick notifier")?);
    }
    Ok(notifiers)
}

impl Ports {
    /// `sem_node`: the node the tick events are created on when the run wakes by semaphore.
    fn create(node: &Node<Svc>, sem_node: Option<&Node<SemSvc>>, run: &Run) -> Result<Ports> {
        let n = run.n;
        let data_services = if run.variant.per_follower_data() { n } else { 1 };
        let mut pubs = Vec::with_capacity(data_services);
        for i in 0..data_services {
            let subs = n / data_services; // N (shared) or 1
            let svc = node
                .service_builder(&service_name(&run.variant.tick_service(i))?)
                .publish_subscribe::<Tick>()
                .max_publishers(1)
                .max_subscribers(subs)
                .max_nodes(subs + 1)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(1)
                .history_size(0)
                .enable_safe_overflow(true) // never block on a dead/slow subscriber
                .create()
                .context("create tick service")?;
            pubs.push(svc.publisher_builder().max_loaned_samples(1).create().context("tick publisher")?);
        }
        let notifiers = match sem_node {
            Some(sem_node) => TickNotifiers::Semaphore(tick_notifiers(sem_node, run)?),
            None => TickNotifiers::Socket(tick_notifiers(node, run)?),
        };
        // replies: one service with N publishers (shared), or one per follower (--reply per)
        let reply_services = if run.reply_per { n } else { 1 };
        let mut reply_subs = Vec::with_capacity(reply_services);
        for i in 0..reply_services {
            let pubs_here = n / reply_services;
            let svc = node
                .service_builder(&service_name(&reply_service(run.reply_per, i))?)
                .publish_subscribe::<Reply>()
                .max_publishers(pubs_here)
                .max_subscribers(1)
                .max_nodes(pubs_here + 1)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(1)
                .history_size(0)
                .enable_safe_overflow(true)
                .create()
                .context("create reply service")?;
            reply_subs.push(svc.subscriber_builder().create().context("reply subscriber")?);
        }
        let reply_ev = node
            .service_builder(&service_name(REPLY_EVENT)?)
            .event()
            .max_notifiers(n)
            .max_listeners(1)
            .max_nodes(n + 1)
            // event ids are follower indexes with --reply per (the default maximum is 255)
            .event_id_max_value(n.max(255))
            .create()
            .context("create reply event")?;
        let reply_listener = reply_ev.listener_builder().create().context("reply listener")?;
        Ok(Ports { pubs, notifiers, reply_subs, reply_listener })
    }
}

/// Start the N followers: this same executable, `follow`.
fn spawn(run: &Run, children: &mut Vec<Child>) -> Result<()> {
    let exe = std::env::current_exe().context("current_exe")?;
    let leader_pid = std::process::id().to_string();
    let warmup = run.warmup.to_string();
    for i in 0..run.n {
        let child = Command::new(&exe)
            .arg("follow")
            .args(["--index", &i.to_string()])
            .args(["--warmup", &warmup])
            .args(["--variant", run.variant.name()])
            .args(["--prefix", &run.prefix])
            .args(["--root", &run.root])
            .args(["--leader-pid", &leader_pid])
            .args(["--sched", run.sched.name()])
            .args(["--heal-ms", &run.heal_ms.to_string()])
            .args(run.scan.then_some("--scan"))
            .args(run.reply_per.then_some("--reply-per"))
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("spawn follower {i}"))?;
        children.push(child);
    }
    Ok(())
}

/// Everything that needs the leader's node and ports; they are dropped when this returns.
fn drive(run: &Run, config: &Config, children: &mut Vec<Child>, out: &mut RunResult, rounds: Rounds) -> Result<()> {
    let node = NodeBuilder::new()
        .name(&sem(NodeName::new("leader"), "node name")?)
        .config(config)
        .create::<Svc>()
        .context("leader node")?;
    // per-sem: a second node, of the semaphore service type, for the tick events alone
    let sem_node = if run.variant.by_semaphore() {
        let name = sem(NodeName::new(&semaphore::node_name("leader")), "node name")?;
        Some(NodeBuilder::new().name(&name).config(config).create::<SemSvc>().context("leader semaphore node")?)
    } else {
        None
    };
    let Ports { pubs, notifiers, reply_subs, reply_listener } = Ports::create(&node, sem_node.as_ref(), run)?;

    let waitset = WaitSetBuilder::new().create::<Svc>().context("waitset")?;
    let guard = waitset.attach_notification(&reply_listener).context("attach reply listener")?;
    let waiter = ReplyWaiter {
        waitset: &waitset,
        guard: &guard,
        listener: &reply_listener,
        subs: &reply_subs,
        routed: run.reply_per,
    };

    let t_spawn = Instant::now();
    spawn(run, children)?;
    out.spawn_ms = ms(t_spawn.elapsed());
    let mut fds_ready = 0u32;
    let no_kick = |_: &[bool]| -> Result<u64> { Ok(0) };
    let everybody = vec![true; run.n];
    // startup waits are expected to stall: not counted
    let mut startup = Stalls::default();
    waiter.wait(READY, &everybody, Duration::from_secs(60), children, false, &mut startup, &no_kick, |r| {
        fds_ready = fds_ready.max(r.fds);
    })?;
    out.startup_ms = ms(t_spawn.elapsed());
    out.follower_fds_ready = fds_ready;

    let mut fan = Broadcast::new(pubs, Wake::new(run.variant, notifiers, run.n)?, run.n);
    let mut stalls = Stalls::default();
    match rounds {
        Rounds::Ticks(hosts) => ticks::run(run, config, &waiter, &mut fan, children, &mut stalls, out, hosts)?,
        Rounds::Frames { echo, first } => ticks::frames(echo, first, &waiter, &mut fan, children, &mut stalls, out)?,
    }
    shutdown(run, config, &waiter, &mut fan, children, &mut stalls, out)
}

/// Tell the followers to exit, collect their CPU usage, reap them.
fn shutdown(
    run: &Run,
    config: &Config,
    waiter: &ReplyWaiter,
    fan: &mut Broadcast,
    children: &mut [Child],
    stalls: &mut Stalls,
    out: &mut RunResult,
) -> Result<()> {
    let t_stop = Instant::now();
    fan.send_all(0, KIND_EXIT)?;
    let (mut cpu, mut preempt, mut byes, mut fheals) = (0.0, 0.0, 0usize, 0u64);
    let kick = |replied: &[bool]| fan.kick(replied);
    let bye = waiter.wait(BYE, &fan.alive, Duration::from_secs(10), children, true, stalls, &kick, |r| {
        if r.data[3] > 0.0 {
            cpu += r.data[0] / r.data[3];
            preempt += r.data[2] / r.data[3];
        }
        byes += 1;
        fheals += r.heals as u64;
    });
    if let Err(e) = bye {
        eprintln!("warning: {e:#}");
    }
    out.byes = byes;
    out.follower_heals = fheals;
    (out.short_deliveries, out.short_notifies) = fan.short;
    out.stall_slices = stalls.slices;
    out.found_without_wakeup = stalls.found_without_wakeup;
    out.kicks = stalls.kicks;
    if byes > 0 {
        out.follower_cpu_us = cpu / byes as f64;
        out.follower_preempt = preempt / byes as f64;
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for (i, c) in children.iter_mut().enumerate() {
        // the followers are on their way out; a short sleep-poll per child is fine here
        loop {
            match c.try_wait()? {
                Some(status) => {
                    if !status.success() && fan.alive[i] {
                        eprintln!("follower {} exited with {status}", c.id());
                    }
                    break;
                }
                None if Instant::now() >= deadline => {
                    let _ = c.kill();
                    let _ = c.wait();
                    out.killed += 1;
                    break;
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }
    out.shutdown_ms = ms(t_stop.elapsed());
    if out.killed > 0 {
        // killed followers left dead nodes behind: remove their stale resources
        out.dead_nodes_cleaned += cleanup_dead_nodes(config, run.variant.by_semaphore()).1;
    }
    Ok(())
}
