//! The run directory: what `swarm sim` and `swarm run` write, and reading it
//! back for `swarm report` and `swarm export`.
//!
//! ```text
//! RUN_DIR/
//!   manifest.json    format name and version, executor, original config path, shapes
//!   config.toml      the config's text, as read
//!   overrides.json   the command-line overrides (seed, robots, shape, duration, mode, agent)
//!   shapes/          copies of every shape file (i-name), so the run reloads anywhere
//!   metrics.csv      one row per metric sample
//!   events.csv       time,action,targets,selection,outcome (scenarios; header only for now)
//!   recording.bin    frames of positions, velocities, interpretations (see `recording`)
//!   summary.json     the `--json` object (written when the run ends)
//!   latency.hdr      `swarm run` only: loop-latency HDR histograms, `name base64` per line
//!   latency.csv      `swarm run` only: the loop's p50 and p99 per metric sample (see `latency`)
//!   scenario.toml    the scenario the run played, as written (runs with one)
//!   stderr/          `swarm run` only: each robot process's stderr, robot-<slot>.txt (a
//!                    standby never given a slot: standby-<pid>.txt), bounded
//!   (later)          report.md and figures (`swarm report`), trajectories.csv and run.mcap (`swarm export`)
//! ```

//!
//! Every file is written without following a link (see [`crate::files`]);
//! [`open`] reads a directory back as untrusted data (see [`read`]).

mod latency;
mod read;
mod values;

pub use latency::{LATENCY_SERIES, LATENCY_SERIES_HEADER, write_latency_series};
pub use read::{Event, RunDir, csv_fields, open};
pub use swarm_core::latency::{LatencyRow, Percentiles};

use super::files::{self, WriteError};
use super::recording::{self, Activity, Frame, Header, Interp, RobotState};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use swarm_core::dynamics::Attitude;
use swarm_core::{Broadcast, Reference, World};
use swarm_experiment::config::{Experiment, Mode, Overrides, Wake};
use swarm_experiment::error::InputError;
use swarm_experiment::freezes::Freezes;
use swarm_experiment::input::Follow;
use swarm_experiment::observer::{Observed, RecordError, Recorder, Sample};
use swarm_experiment::start::start;
use swarm_shape::interpretation::read;

/// Names the run directory format.
pub const FORMAT: &str = "swarm-run";
/// The run directory version this build writes and reads.
pub const VERSION: u32 = 1;

pub const MANIFEST: &str = "manifest.json";
pub const CONFIG: &str = "config.toml";
pub const OVERRIDES: &str = "overrides.json";
pub const METRICS: &str = "metrics.csv";
pub const EVENTS: &str = "events.csv";
/// The scenario the run played, as it was written.
pub const SCENARIO: &str = "scenario.toml";
pub const RECORDING: &str = "recording.bin";
pub const SUMMARY: &str = "summary.json";
pub const LATENCY: &str = "latency.hdr";
/// `swarm report`'s page and `swarm export`'s default file.
pub const REPORT: &str = "report.md";
pub const TRAJECTORIES: &str = "trajectories.csv";
/// `swarm export --mcap`'s default file.
pub const MCAP: &str = "run.mcap";
/// `swarm run`'s folder of the robots' stderr files.
pub const STDERR: &str = "stderr";

pub const METRICS_HEADER: &str = "time_s,robots,entering,coverage,uniformity,min_distance_m,contacts,collisions,negotiation_error_m,mean_speed_mps,groups,largest_group";
/// `metrics.csv` as it was before the sensing graph's groups were counted
/// (still read: its rows have no groups).
pub const METRICS_HEADER_BEFORE_GROUPS: &str =
    "time_s,robots,entering,coverage,uniformity,min_distance_m,contacts,collisions,negotiation_error_m,mean_speed_mps";
pub const EVENTS_HEADER: &str = "time,action,targets,selection,outcome";

/// What `manifest.json` holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    /// `sim` or `run`.
    pub executor: String,
    /// The config file as given, and made absolute.
    pub config_path: String,
    pub config_name: String,
    pub created_utc: String,
    pub swarm_version: String,
    /// The copied shapes, relative to the run directory: the first, then one
    /// per switch.
    pub shapes: Vec<String>,
}

