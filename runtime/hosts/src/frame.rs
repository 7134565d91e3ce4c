//! A host's frame: per host and tick, one frame each way between physics
//! and the host's bridge. To the host it carries the sense of every robot
//! of that host; back to physics, every command and every change of
//! membership (a robot ready, a robot gone). Each frame is sealed under a
//! key of the run and the host ([`FrameKey`], never sent over the network)
//! with a sequence number: whoever receives one checks its length, its
//! seal, its sequence, its host and each of its slots before believing a
//! byte of it, and a bad one is a counted [`HostFrameError`], never a
//! panic. Senses and commands inside are [`codec`]'s bytes, floats by their
//! bits, so lockstep across hosts keeps `swarm sim`'s checksum; a sense's
//! neighbours are indices into the frame's table of messages
//! ([`crate::messages`]): each sender's message once per frame.
//!
//! Layout, little-endian:
//!
//! ```text
//! magic u32 "SWH5" | direction u32 | host u32 | seq u64 | tick u64 | items u32 | messages u32
//! items × ( slot u32 | kind u32 | len u32 | len bytes )
//! messages × ( position, velocity 4 × f64 | payload 12 × f64 | kind u32 )   what the senses name (none to physics)
//! seal 16 bytes: keyed BLAKE3 of everything before it (the FrameKey), its first 128 bits
//! ```

use crate::codec::{self, CMD_BYTES, CmdFrame, FrameError, Reader};
use crate::messages::{Interner, MESSAGE_BYTES, Table};
use std::collections::HashSet;
use std::ops::Range;
use swarm_core::Neighbour;
use swarm_core::tick::Neighbours;
use swarm_transport::{HostOrder, Secret, SenseHeader};

/// Version 5: the table holds each neighbour's whole message (version 4:
/// its broadcast alone, the position and velocity in each sense). Since
/// version 4 a command carries its payload's kind, and since version 3
/// senses name what they hear in the frame's table. A frame of an older
/// version (`SWH4`, `SWH3`, `SWH2`) is refused by its magic, and counted
/// by its receiver.
const MAGIC: u32 = u32::from_le_bytes(*b"SWH5");
/// Bytes of a frame's header, of an item's head and of the seal.
pub const HEAD_BYTES: usize = 4 + 4 + 4 + 8 + 8 + 4 + 4;
pub const ITEM_HEAD_BYTES: usize = 4 + 4 + 4;
pub const SEAL_BYTES: usize = 16;
/// Items per slot a frame may carry: to physics a robot can be ready,
/// answer, be frozen and be gone within one tick; to the host it can be
/// sensed and given orders.
const ITEMS_PER_SLOT: usize = 4;
/// Bytes of a start's or restart's heading.
const HEADING_BYTES: usize = 8;

/// Which way a frame goes. A frame names it, so one sent to the host
/// cannot be handed back to physics as if the host had written it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    ToHost = 1,
    ToPhysics = 2,
}

/// What one item of a frame is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ItemKind {
    /// A robot's sense ([`codec::write_sense`]; its neighbours' messages in the
    /// frame's table), to the host.
    Sense = 1,
    /// A robot's command ([`codec::write_cmd`]), to physics.
    Command = 2,
    /// The robot of the slot said READY to its host (no bytes).
    Ready = 3,
    /// The robot of the slot is gone: its process ended (no bytes).
    Gone = 4,
    /// Orders to the host ([`HostOrder`]): start (the heading's bits, u64),
    /// restart (the same), kill, stop, freeze, thaw (no bytes).
    Start = 5,
    Restart = 6,
    Kill = 7,
    Stop = 8,
    Freeze = 9,
    Thaw = 10,
    /// The robot of the slot was frozen (SIGSTOP sent; no bytes), to physics.
    Frozen = 11,
}

impl ItemKind {
    fn of(v: u32, direction: Direction) -> Option<ItemKind> {
        use ItemKind::*;
        let kind = [Sense, Command, Ready, Gone, Start, Restart, Kill, Stop, Freeze, Thaw, Frozen]
            .into_iter()
            .find(|k| *k as u32 == v)?;
        let to_host = matches!(kind, Sense | Start | Restart | Kill | Stop | Freeze | Thaw);
        (to_host == (direction == Direction::ToHost)).then_some(kind)
    }

    fn order(order: HostOrder) -> ItemKind {
        match order {
            HostOrder::Start { .. } => ItemKind::Start,
            HostOrder::Restart { .. } => ItemKind::Restart,
            HostOrder::Kill => ItemKind::Kill,
            HostOrder::Stop => ItemKind::Stop,
            HostOrder::Freeze => ItemKind::Freeze,
            HostOrder::Thaw => ItemKind::Thaw,
        }
    }
}

