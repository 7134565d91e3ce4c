//! The run directory: what `swarm sim` and `swarm run` write, and reading it
//! back for `swarm report` and `swarm export`.
//!
//! ```text
//! RUN_DIR/
//!   manifest.json    format name and version, executor, original config path, shapes
//!   config.toml      the config's text, as read
//!   overrides.json   the command-line overrides (seed, robots, shape, duration, mode)
//!   shapes/          copies of every shape file (i-name), so the run reloads anywhere
//!   metrics.csv      one row per metric sample
//!   events.csv       time,action,targets,selection,outcome (scenarios; header only for now)
//!   recording.bin    frames of positions, velocities, interpretations (see `recording`)
//!   summary.json     the `--json` object (written when the run ends)
//!   latency.hdr      `swarm run` only: loop-latency HDR histograms, `name base64` per line
//! ```

use super::recording::{self, Frame, Header, Interp, Recording, RobotState};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use swarm_core::{Payload, Reference, World};
use swarm_experiment::config::{self, Experiment, Mode, Overrides};
use swarm_experiment::error::InputError;
use swarm_experiment::input::Follow;
use swarm_experiment::observer::{Observed, Recorder, Sample};
use swarm_experiment::start::start;
use swarm_formation::brain::decode;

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

pub const METRICS_HEADER: &str =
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
}