/// The overrides of a run, as stored.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StoredOverrides {
    pub seed: Option<u64>,
    pub robots: Option<u64>,
    /// The shape file given with `--shape` (its copy is `shapes/0-…`).
    pub shape: Option<String>,
    pub duration: Option<f64>,
    pub mode: Option<Mode>,
    /// `swarm run --agent`, as its words (for the record: nothing reads a
    /// run directory to start a program).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent: Option<Vec<String>>,
    /// `swarm run --wake`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wake: Option<Wake>,
}

impl StoredOverrides {
    pub fn of(over: &Overrides) -> StoredOverrides {
        StoredOverrides {
            seed: over.seed,
            robots: over.robots,
            shape: over.shape.as_ref().map(|p| p.display().to_string()),
            duration: over.duration,
            mode: over.mode,
            agent: over.agent.clone(),
            wake: over.wake,
        }
    }
}

/// Every file a run writes into its directory.
const OUTPUTS: [&str; 13] = [
    MANIFEST,
    CONFIG,
    OVERRIDES,
    METRICS,
    EVENTS,
    SCENARIO,
    RECORDING,
    SUMMARY,
    LATENCY,
    LATENCY_SERIES,
    REPORT,
    TRAJECTORIES,
    MCAP,
];

/// The permission bits of a file the user gave (a copy keeps them).
fn mode_of(path: &Path) -> u32 {
    std::fs::metadata(path).map_or(files::DEFAULT_MODE, |m| m.permissions().mode() & 0o777)
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time, UTC.
pub fn utc_stamp(secs: u64) -> String {
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

fn now_stamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    utc_stamp(secs)
}

/// Makes the output directory: `out` if given (created if need be), else a
/// fresh `runs/<name>-<UTC time>` (with `-2`, `-3`, … if that exists). Returns
/// it as an absolute path.
pub fn claim(out: Option<&Path>, name: &str) -> Result<PathBuf, InputError> {
    let dir = match out {
        Some(d) => {
            std::fs::create_dir_all(d)
                .map_err(|e| InputError::new(Some(d), format!("cannot create the output directory: {e}")))?;
            d.to_path_buf()
        }
        None => {
            let runs = Path::new("runs");
            std::fs::create_dir_all(runs)
                .map_err(|e| InputError::new(Some(runs), format!("cannot create the runs directory: {e}")))?;
            let stem = format!("{name}-{}", now_stamp());
            let mut k = 1;
            loop {
                let d = if k == 1 { runs.join(&stem) } else { runs.join(format!("{stem}-{k}")) };
                match std::fs::create_dir(&d) {
                    Ok(()) => break d,
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => k += 1,
                    Err(e) => return Err(InputError::new(Some(&d), format!("cannot create the run directory: {e}"))),
                }
            }
        }
    };
    std::path::absolute(&dir).map_err(|e| InputError::new(Some(&dir), format!("cannot resolve the directory: {e}")))
}

/// An earlier run's robot stderr files: removed (their folder stays); a
/// link or a file there is refused, and so is anything in it but files.
fn remove_stale_stderr(folder: &Path) -> Result<(), InputError> {
    match std::fs::symlink_metadata(folder) {
        Err(_) => return Ok(()),
        Ok(m) if !m.is_dir() => {
            return Err(InputError::new(
                Some(folder),
                "is not a folder (a link or a file): swarm run keeps the robots' stderr only in a folder of its own",
            ));
        }
        Ok(_) => {}
    }
    let entries = std::fs::read_dir(folder).map_err(|e| InputError::new(Some(folder), e.to_string()))?;
    for entry in entries.flatten() {
        files::remove_stale(&entry.path())?;
    }
    Ok(())
}

/// Writes the parts of a run directory known before the run: manifest,
/// config, overrides, shapes and the events header. `executor` is `sim` or
/// `run`. A link (or folder) at any name the run writes is refused here,
/// before the run, and left alone. Copies keep their source's permission bits.
pub fn prepare(dir: &Path, exp: &Experiment, over: &Overrides, executor: &str) -> Result<(), InputError> {
    for name in OUTPUTS {
        files::check_target(&dir.join(name))?;
    }
    // Outputs of an earlier run in the same directory would mislead.
    for stale in [SUMMARY, LATENCY, LATENCY_SERIES, REPORT, TRAJECTORIES, MCAP] {
        files::remove_stale(&dir.join(stale))?;
    }
    remove_stale_stderr(&dir.join(STDERR))?;
    let shapes_dir = dir.join("shapes");
    match std::fs::symlink_metadata(&shapes_dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            return Err(InputError::new(
                Some(&shapes_dir),
                "is not a folder (a link or a file): swarm writes the shape copies only into a folder of its own",
            ));
        }
        Err(_) => std::fs::create_dir(&shapes_dir)
            .map_err(|e| InputError::new(None, format!("{}: {e}", shapes_dir.display())))?,
    }
    let mut shapes = Vec::new();
    for (i, f) in exp.formation.shape_files.iter().enumerate() {
        let name = f.file_name().map_or_else(|| "shape".into(), |n| n.to_string_lossy().into_owned());
        let rel = format!("shapes/{i}-{name}");
        let bytes = swarm_experiment::input::read(f, "shape file", Follow::Links)?;
        files::replace_with_mode(&dir.join(&rel), &bytes, mode_of(f))?;
        shapes.push(rel);
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        version: VERSION,
        executor: executor.into(),
        config_path: std::path::absolute(&exp.origin.config_path)
            .unwrap_or_else(|_| exp.origin.config_path.clone())
            .display()
            .to_string(),
        config_name: exp.run.name.clone(),
        created_utc: now_stamp(),
        swarm_version: env!("CARGO_PKG_VERSION").into(),
        shapes,
    };
    let fail = |e: WriteJsonError| InputError::new(None, e.to_string());
    write_json(&dir.join(MANIFEST), &manifest).map_err(fail)?;
    write_json(&dir.join(OVERRIDES), &StoredOverrides::of(over)).map_err(fail)?;
    files::replace_with_mode(&dir.join(CONFIG), exp.origin.source.as_bytes(), mode_of(&exp.origin.config_path))?;
    write_events(dir, &[]).map_err(|e| InputError::new(None, e.to_string()))?;
    let scenario = dir.join(SCENARIO);
    match (&exp.scenario, &exp.origin.scenario_path) {
        (Some(sc), path) => {
            let mode = path.as_deref().map_or(files::DEFAULT_MODE, mode_of);
            files::replace_with_mode(&scenario, sc.source.as_bytes(), mode)?;
        }
        (None, _) => files::remove_stale(&scenario)?,
    }
    Ok(())
}