/// The key of one run's frames with one host: derived on both sides from
/// the host key, the run and the tag of the offer the host took, so it is
/// never sent, and it is good for that host's bridge of that run alone.
/// A frame's seal is keyed BLAKE3 of its bytes, cut to 128 bits: a MAC
/// that keeps up with the bytes a host's frame carries (a sense is 1.7 KB;
/// SipHash-2-4, the offers' MAC, cost physics 1.1 µs a remote robot-tick
/// where BLAKE3 costs a third of that on this machine's AVX2).
#[derive(Clone, Copy)]
pub struct FrameKey([u8; 32]);

impl FrameKey {
    pub fn new(host_key: &Secret, run: &str, tag: u64) -> FrameKey {
        let context = "swarm host frames 2026-12 BLAKE3 keyed seal";
        let secret = host_key.derive(format!("swarm host frames {run} {tag:016x}").as_bytes());
        FrameKey(blake3::derive_key(context, &secret.bytes()))
    }

    fn seal(&self, bytes: &[u8]) -> [u8; SEAL_BYTES] {
        let hash = blake3::keyed_hash(&self.0, bytes);
        let mut out = [0u8; SEAL_BYTES];
        out.copy_from_slice(&hash.as_bytes()[..SEAL_BYTES]);
        out
    }
}

/// Writes one direction's frames, each with the next sequence number.
pub struct Sealer {
    key: FrameKey,
    direction: Direction,
    host: u32,
    seq: u64,
    buf: Vec<u8>,
    items: u32,
    /// The messages the frame's senses name.
    table: Interner,
    /// Bytes of the last frame sealed: the next one's buffer is made as large.
    last_len: usize,
}

impl Sealer {
    pub fn new(key: FrameKey, direction: Direction, host: u32) -> Sealer {
        Sealer { key, direction, host, seq: 0, buf: Vec::new(), items: 0, table: Interner::default(), last_len: 0 }
    }

    /// Starts the frame of `tick` (anything written and not sealed is dropped).
    pub fn begin(&mut self, tick: u64) {
        self.buf.clear();
        self.buf.reserve(self.last_len);
        self.table.clear();
        self.items = 0;
        self.buf.extend_from_slice(&MAGIC.to_le_bytes());
        self.buf.extend_from_slice(&(self.direction as u32).to_le_bytes());
        self.buf.extend_from_slice(&self.host.to_le_bytes());
        self.buf.extend_from_slice(&(self.seq + 1).to_le_bytes());
        self.buf.extend_from_slice(&tick.to_le_bytes());
        self.buf.extend_from_slice(&0u32.to_le_bytes());
        self.buf.extend_from_slice(&0u32.to_le_bytes());
    }

    /// `slot`'s sense (a frame to the host).
    pub fn sense(&mut self, slot: usize, header: &SenseHeader, neighbours: &[Neighbour]) {
        self.sense_with(slot, header, neighbours.len(), |k, t| t.intern(&neighbours[k]));
    }

    /// `slot`'s sense as the tick holds it: straight from the medium (as
    /// physics writes a local robot's into its sample), each neighbour's
    /// message looked up by its sender (the medium's messages are the
    /// senders' alone within the tick this frame is of); or the messages a
    /// fault drew, by their bits.
    pub fn sense_of(&mut self, slot: usize, header: &SenseHeader, neighbours: &Neighbours<'_>) {
        match neighbours {
            Neighbours::Medium { slots, .. } => {
                self.sense_with(slot, header, slots.len(), |k, t| t.intern_sender(slots[k], || neighbours.get(k)))
            }
            Neighbours::Drawn(m) => self.sense(slot, header, m),
        }
    }

    /// `slot`'s sense of `count` neighbours, the `k`-th named by the index
    /// `index(k, table)` gives its message in the frame's table.
    pub fn sense_with(
        &mut self,
        slot: usize,
        header: &SenseHeader,
        count: usize,
        index: impl FnMut(usize, &mut Interner) -> u32,
    ) {
        debug_assert_eq!(self.direction, Direction::ToHost);
        item(&mut self.buf, slot, ItemKind::Sense, |out| {
            codec::write_sense(out, header, count, index, &mut self.table)
        });
        self.items += 1;
    }

