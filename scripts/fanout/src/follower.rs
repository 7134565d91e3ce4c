//! `swarm-fanout follow`: one follower. It opens the services the leader created, says it is
//! ready, then sleeps on its tick event and answers every tick with one reply, until the exit
//! message (answered with its CPU usage) or SIGINT/SIGTERM.

use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use swarm_transport::sys;

use crate::args::FollowArgs;
use crate::sys::{Usage, count_fds, set_sched};
use crate::wire::{ALL, BYE, KIND_EXIT, READY, REPLY_EVENT, Reply, Svc, Tick, Variant};
use crate::wire::{make_config, reply_service, sem, service_name};

/// A follower's ports; its services stay alive through them.
struct Ports {
    sub: Subscriber<Svc, Tick, ()>,
    listener: Listener<Svc>,
    publisher: Publisher<Svc, Reply, ()>,
    notifier: Notifier<Svc>,
}

impl Ports {
    fn open(node: &Node<Svc>, a: &FollowArgs) -> Result<Ports> {
        let index = a.index;
        let variant: Variant = a.variant;
        // Opening needs no sizes: only what a builder call sets is verified against the existing
        // service (and must be <= what the creator chose). The payload type must match.
        let tick_svc = node
            .service_builder(&service_name(&variant.tick_service(index))?)
            .publish_subscribe::<Tick>()
            .open()
            .context("open tick service")?;
        let tick_ev = node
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
        Ok(Ports { sub, listener, publisher, notifier })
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
fn process(ports: &Ports, st: &mut FollowerState) -> Result<usize> {
    sem(ports.listener.try_wait(|_| {}), "listener.try_wait")?;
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
    let ports = Ports::open(&node, &a)?;

    let waitset = WaitSetBuilder::new().create::<Svc>().context("waitset")?;
    let guard = waitset.attach_notification(&ports.listener).context("attach listener")?;

    let index = a.index as u32;
    ports.send(Reply { tick: READY, index, fds: count_fds(), heals: 0, _pad: 0, data: [0.0; 4] }).context("ready")?;

    let mut st =
        FollowerState { index, warmup: a.warmup, fds: 0, exit: false, measure_from: None, measured: 0, heals: 0 };
    let heal = Duration::from_millis(a.heal_ms);
    loop {
        let mut woke = false;
        let mut err: Option<anyhow::Error> = None;
        let run = waitset.wait_and_process_once_with_timeout(
            |id: WaitSetAttachmentId<Svc>| {
                if id.has_event_from(&guard) {
                    woke = true;
                    if let Err(e) = process(&ports, &mut st) {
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
            if process(&ports, &mut st)? > 0 && !interrupted {
                st.heals += 1;
            }
            if st.exit {
                return Ok(());
            }
        }
    }
}
