//! A host frame's table of broadcasts. Every robot's sense carries its
//! neighbours' broadcasts, and within one host's frame the same broadcast
//! reaches several of that host's robots: the frame holds each distinct one
//! once, and a neighbour in a sense's bytes names it by its index.
//! Broadcasts are told apart by their bits (the payload's words and
//! its kind), never by their sender: a delayed or duplicated message
//! (a link fault) is whatever bits it carries, so every receiver decodes
//! exactly the `Neighbour` physics built for it.
//!
//! ```text
//! payloads × ( payload 12 × f64 | kind u32 )      little-endian, floats by their bits (kind 0: none)
//! ```

use std::collections::HashMap;
use swarm_core::Neighbour;
use swarm_core::message::{PAYLOAD_WORDS, Payload};

/// Bytes of one broadcast in the table.
pub const PAYLOAD_BYTES: usize = PAYLOAD_WORDS * 8 + 4;

/// One broadcast's bytes: the payload's words, then its kind.
fn bytes_of(n: &Neighbour) -> [u8; PAYLOAD_BYTES] {
    let mut b = [0u8; PAYLOAD_BYTES];
    for (k, x) in n.payload.0.iter().enumerate() {
        b[8 * k..8 * k + 8].copy_from_slice(&x.to_bits().to_le_bytes());
    }
    b[PAYLOAD_WORDS * 8..].copy_from_slice(&n.kind.to_le_bytes());
    b
}

/// Senders past this are not remembered ([`Interner::intern_from`] looks
/// their broadcasts up by their bits alone).
const MEMO_MAX: usize = 1 << 20;

/// The table a frame is being written with: each distinct broadcast once,
/// in the order first met.
#[derive(Default)]
pub struct Interner {
    bytes: Vec<u8>,
    /// Seeded at random (foldhash's `RandomState`): a broadcast is what a
    /// robot chose, and robots must not be able to make lookups collide.
    index: HashMap<[u8; PAYLOAD_BYTES], u32, foldhash::fast::RandomState>,
    /// Per sender slot, the index its broadcast last got in this table (if
    /// its `generation` is this table's): a frame's senses name the same
    /// robots' broadcasts again and again, and a hit, checked against the
    /// table's bytes, spares the hash of a hundred bytes.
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

    /// The index of `n`'s broadcast, added if the table does not hold it yet.
    pub fn intern(&mut self, n: &Neighbour) -> u32 {
        let key = bytes_of(n);
        let next = self.index.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.bytes.extend_from_slice(&key);
            next
        })
    }

    /// The index of `n`'s broadcast, which robot `sender` sent (if known:
    /// a hint, the bits decide): the very index [`Interner::intern`] gives.
    pub fn intern_from(&mut self, sender: Option<usize>, n: &Neighbour) -> u32 {
        let Some(s) = sender.filter(|&s| s < MEMO_MAX) else { return self.intern(n) };
        let generation = self.generation.max(1);
        self.generation = generation;
        if let Some(&(g, i)) = self.memo.get(s)
            && g == generation
        {
            let at = i as usize * PAYLOAD_BYTES;
            if self.bytes.get(at..at + PAYLOAD_BYTES) == Some(&bytes_of(n)[..]) {
                return i;
            }
        }
        let i = self.intern(n);
        if self.memo.len() <= s {
            self.memo.resize(s + 1, (0, 0));
        }
        self.memo[s] = (generation, i);
        i
    }

    /// Broadcasts in the table.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The table's bytes, as they go into the frame.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }
}

/// A table as a frame carries it: `len` broadcasts of [`PAYLOAD_BYTES`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Table<'a>(&'a [u8]);

