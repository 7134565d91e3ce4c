//! The bytes of a sense and a command on the network: every field written
//! little-endian, floats by their bits, so a remote robot acts on exactly
//! the numbers physics sent (lockstep across hosts keeps `swarm sim`'s
//! checksum). A sense's neighbours are indices into their host frame's
//! table of messages ([`crate::messages`]): a message that reaches several
//! of a host's robots crosses once. Decoding is bounds-checked and never
//! panics: a frame from the network is untrusted, and a bad one is a counted
//! [`FrameError`].
//!
//! A sense, little-endian:
//!
//! ```text
//! magic u32 "SWS4" | tick u64 | time f64 | dt f64 | sent_ns u64
//! kind u32 | robots u32 | target u32 | informed u32 | wake u32 | has_goal u32
//! reference 9 × f64 (only if informed ≠ 0) | position, velocity 4 × f64 | goal 2 × f64 (only if has_goal ≠ 0)
//! count u32 | count × ( message u32: its index in the frame's table )
//! ```

use crate::messages::Interner;
use swarm_core::Neighbour;
use swarm_core::message::{Command, PAYLOAD_WORDS, Payload, Reference};
use swarm_transport::SenseHeader;

/// A sense frame starts with this (`SWS4`: version 4 names each neighbour's
/// whole message in the frame's table; version 3 named only its broadcast
/// there, and since version 3 a sense carries a reference and a goal only
/// where there is one; versions 1 to 3 are refused by their magic).
const SENSE_MAGIC: u32 = u32::from_le_bytes(*b"SWS4");
/// A command frame starts with this (`SWC2`: version 2 carries the
/// broadcast's kind after its payload; version 1 is refused by its magic).
const CMD_MAGIC: u32 = u32::from_le_bytes(*b"SWC2");

/// Bytes of a sense's header with neither reference nor goal; of a
/// reference and of a goal, where the header has them.
pub const SENSE_HEAD_BYTES: usize = 4 + 4 * 8 + 6 * 4 + 4 * 8 + 4;
const REFERENCE_BYTES: usize = 9 * 8;
const GOAL_BYTES: usize = 2 * 8;
/// Bytes of one neighbour on the wire (its message is in the table).
pub const NEIGHBOUR_BYTES: usize = 4;
/// Bytes of a command frame.
pub const CMD_BYTES: usize = 4 + 8 + 4 + (2 + PAYLOAD_WORDS) * 8 + 4 + 3 * 8;

/// The largest sense with `max_neighbours` neighbours (not counting their
/// messages in the table).
pub fn max_sense_bytes(max_neighbours: usize) -> usize {
    SENSE_HEAD_BYTES + REFERENCE_BYTES + GOAL_BYTES + max_neighbours * NEIGHBOUR_BYTES
}

/// Bytes of the sense [`write_sense`] writes for `h` with `count` neighbours.
pub fn sense_bytes(h: &SenseHeader, count: usize) -> usize {
    SENSE_HEAD_BYTES
        + if h.informed != 0 { REFERENCE_BYTES } else { 0 }
        + if h.has_goal != 0 { GOAL_BYTES } else { 0 }
        + count * NEIGHBOUR_BYTES
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// Shorter than its fields, or longer.
    Length { got: usize, want: usize },
    /// Not a frame of this kind (or of another version).
    Magic(u32),
    /// More neighbours than the run's `max_neighbours`.
    Neighbours { got: usize, most: usize },
    /// A neighbour names a message past the end of its frame's table.
    Message { index: u32, len: usize },
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            FrameError::Length { got, want } => write!(f, "a frame of {got} bytes where {want} were due"),
            FrameError::Magic(m) => write!(f, "not a frame of this kind (it starts {m:#010x})"),
            FrameError::Neighbours { got, most } => write!(f, "{got} neighbours, the run allows {most}"),
            FrameError::Message { index, len } => {
                write!(f, "a neighbour names message {index}, the frame's table holds {len}")
            }
        }
    }
}

impl std::error::Error for FrameError {}

/// What a host's bridge sends back for one tick's command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CmdFrame {
    pub tick: u64,
    /// A [`swarm_transport::CmdKind`] as its `u32`.
    pub kind: u32,
    pub command: Command,
    pub compute_ns: u64,
    /// On the host's clock: the bridge had the sense -> it sent this command.
    pub residence_ns: u64,
    /// On the host's clock: the robot woke -> the bridge sent this command.
    pub since_woke_ns: u64,
}

struct Writer(Vec<u8>);

impl Writer {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.u64(x.to_bits());
        }
    }
}

