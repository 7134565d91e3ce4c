//! The frame's unit tests: what opens, what is refused and why.

use super::*;
use swarm_core::message::{Command, Payload};

fn key(run: &str) -> FrameKey {
    FrameKey::new(&Secret::from_hex("00112233445566778899aabbccddeeff").unwrap(), run, 7)
}

fn header(tick: u64) -> SenseHeader {
    SenseHeader { tick, time: 0.1 + 0.2, dt: 0.01, robots: 3, position: [1.0 / 3.0, -2.5], ..Default::default() }
}

fn neighbour(x: f64) -> Neighbour {
    Neighbour { position: [x, -x], velocity: [0.5, f64::MIN_POSITIVE], payload: Payload([x; 12]), kind: 1, _pad: 0 }
}

fn command(tick: u64) -> CmdFrame {
    CmdFrame {
        tick,
        kind: 0,
        command: Command { accel: [0.1, -0.7], payload: Payload([2.0; 12]), kind: 7, _pad: 0 },
        compute_ns: 10,
        residence_ns: 20,
        since_woke_ns: 30,
    }
}

fn senses(tick: u64) -> Vec<u8> {
    let mut s = Sealer::new(key("r1"), Direction::ToHost, 1);
    s.begin(tick);
    s.sense(4, &header(tick), &[neighbour(1.0), neighbour(2.0)]);
    s.sense(9, &header(tick), &[]);
    s.seal()
}

fn to_host() -> Opener {
    Opener::new(key("r1"), Direction::ToHost, 1, 10, 48)
}

fn here(slot: usize) -> bool {
    slot < 10
}

#[test]
fn a_sealed_frame_opens_to_the_senses_written_bit_for_bit() {
    let mut out = Opened::default();
    to_host().open(&senses(5), here, &mut out).unwrap();
    assert_eq!((out.tick, out.seq), (5, 1));
    assert_eq!(out.senses.len(), 2);
    let (slot, h, range) = out.senses[0].clone();
    assert_eq!((slot, h.tick, h.time.to_bits(), h.position), (4, 5, (0.1f64 + 0.2).to_bits(), [1.0 / 3.0, -2.5]));
    assert_eq!(out.neighbours[range], [neighbour(1.0), neighbour(2.0)]);
    assert_eq!((out.senses[1].0, out.senses[1].2.len()), (9, 0));
}

#[test]
fn commands_ready_and_gone_cross_to_physics() {
    let mut s = Sealer::new(key("r1"), Direction::ToPhysics, 1);
    s.begin(3);
    s.ready(2);
    s.command(2, &command(3));
    s.gone(8);
    assert_eq!(s.items(), 3);
    let bytes = s.seal();
    let mut out = Opened::default();
    Opener::new(key("r1"), Direction::ToPhysics, 1, 10, 48).open(&bytes, here, &mut out).unwrap();
    assert_eq!(out.commands, [(2, command(3))]);
    assert_eq!((out.ready.as_slice(), out.gone.as_slice()), (&[2][..], &[8][..]));
}

#[test]
fn orders_cross_to_the_host_with_their_headings_bit_for_bit() {
    let mut s = Sealer::new(key("r1"), Direction::ToHost, 1);
    s.begin(3);
    let orders = [
        (1, HostOrder::Start { heading: 0.1 + 0.2 }),
        (2, HostOrder::Restart { heading: -f64::MIN_POSITIVE }),
        (3, HostOrder::Kill),
        (4, HostOrder::Stop),
        (5, HostOrder::Freeze),
        (6, HostOrder::Thaw),
    ];
    for (slot, o) in orders {
        s.order(slot, o);
    }
    s.sense(1, &header(3), &[]);
    let bytes = s.seal();
    let mut out = Opened::default();
    to_host().open(&bytes, here, &mut out).unwrap();
    assert_eq!(out.orders, orders);
    assert_eq!(out.senses.len(), 1, "a sense beside an order of the same slot");
    // A heading that is no number is refused.
    s.begin(4);
    s.order(1, HostOrder::Start { heading: f64::NAN });
    let bad = s.seal();
    let mut o = to_host();
    assert_eq!(o.open(&bad, here, &mut out), Err(HostFrameError::Heading { index: 0 }));
    // An order is not something the host may send back.
    let mut back = Sealer::new(key("r1"), Direction::ToPhysics, 1);
    back.begin(3);
    back.frozen(2);
    let up = back.seal();
    let mut physics = Opener::new(key("r1"), Direction::ToPhysics, 1, 10, 48);
    physics.open(&up, here, &mut out).unwrap();
    assert_eq!(out.frozen, [2]);
}