impl StoredOverrides {
    pub fn of(over: &Overrides) -> StoredOverrides {
        StoredOverrides {
            seed: over.seed,
            robots: over.robots,
            shape: over.shape.as_ref().map(|p| p.display().to_string()),
            duration: over.duration,
            mode: over.mode,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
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

/// Writes the parts of a run directory known before the run: manifest,
/// config, overrides, shapes and the events header. `executor` is `sim` or `run`.
pub fn prepare(dir: &Path, exp: &Experiment, over: &Overrides, executor: &str) -> Result<(), String> {
    // Outputs of an earlier run in the same directory would mislead.
    for stale in [SUMMARY, LATENCY, REPORT, TRAJECTORIES] {
        let _ = std::fs::remove_file(dir.join(stale));
    }
    let shapes_dir = dir.join("shapes");
    std::fs::create_dir_all(&shapes_dir).map_err(io(&shapes_dir))?;
    let mut shapes = Vec::new();
    for (i, f) in exp.shape_files.iter().enumerate() {
        let name = f.file_name().map_or_else(|| "shape".into(), |n| n.to_string_lossy().into_owned());
        let rel = format!("shapes/{i}-{name}");
        std::fs::copy(f, dir.join(&rel)).map_err(io(f))?;
        shapes.push(rel);
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        version: VERSION,
        executor: executor.into(),
        config_path: std::path::absolute(&exp.config_path)
            .unwrap_or_else(|_| exp.config_path.clone())
            .display()
            .to_string(),
        config_name: exp.name.clone(),
        created_utc: now_stamp(),
        swarm_version: env!("CARGO_PKG_VERSION").into(),
        shapes,
    };
    write_json(&dir.join(MANIFEST), &manifest)?;
    write_json(&dir.join(OVERRIDES), &StoredOverrides::of(over))?;
    std::fs::write(dir.join(CONFIG), &exp.source).map_err(io(&dir.join(CONFIG)))?;
    std::fs::write(dir.join(EVENTS), format!("{EVENTS_HEADER}\n")).map_err(io(&dir.join(EVENTS)))?;
    let scenario = dir.join(SCENARIO);
    match &exp.scenario {
        Some(sc) => std::fs::write(&scenario, &sc.source).map_err(io(&scenario))?,
        None => {
            let _ = std::fs::remove_file(&scenario);
        }
    }
    Ok(())
}

/// Writes the event history (`events.csv`), replacing what is there.
pub fn write_events(dir: &Path, rows: &[swarm_experiment::driver::EventRecord]) -> Result<(), String> {
    let quote =
        |f: &str| if f.contains([',', '"']) { format!("\"{}\"", f.replace('"', "\"\"")) } else { f.to_string() };
    let mut text = format!("{EVENTS_HEADER}\n");
    for r in rows {
        text.push_str(&format!(
            "{},{}_{},{},{},{}\n",
            r.time,
            r.action,
            r.phase,
            r.targets,
            quote(&r.selection),
            quote(&r.outcome)
        ));
    }
    std::fs::write(dir.join(EVENTS), text).map_err(io(&dir.join(EVENTS)))
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(io(path))
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

/// The metrics row of a sample.
pub fn metrics_row(s: &Sample) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{}\n",
        s.time,
        s.robots,
        s.entering,
        s.coverage,
        s.uniformity,
        opt(s.min_distance),
        s.contacts,
        s.collisions,
        s.negotiation_error,
        s.mean_speed
    )
}

/// Streams a run's time series into its directory while it runs: frames into
/// `recording.bin`, samples into `metrics.csv`, each written whole as it comes.
pub struct RunWriter {
    dir: PathBuf,
    recording: recording::Writer,
    metrics: File,
    every: u64,
}

/// A frame of the world as the observer sees it.
pub fn frame_of(
    tick: u64,
    time: f64,
    world: &World,
    broadcasts: &[Option<Payload>],
    target: u32,
    reference: Option<&Reference>,
) -> Frame {
    let robots = (0..world.len())
        .filter(|&i| world.alive[i])
        .map(|i| RobotState {
            slot: i as u32,
            p: world.position[i],
            v: world.velocity[i],
            interp: broadcasts.get(i).copied().flatten().map(|b| Interp::from(&decode(&b))),
        })
        .collect();
    Frame { tick, time, target, reference: reference.map(|r| [r.position[0], r.position[1], r.heading]), robots }
}

impl RunWriter {
    /// Opens `recording.bin` and `metrics.csv` in `dir` and records the
    /// initial state (tick 0), which both executors start from.
    pub fn open(dir: &Path, exp: &Experiment) -> Result<RunWriter, String> {
        let header = Header {
            config: exp.name.clone(),
            robots: exp.robots as u32,
            seed: exp.seed,
            dt: exp.dt,
            record_every: exp.record_every,
            ticks: exp.ticks(),
            shape_files: exp
                .shape_files
                .iter()
                .enumerate()
                .map(|(i, f)| format!("shapes/{i}-{}", f.file_name().map_or("shape".into(), |n| n.to_string_lossy())))
                .collect(),
            switches: exp.targets.clone(),
        };
        let mut rec = recording::Writer::create(&dir.join(RECORDING), &header)?;
        let world = start(exp).world;
        let reference = exp.reference.as_ref().map(|r| r.sample(0.0));
        rec.frame(&frame_of(0, 0.0, &world, &vec![None; world.len()], 0, reference.as_ref()))?;
        let path = dir.join(METRICS);
        let mut metrics = File::create(&path).map_err(io(&path))?;
        metrics.write_all(format!("{METRICS_HEADER}\n").as_bytes()).map_err(io(&path))?;
        Ok(RunWriter { dir: dir.to_path_buf(), recording: rec, metrics, every: exp.record_every.max(1) })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Recorder for RunWriter {
    /// Records the state after a tick if it is a recording tick (or the last).
    fn observe(&mut self, at: &Observed) -> Result<(), String> {
        if at.last || at.tick.is_multiple_of(self.every) {
            let frame = frame_of(at.tick, at.time, at.world, at.broadcasts, at.target, at.reference);
            self.recording.frame(&frame)?;
        }
        Ok(())
    }

    fn sample(&mut self, s: &Sample) -> Result<(), String> {
        self.metrics.write_all(metrics_row(s).as_bytes()).map_err(|e| format!("{METRICS}: {e}"))
    }

    fn events(&mut self, rows: &[swarm_experiment::driver::EventRecord]) -> Result<(), String> {
        write_events(&self.dir, rows)
    }

    /// Ends the run: flushes, and writes the latency histograms if there are
    /// any. `summary.json` is the caller's, who knows the final summary.
    fn finish(&mut self, latency: Option<&str>) -> Result<(), String> {
        self.recording.flush()?;
        self.metrics.flush().map_err(|e| format!("{METRICS}: {e}"))?;
        if let Some(text) = latency {
            std::fs::write(self.dir.join(LATENCY), text).map_err(io(&self.dir.join(LATENCY)))?;
        }
        Ok(())
    }
}

/// One row of `events.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub time: f64,
    pub action: String,
    pub targets: String,
    pub selection: String,
    pub outcome: String,
}

/// A run directory read back.
pub struct RunDir {
    pub path: PathBuf,
    pub manifest: Manifest,
    pub overrides: StoredOverrides,
    /// The experiment, reloaded from the stored config, overrides and shapes.
    pub exp: Experiment,
    pub recording: Recording,
    /// `None` if `metrics.csv` is missing.
    pub samples: Option<Vec<Sample>>,
    pub events: Vec<Event>,
    /// `None` if the run did not finish (no `summary.json`).
    pub summary: Option<serde_json::Value>,
    /// The `latency.hdr` text, if there is one.
    pub latency: Option<String>,
    /// What is missing or cut short, for the reader.
    pub warnings: Vec<String>,
}

fn bad(path: &Path, message: impl Into<String>) -> InputError {
    InputError::new(Some(path), message)
}

/// Splits a CSV line into fields (double quotes group, `""` is a quote).
pub fn csv_fields(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            c => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// A file of the run directory: a regular file, not a link, UTF-8.
fn read_in(path: &Path, what: &str) -> Result<String, InputError> {
    swarm_experiment::input::read_text(path, what, Follow::NoLinks)
}

fn read_metrics(path: &Path) -> Result<Vec<Sample>, InputError> {
    let text = read_in(path, "metrics file")?;
    let mut lines = text.lines();
    let head = lines.next().unwrap_or_default();
    if head.trim() != METRICS_HEADER {
        return Err(bad(path, format!("unexpected header {head:?}; expected {METRICS_HEADER:?}")));
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let f = csv_fields(line);
        if f.len() != 10 {
            // A run cut short may leave half a line at the end.
            continue;
        }
        let num = |k: usize| -> Result<f64, InputError> {
            f[k].trim()
                .parse::<f64>()
                .map_err(|_| InputError::at(path, i + 2, 1, format!("column {} is not a number: {:?}", k + 1, f[k])))
        };
        out.push(Sample {
            time: num(0)?,
            robots: num(1)? as usize,
            entering: num(2)?,
            coverage: num(3)?,
            uniformity: num(4)?,
            min_distance: if f[5].trim().is_empty() { None } else { Some(num(5)?) },
            contacts: num(6)? as usize,
            collisions: num(7)? as u64,
            negotiation_error: num(8)?,
            mean_speed: num(9)?,
        });
    }
    Ok(out)
}

fn read_events(path: &Path) -> Result<Vec<Event>, InputError> {
    let text = read_in(path, "event history")?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f = csv_fields(line);
        let time = f[0]
            .trim()
            .parse::<f64>()
            .map_err(|_| InputError::at(path, i + 1, 1, format!("the time is not a number: {:?}", f[0])))?;
        let get = |k: usize| f.get(k).cloned().unwrap_or_default();
        out.push(Event { time, action: get(1), targets: get(2), selection: get(3), outcome: get(4) });
    }
    Ok(out)
}

/// The config text with its shape paths pointing at the copies in the run
/// directory.
fn with_copied_shapes(src: &str, shapes: &[String]) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = src.parse().map_err(|e: toml_edit::TomlError| e.to_string())?;
    let Some(form) = doc.get_mut("formation").and_then(|f| f.as_table_like_mut()) else {
        return Ok(src.to_string());
    };
    if let Some(first) = shapes.first() {
        form.insert("shape", toml_edit::value(first.as_str()));
    }
    if let Some(sw) = form.get_mut("switch") {
        if let Some(arr) = sw.as_array_of_tables_mut() {
            for (i, t) in arr.iter_mut().enumerate() {
                if let Some(s) = shapes.get(i + 1) {
                    t.insert("shape", toml_edit::value(s.as_str()));
                }
            }
        } else if let Some(arr) = sw.as_array_mut() {
            for (i, v) in arr.iter_mut().enumerate() {
                if let (Some(t), Some(s)) = (v.as_inline_table_mut(), shapes.get(i + 1)) {
                    t.insert("shape", s.as_str().into());
                }
            }
        }
    }
    Ok(doc.to_string())
}

/// Reads a run directory. Missing, truncated or other-version directories
/// are bad input; a recording or metrics cut short by a crash are read as far
/// as they go (with a warning).
pub fn open(path: &Path) -> Result<RunDir, InputError> {
    if !path.is_dir() {
        return Err(bad(path, "no such run directory"));
    }
    let mpath = path.join(MANIFEST);
    if !mpath.exists() {
        return Err(bad(&mpath, "missing: not a run directory (swarm sim and swarm run write one with --out)"));
    }
    let text = read_in(&mpath, "manifest")?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(&mpath, format!("not valid JSON: {e}")))?;
    if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(bad(&mpath, format!("not a swarm run directory manifest (its `format` is not {FORMAT:?})")));
    }
    match value.get("version").and_then(|v| v.as_u64()) {
        Some(v) if v == VERSION as u64 => {}
        Some(v) => {
            return Err(bad(
                &mpath,
                format!(
                    "the run directory is in format version {v}; this swarm reads version {VERSION} (use the swarm that wrote it)"
                ),
            ));
        }
        None => return Err(bad(&mpath, "the manifest has no format version")),
    }
    let manifest: Manifest = serde_json::from_value(value).map_err(|e| bad(&mpath, format!("unreadable: {e}")))?;
    let opath = path.join(OVERRIDES);
    let overrides: StoredOverrides =
        serde_json::from_str(&read_in(&opath, "overrides")?).map_err(|e| bad(&opath, format!("unreadable: {e}")))?;
    let cpath = path.join(CONFIG);
    let src = read_in(&cpath, "config")?;
    for s in &manifest.shapes {
        // Only `shapes/NAME` inside the directory: no absolute path, no `..`.
        let rel = Path::new(s);
        let inside = rel.components().count() == 2
            && rel.starts_with("shapes")
            && rel.components().all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside {
            return Err(bad(&mpath, format!("the manifest names a shape outside the run directory's shapes/: {s:?}")));
        }
        let is_file = std::fs::symlink_metadata(path.join(s)).is_ok_and(|m| m.file_type().is_file());
        if !is_file {
            return Err(bad(
                &path.join(s),
                "the run directory's copy of this shape is missing (or not a regular file)",
            ));
        }
    }
    let text = with_copied_shapes(&src, &manifest.shapes).map_err(|e| bad(&cpath, e))?;
    let stored_scenario = path.join(SCENARIO);
    let over = Overrides {
        seed: overrides.seed,
        robots: overrides.robots,
        duration: overrides.duration,
        scenario: stored_scenario.is_file().then_some(stored_scenario),
        ..Default::default()
    };
    let exp = config::parse(&cpath, &text, &over)?;