/// Fields read little-endian off the front of a frame (also a host
/// frame's).
pub(crate) struct Reader<'a>(pub(crate) &'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        // Callers check the length first: a short frame reads zeros, never panics.
        let mut out = [0u8; N];
        if let Some((head, rest)) = self.0.split_first_chunk::<N>() {
            out = *head;
            self.0 = rest;
        }
        out
    }
    pub(crate) fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    pub(crate) fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    fn pair(&mut self) -> [f64; 2] {
        [self.f64(), self.f64()]
    }
    fn payload(&mut self) -> Payload {
        let mut p = Payload::default();
        for w in p.0.iter_mut() {
            *w = self.f64();
        }
        p
    }
}

/// A sense as physics sent it: its header and neighbours, their messages
/// into `table`.
pub fn encode_sense(h: &SenseHeader, neighbours: &[Neighbour], table: &mut Interner) -> Vec<u8> {
    let mut out = Vec::with_capacity(sense_bytes(h, neighbours.len()));
    write_sense(&mut out, h, neighbours.len(), |k, t| t.intern(&neighbours[k]), table);
    out
}

/// A sense of `count` neighbours appended to `out` (a host frame's
/// buffer): the `k`-th named by its message's index in `table`, as
/// `index(k, table)` puts it there (once per frame).
pub fn write_sense(
    out: &mut Vec<u8>,
    h: &SenseHeader,
    count: usize,
    mut index: impl FnMut(usize, &mut Interner) -> u32,
    table: &mut Interner,
) {
    out.reserve(sense_bytes(h, count));
    let mut w = Writer(std::mem::take(out));
    w.u32(SENSE_MAGIC);
    w.u64(h.tick);
    w.f64s(&[h.time, h.dt]);
    w.u64(h.sent_ns);
    for v in [h.kind, h.robots, h.target, h.informed, h.wake, h.has_goal] {
        w.u32(v);
    }
    if h.informed != 0 {
        let r = &h.reference;
        w.f64s(&r.position);
        w.f64s(&r.velocity);
        w.f64s(&r.accel);
        w.f64s(&[r.heading, r.turn_rate, r.turn_accel]);
    }
    w.f64s(&h.position);
    w.f64s(&h.velocity);
    if h.has_goal != 0 {
        w.f64s(&h.goal);
    }
    w.u32(count as u32);
    for k in 0..count {
        w.u32(index(k, table));
    }
    *out = w.0;
}

/// The inverse of [`write_sense`], its neighbours' messages read from
/// `table` (the frame's, [`crate::messages::Table::read`]); `neighbours`
/// is cleared and refilled. A header without a reference (goal) reads a
/// zero one, as physics writes it.
pub fn decode_sense(
    bytes: &[u8],
    max_neighbours: usize,
    table: &[Neighbour],
    neighbours: &mut Vec<Neighbour>,
) -> Result<SenseHeader, FrameError> {
    if bytes.len() < SENSE_HEAD_BYTES {
        return Err(FrameError::Length { got: bytes.len(), want: SENSE_HEAD_BYTES });
    }
    let mut r = Reader(bytes);
    let magic = r.u32();
    if magic != SENSE_MAGIC {
        return Err(FrameError::Magic(magic));
    }
    let mut h = SenseHeader { tick: r.u64(), time: r.f64(), dt: r.f64(), sent_ns: r.u64(), ..Default::default() };
    [h.kind, h.robots, h.target, h.informed, h.wake, h.has_goal] =
        [r.u32(), r.u32(), r.u32(), r.u32(), r.u32(), r.u32()];
    let head = sense_bytes(&h, 0);
    if bytes.len() < head {
        return Err(FrameError::Length { got: bytes.len(), want: head });
    }
    if h.informed != 0 {
        h.reference = Reference {
            position: r.pair(),
            velocity: r.pair(),
            accel: r.pair(),
            heading: r.f64(),
            turn_rate: r.f64(),
            turn_accel: r.f64(),
        };
    }
    h.position = r.pair();
    h.velocity = r.pair();
    if h.has_goal != 0 {
        h.goal = r.pair();
    }
    let count = r.u32() as usize;
    if count > max_neighbours {
        return Err(FrameError::Neighbours { got: count, most: max_neighbours });
    }
    let want = head + count * NEIGHBOUR_BYTES;
    if bytes.len() != want {
        return Err(FrameError::Length { got: bytes.len(), want });
    }
    neighbours.clear();
    for _ in 0..count {
        let index = r.u32();
        let Some(n) = table.get(index as usize) else {
            return Err(FrameError::Message { index, len: table.len() });
        };
        neighbours.push(*n);
    }
    Ok(h)
}

pub fn encode_cmd(c: &CmdFrame) -> Vec<u8> {
    let mut out = Vec::with_capacity(CMD_BYTES);
    write_cmd(&mut out, c);
    out
}