#[test]
fn a_flipped_bit_anywhere_breaks_the_seal() {
    let bytes = senses(5);
    for at in 0..bytes.len() {
        let mut bad = bytes.clone();
        bad[at] ^= 0x10;
        assert_eq!(to_host().open(&bad, here, &mut Opened::default()), Err(HostFrameError::Seal), "byte {at}");
    }
}

#[test]
fn a_frame_sealed_for_another_run_or_host_key_is_refused() {
    let mut s = Sealer::new(key("r2"), Direction::ToHost, 1);
    s.begin(5);
    let bytes = s.seal();
    assert_eq!(to_host().open(&bytes, here, &mut Opened::default()), Err(HostFrameError::Seal));
}

#[test]
fn a_replayed_frame_is_refused_and_the_next_one_opens() {
    let mut s = Sealer::new(key("r1"), Direction::ToHost, 1);
    let mut o = to_host();
    let mut out = Opened::default();
    s.begin(1);
    let first = s.seal();
    o.open(&first, here, &mut out).unwrap();
    assert_eq!(o.open(&first, here, &mut out), Err(HostFrameError::Replay { got: 1, last: 1 }));
    s.begin(2);
    o.open(&s.seal(), here, &mut out).unwrap();
    assert_eq!((out.tick, out.seq), (2, 2));
}

#[test]
fn a_frame_that_goes_the_other_way_or_names_another_host_is_refused() {
    let mut back = Opener::new(key("r1"), Direction::ToPhysics, 1, 10, 48);
    assert_eq!(back.open(&senses(5), here, &mut Opened::default()), Err(HostFrameError::Direction));
    let mut other = Opener::new(key("r1"), Direction::ToHost, 2, 10, 48);
    assert_eq!(other.open(&senses(5), here, &mut Opened::default()), Err(HostFrameError::Host { got: 1, want: 2 }));
}

#[test]
fn a_slot_not_placed_here_or_twice_is_refused() {
    let only_four = |slot| slot == 4;
    let err = to_host().open(&senses(5), only_four, &mut Opened::default());
    assert_eq!(err, Err(HostFrameError::NotPlaced { index: 1, slot: 9 }));
    let mut s = Sealer::new(key("r1"), Direction::ToHost, 1);
    s.begin(5);
    s.sense(4, &header(5), &[]);
    s.sense(4, &header(5), &[]);
    let twice = s.seal();
    assert_eq!(
        to_host().open(&twice, here, &mut Opened::default()),
        Err(HostFrameError::Duplicate { index: 1, slot: 4 })
    );
}

#[test]
fn frames_past_the_hosts_bound_or_shorter_than_a_header_are_refused() {
    let mut small = Opener::new(key("r1"), Direction::ToHost, 1, 1, 1);
    let big = senses(5);
    assert!(big.len() > small.max_bytes());
    assert_eq!(
        small.open(&big, here, &mut Opened::default()),
        Err(HostFrameError::TooLong { got: big.len(), most: small.max_bytes() })
    );
    assert_eq!(to_host().open(&big[..20], here, &mut Opened::default()), Err(HostFrameError::TooShort(20)));
}

/// `bytes`' body changed by `edit` and sealed again under the run's key:
/// what a peer of another build (or a buggy one) would send.
fn resealed(bytes: &[u8], edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut body = bytes[..bytes.len() - SEAL_BYTES].to_vec();
    edit(&mut body);
    let seal = key("r1").seal(&body);
    body.extend_from_slice(&seal);
    body
}