    /// An order for `slot`'s robot (a frame to the host).
    pub fn order(&mut self, slot: usize, order: HostOrder) {
        debug_assert_eq!(self.direction, Direction::ToHost);
        self.item(slot, ItemKind::order(order), |out| match order {
            HostOrder::Start { heading } | HostOrder::Restart { heading } => {
                out.extend_from_slice(&heading.to_bits().to_le_bytes())
            }
            HostOrder::Kill | HostOrder::Stop | HostOrder::Freeze | HostOrder::Thaw => {}
        });
    }

    /// `slot`'s robot was frozen (a frame to physics).
    pub fn frozen(&mut self, slot: usize) {
        debug_assert_eq!(self.direction, Direction::ToPhysics);
        self.item(slot, ItemKind::Frozen, |_| {});
    }

    /// `slot`'s command (a frame to physics).
    pub fn command(&mut self, slot: usize, command: &CmdFrame) {
        debug_assert_eq!(self.direction, Direction::ToPhysics);
        self.item(slot, ItemKind::Command, |out| codec::write_cmd(out, command));
    }

    /// `slot`'s robot is ready (a frame to physics).
    pub fn ready(&mut self, slot: usize) {
        debug_assert_eq!(self.direction, Direction::ToPhysics);
        self.item(slot, ItemKind::Ready, |_| {});
    }

    /// `slot`'s robot is gone (a frame to physics).
    pub fn gone(&mut self, slot: usize) {
        debug_assert_eq!(self.direction, Direction::ToPhysics);
        self.item(slot, ItemKind::Gone, |_| {});
    }

    fn item(&mut self, slot: usize, kind: ItemKind, body: impl FnOnce(&mut Vec<u8>)) {
        item(&mut self.buf, slot, kind, body);
        self.items += 1;
    }

    /// The frame begun last is of `tick` (known only once it is sent).
    pub fn set_tick(&mut self, tick: u64) {
        if self.buf.len() >= HEAD_BYTES {
            self.buf[20..28].copy_from_slice(&tick.to_le_bytes());
        }
    }

    /// Items written since [`Sealer::begin`].
    pub fn items(&self) -> usize {
        self.items as usize
    }

    /// Seals the frame begun last: its bytes, to be sent as they are (the
    /// buffer itself: the next frame gets a new one).
    pub fn seal(&mut self) -> Vec<u8> {
        self.seq += 1;
        self.buf[HEAD_BYTES - 8..HEAD_BYTES - 4].copy_from_slice(&self.items.to_le_bytes());
        self.buf[HEAD_BYTES - 4..HEAD_BYTES].copy_from_slice(&(self.table.len() as u32).to_le_bytes());
        self.buf.extend_from_slice(self.table.bytes());
        let seal = self.key.seal(&self.buf);
        self.buf.extend_from_slice(&seal);
        self.last_len = self.buf.len();
        std::mem::take(&mut self.buf)
    }
}

/// Appends one item: its slot, kind, length and `body`'s bytes.
fn item(buf: &mut Vec<u8>, slot: usize, kind: ItemKind, body: impl FnOnce(&mut Vec<u8>)) {
    buf.extend_from_slice(&(slot as u32).to_le_bytes());
    buf.extend_from_slice(&(kind as u32).to_le_bytes());
    let len_at = buf.len();
    buf.extend_from_slice(&0u32.to_le_bytes());
    body(buf);
    let len = (buf.len() - len_at - 4) as u32;
    buf[len_at..len_at + 4].copy_from_slice(&len.to_le_bytes());
}

/// Why a frame was refused. Counted by the receiver; the frame is dropped.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HostFrameError {
    #[error("a frame of {0} bytes is shorter than its header and seal")]
    TooShort(usize),
    #[error("a frame of {got} bytes, more than the {most} a frame of this host may have")]
    TooLong { got: usize, most: usize },
    #[error("the frame's seal is not the run's (forged, damaged, or of another run or host)")]
    Seal,
    #[error("not a host frame of this version (it starts {0:#010x})")]
    Magic(u32),
    #[error("a frame that goes the other way")]
    Direction,
    #[error("a frame of host {got} where host {want}'s was due")]
    Host { got: u32, want: u32 },
    #[error("sequence number {got} is not above the last one opened ({last}): a replay")]
    Replay { got: u64, last: u64 },
    #[error("{got} items, more than the {most} a frame of this host may carry")]
    Items { got: usize, most: usize },
    #[error("item {index}: kind {kind} is not one a frame this way carries")]
    Kind { index: usize, kind: u32 },
    #[error("item {index}: slot {slot} is not placed on this host")]
    NotPlaced { index: usize, slot: usize },
    #[error("item {index}: slot {slot} twice")]
    Duplicate { index: usize, slot: usize },
    #[error("item {index}: {len} bytes, past the frame's end")]
    Truncated { index: usize, len: usize },
    #[error("item {index}: {source}")]
    Item { index: usize, source: FrameError },
    #[error("item {index}: a heading that is not a finite number")]
    Heading { index: usize },
    #[error("{0} bytes after the last item")]
    Trailing(usize),
    #[error("a table of {got} messages, more than the {most} a frame this way may carry")]
    Messages { got: usize, most: usize },
    #[error("a table of {messages} messages, longer than the frame")]
    Table { messages: usize },
}

