//! `recording.bin`: every live robot's position, velocity and interpretation
//! over time.
//!
//! Layout (format version 4): the magic `SWARMREC`, the format version (u32,
//! little-endian), then records: first the [`Header`], then one [`Frame`]
//! after another. A record is
//!
//! ```text
//! len: u32 LE | head: u32 LE | body: len bytes (bincode 2, serde, standard) | check: u32 LE
//! head  = CRC-32(chain, len)      check = CRC-32(head, body)
//! chain = CRC-32 of the magic and version for the header, else the previous record's check
//! ```
//!
//! So every byte is under a checksum: a flipped bit anywhere is found, and
//! since each record's checksums start from the one before, so is a record
//! dropped, repeated or moved. The length has its own check (`head`), which
//! tells a damaged length from a file that simply ends early: frames are
//! buffered and each buffer written whole (a frame never spans two writes
//! unless it alone outgrows the buffer), and a recording cut short by a
//! crash reads up to its last whole frame. Frames must also come in time order (tick and
//! time strictly increasing) with finite values.
//!
//! Version 3 added each robot's [`Activity`] (acting, frozen by a scenario,
//! or an inert body); version 2 files are still read, every robot acting.
//! Version 4 added each robot's attitude (a quadrotor's roll, pitch and yaw;
//! `None` when level, as a double integrator always is); version 2 and 3
//! files are read as level.

use super::files::{self, WriteError};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::path::Path;
use swarm_shape::Interpretation;

pub const MAGIC: [u8; 8] = *b"SWARMREC";
/// The format version this build writes and reads. Version 1 had no
/// checksums; version 2 (still read) no [`Activity`]; version 3 (still
/// read) no attitude.
pub const VERSION: u32 = 4;
/// The oldest version this build reads.
pub const OLDEST: u32 = 2;
/// Largest record a reader accepts (a frame of 2000 robots is ~250 kB).
const MAX_RECORD: u32 = 1 << 28;
/// Bytes a record adds to its body: length, head and check.
pub const RECORD_OVERHEAD: usize = 12;

/// What the whole recording shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The config's name (file stem).
    #[serde(deserialize_with = "text::one")]
    pub config: String,
    /// Robots (slots) at the start.
    pub robots: u32,
    pub seed: u64,
    /// Tick length, s.
    pub dt: f64,
    /// Ticks between frames (the last tick is always recorded too).
    pub record_every: u64,
    /// Ticks the run was set to last.
    pub ticks: u64,
    /// The shapes, as copied into the run directory (relative to it).
    #[serde(deserialize_with = "text::many")]
    pub shape_files: Vec<String>,
    /// `(tick, shape index)` switches after the first shape.
    pub switches: Vec<(u64, u32)>,
}

/// Strings read where they lie in a record's bytes. bincode reads an owned
/// string by allocating the length its record claims, then reading: a
/// CRC-valid record claiming 2^62 bytes aborted the reader. Read through
/// `deserialize_str` instead, a string borrows its bytes from the record,
/// which holds them or is refused ([`decode`]), and only then is copied.
/// (Sequences are safe as they are: serde allocates at most 1 MiB ahead of
/// the elements it has read, whatever length a record claims.)
mod text {
    use serde::de::{Deserialize, Deserializer, Error, Visitor};
    use std::fmt;

    struct Text(String);

    impl<'de> Deserialize<'de> for Text {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Text, D::Error> {
            struct Words;
            impl Visitor<'_> for Words {
                type Value = Text;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a string")
                }
                fn visit_str<E: Error>(self, v: &str) -> Result<Text, E> {
                    Ok(Text(v.to_owned()))
                }
                fn visit_string<E: Error>(self, v: String) -> Result<Text, E> {
                    Ok(Text(v))
                }
            }
            d.deserialize_str(Words)
        }
    }

    pub fn one<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        Text::deserialize(d).map(|t| t.0)
    }

    pub fn many<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
        Vec::<Text>::deserialize(d).map(|v| v.into_iter().map(|t| t.0).collect())
    }
}

/// A robot's interpretation of the formation (the decoded payload).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Interp {
    pub p: [f64; 2],
    pub v: [f64; 2],
    pub dv: [f64; 2],
    pub phi: f64,
    pub w: f64,
    pub dw: f64,
}