/// Why `events.csv` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteEventsError {
    #[error("{EVENTS}: {0}")]
    Encode(#[from] csv::Error),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Writes the event history (`events.csv`), replacing what is there.
pub fn write_events(dir: &Path, rows: &[swarm_experiment::driver::EventRecord]) -> Result<(), WriteEventsError> {
    // One event, one line: a line break in a field would split it (the csv
    // crate would quote it, but line-oriented readers would not).
    let one_line = |f: &str| f.replace(['\n', '\r'], " ");
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(EVENTS_HEADER.split(','))?;
    for r in rows {
        w.write_record([
            r.time.to_string(),
            format!("{}_{}", r.action, r.phase),
            r.targets.to_string(),
            one_line(&r.selection),
            one_line(&r.outcome),
        ])?;
    }
    let text = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(files::replace(&dir.join(EVENTS), &text)?)
}

/// Why a JSON file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteJsonError {
    #[error(transparent)]
    Encode(#[from] serde_json::Error),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Writes `value` as pretty JSON to `path`, never through a link.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), WriteJsonError> {
    let text = serde_json::to_string_pretty(value)?;
    Ok(files::replace(path, (text + "\n").as_bytes())?)
}

/// One CSV record as the csv crate writes it: quoted where a field needs
/// it, ended by `\n`. Floats come in formatted by `Display`, the shortest
/// text that reads back to the same bits; the crate's serde writer would
/// format them its own way (`1.0` for `1`, `1e-7` for `0.0000001`) and
/// change the files' bytes.
pub(crate) fn csv_record<I, T>(fields: I) -> Result<Vec<u8>, csv::Error>
where
    I: IntoIterator<Item = T>,
    T: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new().buffer_capacity(256).from_writer(Vec::new());
    w.write_record(fields)?;
    w.into_inner().map_err(|e| csv::Error::from(e.into_error()))
}