impl<'a> Table<'a> {
    /// The table in `bytes`, None unless they are whole broadcasts.
    pub fn new(bytes: &'a [u8]) -> Option<Table<'a>> {
        bytes.len().is_multiple_of(PAYLOAD_BYTES).then_some(Table(bytes))
    }

    pub fn len(&self) -> usize {
        self.0.len() / PAYLOAD_BYTES
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Broadcast `index`: its payload and kind (as the wire has it, 0 for
    /// none); None past the table's end.
    pub fn get(&self, index: u32) -> Option<(Payload, u32)> {
        let at = (index as usize).checked_mul(PAYLOAD_BYTES)?;
        let b: &[u8; PAYLOAD_BYTES] = self.0.get(at..at.checked_add(PAYLOAD_BYTES)?)?.try_into().ok()?;
        let mut payload = Payload::default();
        for (k, w) in payload.0.iter_mut().enumerate() {
            let word: [u8; 8] = b[8 * k..8 * k + 8].try_into().unwrap_or_default();
            *w = f64::from_bits(u64::from_le_bytes(word));
        }
        let kind: [u8; 4] = b[PAYLOAD_WORDS * 8..].try_into().unwrap_or_default();
        Some((payload, u32::from_le_bytes(kind)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(words: [f64; PAYLOAD_WORDS], kind: u32) -> Neighbour {
        Neighbour { payload: Payload(words), kind, ..Default::default() }
    }

    /// The same bits are one entry; any other bits (a -0.0, a NaN of
    /// another payload, the kind alone) another, read back bit for bit.
    #[test]
    fn a_broadcast_is_held_once_per_distinct_bits_and_reads_back_bit_for_bit() {
        let mut odd = [0.0; PAYLOAD_WORDS];
        odd[0] = -0.0;
        odd[11] = f64::from_bits(0x7ff8_0000_0000_0001);
        let cases = [sent([0.0; PAYLOAD_WORDS], 0), sent([0.0; PAYLOAD_WORDS], 1), sent(odd, 1), sent([0.5; 12], 1)];
        let mut t = Interner::default();
        let first: Vec<u32> = cases.iter().map(|n| t.intern(n)).collect();
        let again: Vec<u32> = cases.iter().rev().map(|n| t.intern(n)).collect();
        assert_eq!(first, [0, 1, 2, 3]);
        assert_eq!(again, [3, 2, 1, 0]);
        assert_eq!((t.len(), t.bytes().len()), (4, 4 * PAYLOAD_BYTES));
        let table = Table::new(t.bytes()).unwrap();
        for (i, n) in cases.iter().enumerate() {
            let (payload, has) = table.get(i as u32).unwrap();
            assert_eq!(payload.0.map(f64::to_bits), n.payload.0.map(f64::to_bits));
            assert_eq!(has, n.kind);
        }
        t.clear();
        assert_eq!((t.len(), t.intern(&cases[3])), (0, 0));
    }

    /// What a sender is remembered by never changes an index: another
    /// broadcast of the same sender, one sender's broadcast named for
    /// another, a cleared table, all get what the bits alone give.
    #[test]
    fn a_remembered_sender_gives_the_index_its_bits_give() {
        let (a, b, c) = (sent([1.0; 12], 1), sent([2.0; 12], 1), sent([3.0; 12], 0));
        let mut memo = Interner::default();
        let mut bits = Interner::default();
        let heard =
            [(Some(4), &a), (Some(4), &a), (Some(4), &b), (Some(7), &a), (None, &c), (Some(7), &c), (Some(4), &b)];
        for (sender, n) in heard {
            assert_eq!(memo.intern_from(sender, n), bits.intern(n), "{sender:?}");
        }
        assert_eq!(memo.bytes(), bits.bytes());
        memo.clear();
        bits.clear();
        assert_eq!(memo.intern_from(Some(7), &b), 0, "a cleared table forgets its senders");
        assert_eq!(memo.intern_from(Some(4), &c), 1);
        assert_eq!(memo.intern_from(Some(4), &b), bits.intern(&b));
    }

    #[test]
    fn an_index_past_the_table_or_a_torn_table_reads_nothing() {
        let mut t = Interner::default();
        t.intern(&sent([1.0; 12], 1));
        let table = Table::new(t.bytes()).unwrap();
        assert!(table.get(0).is_some());
        assert_eq!(table.get(1), None);
        assert_eq!(table.get(u32::MAX), None);
        assert!(Table::new(&t.bytes()[..PAYLOAD_BYTES - 1]).is_none());
        assert_eq!(Table::default().get(0), None);
    }
}