impl From<&Interpretation> for Interp {
    fn from(s: &Interpretation) -> Interp {
        Interp { p: s.p.into(), v: s.v.into(), dv: s.dv.into(), phi: s.phi, w: s.w, dw: s.dw }
    }
}

/// What a live robot is doing when its frame is recorded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activity {
    /// Sensing and commanding as usual (also every robot of a version 2 file).
    #[default]
    Acting,
    /// Frozen by a scenario's `freeze` (not asked; SIGSTOP under `swarm run`).
    Frozen,
    /// Killed with `inert = true`: its body stays, it no longer acts.
    Inert,
}

/// One live robot in a frame. The slot is the operator's handle (robots never
/// see it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    pub slot: u32,
    pub p: [f64; 2],
    pub v: [f64; 2],
    /// `None` before the robot's first broadcast.
    pub interp: Option<Interp>,
    pub activity: Activity,
    /// Roll, pitch and yaw, rad (the Crazyflie's convention,
    /// `swarm_core::dynamics`); `None` when level.
    pub attitude: Option<[f64; 3]>,
}

impl RobotState {
    /// The angle between the robot's thrust axis and vertical, rad (0 when level).
    pub fn tilt(&self) -> f64 {
        self.attitude.map_or(0.0, |[roll, pitch, _]| (roll.cos() * pitch.cos()).clamp(-1.0, 1.0).acos())
    }
}

/// Format version 3's frame: robots without their attitude.
mod v3 {
    use super::{Activity, Interp};
    use serde::Deserialize;

    #[derive(Deserialize)]
    pub struct RobotState {
        pub(super) slot: u32,
        pub(super) p: [f64; 2],
        pub(super) v: [f64; 2],
        pub(super) interp: Option<Interp>,
        pub(super) activity: Activity,
    }

    #[derive(Deserialize)]
    pub struct Frame {
        pub(super) tick: u64,
        pub(super) time: f64,
        pub(super) target: u32,
        pub(super) reference: Option<[f64; 3]>,
        pub(super) robots: Vec<RobotState>,
    }

    impl From<Frame> for super::Frame {
        fn from(f: Frame) -> super::Frame {
            let robots = f
                .robots
                .into_iter()
                .map(|r| super::RobotState {
                    slot: r.slot,
                    p: r.p,
                    v: r.v,
                    interp: r.interp,
                    activity: r.activity,
                    attitude: None,
                })
                .collect();
            super::Frame { tick: f.tick, time: f.time, target: f.target, reference: f.reference, robots }
        }
    }
}

/// Format version 2's frame: robots without their [`Activity`] (read as
/// version 3's, every robot acting).
mod v2 {
    use super::{Activity, Interp};
    use serde::Deserialize;

    #[derive(Deserialize)]
    pub struct RobotState {
        slot: u32,
        p: [f64; 2],
        v: [f64; 2],
        interp: Option<Interp>,
    }

    #[derive(Deserialize)]
    pub struct Frame {
        tick: u64,
        time: f64,
        target: u32,
        reference: Option<[f64; 3]>,
        robots: Vec<RobotState>,
    }

    impl From<Frame> for super::v3::Frame {
        fn from(f: Frame) -> super::v3::Frame {
            let robots = f
                .robots
                .into_iter()
                .map(|r| super::v3::RobotState {
                    slot: r.slot,
                    p: r.p,
                    v: r.v,
                    interp: r.interp,
                    activity: Activity::Acting,
                })
                .collect();
            super::v3::Frame { tick: f.tick, time: f.time, target: f.target, reference: f.reference, robots }
        }
    }
}

/// The swarm at one instant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Ticks done (0: the initial state).
    pub tick: u64,
    pub time: f64,
    /// Index of the target shape.
    pub target: u32,
    /// The reference (x, y, heading), if the run has one.
    pub reference: Option<[f64; 3]>,
    pub robots: Vec<RobotState>,
}

/// Continues the CRC-32 `crc` over `bytes` (`crc32(crc32(0, a), b)` is the
/// CRC of `a` then `b`).
pub fn crc32(crc: u32, bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new_with_initial(crc);
    h.update(bytes);
    h.finalize()
}

/// The checksum chain's start: the magic and version.
fn chain_start(version: u32) -> u32 {
    crc32(crc32(0, &MAGIC), &version.to_le_bytes())
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Why a record could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("encoding a record: {0}")]
    Bincode(#[from] bincode::error::EncodeError),
    #[error("a record over 256 MiB")]
    TooLarge,
}

