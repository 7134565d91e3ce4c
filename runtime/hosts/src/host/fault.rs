//! A scenario's `host` faults, as the host carries them out: `kill` (the
//! daemon and every robot it runs die at once, as if the machine lost
//! power), `partition MS` (the run's link drops: senses and commands are
//! lost both ways for MS) and `delay MS` (each command waits MS before it
//! leaves the host, for MS... until a `delay 0`). Each is signed with the
//! host key over `WHAT RUN TAG SEQ` (TAG: the offer this bridge took) and
//! carried out only if its SEQ is above every one this bridge has seen (a
//! replay, or a fault signed for another host, is refused).

use super::bridge::Bridge;
use crate::protocol::{self, Fault};
use zenoh::Wait;
use zenoh::query::Query;

/// What a fault asks, parsed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HostFault {
    Kill,
    Partition(std::time::Duration),
    Delay(std::time::Duration),
}

pub fn parse(what: &str) -> Option<HostFault> {
    let mut it = what.split_whitespace();
    let kind = it.next()?;
    let ms = |v: Option<&str>| v.and_then(|v| v.parse::<u64>().ok()).filter(|&m| m <= 3_600_000);
    let f = match kind {
        "kill" => HostFault::Kill,
        "partition" => HostFault::Partition(std::time::Duration::from_millis(ms(it.next())?)),
        "delay" => HostFault::Delay(std::time::Duration::from_millis(ms(it.next())?)),
        _ => return None,
    };
    it.next().is_none().then_some(f)
}

/// A fault to carry out, and its number: signed with `key` for `run`, and
/// newer than the `last` one carried out.
fn accept(key: &swarm_transport::Secret, run: &str, tag: u64, last: u64, f: &Fault) -> Option<(HostFault, u64)> {
    let msg = protocol::fault_message(&f.what, run, tag, f.seq);
    (protocol::verify(key, msg.as_bytes(), &f.mac) && f.seq > last).then_some((parse(&f.what)?, f.seq))
}

pub fn apply(b: &mut Bridge, q: Query) {
    let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    let fault = protocol::parse::<Fault>(&bytes, "fault").ok();
    let Some((f, seq)) = fault.and_then(|f| accept(b.key(), b.run(), b.tag(), b.last_fault, &f)) else {
        b.reject();
        let _ = q.reply_err("not a new fault signed with this host's key").wait();
        return;
    };
    b.last_fault = seq;
    let _ = q.reply(q.key_expr().clone(), "ok").wait();
    match f {
        HostFault::Kill => {
            // The robots go first (their parent-death signal would follow
            // the daemon anyway), then the daemon, with no clean-up: what a
            // dead machine leaves is swept at its next start.
            for pid in b.slot_pids() {
                swarm_transport::sys::signal(pid, libc::SIGKILL);
            }
            swarm_transport::sys::signal(std::process::id(), libc::SIGKILL);
        }
        HostFault::Partition(d) => b.cut_for(d),
        HostFault::Delay(d) => b.delay(d),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_fault_is_carried_out_once_and_only_signed_for_its_run() {
        let key = swarm_transport::Secret::fresh().unwrap();
        let signed = |what: &str, run: &str, seq| Fault {
            what: what.into(),
            seq,
            mac: protocol::mac(&key, protocol::fault_message(what, run, 7, seq).as_bytes()),
        };
        let f = signed("partition 500", "r1", 3);
        assert_eq!(accept(&key, "r1", 7, 2, &f), Some((HostFault::Partition(Duration::from_millis(500)), 3)));
        assert_eq!(accept(&key, "r1", 7, 3, &f), None, "a replay of the last one");
        assert_eq!(accept(&key, "r2", 7, 0, &f), None, "another run's");
        assert_eq!(accept(&key, "r1", 8, 0, &f), None, "another host's, or an earlier daemon's");
        let other = swarm_transport::Secret::fresh().unwrap();
        assert_eq!(accept(&other, "r1", 7, 0, &f), None, "another key");
        let forged = Fault { seq: 9, ..f.clone() };
        assert_eq!(accept(&key, "r1", 7, 0, &forged), None, "its number changed");
        assert_eq!(accept(&key, "r1", 7, 0, &signed("reboot", "r1", 1)), None, "signed, not a fault");
    }

    #[test]
    fn faults_parse_and_junk_does_not() {
        assert_eq!(parse("kill"), Some(HostFault::Kill));
        assert_eq!(parse("partition 500"), Some(HostFault::Partition(Duration::from_millis(500))));
        assert_eq!(parse("delay 20"), Some(HostFault::Delay(Duration::from_millis(20))));
        for bad in ["", "kill 3", "partition", "partition -1", "delay 99999999999", "reboot"] {
            assert_eq!(parse(bad), None, "{bad}");
        }
    }
}