/// [`encode_cmd`]'s bytes, appended to `out` (a host frame's buffer).
pub fn write_cmd(out: &mut Vec<u8>, c: &CmdFrame) {
    let mut w = Writer(std::mem::take(out));
    w.u32(CMD_MAGIC);
    w.u64(c.tick);
    w.u32(c.kind);
    w.f64s(&c.command.accel);
    w.f64s(&c.command.payload.0);
    w.u32(c.command.kind);
    for v in [c.compute_ns, c.residence_ns, c.since_woke_ns] {
        w.u64(v);
    }
    *out = w.0;
}

pub fn decode_cmd(bytes: &[u8]) -> Result<CmdFrame, FrameError> {
    if bytes.len() != CMD_BYTES {
        return Err(FrameError::Length { got: bytes.len(), want: CMD_BYTES });
    }
    let mut r = Reader(bytes);
    let magic = r.u32();
    if magic != CMD_MAGIC {
        return Err(FrameError::Magic(magic));
    }
    let (tick, kind) = (r.u64(), r.u32());
    let command = Command { accel: r.pair(), payload: r.payload(), kind: r.u32(), _pad: 0 };
    Ok(CmdFrame { tick, kind, command, compute_ns: r.u64(), residence_ns: r.u64(), since_woke_ns: r.u64() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Table;

    fn header() -> SenseHeader {
        SenseHeader {
            tick: 7,
            time: 0.07,
            dt: 0.01,
            sent_ns: 99,
            kind: 0,
            robots: 32,
            target: 1,
            informed: 1,
            wake: 1,
            has_goal: 1,
            reference: Reference {
                position: [1.0, -2.0],
                heading: 0.3,
                turn_accel: f64::MIN_POSITIVE,
                ..Default::default()
            },
            position: [0.1 + 0.2, f64::MAX],
            velocity: [-0.0, 1e-300],
            goal: [-1.0 / 3.0, f64::MIN],
        }
    }

    /// `bytes`' sense, its neighbours' messages read from `table`.
    fn decode(bytes: &[u8], most: usize, table: &Interner, v: &mut Vec<Neighbour>) -> Result<SenseHeader, FrameError> {
        let mut messages = Vec::new();
        Table::new(table.bytes()).unwrap().read(&mut messages);
        decode_sense(bytes, most, &messages, v)
    }

    #[test]
    fn a_sense_crosses_the_network_bit_for_bit() {
        let mut p = Payload::default();
        p.0[11] = std::f64::consts::PI;
        let ns = vec![
            Neighbour { position: [1.5, 2.5], velocity: [0.0, -1.0], payload: p, kind: 0x8000_0001, _pad: 0 },
            Neighbour::default(),
        ];
        let mut table = Interner::default();
        let bytes = encode_sense(&header(), &ns, &mut table);
        assert_eq!(bytes.len(), max_sense_bytes(2));
        let mut back = Vec::new();
        let h = decode(&bytes, 48, &table, &mut back).unwrap();
        assert_eq!(format!("{h:?}"), format!("{:?}", header()));
        assert_eq!(h.velocity[0].to_bits(), (-0.0f64).to_bits());
        assert_eq!(back, ns);
    }

    /// Two of a host's robots that hear the same robot carry its message
    /// once between them; one heard with other bits (a delayed or noisy
    /// message) is a second entry, and each decodes to what was sent.
    #[test]
    fn a_message_heard_by_several_robots_crosses_once() {
        let heard = |x: f64, word: f64| Neighbour {
            position: [x, -x],
            velocity: [0.5, 0.25],
            payload: Payload([word; PAYLOAD_WORDS]),
            kind: 1,
            _pad: 0,
        };
        let (a, b) = (vec![heard(1.0, 7.0), heard(2.0, 8.0)], vec![heard(1.0, 7.0), heard(4.0, 6.5), heard(3.0, 7.0)]);
        let mut table = Interner::default();
        let (sa, sb) = (encode_sense(&header(), &a, &mut table), encode_sense(&header(), &b, &mut table));
        assert_eq!(table.len(), 4, "(1.0, 7.0) once for both robots; (3.0, 7.0) is another message");
        let mut back = Vec::new();
        decode(&sa, 48, &table, &mut back).unwrap();
        assert_eq!(back, a);
        decode(&sb, 48, &table, &mut back).unwrap();
        assert_eq!(back, b);
    }

    /// The planner's goal crosses with the sense, bit for bit, and so does
    /// its absence (and a reference's: an uninformed robot's sense is
    /// shorter); a frame of an older layout is refused.
    #[test]
    fn a_planners_goal_crosses_the_network_and_old_frames_are_refused() {
        let (mut v, mut t) = (Vec::new(), Interner::default());
        let h = decode(&encode_sense(&header(), &[], &mut t), 48, &t, &mut v).unwrap();
        assert_eq!((h.has_goal, h.goal.map(f64::to_bits)), (1, header().goal.map(f64::to_bits)));
        let none =
            SenseHeader { has_goal: 0, goal: [0.0; 2], informed: 0, reference: Reference::default(), ..header() };
        let bytes = encode_sense(&none, &[], &mut t);
        assert_eq!(bytes.len(), SENSE_HEAD_BYTES);
        let h = decode(&bytes, 48, &t, &mut v).unwrap();
        assert_eq!(format!("{h:?}"), format!("{none:?}"));
        assert_eq!((h.sense(&[]).goal, h.sense(&[]).reference), (None, None));
        assert_eq!(header().sense(&[]).goal, Some(header().goal.into()));
        for version in [0x3153_5753u32, 0x3253_5753, 0x3353_5753] {
            let mut old = encode_sense(&header(), &[], &mut t);
            old[..4].copy_from_slice(&version.to_le_bytes());
            assert_eq!(decode(&old, 48, &t, &mut v).unwrap_err(), FrameError::Magic(version));
        }
    }

    /// A neighbour that names a message the frame's table does not hold
    /// is refused by name, whatever the index.
    #[test]
    fn a_message_index_past_the_table_is_refused() {
        let mut table = Interner::default();
        let good = encode_sense(&header(), &[Neighbour::default(); 2], &mut table);
        let last = good.len() - 4;
        let mut v = Vec::new();
        for index in [1u32, 2, 0x0100_0000, u32::MAX] {
            let mut bad = good.clone();
            bad[last..].copy_from_slice(&index.to_le_bytes());
            assert_eq!(decode(&bad, 48, &table, &mut v).unwrap_err(), FrameError::Message { index, len: 1 });
        }
        let empty = decode_sense(&good, 48, &[], &mut v).unwrap_err();
        assert_eq!(empty, FrameError::Message { index: 0, len: 0 });
    }

    #[test]
    fn a_command_crosses_the_network_bit_for_bit() {
        let c = CmdFrame {
            tick: 3,
            kind: 0,
            command: Command {
                accel: [0.1, -7.25],
                payload: Payload([0.5; PAYLOAD_WORDS]),
                kind: 0xfeed_0001,
                _pad: 0,
            },
            compute_ns: 11,
            residence_ns: 22,
            since_woke_ns: 33,
        };
        assert_eq!(decode_cmd(&encode_cmd(&c)), Ok(c));
        // A version 1 command (no kind) is refused by its magic.
        let mut old = encode_cmd(&c);
        old[..4].copy_from_slice(b"SWC1");
        assert_eq!(decode_cmd(&old), Err(FrameError::Magic(u32::from_le_bytes(*b"SWC1"))));
    }

    /// A frame from the network may be anything; each kind of bad
    /// frame is refused by name, none panics.
    #[test]
    fn bad_frames_are_refused_never_a_panic() {
        let mut t = Interner::default();
        let good = encode_sense(&header(), &[Neighbour::default(); 3], &mut t);
        let mut v = Vec::new();
        assert!(matches!(decode(&good, 2, &t, &mut v), Err(FrameError::Neighbours { got: 3, most: 2 })));
        assert!(matches!(decode(&good[..good.len() - 1], 48, &t, &mut v), Err(FrameError::Length { .. })));
        assert!(matches!(decode(&[], 48, &t, &mut v), Err(FrameError::Length { .. })));
        let mut bad = good.clone();
        bad[0] ^= 1;
        assert!(matches!(decode(&bad, 48, &t, &mut v), Err(FrameError::Magic(_))));
        // A count that claims 4 billion neighbours.
        let mut huge = good.clone();
        let at = max_sense_bytes(0) - 4;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(&huge, usize::MAX, &t, &mut v).is_err());
        // Flags that claim a reference and a goal the bytes do not hold.
        let mut flags = encode_sense(&SenseHeader { informed: 0, has_goal: 0, ..header() }, &[], &mut t);
        flags[4 + 32 + 12..4 + 32 + 24].fill(0xff);
        assert!(matches!(decode(&flags, 48, &t, &mut v), Err(FrameError::Length { .. })));
        assert!(decode_cmd(&good).is_err() && decode_cmd(&[0; CMD_BYTES]).is_err());
        for len in 0..200 {
            let junk: Vec<u8> = (0..len).map(|i| (i * 37 % 256) as u8).collect();
            let _ = decode(&junk, 48, &t, &mut v);
            let _ = decode_cmd(&junk);
        }
    }
}