/// Why a frame could not be appended to the recording.
#[derive(Debug, thiserror::Error)]
pub enum AppendError {
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error("recording.bin: {0}")]
    Io(#[from] std::io::Error),
}

/// The recording's buffered frames could not be written out.
#[derive(Debug, thiserror::Error)]
#[error("recording.bin: {0}")]
pub struct FlushError(#[from] std::io::Error);

/// A record's bytes, chained to `chain`; returns them and the new chain.
fn record<T: Serialize>(value: &T, chain: u32) -> Result<(Vec<u8>, u32), EncodeError> {
    record_of(&bincode::serde::encode_to_vec(value, config())?, chain)
}

/// The record of `body`, chained to `chain`, and the new chain.
fn record_of(body: &[u8], chain: u32) -> Result<(Vec<u8>, u32), EncodeError> {
    let len = u32::try_from(body.len()).ok().filter(|&l| l <= MAX_RECORD).ok_or(EncodeError::TooLarge)?;
    let head = crc32(chain, &len.to_le_bytes());
    let check = crc32(head, body);
    let mut out = Vec::with_capacity(RECORD_OVERHEAD + body.len());
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&head.to_le_bytes());
    out.extend_from_slice(body);
    out.extend_from_slice(&check.to_le_bytes());
    Ok((out, check))
}

/// Streams a recording to a file.
pub struct Writer {
    /// Buffered: a write per frame cost the observer a system call each.
    file: std::io::BufWriter<File>,
    chain: u32,
}

impl Writer {
    /// Creates `path` anew (an earlier file is replaced, a link refused) and
    /// writes the magic, version and header.
    pub fn create(path: &Path, header: &Header) -> Result<Writer, WriteError> {
        let mut file = files::create_fresh(path)?;
        let mut start = MAGIC.to_vec();
        start.extend_from_slice(&VERSION.to_le_bytes());
        let (rec, chain) = record(header, chain_start(VERSION)).map_err(|e| WriteError::Failed(e.to_string()))?;
        start.extend_from_slice(&rec);
        file.write_all(&start).map_err(|e| WriteError::Failed(format!("{}: {e}", path.display())))?;
        Ok(Writer { file: std::io::BufWriter::with_capacity(files::WRITE_BUFFER, file), chain })
    }

    /// Appends one frame, whole. The writer records what it is given; the
    /// reader is the one that refuses frames out of order.
    pub fn frame(&mut self, frame: &Frame) -> Result<(), AppendError> {
        let (rec, chain) = record(frame, self.chain)?;
        self.file.write_all(&rec)?;
        self.chain = chain;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), FlushError> {
        Ok(self.file.flush()?)
    }
}

/// What to do about a damaged recording.
const RECORD_AGAIN: &str = "the file changed after it was written (a flipped bit, a bad copy or an edit); \
     run the experiment again to record it (swarm sim or swarm run with --out)";

/// Why a recording could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read (the reader's own message).
    #[error("cannot read the recording: {0}")]
    Missing(String),
    #[error("not a swarm recording ({0})")]
    NotARecording(NotARecording),
    /// Written by another format version.
    #[error("{}", version_words(*.0))]
    Version(u32),
    /// The header is cut short, damaged or unreadable.
    #[error("the recording's header is unreadable ({0})")]
    BadHeader(HeaderError),
    /// Frame `frame` (0: the first after the header), starting at byte
    /// `offset`, does not match its checksum or does not decode.
    #[error("frame {frame} (at byte {offset}) is damaged: {why}: {RECORD_AGAIN}")]
    Damaged { frame: usize, offset: usize, why: Damage },
    /// Frame `frame` at byte `offset` is whole but its values are wrong: out
    /// of time order, repeated, or not finite.
    #[error("frame {frame} (at byte {offset}): {why}")]
    BadFrame { frame: usize, offset: usize, why: FrameError },
}

fn version_words(v: u32) -> String {
    match v {
        1 => format!(
            "the recording is in format version 1, which has no checksums; this swarm reads versions {OLDEST} to {VERSION} \
             (run the experiment again to record it, or read it with the swarm that wrote it)"
        ),
        v => format!(
            "the recording is in format version {v}; this swarm reads versions {OLDEST} to {VERSION} (use the swarm that wrote it)"
        ),
    }
}

