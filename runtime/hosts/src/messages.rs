//! A host frame's table of neighbour messages. A sense carries what its
//! robot hears of each neighbour (where it is, how it moves, what it last
//! broadcast), and within one host's frame the same message reaches
//! several of that host's robots: the frame holds it once, and a sense
//! names it by its index (4 bytes in place of 132). A message read from the
//! medium is its sender's alone within a tick (the world and the radio stay
//! as they are while the tick's senses go out, and a frame holds one
//! tick's), so it is looked up by its sender and built once per frame
//! ([`Interner::intern_sender`]); one a fault drew (delayed, duplicated,
//! noisy) is whatever bits it carries, looked up by them
//! ([`Interner::intern`]). Either way every receiver decodes exactly the
//! `Neighbour` physics built for it.
//!
//! ```text
//! messages × ( position 2 × f64 | velocity 2 × f64 | payload 12 × f64 | kind u32 )
//!                                      little-endian, floats by their bits (kind 0: no broadcast)
//! ```

use std::collections::HashMap;
use swarm_core::Neighbour;
use swarm_core::message::{PAYLOAD_WORDS, Payload};

/// Words of one message: position, velocity, payload.
const WORDS: usize = 4 + PAYLOAD_WORDS;
/// Bytes of one message in the table.
pub const MESSAGE_BYTES: usize = WORDS * 8 + 4;

/// A message's words, in the table's order.
fn words(n: &Neighbour) -> [f64; WORDS] {
    let mut w = [0.0; WORDS];
    w[..4].copy_from_slice(&[n.position[0], n.position[1], n.velocity[0], n.velocity[1]]);
    w[4..].copy_from_slice(&n.payload.0);
    w
}

/// One message's bytes: its words, then its kind.
fn bytes_of(n: &Neighbour) -> [u8; MESSAGE_BYTES] {
    let mut b = [0u8; MESSAGE_BYTES];
    for (k, x) in words(n).iter().enumerate() {
        b[8 * k..8 * k + 8].copy_from_slice(&x.to_bits().to_le_bytes());
    }
    b[WORDS * 8..].copy_from_slice(&n.kind.to_le_bytes());
    b
}

/// Whether `a` and `b` are the same message, bit for bit (a -0.0 is not
/// a 0.0, a NaN is itself).
#[cfg(test)]
fn same(a: &Neighbour, b: &Neighbour) -> bool {
    let bits = |n: &Neighbour| words(n).map(f64::to_bits);
    a.kind == b.kind && bits(a) == bits(b)
}

/// Senders past this are not remembered ([`Interner::intern_sender`] looks
/// their messages up by their bits).
const MEMO_MAX: usize = 1 << 20;

/// The table a frame is being written with: each message once, in the
/// order first met.
#[derive(Default)]
pub struct Interner {
    bytes: Vec<u8>,
    /// Seeded at random (foldhash's `RandomState`): a broadcast is what a
    /// robot chose, and robots must not be able to make lookups collide.
    index: HashMap<[u8; MESSAGE_BYTES], u32, foldhash::fast::RandomState>,
    /// Per sender slot, the index its message got in this table (if its
    /// `generation` is this table's): a frame's senses name the same robots
    /// again and again, and a hit spares building, copying and hashing the
    /// message. A sender's message gets an entry of its own, unhashed: two
    /// robots whose messages are bit for bit the same (the same place, speed
    /// and broadcast) cross twice, which costs bytes, never a wrong neighbour.
    memo: Vec<(u32, u32)>,
    generation: u32,
}

impl Interner {
    /// Empties the table (its memory kept) for the next frame.
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.index.clear();
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.memo.clear();
            self.generation = 1;
        }
    }

    /// The index of message `n`, added if the table does not hold it yet
    /// (among the messages added by their bits: one added for its sender,
    /// [`Interner::intern_sender`], is not looked up by them).
    pub fn intern(&mut self, n: &Neighbour) -> u32 {
        let key = bytes_of(n);
        let next = self.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.bytes.extend_from_slice(&key);
            next
        })
    }

    /// The index of robot `sender`'s message, `message()` (what the medium
    /// has of it), added the first time this table meets `sender`. The
    /// caller vouches that the sender's message is the same whenever it
    /// meets it in one table: so it is for the medium's messages within a
    /// tick, not for the ones a fault draws ([`Interner::intern`]).
    pub fn intern_sender(&mut self, sender: usize, message: impl FnOnce() -> Neighbour) -> u32 {
        if sender >= MEMO_MAX {
            return self.intern(&message());
        }
        let generation = self.generation.max(1);
        self.generation = generation;
        if let Some(&(g, i)) = self.memo.get(sender)
            && g == generation
        {
            // What the caller vouches for, checked where it costs nothing.
            debug_assert_eq!(
                &self.bytes[i as usize * MESSAGE_BYTES..][..MESSAGE_BYTES],
                &bytes_of(&message())[..],
                "sender {sender}'s message changed within one table"
            );
            return i;
        }
        let i = self.len() as u32;
        self.bytes.extend_from_slice(&bytes_of(&message()));
        if self.memo.len() <= sender {
            self.memo.resize(sender + 1, (0, 0));
        }
        self.memo[sender] = (generation, i);
        i
    }

    /// Messages in the table.
    pub fn len(&self) -> usize {
        self.bytes.len() / MESSAGE_BYTES
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The table's bytes, as they go into the frame.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }
}

/// A table as a frame carries it: whole messages of [`MESSAGE_BYTES`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Table<'a>(&'a [u8]);

