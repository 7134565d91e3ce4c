//! `swarm export RUN_DIR --mcap`: a run directory as one MCAP file for
//! Foxglove, on four topics, every message stamped with the simulated time:
//!
//! ```text
//! /robots   foxglove.SceneUpdate  one per frame: a sphere per live robot (a
//!                                 quadrotor's posed to its attitude, with an arrow
//!                                 along its thrust axis)
//! /shape    foxglove.SceneUpdate  one per frame: the target shape's black cells as
//!                                 cubes, placed as `swarm report` draws it (at the
//!                                 mean interpretation), and the reference as an arrow
//! /metrics  swarm.Metrics         one per row of metrics.csv
//! /events   foxglove.Log          one per row of events.csv, level INFO
//! ```
//!
//! Entities are in the frame `world` (metres, z up; the swarm lives in the
//! plane z = 0). Every SceneUpdate first deletes the topic's older entities,
//! so a robot that left is gone from the next frame on. Robot entities are
//! named by slot, the operator's handle (as in `--csv`); robots never see it.
//!
//! Input is a [`RunDir`] as the untrusted reader returned it: every value is
//! already checked. The file is written under a temporary name and renamed
//! into place ([`crate::files`]).

mod schemas;

use self::schemas::{
    Arrow, Color, DELETE_ALL, INFO, Log, Metrics, Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate,
    Solid, Time, Vector3,
};
use super::figures::placement;
use super::files::{DEFAULT_MODE, Pending, WriteError};
use super::recording::Frame;
use super::rundir::{EVENTS, Event, RunDir};
use mcap::{Compression, WriteOptions};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;
use swarm_experiment::config::Experiment;
use swarm_experiment::observer::Sample;
use swarm_shape::GrayShape;

pub use super::rundir::MCAP;

pub const ROBOTS: &str = "/robots";
pub const SHAPE: &str = "/shape";
pub const METRICS: &str = "/metrics";
pub const EVENTS_TOPIC: &str = "/events";

/// The frame every entity is placed in.
pub const WORLD: &str = "world";

const ROBOT: Color = Color { r: 25.0 / 255.0, g: 25.0 / 255.0, b: 35.0 / 255.0, a: 1.0 };
const CELL: Color = Color { r: 176.0 / 255.0, g: 206.0 / 255.0, b: 240.0 / 255.0, a: 0.8 };
const REFERENCE: Color = Color { r: 200.0 / 255.0, g: 30.0 / 255.0, b: 30.0 / 255.0, a: 1.0 };
/// Thickness of the shape's cells, m (a slab just under the plane).
const SLAB: f64 = 0.01;

/// How many messages went on each topic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Written {
    pub robots: usize,
    pub shape: usize,
    pub metrics: usize,
    pub events: usize,
}

/// Nanoseconds of a simulated time in seconds (checked finite and
/// non-negative by the reader; `as` saturates anything else).
fn nanos(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

fn at(t: f64) -> Time {
    Time::from_nanos(nanos(t))
}

fn flat(x: f64, y: f64, z: f64, heading: f64) -> Pose {
    Pose { position: Vector3 { x, y, z }, orientation: Quaternion::about_z(heading) }
}

/// An entity of the frame `world`, shown until replaced.
fn entity(time: f64, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: at(time),
        frame_id: WORLD,
        id,
        lifetime: Time::default(),
        frame_locked: false,
        arrows: Vec::new(),
        cubes: Vec::new(),
        spheres: Vec::new(),
    }
}

/// A SceneUpdate that replaces everything the topic showed before `time`.
fn replacing(time: f64, entities: Vec<SceneEntity>) -> SceneUpdate {
    SceneUpdate {
        deletions: vec![SceneEntityDeletion { timestamp: at(time), kind: DELETE_ALL, id: String::new() }],
        entities,
    }
}

/// `/robots` of a frame: a sphere of the body's diameter per live robot,
/// resting on the plane; a quadrotor's sphere carries its attitude in its
/// pose, and an arrow along its thrust axis shows its lean.
fn robots(frame: &Frame, r_body: f64) -> SceneUpdate {
    let d = 2.0 * r_body;
    let entities = frame
        .robots
        .iter()
        .map(|r| {
            let mut e = entity(frame.time, format!("robot/{}", r.slot));
            let size = Vector3 { x: d, y: d, z: d };
            let mut pose = flat(r.p[0], r.p[1], r_body, 0.0);
            if let Some(a) = r.attitude {
                pose.orientation = Quaternion::of_attitude(a);
                e.arrows.push(Arrow {
                    pose: Pose { orientation: Quaternion::thrust_arrow(a), ..pose },
                    shaft_length: 2.0 * r_body,
                    shaft_diameter: r_body / 4.0,
                    head_length: r_body,
                    head_diameter: r_body / 2.0,
                    color: ROBOT,
                });
            }
            e.spheres.push(Solid { pose, size, color: ROBOT });
            e
        })
        .collect();
    replacing(frame.time, entities)
}

/// The black cells of `shape`, row by row, as runs `(y, x_first, x_last)`:
/// one cube per run draws the same cells with far fewer primitives (a
/// 3x-scaled triangle has about 1200 cells but 40 runs).
fn black_runs(shape: &GrayShape) -> Vec<(usize, usize, usize)> {
    let mut runs = Vec::new();
    for y in 0..shape.height {
        let row = &shape.xi[y * shape.width..(y + 1) * shape.width];
        let mut x = 0;
        while x < row.len() {
            if row[x] == 0.0 {
                let first = x;
                while x + 1 < row.len() && row[x + 1] == 0.0 {
                    x += 1;
                }
                runs.push((y, first, x));
            }
            x += 1;
        }
    }
    runs
}