/// Why a file is not a recording at all.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NotARecording {
    #[error("{0} bytes, shorter than the magic and version")]
    Short(usize),
    #[error("it does not start with SWARMREC")]
    Magic,
}

/// Why the recording's header could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HeaderError {
    #[error("the file ends before the header")]
    Missing,
    #[error(transparent)]
    Cut(CutShort),
    #[error("it is damaged: {0}: {RECORD_AGAIN}")]
    Damaged(Damage),
    #[error(transparent)]
    Decode(DecodeError),
    #[error(transparent)]
    Value(HeaderValueError),
}

/// Where a file ends inside a record (a crash while it was written).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CutShort {
    #[error("the file ends {0} bytes into a record's length")]
    InLength(usize),
    #[error("the last record has {have} of its {len} bytes")]
    InBody { have: usize, len: usize },
}

/// A whole record that does not match its checksums, or does not decode.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Damage {
    #[error("its length does not match its checksum")]
    Length,
    #[error("it claims {0} bytes")]
    TooLong(u32),
    #[error("its bytes do not match their checksum")]
    Bytes,
    #[error(transparent)]
    Decode(#[from] DecodeError),
}

/// A record whose checksum matched but whose bytes do not decode: a file
/// made by something other than swarm.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{0} bytes are left over after it")]
    LeftOver(usize),
    /// bincode's own message is Debug text, so it is not shown.
    #[error("its checksum matches but its bytes are not a record of this version")]
    NotThisVersion,
}

/// A header whose values no run has.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HeaderValueError {
    #[error("the tick length dt = {0} is not a positive number")]
    Dt(f64),
    #[error("record_every is 0")]
    RecordEvery,
}

/// A frame whose values are out of range or out of order.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("its time {0} is not a finite time from 0")]
    Time(f64),
    #[error(
        "tick {tick} at {time} s does not come after the previous frame's tick {prev_tick} at {prev_time} s (frames out of order or repeated)"
    )]
    Order { tick: u64, time: f64, prev_tick: u64, prev_time: f64 },
    #[error("tick {tick} is past the run's last tick {last}")]
    PastEnd { tick: u64, last: u64 },
    #[error("its target shape {target} is not one of the {shapes} shapes")]
    Target { target: u32, shapes: usize },
    #[error("robot slot {0} is repeated or out of order")]
    Slot(u32),
    #[error("{what} is {value}, not a finite number")]
    NotFinite { what: String, value: f64 },
}

/// A recording as read: the header, every whole frame, and whether it ended
/// early (a crash cut it: its last frame is incomplete).
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The file's format version ([`OLDEST`] to [`VERSION`]).
    pub version: u32,
    pub header: Header,
    pub frames: Vec<Frame>,
    /// `Some(where)` when the file ends inside a frame.
    pub cut_short: Option<CutShort>,
}

/// What reading one record found.
enum Next<'a> {
    /// The file ends cleanly here.
    End,
    /// The file ends inside this record (a crash while it was written).
    Cut(CutShort),
    /// A whole record whose checksums match: its body.
    Body(&'a [u8]),
    /// A whole record that does not match its checksums.
    Damaged(Damage),
}

/// Reads the record at `*at`, chained to `*chain`; on a whole, matching
/// record moves both past it.
fn next_record<'a>(bytes: &'a [u8], at: &mut usize, chain: &mut u32) -> Next<'a> {
    let rest = &bytes[*at..];
    if rest.is_empty() {
        return Next::End;
    }
    if rest.len() < 8 {
        return Next::Cut(CutShort::InLength(rest.len()));
    }
    let word = |k: usize| u32::from_le_bytes([rest[k], rest[k + 1], rest[k + 2], rest[k + 3]]);
    let (len, head) = (word(0), word(4));
    if head != crc32(*chain, &rest[..4]) {
        return Next::Damaged(Damage::Length);
    }
    if len > MAX_RECORD {
        return Next::Damaged(Damage::TooLong(len));
    }
    let len = len as usize;
    if rest.len() < RECORD_OVERHEAD + len {
        return Next::Cut(CutShort::InBody { have: rest.len().saturating_sub(8), len });
    }
    let body = &rest[8..8 + len];
    let check = word(8 + len);
    if check != crc32(head, body) {
        return Next::Damaged(Damage::Bytes);
    }
    *at += RECORD_OVERHEAD + len;
    *chain = check;
    Next::Body(body)
}

