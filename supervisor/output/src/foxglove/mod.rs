//! `swarm export RUN_DIR --mcap`: a run directory as one MCAP file for
//! Foxglove, on four topics, every message stamped with the simulated time:
//!
//! ```text
//! /robots   foxglove.SceneUpdate  one per frame: a sphere per live robot (frozen
//!                                 and inert ones in colours of their own; a
//!                                 quadrotor's posed to its attitude, with an arrow
//!                                 along its thrust axis)
//! /shape    foxglove.SceneUpdate  one per frame: the target shape's black cells as
//!                                 cubes, placed as `swarm report` draws it (at the
//!                                 mean interpretation), and the reference as an arrow
//! /metrics  swarm.Metrics         one per row of metrics.csv (JSON)
//! /events   foxglove.Log          one per row of events.csv, level INFO
//! ```
//!
//! The well-known messages are the Foxglove SDK's (`foxglove::messages`):
//! protobuf, with the SDK's schemas ([`scene`]); the live Foxglove channel
//! (`--foxglove`, `swarm-serve`) sends the very same `/robots` and `/shape`.
//!
//! Input is a [`RunDir`] as the untrusted reader returned it: every value is
//! already checked. The file is written under a temporary name and renamed
//! into place ([`crate::files`]).

mod metrics;
pub mod scene;

pub use self::metrics::{MESSAGE_ENCODING, METRICS_SCHEMA, SCHEMA_ENCODING};
pub use self::scene::{WORLD, nanos, timestamp};

use self::metrics::Metrics;
use super::files::{DEFAULT_MODE, Pending, WriteError};
use super::rundir::{EVENTS, Event, RunDir};
use foxglove::Encode;
use foxglove::messages::{Log, SceneUpdate, log::Level};
use mcap::{Compression, WriteOptions};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;
use swarm_experiment::observer::Sample;

pub use super::rundir::MCAP;

pub const ROBOTS: &str = "/robots";
pub const SHAPE: &str = "/shape";
pub const METRICS: &str = "/metrics";
pub const EVENTS_TOPIC: &str = "/events";

/// How many messages went on each topic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Written {
    pub robots: usize,
    pub shape: usize,
    pub metrics: usize,
    pub events: usize,
}

fn metrics(s: &Sample) -> Metrics {
    Metrics {
        time_s: s.time,
        robots: s.robots,
        entering: s.entering,
        coverage: s.coverage,
        uniformity: s.uniformity,
        min_distance_m: s.min_distance,
        contacts: s.contacts,
        collisions: s.collisions,
        negotiation_error_m: s.negotiation_error,
        mean_speed_mps: s.mean_speed,
    }
}

/// The event's line: `kill_start 2 robots, random 2 of 32: ok`.
fn event_text(e: &Event) -> String {
    let mut text = format!("{} {} robots", e.action, e.targets);
    if !e.selection.is_empty() {
        text.push_str(&format!(", {}", e.selection));
    }
    if !e.outcome.is_empty() {
        text.push_str(&format!(": {}", e.outcome));
    }
    text
}

/// `index`: the event's row, 0 the first after the header (line 2).
fn log(e: &Event, index: usize) -> Log {
    Log {
        timestamp: Some(timestamp(e.time)),
        level: Level::Info as i32,
        message: event_text(e),
        name: "scenario".into(),
        file: EVENTS.into(),
        line: (index + 2).min(u32::MAX as usize) as u32,
    }
}

/// Why a message or record could not be written into the MCAP file.
#[derive(Debug, thiserror::Error)]
enum McapWriteError {
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Mcap(#[from] mcap::McapError),
    #[error("encoding a message: {0}")]
    Encode(#[source] <SceneUpdate as Encode>::Error),
}

/// The MCAP writer with its channels, counting what goes on each.
struct Sink<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    channels: [u16; 4],
    sequence: [u32; 4],
}

/// A channel's schema and message encoding.
struct Spec {
    topic: &'static str,
    schema: foxglove::Schema,
    message_encoding: String,
}

/// A channel of one of the SDK's messages.
fn sdk<T: Encode>(topic: &'static str) -> Spec {
    let schema = T::get_schema().expect("the SDK's well-known messages have schemas");
    Spec { topic, schema, message_encoding: T::get_message_encoding() }
}

/// The topics, in the order of [`Sink::channels`].
fn topics() -> [Spec; 4] {
    let metrics = foxglove::Schema::new(metrics::METRICS, SCHEMA_ENCODING, METRICS_SCHEMA.as_bytes());
    [
        sdk::<SceneUpdate>(ROBOTS),
        sdk::<SceneUpdate>(SHAPE),
        Spec { topic: METRICS, schema: metrics, message_encoding: MESSAGE_ENCODING.into() },
        sdk::<Log>(EVENTS_TOPIC),
    ]
}

/// A message's bytes on its channel.
trait Body {
    fn body(&self) -> Result<Vec<u8>, McapWriteError>;
}

impl Body for SceneUpdate {
    fn body(&self) -> Result<Vec<u8>, McapWriteError> {
        let mut buf = Vec::with_capacity(Encode::encoded_len(self).unwrap_or(1024));
        Encode::encode(self, &mut buf).map_err(McapWriteError::Encode)?;
        Ok(buf)
    }
}

impl Body for Log {
    fn body(&self) -> Result<Vec<u8>, McapWriteError> {
        let mut buf = Vec::with_capacity(Encode::encoded_len(self).unwrap_or(128));
        Encode::encode(self, &mut buf).map_err(McapWriteError::Encode)?;
        Ok(buf)
    }
}

impl Body for Metrics {
    fn body(&self) -> Result<Vec<u8>, McapWriteError> {
        Ok(serde_json::to_vec(self)?)
    }
}

impl<W: Write + Seek> Sink<W> {
    fn open(w: W) -> mcap::McapResult<Sink<W>> {
        let mut mcap = WriteOptions::new().compression(Some(Compression::Lz4)).create(w)?;
        let mut channels = [0; 4];
        for (k, spec) in topics().iter().enumerate() {
            // The same schema twice is stored once (the writer dedups it).
            let s = &spec.schema;
            let id = mcap.add_schema(&s.name, &s.encoding, &s.data)?;
            channels[k] = mcap.add_channel(id, spec.topic, &spec.message_encoding, &BTreeMap::new())?;
        }
        Ok(Sink { mcap, channels, sequence: [0; 4] })
    }