/// `/shape` of a frame: the target shape's black cells placed as `swarm
/// report` places them, and the reference, if the run has one.
fn shape(exp: &Experiment, frame: &Frame) -> SceneUpdate {
    let mut entities = Vec::new();
    if let Some((shape, pl)) = placement(exp, frame) {
        let mut cells = entity(frame.time, "shape".into());
        for (y, first, last) in black_runs(shape) {
            let centre = pl.to_world([(first + last) as f64 / 2.0, y as f64].into());
            cells.cubes.push(Solid {
                pose: flat(centre[0], centre[1], -SLAB / 2.0, pl.heading),
                size: Vector3 { x: (last - first + 1) as f64 * pl.cell, y: pl.cell, z: SLAB },
                color: CELL,
            });
        }
        entities.push(cells);
    }
    if let Some([x, y, heading]) = frame.reference {
        let mut e = entity(frame.time, "reference".into());
        let r = exp.robot.r_body;
        e.arrows.push(Arrow {
            pose: flat(x, y, r, heading),
            shaft_length: 4.0 * r,
            shaft_diameter: r / 2.0,
            head_length: 2.0 * r,
            head_diameter: r,
            color: REFERENCE,
        });
        entities.push(e);
    }
    replacing(frame.time, entities)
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
    Log { timestamp: at(e.time), level: INFO, message: event_text(e), name: "scenario", file: EVENTS, line: index + 2 }
}

/// Why a message or record could not be written into the MCAP file.
#[derive(Debug, thiserror::Error)]
enum McapWriteError {
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Mcap(#[from] mcap::McapError),
}

/// The MCAP writer with its channels, counting what goes on each.
struct Sink<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    channels: [u16; 4],
    sequence: [u32; 4],
}

/// The topics, in the order of [`Sink::channels`].
const TOPICS: [(&str, &str, &str); 4] = [
    (ROBOTS, schemas::SCENE_UPDATE, schemas::SCENE_UPDATE_SCHEMA),
    (SHAPE, schemas::SCENE_UPDATE, schemas::SCENE_UPDATE_SCHEMA),
    (METRICS, schemas::METRICS, schemas::METRICS_SCHEMA),
    (EVENTS_TOPIC, schemas::LOG, schemas::LOG_SCHEMA),
];

impl<W: Write + Seek> Sink<W> {
    fn open(w: W) -> mcap::McapResult<Sink<W>> {
        let mut mcap = WriteOptions::new().compression(Some(Compression::Lz4)).create(w)?;
        let mut channels = [0; 4];
        for (k, (topic, name, schema)) in TOPICS.iter().enumerate() {
            // The same schema twice is stored once (the writer dedups it).
            let id = mcap.add_schema(name, schemas::SCHEMA_ENCODING, schema.as_bytes())?;
            channels[k] = mcap.add_channel(id, topic, schemas::MESSAGE_ENCODING, &BTreeMap::new())?;
        }
        Ok(Sink { mcap, channels, sequence: [0; 4] })
    }

    /// Writes `message` on topic `k` (an index into [`TOPICS`]) at `time`.
    fn put<T: Serialize>(&mut self, k: usize, time: f64, message: &T) -> Result<(), McapWriteError> {
        let data = serde_json::to_vec(message)?;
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
        sink.put(0, frame.time, &robots(frame, rd.exp.robot.r_body))?;
        sink.put(1, frame.time, &shape(&rd.exp, frame))?;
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
    use swarm_shape::shape::BinaryGrid;

    #[test]
    fn runs_cover_exactly_the_black_cells() {
        let grid = BinaryGrid::parse_ascii("#.##\n####\n..#.\n").unwrap();
        let shape = GrayShape::new(&grid, 1);
        let runs = black_runs(&shape);
        let mut from_runs: Vec<(usize, usize)> =
            runs.iter().flat_map(|&(y, a, b)| (a..=b).map(move |x| (x, y))).collect();
        from_runs.sort_unstable();
        let mut black: Vec<(usize, usize)> = (0..shape.height)
            .flat_map(|y| (0..shape.width).map(move |x| (x, y)))
            .filter(|&(x, y)| shape.xi[y * shape.width + x] == 0.0)
            .collect();
        black.sort_unstable();
        assert_eq!(from_runs, black);
        assert_eq!(black.len(), 8);
        // Rows "#.##", "####", "..#.": 2 + 1 + 1 runs.
        assert_eq!(runs.len(), 4, "{runs:?}");
    }

    #[test]
    fn times_are_whole_nanoseconds() {
        assert_eq!(nanos(0.0), 0);
        assert_eq!(nanos(0.1), 100_000_000);
        assert_eq!(nanos(20.0), 20_000_000_000);
        assert_eq!(at(2.5), Time { sec: 2, nsec: 500_000_000 });
        // Out-of-range values saturate rather than panic (the reader refuses them).
        assert_eq!(nanos(-1.0), 0);
        assert_eq!(nanos(f64::INFINITY), u64::MAX);
    }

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
