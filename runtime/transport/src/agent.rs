//! The agent loop: one robot's brain, any [`Behaviour`], behind its own
//! iceoryx2 ports. It sleeps on its sense event, acts on each sense message
//! and answers with a command. It knows its own topics and nothing of any
//! other robot.

use crate::{self as transport, CmdKind, CmdMsg, Namespace, SenseHeader, SenseKind, sys};
use iceoryx2::prelude::*;
use swarm_core::Neighbour;
use swarm_core::{Behaviour, Command};

/// Test-only ways to misbehave, so the runtime's defences can be checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Misbehave {
    /// Exit abruptly when this tick arrives.
    Crash(u64),
    /// Send NaN accelerations from this tick on.
    Nan(u64),
    /// Stop answering (but stay alive) from this tick on.
    Hang(u64),
}

impl Misbehave {
    /// Parses `crash@T`, `nan@T` or `hang@T`.
    pub fn parse(s: &str) -> Option<Misbehave> {
        let (kind, tick) = s.split_once('@')?;
        let tick = tick.parse().ok()?;
        match kind {
            "crash" => Some(Misbehave::Crash(tick)),
            "nan" => Some(Misbehave::Nan(tick)),
            "hang" => Some(Misbehave::Hang(tick)),
            _ => None,
        }
    }
}

/// How the agent was started.
#[derive(Clone, Debug)]
pub struct AgentArgs {
    /// What the robot is told (its behaviour's parameters; read by the
    /// behaviour's own binary).
    pub spec: std::path::PathBuf,
    /// `None`: a standby process, told its slot and heading on stdin.
    pub slot: Option<usize>,
    pub heading: f64,
    pub namespace: Namespace,
    pub parent: u32,
    pub misbehave: Option<Misbehave>,
}

type Svc = ipc::Service;

/// Longest sleep without looking at the sense topic (see `run`).
const IDLE: std::time::Duration = std::time::Duration::from_millis(200);

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e:?}")
}

/// What every agent process does first: drop descriptors it inherited and
/// die with the supervisor that started it.
pub fn prepare(args: &AgentArgs) -> Result<(), String> {
    sys::close_inherited_fds()?;
    sys::die_with_parent(args.parent)
}