impl<'a> Table<'a> {
    /// The table in `bytes`, None unless they are whole messages.
    pub fn new(bytes: &'a [u8]) -> Option<Table<'a>> {
        bytes.len().is_multiple_of(MESSAGE_BYTES).then_some(Table(bytes))
    }

    pub fn len(&self) -> usize {
        self.0.len() / MESSAGE_BYTES
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Message `index`, None past the table's end.
    pub fn get(&self, index: u32) -> Option<Neighbour> {
        let at = (index as usize).checked_mul(MESSAGE_BYTES)?;
        let b: &[u8; MESSAGE_BYTES] = self.0.get(at..at.checked_add(MESSAGE_BYTES)?)?.try_into().ok()?;
        Some(message(b))
    }

    /// Every message, in order, into `out` (cleared first): a frame's
    /// senses then copy theirs by index.
    pub fn read(&self, out: &mut Vec<Neighbour>) {
        out.clear();
        out.extend(self.0.chunks_exact(MESSAGE_BYTES).filter_map(|b| b.try_into().ok().map(message)));
    }
}

/// The message of one table entry's bytes.
fn message(b: &[u8; MESSAGE_BYTES]) -> Neighbour {
    let word = |k: usize| {
        let bits: [u8; 8] = b[8 * k..8 * k + 8].try_into().unwrap_or_default();
        f64::from_bits(u64::from_le_bytes(bits))
    };
    let mut payload = Payload::default();
    for (k, w) in payload.0.iter_mut().enumerate() {
        *w = word(4 + k);
    }
    let kind: [u8; 4] = b[WORDS * 8..].try_into().unwrap_or_default();
    Neighbour {
        position: [word(0), word(1)],
        velocity: [word(2), word(3)],
        payload,
        kind: u32::from_le_bytes(kind),
        _pad: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(words: [f64; PAYLOAD_WORDS], kind: u32) -> Neighbour {
        Neighbour { position: [1.0, -2.0], velocity: [0.5, 0.0], payload: Payload(words), kind, _pad: 0 }
    }

    /// The same bits are one entry; any other bits (a -0.0, a NaN of
    /// another payload, the kind alone, the position alone) another, read
    /// back bit for bit.
    #[test]
    fn a_message_is_held_once_per_distinct_bits_and_reads_back_bit_for_bit() {
        let mut odd = [0.0; PAYLOAD_WORDS];
        odd[0] = -0.0;
        odd[11] = f64::from_bits(0x7ff8_0000_0000_0001);
        let moved = Neighbour { position: [1.0, -0.0], ..sent([0.5; 12], 1) };
        let cases =
            [sent([0.0; PAYLOAD_WORDS], 0), sent([0.0; PAYLOAD_WORDS], 1), sent(odd, 1), sent([0.5; 12], 1), moved];
        let mut t = Interner::default();
        let first: Vec<u32> = cases.iter().map(|n| t.intern(n)).collect();
        let again: Vec<u32> = cases.iter().rev().map(|n| t.intern(n)).collect();
        assert_eq!(first, [0, 1, 2, 3, 4]);
        assert_eq!(again, [4, 3, 2, 1, 0]);
        assert_eq!((t.len(), t.bytes().len()), (5, 5 * MESSAGE_BYTES));
        let table = Table::new(t.bytes()).unwrap();
        let mut all = Vec::new();
        table.read(&mut all);
        for (i, n) in cases.iter().enumerate() {
            let back = table.get(i as u32).unwrap();
            assert!(same(&back, n), "{i}");
            assert!(same(&all[i], n), "{i}");
        }
        t.clear();
        assert_eq!((t.len(), t.intern(&cases[3])), (0, 0));
    }

    /// A sender's message is built once per table and heard again by its
    /// index; another sender, a cleared table: a new index; a message added
    /// for its sender is not looked up by its bits; every index reads back
    /// the very message it was given.
    #[test]
    fn a_senders_message_is_built_once_per_table_and_every_index_reads_back_its_message() {
        let (a, b, c) = (sent([1.0; 12], 1), sent([2.0; 12], 1), sent([3.0; 12], 0));
        let mut t = Interner::default();
        let built = std::cell::Cell::new(0);
        let by = |n: Neighbour| {
            let built = &built;
            move || {
                built.set(built.get() + 1);
                n
            }
        };
        let heard = [(4, a, 0), (4, a, 0), (7, b, 1), (4, a, 0), (MEMO_MAX, c, 2), (MEMO_MAX, c, 2), (9, c, 3)];
        for (sender, n, want) in heard {
            assert_eq!(t.intern_sender(sender, by(n)), want, "sender {sender}");
        }
        assert_eq!(built.get(), 5, "senders 4 and 7 built once each; past the memo, looked up by its bits");
        let mut back = Vec::new();
        Table::new(t.bytes()).unwrap().read(&mut back);
        assert_eq!(back.len(), 4);
        for (i, n) in [a, b, c, c].iter().enumerate() {
            assert!(same(&back[i], n), "index {i}");
        }
        t.clear();
        assert_eq!(t.intern_sender(7, by(a)), 0, "a cleared table forgets its senders");
        assert_eq!(t.intern_sender(4, by(c)), 1);
        assert_eq!(t.intern(&a), 2, "a message added for its sender is not looked up by its bits");
        assert_eq!(t.len(), 3);
    }

    #[test]
    fn an_index_past_the_table_or_a_torn_table_reads_nothing() {
        let mut t = Interner::default();
        t.intern(&sent([1.0; 12], 1));
        let table = Table::new(t.bytes()).unwrap();
        assert!(table.get(0).is_some());
        assert_eq!(table.get(1), None);
        assert_eq!(table.get(u32::MAX), None);
        assert!(Table::new(&t.bytes()[..MESSAGE_BYTES - 1]).is_none());
        assert_eq!(Table::default().get(0), None);
    }
}