/// Decodes a record whose checksum matched: it can fail only for a file
/// made by something other than swarm. Borrowed from `body`, so a length a
/// record claims for a string is checked against the bytes it holds before
/// anything is allocated (see [`text`]).
fn decode<'a, T: Deserialize<'a>>(body: &'a [u8]) -> Result<T, DecodeError> {
    match bincode::serde::borrow_decode_from_slice::<T, _>(body, config()) {
        Ok((v, used)) if used == body.len() => Ok(v),
        Ok((_, used)) => Err(DecodeError::LeftOver(body.len() - used)),
        Err(_) => Err(DecodeError::NotThisVersion),
    }
}

fn finite(what: &str, xs: &[f64]) -> Result<(), FrameError> {
    match xs.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(FrameError::NotFinite { what: what.into(), value }),
        None => Ok(()),
    }
}

fn check_header(h: &Header) -> Result<(), HeaderValueError> {
    if !(h.dt.is_finite() && h.dt > 0.0) {
        return Err(HeaderValueError::Dt(h.dt));
    }
    if h.record_every == 0 {
        return Err(HeaderValueError::RecordEvery);
    }
    Ok(())
}

/// Range checks of a frame and its order after `prev`.
fn check_frame(h: &Header, prev: Option<&Frame>, f: &Frame) -> Result<(), FrameError> {
    if !(f.time.is_finite() && f.time >= 0.0) {
        return Err(FrameError::Time(f.time));
    }
    if let Some(p) = prev
        && !(f.tick > p.tick && f.time > p.time)
    {
        return Err(FrameError::Order { tick: f.tick, time: f.time, prev_tick: p.tick, prev_time: p.time });
    }
    if f.tick > h.ticks {
        return Err(FrameError::PastEnd { tick: f.tick, last: h.ticks });
    }
    if (f.target as usize) >= h.shape_files.len().max(1) {
        return Err(FrameError::Target { target: f.target, shapes: h.shape_files.len() });
    }
    if let Some(r) = &f.reference {
        finite("the reference", r)?;
    }
    let mut last_slot = None;
    for r in &f.robots {
        if last_slot.is_some_and(|s| r.slot <= s) {
            return Err(FrameError::Slot(r.slot));
        }
        last_slot = Some(r.slot);
        let what = format!("robot {}'s state", r.slot);
        finite(&what, &[r.p[0], r.p[1], r.v[0], r.v[1]])?;
        if let Some(i) = &r.interp {
            finite(&what, &[i.p[0], i.p[1], i.v[0], i.v[1], i.dv[0], i.dv[1], i.phi, i.w, i.dw])?;
        }
        if let Some(a) = &r.attitude {
            finite(&what, a)?;
        }
    }
    Ok(())
}