/// What one frame carried, in the frame's order; refilled by each
/// [`Opener::open`] (its buffers kept).
#[derive(Debug, Default)]
pub struct Opened {
    pub tick: u64,
    pub seq: u64,
    /// Each sense: its slot, its header, its neighbours in [`Opened::neighbours`].
    pub senses: Vec<(usize, SenseHeader, Range<usize>)>,
    pub neighbours: Vec<Neighbour>,
    pub commands: Vec<(usize, CmdFrame)>,
    pub ready: Vec<usize>,
    pub gone: Vec<usize>,
    pub frozen: Vec<usize>,
    /// Orders to the host, in the frame's order.
    pub orders: Vec<(usize, HostOrder)>,
}

impl Opened {
    fn clear(&mut self) {
        self.senses.clear();
        self.neighbours.clear();
        self.commands.clear();
        self.ready.clear();
        self.gone.clear();
        self.frozen.clear();
        self.orders.clear();
    }
}

/// Opens one direction's frames from one host, and remembers the last
/// sequence number opened.
pub struct Opener {
    key: FrameKey,
    direction: Direction,
    host: u32,
    last: u64,
    max_neighbours: usize,
    max_items: usize,
    max_messages: usize,
    max_bytes: usize,
    /// The (kind, slot) of each item of the frame being opened (seeded at
    /// random: slots come from the network).
    seen: HashSet<(u32, usize), foldhash::fast::RandomState>,
    /// The frame's table, read once; and one sense's neighbours.
    messages: Vec<Neighbour>,
    scratch: Vec<Neighbour>,
}

