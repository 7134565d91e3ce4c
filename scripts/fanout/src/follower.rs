//! `swarm-fanout follow`: one follower. It opens the services the leader created, says it is
//! ready, then sleeps on its tick event (in a WaitSet, or with `per-sem` in the semaphore's
//! `blocking_wait`) and answers every tick with one reply, until the exit message (answered
//! with its CPU usage) or SIGINT/SIGTERM.

use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::signal::SignalHandler;
use swarm_transport::sys;

use crate::args::FollowArgs;
use crate::sys::{Usage, count_fds, set_sched};
use crate::wire::{ALL, BYE, KIND_EXIT, READY, REPLY_EVENT, Reply, SemSvc, Svc, Tick, Variant};
use crate::wire::{make_config, reply_service, sem, service_name};
use swarm_transport::semaphore;

/// A follower's ports but its tick listener; its services stay alive through them.
struct Ports {
    sub: Subscriber<Svc, Tick, ()>,
    publisher: Publisher<Svc, Reply, ()>,
    notifier: Notifier<Svc>,
}

impl Ports {
    /// The ports, and the tick listener on `ev_node` (`node` itself, or the `SemSvc` node of
    /// `per-sem`), created in the order they always were.
    fn open<S: Service>(node: &Node<Svc>, ev_node: &Node<S>, a: &FollowArgs) -> Result<(Ports, Listener<S>)> {
        let index = a.index;
        let variant: Variant = a.variant;
        // Opening needs no sizes: only what a builder call sets is verified against the existing
        // service (and must be <= what the creator chose). The payload type must match.
        let tick_svc = node
            .service_builder(&service_name(&variant.tick_service(index))?)
            .publish_subscribe::<Tick>()
            .open()
            .context("open tick service")?;
        let tick_ev = ev_node
            .service_builder(&service_name(&variant.tick_event(index))?)
            .event()
            .open()
            .context("open tick event")?;
        let reply_svc = node
            .service_builder(&service_name(&reply_service(a.reply_per, index))?)
            .publish_subscribe::<Reply>()
            .open()
            .context("open reply service")?;
        let reply_ev = node.service_builder(&service_name(REPLY_EVENT)?).event().open().context("open reply event")?;

        let port_name = sem(PortName::new(&format!("f{index}")), "port name")?;
        let sub = tick_svc.subscriber_builder().create().context("subscriber")?;
        // the name lets the leader find this listener in Notifier::for_each_listener (keyed)
        let listener = tick_ev.listener_builder().name(&port_name).create().context("listener")?;
        let publisher = reply_svc.publisher_builder().create().context("publisher")?;
        // with per-follower reply services the event id tells the leader whose reply to read
        let event_id = EventId::new(if a.reply_per { index } else { 0 });
        let notifier = reply_ev.notifier_builder().default_event_id(event_id).create().context("notifier")?;
        Ok((Ports { sub, publisher, notifier }, listener))
    }

    fn send(&self, reply: Reply) -> Result<()> {
        let sample = sem(self.publisher.loan_uninit(), "loan_uninit")?;
        sem(sample.write_payload(reply).send(), "send")?;
        sem(self.notifier.notify(), "notify")?;
        Ok(())
    }
}

struct FollowerState {
    index: u32,
    warmup: u64,
    fds: u32,
    exit: bool,
    measure_from: Option<Usage>,
    measured: u64,
    /// samples found only after a timeout (their notification never woke us)
    heals: u32,
}

impl FollowerState {
    fn reply(&self, tick: u64, data: [f64; 4]) -> Reply {
        Reply { tick, index: self.index, fds: self.fds, heals: self.heals, _pad: 0, data }
    }

    /// The reply to one message of the leader (after the exit message: `exit` is set).
    fn answer(&mut self, tick: &Tick) -> Reply {
        if tick.kind == KIND_EXIT {
            let u = self.measure_from.map(|from| Usage::now().since(from)).unwrap_or_default();
            self.exit = true;
            return self.reply(BYE, [u.cpu_us, u.nvcsw, u.nivcsw, self.measured as f64]);
        }
        if tick.tick == self.warmup + 1 {
            self.measure_from = Some(Usage::now());
        }
        if self.measure_from.is_some() {
            self.measured += 1;
        }
        if tick.tick == 2 {
            self.fds = count_fds();
        }
        let ok = tick.target == ALL || tick.target == self.index;
        self.reply(tick.tick, [tick.data[0], self.index as f64, 2.0 * tick.data[2], if ok { 1.0 } else { 0.0 }])
    }
}

/// Handle what is there: consume the notification(s) first, then the samples (a sample is
/// always sent before its notify, so nothing is missed in this order). Returns the samples read.
fn process(ports: &Ports, listener: &Listener<Svc>, st: &mut FollowerState) -> Result<usize> {
    sem(listener.try_wait(|_| {}), "listener.try_wait")?;
    answer(ports, st)
}