/// A message that several of the host's robots hear is in the frame's
/// table once, and opens into each robot's neighbours bit for bit.
#[test]
fn a_message_several_senses_name_crosses_once_and_opens_into_each() {
    let mut s = Sealer::new(key("r1"), Direction::ToHost, 1);
    s.begin(5);
    let (a, b) = ([neighbour(1.0), neighbour(2.0)], [neighbour(2.0), neighbour(3.0), neighbour(1.0)]);
    s.sense(4, &header(5), &a);
    s.sense(9, &header(5), &b);
    let bytes = s.seal();
    assert_eq!(u32::from_le_bytes(bytes[32..36].try_into().unwrap()), 3, "three distinct messages");
    let mut out = Opened::default();
    to_host().open(&bytes, here, &mut out).unwrap();
    assert_eq!(out.neighbours[out.senses[0].2.clone()], a);
    assert_eq!(out.neighbours[out.senses[1].2.clone()], b);
    // The next frame has a table of its own.
    s.begin(6);
    s.sense(4, &header(6), &[neighbour(3.0)]);
    let next = s.seal();
    to_host().open(&next, here, &mut out).unwrap();
    assert_eq!(out.neighbours, [neighbour(3.0)]);
}

/// A frame of the layout before the table (`SWH2`), before kinds
/// (`SWH3`) or before whole messages in the table (`SWH4`), sealed under
/// the right key, is refused by its magic.
#[test]
fn a_frame_of_an_older_version_is_refused() {
    for version in [b"SWH2", b"SWH3", b"SWH4"] {
        let old = resealed(&senses(5), |b| b[..4].copy_from_slice(version));
        let magic = u32::from_le_bytes(*version);
        assert_eq!(to_host().open(&old, here, &mut Opened::default()), Err(HostFrameError::Magic(magic)));
    }
}

/// A table longer than the frame, larger than the host's bound, one in
/// a frame to physics, or a neighbour naming a message past the
/// table's end: refused, each by name.
#[test]
fn a_table_that_does_not_fit_or_an_index_past_it_is_refused() {
    let set_messages = |n: u32| move |b: &mut Vec<u8>| b[32..36].copy_from_slice(&n.to_le_bytes());
    let mut out = Opened::default();
    let good = senses(5);
    let long = resealed(&good, set_messages(40));
    assert_eq!(to_host().open(&long, here, &mut out), Err(HostFrameError::Table { messages: 40 }));
    let most = 10 * 48;
    let over = resealed(&good, set_messages(most as u32 + 1));
    assert_eq!(to_host().open(&over, here, &mut out), Err(HostFrameError::Messages { got: most + 1, most }));
    let huge = resealed(&good, set_messages(u32::MAX));
    assert!(matches!(to_host().open(&huge, here, &mut out), Err(HostFrameError::Messages { .. })));
    // One message fewer: the last one's bytes become the items' trailing bytes.
    let fewer = resealed(&good, set_messages(1));
    assert!(to_host().open(&fewer, here, &mut out).is_err());
    // The first sense's second neighbour names message 7 of 2.
    let at = HEAD_BYTES + ITEM_HEAD_BYTES + codec::SENSE_HEAD_BYTES + 2 * codec::NEIGHBOUR_BYTES - 4;
    let past = resealed(&good, |b| b[at..at + 4].copy_from_slice(&7u32.to_le_bytes()));
    let source = FrameError::Message { index: 7, len: 2 };
    assert_eq!(to_host().open(&past, here, &mut out), Err(HostFrameError::Item { index: 0, source }));
    let mut back = Sealer::new(key("r1"), Direction::ToPhysics, 1);
    back.begin(3);
    back.ready(2);
    let up = resealed(&back.seal(), |b| {
        b[32..36].copy_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&[0; MESSAGE_BYTES]);
    });
    let mut physics = Opener::new(key("r1"), Direction::ToPhysics, 1, 10, 48);
    assert_eq!(physics.open(&up, here, &mut out), Err(HostFrameError::Messages { got: 1, most: 0 }));
}

/// Whatever a holder of the key seals, opening it returns, never panics:
/// item counts, lengths and kinds that lie are refused.
#[test]
fn sealed_garbage_is_refused_without_a_panic() {
    let k = key("r1");
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let good = senses(5);
    for round in 0..2000 {
        let mut body = good[..good.len() - SEAL_BYTES].to_vec();
        for _ in 0..(1 + round % 6) {
            let at = (next() as usize) % body.len();
            body[at] = next() as u8;
        }
        if round % 7 == 0 {
            body.truncate((next() as usize) % body.len());
        }
        let seal = k.seal(&body);
        body.extend_from_slice(&seal);
        let _ = to_host().open(&body, here, &mut Opened::default());
    }
}