impl Opener {
    /// Frames of `host` going `direction`, for a host that holds at most
    /// `slots` robots of a run whose senses carry at most `max_neighbours`.
    pub fn new(key: FrameKey, direction: Direction, host: u32, slots: usize, max_neighbours: usize) -> Opener {
        let max_items = slots.saturating_mul(ITEMS_PER_SLOT);
        // To the host, at worst each neighbour's message is one of its own;
        // to physics, no sense.
        let (max_messages, per_slot) = match direction {
            Direction::ToHost => (
                slots.saturating_mul(max_neighbours),
                codec::max_sense_bytes(max_neighbours) + max_neighbours * MESSAGE_BYTES + HEADING_BYTES,
            ),
            Direction::ToPhysics => (0, CMD_BYTES),
        };
        let per_slot = per_slot + ITEMS_PER_SLOT * ITEM_HEAD_BYTES;
        let max_bytes = slots.saturating_mul(per_slot).saturating_add(HEAD_BYTES + SEAL_BYTES);
        Opener {
            key,
            direction,
            host,
            last: 0,
            max_neighbours,
            max_items,
            max_messages,
            max_bytes,
            seen: HashSet::default(),
            messages: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// The largest frame this opener takes, bytes.
    pub fn max_bytes(&self) -> usize {
        self.max_bytes
    }

    /// Checks `bytes` and decodes them into `out`; `placed` says whether a
    /// slot is this host's. Nothing of a refused frame is kept (`out` may
    /// hold part of it), and the sequence moves on only with a frame opened.
    pub fn open(
        &mut self,
        bytes: &[u8],
        placed: impl Fn(usize) -> bool,
        out: &mut Opened,
    ) -> Result<(), HostFrameError> {
        out.clear();
        if bytes.len() < HEAD_BYTES + SEAL_BYTES {
            return Err(HostFrameError::TooShort(bytes.len()));
        }
        if bytes.len() > self.max_bytes {
            return Err(HostFrameError::TooLong { got: bytes.len(), most: self.max_bytes });
        }
        let (body, seal) = bytes.split_at(bytes.len() - SEAL_BYTES);
        let want = self.key.seal(body);
        if want.iter().zip(seal).fold(0u8, |d, (a, b)| d | (a ^ b)) != 0 {
            return Err(HostFrameError::Seal);
        }
        let mut r = Reader(body);
        let magic = r.u32();
        if magic != MAGIC {
            return Err(HostFrameError::Magic(magic));
        }
        if r.u32() != self.direction as u32 {
            return Err(HostFrameError::Direction);
        }
        let host = r.u32();
        if host != self.host {
            return Err(HostFrameError::Host { got: host, want: self.host });
        }
        let seq = r.u64();
        if seq <= self.last {
            return Err(HostFrameError::Replay { got: seq, last: self.last });
        }
        out.tick = r.u64();
        out.seq = seq;
        let items = r.u32() as usize;
        if items > self.max_items {
            return Err(HostFrameError::Items { got: items, most: self.max_items });
        }
        let messages = r.u32() as usize;
        if messages > self.max_messages {
            return Err(HostFrameError::Messages { got: messages, most: self.max_messages });
        }
        // The table is the body's last bytes; the items are what is between.
        let Some(at) = messages.checked_mul(MESSAGE_BYTES).and_then(|b| r.0.len().checked_sub(b)) else {
            return Err(HostFrameError::Table { messages });
        };
        let (listed, table) = r.0.split_at(at);
        Table::new(table).ok_or(HostFrameError::Table { messages })?.read(&mut self.messages);
        let mut r = Reader(listed);
        self.seen.clear();
        for index in 0..items {
            self.item(index, &mut r, &placed, out)?;
        }
        if !r.0.is_empty() {
            return Err(HostFrameError::Trailing(r.0.len()));
        }
        self.last = seq;
        Ok(())
    }

    fn item(
        &mut self,
        index: usize,
        r: &mut Reader,
        placed: &impl Fn(usize) -> bool,
        out: &mut Opened,
    ) -> Result<(), HostFrameError> {
        if r.0.len() < ITEM_HEAD_BYTES {
            return Err(HostFrameError::Truncated { index, len: ITEM_HEAD_BYTES });
        }
        let (slot, kind, len) = (r.u32() as usize, r.u32(), r.u32() as usize);
        let Some(what) = ItemKind::of(kind, self.direction) else {
            return Err(HostFrameError::Kind { index, kind });
        };
        if !placed(slot) {
            return Err(HostFrameError::NotPlaced { index, slot });
        }
        if !self.seen.insert((kind, slot)) {
            return Err(HostFrameError::Duplicate { index, slot });
        }
        let Some((bytes, rest)) = r.0.split_at_checked(len) else {
            return Err(HostFrameError::Truncated { index, len });
        };
        r.0 = rest;
        let empty = |bytes: &[u8]| match bytes.len() {
            0 => Ok(()),
            got => Err(HostFrameError::Item { index, source: FrameError::Length { got, want: 0 } }),
        };
        match what {
            ItemKind::Sense => {
                let header = codec::decode_sense(bytes, self.max_neighbours, &self.messages, &mut self.scratch)
                    .map_err(|source| HostFrameError::Item { index, source })?;
                let start = out.neighbours.len();
                out.neighbours.extend_from_slice(&self.scratch);
                out.senses.push((slot, header, start..out.neighbours.len()));
            }
            ItemKind::Command => {
                let command = codec::decode_cmd(bytes).map_err(|source| HostFrameError::Item { index, source })?;
                out.commands.push((slot, command));
            }
            ItemKind::Ready => {
                empty(bytes)?;
                out.ready.push(slot);
            }
            ItemKind::Gone => {
                empty(bytes)?;
                out.gone.push(slot);
            }
            ItemKind::Frozen => {
                empty(bytes)?;
                out.frozen.push(slot);
            }
            ItemKind::Start | ItemKind::Restart => {
                let bits: [u8; 8] = bytes.try_into().map_err(|_| HostFrameError::Item {
                    index,
                    source: FrameError::Length { got: bytes.len(), want: 8 },
                })?;
                let heading = f64::from_bits(u64::from_le_bytes(bits));
                if !heading.is_finite() {
                    return Err(HostFrameError::Heading { index });
                }
                let order =
                    if what == ItemKind::Start { HostOrder::Start { heading } } else { HostOrder::Restart { heading } };
                out.orders.push((slot, order));
            }
            ItemKind::Kill | ItemKind::Stop | ItemKind::Freeze | ItemKind::Thaw => {
                empty(bytes)?;
                let order = match what {
                    ItemKind::Kill => HostOrder::Kill,
                    ItemKind::Stop => HostOrder::Stop,
                    ItemKind::Freeze => HostOrder::Freeze,
                    _ => HostOrder::Thaw,
                };
                out.orders.push((slot, order));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