/// The fields of a sample's metrics row, in [`METRICS_HEADER`]'s order.
fn metrics_fields(s: &Sample) -> [String; 12] {
    [
        s.time.to_string(),
        s.robots.to_string(),
        s.entering.to_string(),
        s.coverage.to_string(),
        s.uniformity.to_string(),
        s.min_distance.map_or(String::new(), |v| v.to_string()),
        s.contacts.to_string(),
        s.collisions.to_string(),
        s.negotiation_error.to_string(),
        s.mean_speed.to_string(),
        s.groups.map_or(String::new(), |g| g.count.to_string()),
        s.groups.map_or(String::new(), |g| g.largest.to_string()),
    ]
}

/// The metrics row of a sample, its line break included.
pub fn metrics_row(s: &Sample) -> Result<Vec<u8>, csv::Error> {
    csv_record(metrics_fields(s))
}

use crate::files::WRITE_BUFFER;

/// The longest a frame or row waits in the buffers: what a run that dies
/// without ending (SIGKILL) may lose of its time series.
pub const FLUSH_EVERY: std::time::Duration = std::time::Duration::from_millis(500);

/// Streams a run's time series into its directory while it runs: frames into
/// `recording.bin`, samples into `metrics.csv`, buffered, each record whole
/// in one write, written at least every [`FLUSH_EVERY`].
pub struct RunWriter {
    dir: PathBuf,
    recording: recording::Writer,
    metrics: std::io::BufWriter<File>,
    every: u64,
    flushed: std::time::Instant,
    /// The freezes in force, as the executor keeps them.
    freezes: Freezes,
}