    let rpath = path.join(RECORDING);
    let recording = recording::read(&rpath).map_err(|e| bad(&rpath, e.to_string()))?;
    let mut warnings = Vec::new();
    if let Some(why) = &recording.cut_short {
        let last = recording.frames.last().map_or(0.0, |f| f.time);
        warnings.push(format!(
            "{}: cut short ({why}): read {} whole frames, up to t = {last:.2} s",
            rpath.display(),
            recording.frames.len()
        ));
    }
    if recording.frames.is_empty() {
        return Err(bad(&rpath, "the recording holds no whole frame"));
    }
    let metrics_path = path.join(METRICS);
    let samples = if metrics_path.is_file() {
        Some(read_metrics(&metrics_path)?)
    } else {
        warnings.push(format!("{}: missing; no metric figures", metrics_path.display()));
        None
    };
    let epath = path.join(EVENTS);
    let events = if epath.is_file() { read_events(&epath)? } else { Vec::new() };
    let spath = path.join(SUMMARY);
    let summary = match spath.exists() {
        true => Some(
            serde_json::from_str(&read_in(&spath, "summary")?)
                .map_err(|e| bad(&spath, format!("not valid JSON: {e}")))?,
        ),
        false => {
            warnings.push(format!("{}: missing: the run did not finish", spath.display()));
            None
        }
    };
    let lpath = path.join(LATENCY);
    let latency = if lpath.exists() { Some(read_in(&lpath, "latency histograms")?) } else { None };
    Ok(RunDir {
        path: path.to_path_buf(),
        manifest,
        overrides,
        exp,
        recording,
        samples,
        events,
        summary,
        latency,
        warnings,
    })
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
    fn csv_fields_respect_quotes() {
        assert_eq!(csv_fields("1,a,\"b,c\",\"say \"\"hi\"\"\","), vec!["1", "a", "b,c", "say \"hi\"", ""]);
    }

    #[test]
    fn shapes_point_at_the_copies() {
        let src = "[run]\nrobots = 3\n\n[formation]\nshape = \"../a.txt\" # first\n\n[[formation.switch]]\nat = 1.0\nshape = \"../b.txt\"\n";
        let out = with_copied_shapes(src, &["shapes/0-a.txt".into(), "shapes/1-b.txt".into()]).unwrap();
        assert!(out.contains("shape = \"shapes/0-a.txt\""), "{out}");
        assert!(out.contains("shape = \"shapes/1-b.txt\""), "{out}");
        assert!(!out.contains("../"), "{out}");
    }
}