/// Runs the robot until physics says stop, or its parent dies. `brain`
/// makes its behaviour once its initial heading interpretation is known
/// (at once, or when a standby process is given its slot).
pub fn run<B: Behaviour>(args: &AgentArgs, brain: impl FnOnce(f64) -> B) -> Result<(), String> {
    let config = args.namespace.config()?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("node"))?;
    let cmd_svc = node
        .service_builder(&transport::service(transport::CMD_TOPIC)?)
        .publish_subscribe::<CmdMsg>()
        .open()
        .map_err(err("open command topic"))?;
    let cmd_wake = node
        .service_builder(&transport::service(transport::CMD_WAKE)?)
        .event()
        .open()
        .map_err(err("open command event"))?;
    let publisher = cmd_svc.publisher_builder().create().map_err(err("publisher"))?;
    let notifier = cmd_wake.notifier_builder().create().map_err(err("notifier"))?;
    // A standby process is ready but for its slot: it sleeps on stdin until
    // the supervisor gives it one (a robot joining), or hangs up.
    let (slot, heading) = match args.slot {
        Some(slot) => (slot, args.heading),
        None => match activation(std::io::stdin().lock())? {
            Some(a) => a,
            None => return Ok(()),
        },
    };
    let mut brain = brain(heading);
    let sense_svc = node
        .service_builder(&transport::service(&transport::sense_topic(slot))?)
        .publish_subscribe::<[Neighbour]>()
        .user_header::<SenseHeader>()
        .open()
        .map_err(err("open sense topic"))?;
    let sense_wake = node
        .service_builder(&transport::service(&transport::sense_wake(slot))?)
        .event()
        .open()
        .map_err(err("open sense event"))?;
    let sub = sense_svc.subscriber_builder().create().map_err(err("subscriber"))?;
    let listener = sense_wake.listener_builder().create().map_err(err("listener"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("waitset"))?;
    let _guard = waitset.attach_notification(&listener).map_err(err("attach"))?;

    let slot = slot as u32;
    let send = |tick: u64, kind: CmdKind, woke_ns: u64, compute_ns: u64, command: Command| -> Result<(), String> {
        let sample = publisher.loan_uninit().map_err(err("loan"))?;
        let kind = kind.into();
        let msg = CmdMsg { tick, slot, kind, woke_ns, sent_ns: sys::monotonic_ns(), compute_ns, command };
        sample.write_payload(msg).send().map_err(err("send"))?;
        notifier.notify().map_err(err("notify"))?;
        Ok(())
    };
    send(0, CmdKind::Ready, 0, 0, Command::default())?;

    loop {
        // A bounded wait, then always drain: iceoryx2 0.10 can lose a wake-up
        // for good, and draining re-arms the listener.
        let result = waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, IDLE);
        // Consume the notification, then every sample (data is sent before the notify).
        listener.try_wait(|_| {}).map_err(err("listener"))?;
        // Only the newest sense counts: after a stall (a freeze, a missed
        // deadline) older ones are stale, and acting on each would integrate
        // the negotiation twice.
        let mut newest = None;
        while let Some(sample) = sub.receive().map_err(err("receive"))? {
            match SenseKind::try_from(sample.user_header().kind) {
                Ok(SenseKind::Stop) => return Ok(()),
                Ok(SenseKind::Tick) => newest = Some(sample),
                // Only physics publishes here; a kind it never sends is
                // nothing to act on.
                Err(_) => {}
            }
        }
        if let Some(sample) = newest {
            let woke = sys::monotonic_ns();
            let msg = sample.user_header();
            let sense = msg.sense(sample.payload());
            let before = sys::monotonic_ns();
            let mut command = brain.act(&sense);
            let compute = sys::monotonic_ns() - before;
            match args.misbehave {
                Some(Misbehave::Crash(t)) if msg.tick >= t => std::process::exit(101),
                Some(Misbehave::Hang(t)) if msg.tick >= t => continue,
                Some(Misbehave::Nan(t)) if msg.tick >= t => command.accel = [f64::NAN, f64::INFINITY],
                _ => {}
            }
            send(msg.tick, CmdKind::Tick, woke, compute, command)?;
        }
        match result {
            // A timeout, or SIGSTOP/SIGCONT (freeze) interrupting the wait: carry on.
            Ok(_) => continue,
            Err(e) => return Err(format!("waitset: {e:?}")),
        }
    }
}

/// Reads a standby process's activation, `SLOT HEADING_BITS_HEX`; `None`
/// when the supervisor hung up first.
pub fn activation(mut input: impl std::io::BufRead) -> Result<Option<(usize, f64)>, String> {
    let mut line = String::new();
    if input.read_line(&mut line).map_err(|e| format!("stdin: {e}"))? == 0 {
        return Ok(None);
    }
    let bad = || format!("standby: expected `SLOT HEADING_BITS`, got {:?}", line.trim());
    let mut it = line.split_whitespace();
    let slot = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
    let heading = it.next().and_then(|h| u64::from_str_radix(h, 16).ok()).map(f64::from_bits).ok_or_else(bad)?;
    Ok(Some((slot, heading)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activation_lines_parse() {
        let h = 0.25f64;
        let line = format!("17 {:x}\n", h.to_bits());
        assert_eq!(activation(line.as_bytes()).unwrap(), Some((17, 0.25)));
        assert_eq!(activation(&b""[..]).unwrap(), None);
        assert!(activation(&b"x y\n"[..]).is_err());
    }

    #[test]
    fn misbehaviour_flags_parse() {
        assert_eq!(Misbehave::parse("crash@30"), Some(Misbehave::Crash(30)));
        assert_eq!(Misbehave::parse("nan@0"), Some(Misbehave::Nan(0)));
        assert_eq!(Misbehave::parse("hang@5"), Some(Misbehave::Hang(5)));
        assert_eq!(Misbehave::parse("dance@5"), None);
        assert_eq!(Misbehave::parse("crash"), None);
    }
}