/// Why a run directory's streamed files could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenRunError {
    #[error(transparent)]
    Create(#[from] WriteError),
    #[error(transparent)]
    Frame(#[from] recording::AppendError),
    #[error("{METRICS}: {0}")]
    Metrics(#[from] csv::Error),
}

/// Why a metrics row could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error("{METRICS}: {0}")]
    Encode(#[from] csv::Error),
    #[error("{METRICS}: {0}")]
    Write(#[from] std::io::Error),
    #[error(transparent)]
    Flush(#[from] recording::FlushError),
}

/// Why the end of a run could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FinishError {
    #[error(transparent)]
    Recording(#[from] recording::FlushError),
    #[error("{METRICS}: {0}")]
    Metrics(#[from] std::io::Error),
    #[error(transparent)]
    Latency(#[from] WriteError),
}

/// A frame of the world as the observer sees it; `frozen[slot]`: the
/// freezes in force (slots past its end are not frozen).
pub fn frame_of(
    tick: u64,
    time: f64,
    world: &World,
    broadcasts: &[Option<Broadcast>],
    target: u32,
    reference: Option<&Reference>,
    frozen: &[bool],
) -> Frame {
    let robots = (0..world.len())
        .filter(|&i| world.alive[i])
        .map(|i| RobotState {
            slot: i as u32,
            p: world.position[i].into(),
            v: world.velocity[i].into(),
            interp: broadcasts.get(i).copied().flatten().and_then(|b| read(&b)).map(|it| Interp::from(&it)),
            activity: match (world.inert[i], frozen.get(i).copied().unwrap_or(false)) {
                (true, _) => Activity::Inert,
                (false, true) => Activity::Frozen,
                (false, false) => Activity::Acting,
            },
            attitude: world.attitude.get(i).filter(|a| **a != Attitude::default()).map(|a| [a.roll, a.pitch, a.yaw]),
        })
        .collect();
    Frame { tick, time, target, reference: reference.map(|r| [r.position[0], r.position[1], r.heading]), robots }
}

impl RunWriter {
    /// Opens `recording.bin` and `metrics.csv` in `dir` and records the
    /// initial state (tick 0), which both executors start from.
    pub fn open(dir: &Path, exp: &Experiment) -> Result<RunWriter, OpenRunError> {
        let header = Header {
            config: exp.run.name.clone(),
            robots: exp.run.robots as u32,
            seed: exp.run.seed,
            dt: exp.run.dt,
            record_every: exp.run.record_every,
            ticks: exp.ticks(),
            shape_files: exp
                .formation
                .shape_files
                .iter()
                .enumerate()
                .map(|(i, f)| format!("shapes/{i}-{}", f.file_name().map_or("shape".into(), |n| n.to_string_lossy())))
                .collect(),
            switches: exp.formation.targets.clone(),
        };
        let mut rec = recording::Writer::create(&dir.join(RECORDING), &header)?;
        let world = start(exp).world;
        let reference = exp.reference.path.as_ref().map(|r| r.sample(0.0));
        rec.frame(&frame_of(0, 0.0, &world, &vec![None; world.len()], 0, reference.as_ref(), &[]))?;
        let path = dir.join(METRICS);
        // Buffered: a system call per row cost the observer more than the row.
        let mut metrics = std::io::BufWriter::with_capacity(WRITE_BUFFER, files::create_fresh(&path)?);
        metrics
            .write_all(&csv_record(METRICS_HEADER.split(','))?)
            .map_err(|e| WriteError::Failed(format!("{}: {e}", path.display())))?;
        Ok(RunWriter {
            dir: dir.to_path_buf(),
            recording: rec,
            metrics,
            every: exp.run.record_every.max(1),
            flushed: std::time::Instant::now(),
            freezes: Freezes::default(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl RunWriter {
    /// Records the state after a tick if it is a recording tick (or the last).
    pub fn observe(&mut self, at: &Observed) -> Result<(), recording::AppendError> {
        if at.last || at.tick.is_multiple_of(self.every) {
            let frame = self
                .freezes
                .with(|frozen| frame_of(at.tick, at.time, at.world, at.broadcasts, at.target, at.reference, frozen));
            self.recording.frame(&frame)?;
        }
        Ok(())
    }

    /// Appends a sample's row to `metrics.csv`.
    pub fn sample(&mut self, s: &Sample) -> Result<(), SampleError> {
        self.metrics.write_all(&metrics_row(s)?)?;
        if self.flushed.elapsed() >= FLUSH_EVERY {
            self.recording.flush()?;
            self.metrics.flush()?;
            self.flushed = std::time::Instant::now();
        }
        Ok(())
    }

    /// Ends the run: flushes, and writes the latency histograms if there are
    /// any. `summary.json` is the caller's, who knows the final summary.
    pub fn finish(&mut self, latency: Option<&str>) -> Result<(), FinishError> {
        self.recording.flush()?;
        self.metrics.flush()?;
        if let Some(text) = latency {
            files::replace(&self.dir.join(LATENCY), text.as_bytes())?;
        }
        Ok(())
    }
}

/// The observer's side: its errors, kept whole, end the run's recording.
impl Recorder for RunWriter {
    fn observe(&mut self, at: &Observed) -> Result<(), RecordError> {
        RunWriter::observe(self, at).map_err(RecordError::new)
    }

    fn sample(&mut self, s: &Sample) -> Result<(), RecordError> {
        RunWriter::sample(self, s).map_err(RecordError::new)
    }

    fn events(&mut self, rows: &[swarm_experiment::driver::EventRecord]) -> Result<(), RecordError> {
        write_events(&self.dir, rows).map_err(RecordError::new)
    }

    fn freezes(&mut self, in_force: Freezes) {
        self.freezes = in_force;
    }

    fn finish(&mut self, latency: Option<&str>) -> Result<(), RecordError> {
        RunWriter::finish(self, latency).map_err(RecordError::new)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_797_000_000 + 3661), "20261211T154101Z");
    }

    #[test]
    fn event_fields_stay_on_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let row = swarm_experiment::driver::EventRecord {
            time: 0.5,
            phase: "start",
            action: "kill",
            targets: 2,
            selection: "random\n2, \"far\"".into(),
            outcome: "ok".into(),
        };
        write_events(dir.path(), &[row]).unwrap();
        let text = std::fs::read_to_string(dir.path().join(EVENTS)).unwrap();
        assert_eq!(text, format!("{EVENTS_HEADER}\n0.5,kill_start,2,\"random 2, \"\"far\"\"\",ok\n"));
    }
}