/// Reads a recording from its bytes.
pub fn parse(bytes: &[u8]) -> Result<Recording, ReadError> {
    if bytes.len() < 12 {
        return Err(ReadError::NotARecording(NotARecording::Short(bytes.len())));
    }
    if bytes[..8] != MAGIC {
        return Err(ReadError::NotARecording(NotARecording::Magic));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if !(OLDEST..=VERSION).contains(&version) {
        return Err(ReadError::Version(version));
    }
    let (mut at, mut chain) = (12, chain_start(version));
    let header: Header = match next_record(bytes, &mut at, &mut chain) {
        Next::Body(body) => {
            let h: Header = decode(body).map_err(|e| ReadError::BadHeader(HeaderError::Decode(e)))?;
            check_header(&h).map_err(|e| ReadError::BadHeader(HeaderError::Value(e)))?;
            h
        }
        Next::End => return Err(ReadError::BadHeader(HeaderError::Missing)),
        Next::Cut(why) => return Err(ReadError::BadHeader(HeaderError::Cut(why))),
        Next::Damaged(why) => return Err(ReadError::BadHeader(HeaderError::Damaged(why))),
    };
    let mut frames: Vec<Frame> = Vec::new();
    let mut cut_short = None;
    loop {
        let (frame, offset) = (frames.len(), at);
        match next_record(bytes, &mut at, &mut chain) {
            Next::End => break,
            Next::Cut(why) => {
                cut_short = Some(why);
                break;
            }
            Next::Damaged(why) => return Err(ReadError::Damaged { frame, offset, why }),
            Next::Body(body) => {
                let f: Frame = match version {
                    2 => decode::<v2::Frame>(body).map(|f| Frame::from(v3::Frame::from(f))),
                    3 => decode::<v3::Frame>(body).map(Frame::from),
                    _ => decode(body),
                }
                .map_err(|e| ReadError::Damaged { frame, offset, why: e.into() })?;
                check_frame(&header, frames.last(), &f).map_err(|why| ReadError::BadFrame { frame, offset, why })?;
                frames.push(f);
            }
        }
    }
    Ok(Recording { version, header, frames, cut_short })
}

/// Reads a recording file.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    let bytes = swarm_experiment::input::read(path, "recording", swarm_experiment::input::Follow::NoLinks)
        .map_err(|e| ReadError::Missing(e.message))?;
    parse(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            config: "t".into(),
            robots: 2,
            seed: 1,
            dt: 0.01,
            record_every: 10,
            ticks: 100,
            shape_files: vec!["shapes/0-a.txt".into(), "shapes/1-b.txt".into()],
            switches: vec![(50, 1)],
        }
    }

    fn frame(tick: u64) -> Frame {
        Frame {
            tick,
            time: tick as f64 * 0.01,
            target: 0,
            reference: Some([1.0, 2.0, 0.3]),
            robots: vec![
                RobotState {
                    slot: 0,
                    p: [1.0, 2.0],
                    v: [0.5, 0.0],
                    interp: None,
                    activity: Activity::Acting,
                    attitude: None,
                },
                RobotState {
                    slot: 1,
                    p: [-1.0, 0.25],
                    v: [0.0, 0.5],
                    interp: Some(Interp { phi: 0.1, ..Default::default() }),
                    activity: Activity::Frozen,
                    attitude: Some([0.1, -0.2, 0.05]),
                },
            ],
        }
    }

    fn write(frames: &[Frame]) -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.bin");
        let mut w = Writer::create(&path, &header()).unwrap();
        for f in frames {
            w.frame(f).unwrap();
        }
        drop(w);
        std::fs::read(path).unwrap()
    }

    fn bytes(frames: usize) -> Vec<u8> {
        write(&(0..frames).map(|k| frame(10 * k as u64)).collect::<Vec<_>>())
    }

    #[test]
    fn crc32_is_the_ieee_one() {
        assert_eq!(crc32(0, b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(crc32(0, b"1234"), b"56789"), 0xCBF4_3926);
    }

    #[test]
    fn every_cut_reads_the_whole_frames_before_it() {
        let full = bytes(3);
        let whole = parse(&full).unwrap();
        assert_eq!(whole.frames.len(), 3);
        assert_eq!(whole.cut_short, None);
        let header_end = 12 + RECORD_OVERHEAD + bincode::serde::encode_to_vec(header(), config()).unwrap().len();
        let frame_len = (full.len() - header_end) / 3;
        for cut in header_end..full.len() {
            let r = parse(&full[..cut]).unwrap();
            let whole_frames = (cut - header_end) / frame_len;
            assert_eq!(r.frames.len(), whole_frames, "cut at {cut}");
            assert_eq!(r.cut_short.is_some(), !(cut - header_end).is_multiple_of(frame_len), "cut at {cut}");
        }
        for cut in 0..header_end {
            assert!(parse(&full[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn every_flipped_bit_is_found() {
        let full = bytes(3);
        let mut missed = Vec::new();
        for at in 0..full.len() {
            for bit in 0..8 {
                let mut b = full.clone();
                b[at] ^= 1 << bit;
                if parse(&b).is_ok() {
                    missed.push((at, bit));
                }
            }
        }
        assert!(missed.is_empty(), "{} of {} flips read as a good recording: {missed:?}", missed.len(), 8 * full.len());
    }

    #[test]
    fn frames_out_of_order_repeated_or_not_finite_are_refused() {
        let (a, b, c) = (frame(0), frame(10), frame(20));
        for (frames, bad) in [
            (vec![a.clone(), c.clone(), b.clone()], 2),
            (vec![a.clone(), b.clone(), b.clone()], 2),
            (vec![a.clone(), Frame { time: 0.0, ..b.clone() }], 1),
        ] {
            match parse(&write(&frames)) {
                Err(ReadError::BadFrame { frame, why, .. }) => {
                    assert_eq!(frame, bad, "{why}");
                    assert!(why.to_string().contains("does not come after"), "{why}");
                }
                other => panic!("{other:?}"),
            }
        }
        let mut nan = b.clone();
        nan.robots[1].p[0] = f64::NAN;
        let e = parse(&write(&[a.clone(), nan])).unwrap_err();
        assert!(e.to_string().contains("frame 1") && e.to_string().contains("not a finite number"), "{e}");
        let e = parse(&write(&[Frame { target: 2, ..a.clone() }])).unwrap_err();
        assert!(e.to_string().contains("target shape 2"), "{e}");
        let e = parse(&write(&[Frame { tick: 101, ..a }])).unwrap_err();
        assert!(e.to_string().contains("past the run's last tick"), "{e}");
    }

    /// Whole records moved, dropped or repeated, each with its own checksums
    /// intact, still break the chain.
    #[test]
    fn records_moved_dropped_or_repeated_break_the_chain() {
        let full = bytes(3);
        let header_end = 12 + RECORD_OVERHEAD + bincode::serde::encode_to_vec(header(), config()).unwrap().len();
        let n = (full.len() - header_end) / 3;
        let rec = |k: usize| &full[header_end + k * n..header_end + (k + 1) * n];
        let head = &full[..header_end];
        for order in [[0, 2, 1].as_slice(), &[0, 1, 1], &[0, 2], &[1, 2]] {
            let b: Vec<u8> = order.iter().fold(head.to_vec(), |mut b, &k| {
                b.extend_from_slice(rec(k));
                b
            });
            assert!(matches!(parse(&b), Err(ReadError::Damaged { .. })), "{order:?}");
        }
    }

    #[test]
    fn another_version_is_named() {
        let mut b = bytes(1);
        b[8] = 7;
        assert_eq!(parse(&b), Err(ReadError::Version(7)));
        assert!(ReadError::Version(7).to_string().contains("version 7"));
        b[8] = 1;
        let e = parse(&b).unwrap_err().to_string();
        assert!(e.contains("version 1, which has no checksums") && e.contains("reads versions 2 to 4"), "{e}");
        b[0] = b'X';
        assert!(matches!(parse(&b), Err(ReadError::NotARecording(_))));
    }

    #[test]
    fn a_damaged_frame_is_named_with_its_place_and_no_debug_text() {
        let mut b = bytes(3);
        let at = b.len() - 30;
        b[at] ^= 0x10;
        let e = parse(&b).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, ReadError::Damaged { frame: 2, .. }), "{text}");
        assert!(text.contains("frame 2 (at byte ") && text.contains("run the experiment again"), "{text}");
        assert!(!text.contains('{'), "{text}");
    }

    /// A recording of `header_body` and then `frames` (raw bodies), each
    /// record's checksums right.
    fn raw(header_body: &[u8], frames: &[Vec<u8>]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&VERSION.to_le_bytes());
        let (rec, mut chain) = record_of(header_body, chain_start(VERSION)).unwrap();
        b.extend_from_slice(&rec);
        for f in frames {
            let (rec, next) = record_of(f, chain).unwrap();
            b.extend_from_slice(&rec);
            chain = next;
        }
        b
    }

    /// A recording in an older format `version`: today's header, then
    /// `frames` as that version wrote them.
    fn older<F: Serialize>(version: u32, frames: &[F]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&version.to_le_bytes());
        let (rec, mut chain) = record(&header(), chain_start(version)).unwrap();
        b.extend_from_slice(&rec);
        for f in frames {
            let (rec, next) = record(f, chain).unwrap();
            b.extend_from_slice(&rec);
            chain = next;
        }
        b
    }

    /// bincode's varint of `n` (standard config): 253 and 8 bytes past u32.
    fn varint(n: u64) -> Vec<u8> {
        bincode::encode_to_vec(n, config()).unwrap()
    }

    /// Whose lengths claim more than the record holds: once an allocation of
    /// 2^62 bytes, which aborted `swarm report` and `swarm export` (exit
    /// 134); now each is a record that does not decode.
    #[test]
    fn lengths_a_record_claims_beyond_its_bytes_are_refused_not_allocated() {
        let good = bincode::serde::encode_to_vec(header(), config()).unwrap();
        assert_eq!(varint(1 << 62)[0], 253);
        // The config's name claims 2^62 bytes (its length is the body's start).
        let mut name = varint(1 << 62);
        name.extend_from_slice(b"t");
        // A shape file's name, and the count of shape files, claim as much.
        let upto_shapes = {
            let h = Header { shape_files: Vec::new(), switches: Vec::new(), ..header() };
            let b = bincode::serde::encode_to_vec(&h, config()).unwrap();
            b[..b.len() - 2].to_vec()
        };
        let with = |tail: &[u8]| [upto_shapes.as_slice(), tail].concat();
        let shape_name = with(&[[1].as_slice(), &varint(1 << 62), b"shapes/0-a.txt"].concat());
        let shape_count = with(&[varint(1 << 62).as_slice(), &[1, b'a']].concat());
        for (what, body) in [("the config", name), ("a shape file", shape_name), ("the shape files", shape_count)] {
            match parse(&raw(&body, &[])) {
                Err(ReadError::BadHeader(HeaderError::Decode(DecodeError::NotThisVersion))) => {}
                other => panic!("{what}: {other:?}"),
            }
        }
        // A frame whose robots claim 2^62 entries.
        let frame = [varint(0), 0f64.to_le_bytes().to_vec(), varint(0), vec![0], varint(1 << 62)].concat();
        match parse(&raw(&good, &[frame])) {
            Err(ReadError::Damaged { frame: 0, why: Damage::Decode(DecodeError::NotThisVersion), .. }) => {}
            other => panic!("{other:?}"),
        }
        // The same header, honest, reads.
        assert_eq!(parse(&raw(&good, &[])).unwrap().header, header());
    }

    /// A version 2 file (no activity per robot) is still read: every robot acting.
    #[test]
    fn a_version_2_recording_reads_with_every_robot_acting() {
        #[derive(Serialize)]
        struct OldRobot {
            slot: u32,
            p: [f64; 2],
            v: [f64; 2],
            interp: Option<Interp>,
        }
        #[derive(Serialize)]
        struct OldFrame {
            tick: u64,
            time: f64,
            target: u32,
            reference: Option<[f64; 3]>,
            robots: Vec<OldRobot>,
        }
        let old = |tick: u64| OldFrame {
            tick,
            time: tick as f64 * 0.01,
            target: 0,
            reference: None,
            robots: vec![OldRobot { slot: 3, p: [1.0, 2.0], v: [0.0; 2], interp: None }],
        };
        let r = parse(&older(2, &[old(0), old(10)])).unwrap();
        assert_eq!(r.version, 2);
        assert_eq!(r.frames.len(), 2);
        assert_eq!(r.frames[1].robots[0].activity, Activity::Acting);
        assert_eq!(r.frames[1].robots[0].p, [1.0, 2.0]);
    }

    /// A version 3 file (no attitude per robot) is still read: every robot level.
    #[test]
    fn a_version_3_recording_reads_with_every_robot_level() {
        #[derive(Serialize)]
        struct OldRobot {
            slot: u32,
            p: [f64; 2],
            v: [f64; 2],
            interp: Option<Interp>,
            activity: Activity,
        }
        #[derive(Serialize)]
        struct OldFrame {
            tick: u64,
            time: f64,
            target: u32,
            reference: Option<[f64; 3]>,
            robots: Vec<OldRobot>,
        }
        let old = |tick: u64| OldFrame {
            tick,
            time: tick as f64 * 0.01,
            target: 0,
            reference: None,
            robots: vec![OldRobot { slot: 3, p: [1.0, 2.0], v: [0.0; 2], interp: None, activity: Activity::Frozen }],
        };
        let r = parse(&older(3, &[old(0), old(10)])).unwrap();
        assert_eq!(r.version, 3);
        let robot = &r.frames[1].robots[0];
        assert_eq!((robot.activity, robot.attitude, robot.tilt()), (Activity::Frozen, None, 0.0));
    }

    /// The tilt is the thrust axis' angle from vertical: roll and pitch
    /// together, whatever the yaw.
    #[test]
    fn a_robots_tilt_is_its_roll_and_pitch_together() {
        let r = |attitude| RobotState { attitude, ..frame(0).robots[0] };
        assert_eq!(r(None).tilt(), 0.0);
        let t = r(Some([0.3, 0.0, 1.0])).tilt();
        assert!((t - 0.3).abs() < 1e-12, "{t}");
        let t = r(Some([0.3, -0.4, 0.0])).tilt();
        assert!((t - (0.3f64.cos() * 0.4f64.cos()).acos()).abs() < 1e-12, "{t}");
    }
}