    /// Writes `message` on topic `k` (an index into [`topics`]) at `time`.
    fn put(&mut self, k: usize, time: f64, message: &impl Body) -> Result<(), McapWriteError> {
        let data = message.body()?;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[k],
            sequence: self.sequence[k],
            log_time: nanos(time),
            publish_time: nanos(time),
        };
        self.mcap.write_to_known_channel(&header, &data)?;
        self.sequence[k] += 1;
        Ok(())
    }

    fn written(&self) -> Written {
        let n = |k: usize| self.sequence[k] as usize;
        Written { robots: n(0), shape: n(1), metrics: n(2), events: n(3) }
    }
}

/// What the run directory says about the run, as MCAP metadata `swarm`.
fn run_metadata(rd: &RunDir) -> mcap::records::Metadata {
    let m = &rd.manifest;
    let h = &rd.recording.header;
    let pairs = [
        ("config", m.config_name.clone()),
        ("executor", m.executor.clone()),
        ("created_utc", m.created_utc.clone()),
        ("swarm_version", m.swarm_version.clone()),
        ("robots", h.robots.to_string()),
        ("seed", h.seed.to_string()),
        ("dt_s", h.dt.to_string()),
    ];
    mcap::records::Metadata {
        name: "swarm".into(),
        metadata: pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
    }
}

/// Every message in time order: before each frame, the metric rows and
/// events up to its time.
fn write_all<W: Write + Seek>(sink: &mut Sink<W>, rd: &RunDir) -> Result<(), McapWriteError> {
    sink.mcap.write_metadata(&run_metadata(rd))?;
    let samples = rd.samples.as_deref().unwrap_or_default();
    let (mut s, mut e) = (0, 0);
    let mut until = |sink: &mut Sink<W>, t: f64| -> Result<(), McapWriteError> {
        while let Some(row) = samples.get(s).filter(|r| r.time <= t) {
            sink.put(2, row.time, &metrics(row))?;
            s += 1;
        }
        while let Some(ev) = rd.events.get(e).filter(|ev| ev.time <= t) {
            sink.put(3, ev.time, &log(ev, e))?;
            e += 1;
        }
        Ok(())
    };
    for frame in &rd.recording.frames {
        until(sink, frame.time)?;
        sink.put(0, frame.time, &scene::robots(frame, rd.exp.robot.r_body))?;
        sink.put(1, frame.time, &scene::shape(&rd.exp, &rd.exp.formation.shapes, frame))?;
    }
    until(sink, f64::INFINITY)
}

/// Writes the run as MCAP to `path` (under a temporary name, renamed into
/// place: never through a link); returns the messages per topic.
pub fn mcap(rd: &RunDir, path: &Path) -> Result<Written, WriteError> {
    let mut out = Pending::create(path, DEFAULT_MODE)?;
    let failed = |e: McapWriteError| WriteError::Failed(format!("{}: {e}", path.display()));
    let written = {
        let mut sink = Sink::open(out.writer()).map_err(|e| failed(e.into()))?;
        write_all(&mut sink, rd).map_err(failed)?;
        sink.mcap.finish().map_err(|e| failed(e.into()))?;
        sink.written()
    };
    out.commit()?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_lines_read_as_sentences() {
        let e = Event {
            time: 0.5,
            action: "kill_start".into(),
            targets: "2".into(),
            selection: "random 2 of 32".into(),
            outcome: "ok".into(),
        };
        assert_eq!(event_text(&e), "kill_start 2 robots, random 2 of 32: ok");
        let end = Event { selection: String::new(), outcome: "ended".into(), ..e };
        assert_eq!(log(&end, 3).message, "kill_start 2 robots: ended");
        assert_eq!(log(&end, 3).line, 5);
    }
}
