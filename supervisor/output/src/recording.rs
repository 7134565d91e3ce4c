//! `recording.bin`: every live robot's position, velocity and interpretation
//! over time.
//!
//! Layout: the magic `SWARMREC`, the format version (u32, little-endian), then
//! length-prefixed records (u32 little-endian byte count, then the record in
//! bincode 2 with serde, standard config): first the [`Header`], then one
//! [`Frame`] after another. Each frame is written whole with one `write`, so a
//! recording cut short by a crash still reads up to its last whole frame.

use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::path::Path;
use swarm_formation::negotiation::Interpretation;

pub const MAGIC: [u8; 8] = *b"SWARMREC";
/// The format version this build writes and reads.
pub const VERSION: u32 = 1;
/// Largest record a reader accepts (a frame of 2000 robots is ~250 kB).
const MAX_RECORD: u32 = 1 << 28;

/// What the whole recording shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The config's name (file stem).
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
    pub shape_files: Vec<String>,
    /// `(tick, shape index)` switches after the first shape.
    pub switches: Vec<(u64, u32)>,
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
        Interp { p: s.p, v: s.v, dv: s.dv, phi: s.phi, w: s.w, dw: s.dw }
    }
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

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

fn record<T: Serialize>(value: &T) -> Result<Vec<u8>, String> {
    let body = bincode::serde::encode_to_vec(value, config()).map_err(|e| format!("encoding a record: {e}"))?;
    let len = u32::try_from(body.len()).map_err(|_| "a record over 4 GiB".to_string())?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&body);
    Ok(out)
}

/// Streams a recording to a file.
pub struct Writer {
    file: File,
    buf: Vec<u8>,
}

impl Writer {
    /// Creates (or truncates) `path` and writes the magic, version and header.
    pub fn create(path: &Path, header: &Header) -> Result<Writer, String> {
        let mut file = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut start = MAGIC.to_vec();
        start.extend_from_slice(&VERSION.to_le_bytes());
        start.extend_from_slice(&record(header)?);
        file.write_all(&start).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Writer { file, buf: Vec::new() })
    }

    /// Appends one frame, whole.
    pub fn frame(&mut self, frame: &Frame) -> Result<(), String> {
        self.buf = record(frame)?;
        self.file.write_all(&self.buf).map_err(|e| format!("recording.bin: {e}"))
    }

    pub fn flush(&mut self) -> Result<(), String> {
        self.file.flush().map_err(|e| format!("recording.bin: {e}"))
    }
}

/// Why a recording could not be read at all.
#[derive(Clone, Debug, PartialEq)]
pub enum ReadError {
    Missing(String),
    NotARecording(String),
    /// Written by another format version.
    Version(u32),
    /// The header is cut short or unreadable.
    BadHeader(String),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Missing(e) => write!(f, "cannot read the recording: {e}"),
            ReadError::NotARecording(why) => write!(f, "not a swarm recording ({why})"),
            ReadError::Version(v) => write!(
                f,
                "the recording is in format version {v}; this swarm reads version {VERSION} (use the swarm that wrote it)"
            ),
            ReadError::BadHeader(why) => write!(f, "the recording's header is unreadable ({why})"),
        }
    }
}

/// A recording as read: the header, every whole frame, and whether it ended
/// early (a crash cut it: its last frame is incomplete or unreadable).
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    pub header: Header,
    pub frames: Vec<Frame>,
    /// `Some(why)` when the file ends inside a frame.
    pub cut_short: Option<String>,
}

/// Reads one length-prefixed record: `Ok(None)` at a clean end of file.
fn next_record<'a>(bytes: &'a [u8], at: &mut usize) -> Result<Option<&'a [u8]>, String> {
    let rest = &bytes[*at..];
    if rest.is_empty() {
        return Ok(None);
    }
    if rest.len() < 4 {
        return Err(format!("{} stray bytes at the end", rest.len()));
    }
    let len = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
    if len > MAX_RECORD {
        return Err(format!("a record claims {len} bytes"));
    }
    let len = len as usize;
    if rest.len() < 4 + len {
        return Err(format!("the last record has {} of its {len} bytes", rest.len() - 4));
    }
    *at += 4 + len;
    Ok(Some(&rest[4..4 + len]))
}

fn decode<T: for<'de> Deserialize<'de>>(body: &[u8]) -> Result<T, String> {
    match bincode::serde::decode_from_slice::<T, _>(body, config()) {
        Ok((v, used)) if used == body.len() => Ok(v),
        Ok((_, used)) => Err(format!("{} bytes left over in a record", body.len() - used)),
        Err(e) => Err(e.to_string()),
    }
}

/// Reads a recording from its bytes.
pub fn parse(bytes: &[u8]) -> Result<Recording, ReadError> {
    if bytes.len() < 12 {
        return Err(ReadError::NotARecording(format!("{} bytes, shorter than the magic and version", bytes.len())));
    }
    if bytes[..8] != MAGIC {
        return Err(ReadError::NotARecording("it does not start with SWARMREC".into()));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != VERSION {
        return Err(ReadError::Version(version));
    }
    let mut at = 12;
    let header: Header = match next_record(bytes, &mut at) {
        Ok(Some(body)) => decode(body).map_err(ReadError::BadHeader)?,
        Ok(None) => return Err(ReadError::BadHeader("the file ends before the header".into())),
        Err(e) => return Err(ReadError::BadHeader(e)),
    };
    let mut frames = Vec::new();
    let mut cut_short = None;
    loop {
        match next_record(bytes, &mut at) {
            Ok(None) => break,
            Ok(Some(body)) => match decode::<Frame>(body) {
                Ok(f) => frames.push(f),
                Err(e) => {
                    cut_short = Some(format!("frame {} is unreadable: {e}", frames.len()));
                    break;
                }
            },
            Err(e) => {
                cut_short = Some(e);
                break;
            }
        }
    }
    Ok(Recording { header, frames, cut_short })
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
            shape_files: vec!["shapes/0-a.txt".into()],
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
                RobotState { slot: 0, p: [1.0, 2.0], v: [0.5, 0.0], interp: None },
                RobotState {
                    slot: 1,
                    p: [-1.0, 0.25],
                    v: [0.0, 0.5],
                    interp: Some(Interp { phi: 0.1, ..Default::default() }),
                },
            ],
        }
    }

    fn bytes(frames: usize) -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.bin");
        let mut w = Writer::create(&path, &header()).unwrap();
        for k in 0..frames {
            w.frame(&frame(10 * k as u64)).unwrap();
        }
        drop(w);
        std::fs::read(path).unwrap()
    }

    #[test]
    fn every_cut_reads_the_whole_frames_before_it() {
        let full = bytes(3);
        let whole = parse(&full).unwrap();
        assert_eq!(whole.frames.len(), 3);
        assert_eq!(whole.cut_short, None);
        let header_end = 12 + 4 + bincode::serde::encode_to_vec(header(), config()).unwrap().len();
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
    fn another_version_is_named() {
        let mut b = bytes(1);
        b[8] = 7;
        assert_eq!(parse(&b), Err(ReadError::Version(7)));
        assert!(ReadError::Version(7).to_string().contains("version 7"));
        b[0] = b'X';
        assert!(matches!(parse(&b), Err(ReadError::NotARecording(_))));
    }
}