/// Answer every tick message there is (until the exit message); returns the samples read.
fn answer(ports: &Ports, st: &mut FollowerState) -> Result<usize> {
    let mut got = 0;
    while let Some(sample) = sem(ports.sub.receive(), "receive")? {
        let tick = *sample.payload();
        drop(sample); // give the chunk back before replying
        got += 1;
        ports.send(st.answer(&tick))?;
        if st.exit {
            break;
        }
    }
    Ok(got)
}

pub fn follow(a: FollowArgs) -> Result<()> {
    // first thing: never outlive the leader, and drop the descriptors inherited from it
    sys::die_with_parent(a.leader_pid).map_err(|e| anyhow!("leader: {e}"))?;
    sys::close_inherited_fds().map_err(|e| anyhow!(e))?;
    set_log_level_from_env_or(LogLevel::Warn);
    set_sched(a.sched)?;

    let config = make_config(&a.prefix, &a.root, a.scan)?;
    let node = NodeBuilder::new()
        .name(&sem(NodeName::new(&format!("f{}", a.index)), "node name")?)
        .config(&config)
        .create::<Svc>()
        .context("follower node")?;
    let index = a.index as u32;
    let ready = Reply { tick: READY, index, fds: 0, heals: 0, _pad: 0, data: [0.0; 4] };
    let mut st =
        FollowerState { index, warmup: a.warmup, fds: 0, exit: false, measure_from: None, measured: 0, heals: 0 };
    if a.variant.by_semaphore() {
        let sem_node = NodeBuilder::new()
            .name(&sem(NodeName::new(&semaphore::node_name(&format!("f{}", a.index))), "node name")?)
            .config(&config)
            .create::<SemSvc>()
            .context("follower semaphore node")?;
        let (ports, listener) = Ports::open(&node, &sem_node, &a)?;
        ports.send(Reply { fds: count_fds(), ..ready }).context("ready")?;
        return sleep_on_semaphore(&listener, &ports, &mut st);
    }
    let (ports, listener) = Ports::open(&node, &node, &a)?;

    let waitset = WaitSetBuilder::new().create::<Svc>().context("waitset")?;
    let guard = waitset.attach_notification(&listener).context("attach listener")?;

    ports.send(Reply { fds: count_fds(), ..ready }).context("ready")?;

    let heal = Duration::from_millis(a.heal_ms);
    loop {
        let mut woke = false;
        let mut err: Option<anyhow::Error> = None;
        let run = waitset.wait_and_process_once_with_timeout(
            |id: WaitSetAttachmentId<Svc>| {
                if id.has_event_from(&guard) {
                    woke = true;
                    if let Err(e) = process(&ports, &listener, &mut st) {
                        err = Some(e);
                        return CallbackProgression::Stop;
                    }
                    if st.exit {
                        return CallbackProgression::Stop;
                    }
                }
                CallbackProgression::Continue
            },
            heal,
        );
        if let Some(e) = err {
            return Err(e);
        }
        if st.exit {
            return Ok(());
        }
        match run {
            // SIGINT/SIGTERM (e.g. Ctrl-C on the whole process group): leave quietly and cleanly
            Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
            // AllEventsHandled (also after the timeout), or Interrupt = EINTR: any caught signal,
            // and also SIGSTOP+SIGCONT (freeze/thaw) or a ptrace attach make epoll_wait fail with
            // EINTR. Not a reason to stop; a real SIGINT/SIGTERM comes back as TerminationRequest.
            Ok(_) => {}
            Err(e) => return Err(anyhow!("waitset: {e:?}")),
        }
        if !woke {
            // Nothing woke us for `heal`. iceoryx2 0.10's listener can go deaf (its shared
            // notification state stuck at NOTIFIED with no datagram queued, so every notifier
            // skips the wake-up): try_wait() inside process() resets it. Count it if it mattered.
            let interrupted = matches!(run, Ok(WaitSetRunResult::Interrupt));
            if process(&ports, &listener, &mut st)? > 0 && !interrupted {
                st.heals += 1;
            }
            if st.exit {
                return Ok(());
            }
        }
    }
}

/// `per-sem`: sleep in `blocking_wait` (sem_wait, a futex: no descriptor to poll, so no WaitSet
/// and no timeout; `timed_wait` would spin, see `semaphore`), then answer what is there.
/// No heal pass is needed: the listener's wait first takes a notification state left at
/// NOTIFIED (the lost wake-up the WaitSet loop above heals) and returns at once, instead of
/// sleeping on a descriptor nobody will write to.
fn sleep_on_semaphore(listener: &Listener<SemSvc>, ports: &Ports, st: &mut FollowerState) -> Result<()> {
    loop {
        // What the WaitSet does before each wait (a lock and a swap, no system call); the first
        // call installs iceoryx2's SIGINT/SIGTERM handler, without which SIGTERM would end the
        // process on the spot and leave its nodes behind. A signal caught during the wait
        // interrupts sem_wait, one caught while answering is seen here before the next wait.
        if SignalHandler::termination_requested() {
            return Ok(());
        }
        match listener.blocking_wait(|_| {}) {
            // InterruptSignal: any caught signal (SIGSTOP+SIGCONT too); looked at above
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(anyhow!("listener.blocking_wait: {e:?}")),
        }
        answer(ports, st)?;
        if st.exit {
            return Ok(());
        }
    }
}
