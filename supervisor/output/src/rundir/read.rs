//! Reading a run directory back, as untrusted data: no file is read through
//! a link (`Follow::NoLinks`), no path leads outside the directory, every
//! value is range-checked, and every error is `file:line:column: what is
//! wrong` without the content of any other file.

use super::latency::{LATENCY_SERIES, read_latency_series};
use super::values::{self, Field};
use super::{
    CONFIG, EVENTS, FORMAT, LATENCY, MANIFEST, METRICS, METRICS_HEADER, METRICS_HEADER_BEFORE_GROUPS, OVERRIDES,
    RECORDING, SCENARIO,
};
use super::{Manifest, SUMMARY, StoredOverrides, VERSION};
use crate::recording::{self, Recording};
use std::path::{Path, PathBuf};
use swarm_core::latency::LatencyRow;
use swarm_core::metrics::Groups;
use swarm_experiment::config::{self, Experiment, Overrides};
use swarm_experiment::error::{InputError, line_col, locate};
use swarm_experiment::input::Follow;
use swarm_experiment::observer::{Sample, Summary};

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
    /// `latency.csv` (`swarm run`), if there is one.
    pub latency_series: Option<Vec<LatencyRow>>,
    /// What is missing or cut short, for the reader.
    pub warnings: Vec<String>,
}

fn bad(path: &Path, message: impl Into<String>) -> InputError {
    InputError::new(Some(path), message.into())
}

/// Splits a CSV line into fields (double quotes group, `""` is a quote).
pub fn csv_fields(line: &str) -> Vec<String> {
    let mut r = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(line.as_bytes());
    let mut record = csv::StringRecord::new();
    match r.read_record(&mut record) {
        Ok(true) => record.iter().map(str::to_string).collect(),
        _ => vec![String::new()],
    }
}

/// One record of a run directory's CSV file: its line, and its fields, each
/// with the 1-based column (in characters) it starts at.
pub(super) struct Row {
    pub line: usize,
    fields: Vec<(usize, String)>,
}

/// The columns the fields of a record starting at byte `start` of `text`
/// begin at. The csv crate gives a record's place, not its fields': each
/// field's extent is its text, with its quotes and doubled quotes if it
/// was quoted (as the crate and every writer of these files quote).
fn columns(text: &str, start: usize, record: &csv::StringRecord) -> Vec<usize> {
    let raw = text.as_bytes();
    let mut at = start;
    let column = |at: usize| text[start..].char_indices().take_while(|&(i, _)| i < at - start).count() + 1;
    record
        .iter()
        .map(|f| {
            let here = column(at);
            let quoted = raw.get(at) == Some(&b'"');
            at += f.len() + if quoted { 2 + f.matches('"').count() } else { 0 } + 1;
            here
        })
        .collect()
}

/// The records of a CSV file after its header (read with the csv crate),
/// with their line numbers. A last line without its line break was cut
/// short by a crash: it is left out, with a warning.
pub(super) fn csv_rows(path: &Path, text: &str, warnings: &mut Vec<String>) -> Result<Vec<Row>, InputError> {
    let mut reader = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(text.as_bytes());
    let mut rows = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        let start = reader.position().clone();
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let line = e.position().map_or(start.line(), |p| p.line()) as usize;
                return Err(InputError::at(path, line, 1, format!("not CSV: {e}")));
            }
        }
        let place = record.position().unwrap_or(&start);
        let fields = columns(text, place.byte() as usize, &record).into_iter().zip(record.iter().map(str::to_string));
        rows.push(Row { line: place.line() as usize, fields: fields.collect() });
    }
    // The header.
    if !rows.is_empty() {
        rows.remove(0);
    }
    if !text.is_empty()
        && !text.ends_with('\n')
        && let Some(Row { line, .. }) = rows.pop()
    {
        warnings
            .push(format!("{}:{line}: the last line is cut short (the run ended inside it): left out", path.display()));
    }
    Ok(rows)
}

/// The fields of a row, each with its place; exactly `names.len()` of them.
pub(super) fn fields<'a>(path: &'a Path, row: Row, names: &'a [&'a str]) -> Result<Vec<Field<'a>>, InputError> {
    let line = row.line;
    if row.fields.len() != names.len() {
        return Err(InputError::at(
            path,
            line,
            1,
            format!("{} fields where the header has {} ({})", row.fields.len(), names.len(), names.join(",")),
        ));
    }
    Ok(row
        .fields
        .into_iter()
        .zip(names)
        .map(|((column, text), name)| Field { path, line, column, name, text })
        .collect())
}

/// Whether anything (a file, a link, a folder) has this name.
fn present(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok()
}

/// A file of the run directory: a regular file, not a link, UTF-8.
pub(super) fn read_in(path: &Path, what: &str) -> Result<String, InputError> {
    swarm_experiment::input::read_text(path, what, Follow::NoLinks)
}

fn read_metrics(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<Sample>, InputError> {
    let text = read_in(path, "metrics file")?;
    let head = text.lines().next().unwrap_or_default().trim();
    let Some(header) = [METRICS_HEADER, METRICS_HEADER_BEFORE_GROUPS].into_iter().find(|h| *h == head) else {
        return Err(InputError::at(path, 1, 1, format!("the header is not {METRICS_HEADER:?}")));
    };
    let names: Vec<&str> = header.split(',').collect();
    let mut out: Vec<Sample> = Vec::new();
    // Read as text records, not deserialised with serde: every field is
    // range-checked with its line and column, which serde's errors lack.
    for row in csv_rows(path, &text, warnings)? {
        let line = row.line;
        let f = fields(path, row, &names)?;
        let time = f[0].non_negative()?;
        if let Some(prev) = out.last()
            && time <= prev.time
        {
            return Err(InputError::at(
                path,
                line,
                f[0].column,
                format!(
                    "`time_s` {time} does not come after the row before's {} (rows out of order or repeated)",
                    prev.time
                ),
            ));
        }
        let robots = f[1].count()?;
        let groups = match f.get(10..12) {
            Some([count, largest]) if !(count.text.trim().is_empty() && largest.text.trim().is_empty()) => {
                Some(Groups {
                    count: count.count_up_to(robots, "the row's robots")? as u32,
                    largest: largest.count_up_to(robots, "the row's robots")? as u32,
                    robots: robots as u32,
                })
            }
            _ => None,
        };
        out.push(Sample {
            time,
            robots: robots as usize,
            entering: f[2].fraction()?,
            coverage: f[3].fraction()?,
            uniformity: f[4].non_negative()?,
            min_distance: if f[5].text.trim().is_empty() { None } else { Some(f[5].non_negative()?) },
            contacts: f[6].count()? as usize,
            collisions: f[7].count()?,
            negotiation_error: f[8].non_negative()?,
            mean_speed: f[9].non_negative()?,
            groups,
        });
    }
    Ok(out)
}

fn read_events(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<Event>, InputError> {
    let text = read_in(path, "event history")?;
    let names: Vec<&str> = super::EVENTS_HEADER.split(',').collect();
    let mut out = Vec::new();
    for row in csv_rows(path, &text, warnings)? {
        let f = fields(path, row, &names)?;
        let time = f[0].non_negative()?;
        let get = |k: usize| f[k].text.clone();
        out.push(Event { time, action: get(1), targets: get(2), selection: get(3), outcome: get(4) });
    }
    Ok(out)
}

/// Sets a TOML value to `to`, keeping its comments and spacing (so the lines
/// and columns of the rest stay where they are in the file).
fn set_keeping_decor(v: &mut toml_edit::Value, to: &str) {
    let decor = v.decor().clone();
    *v = to.into();
    *v.decor_mut() = decor;
}

/// The config text with its shape paths pointing at the copies in the run
/// directory (`shapes`, in order: the first, then one per switch). Every
/// file the config names must be a copy inside the directory.
fn with_copied_shapes(path: &Path, src: &str, shapes: &[String], has_scenario: bool) -> Result<String, InputError> {
    let mut doc: toml_edit::DocumentMut = src.parse().map_err(|e: toml_edit::TomlError| {
        let what = swarm_experiment::error::toml_words(src, e.span(), e.message());
        match e.span() {
            Some(s) => {
                let (line, column) = line_col(src, s.start);
                InputError::at(path, line, column, what)
            }
            None => InputError::new(Some(path), what),
        }
    })?;
    let at = |keys: &[&str], what: String| match locate(src, keys) {
        Some((line, column)) => InputError::at(path, line, column, what),
        None => InputError::new(Some(path), what),
    };
    let named_scenario = doc.get("run").and_then(|r| r.get("scenario")).is_some();
    if named_scenario && !has_scenario {
        return Err(at(
            &["run", "scenario"],
            format!("the config names a scenario but the run directory has no {SCENARIO} (it is incomplete)"),
        ));
    }
    let mut named = 0;
    let mut point = |v: Option<&mut toml_edit::Value>| {
        if let Some(v) = v {
            if let Some(copy) = shapes.get(named) {
                set_keeping_decor(v, copy);
            }
            named += 1;
        }
    };
    if let Some(form) = doc.get_mut("formation").and_then(|f| f.as_table_like_mut()) {
        point(form.get_mut("shape").and_then(|s| s.as_value_mut()));
        if let Some(sw) = form.get_mut("switch") {
            if let Some(arr) = sw.as_array_of_tables_mut() {
                for t in arr.iter_mut() {
                    point(t.get_mut("shape").and_then(|s| s.as_value_mut()));
                }
            } else if let Some(arr) = sw.as_array_mut() {
                for v in arr.iter_mut() {
                    point(v.as_inline_table_mut().and_then(|t| t.get_mut("shape")));
                }
            }
        }
    }
    if named > shapes.len() {
        return Err(at(
            &["formation"],
            format!(
                "the config names {named} shape files but the manifest lists {} copies: the others would be read from outside the run directory",
                shapes.len()
            ),
        ));
    }
    Ok(doc.to_string())
}

/// The manifest, its format and version checked first.
fn read_manifest(mpath: &Path) -> Result<Manifest, InputError> {
    let text = read_in(mpath, "manifest")?;
    let value: serde_json::Value = values::from_json(mpath, &text)?;
    if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(bad(mpath, format!("not a swarm run directory manifest (its `format` is not {FORMAT:?})")));
    }
    match value.get("version").and_then(|v| v.as_u64()) {
        Some(v) if v == VERSION as u64 => {}
        Some(v) => {
            return Err(bad(
                mpath,
                format!(
                    "the run directory is in format version {v}; this swarm reads version {VERSION} (use the swarm that wrote it)"
                ),
            ));
        }
        None => return Err(bad(mpath, "the manifest has no format version")),
    }
    values::from_json(mpath, &text)
}

/// Checks the manifest's shape copies: `shapes/NAME` inside the directory
/// (no absolute path, no `..`, no linked `shapes/`), each a regular file.
fn check_shape_copies(path: &Path, mpath: &Path, shapes: &[String]) -> Result<(), InputError> {
    if shapes.is_empty() {
        return Ok(());
    }
    let dir = path.join("shapes");
    if !std::fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir()) {
        return Err(bad(&dir, "is not a folder (missing, or a link): the run directory's shape copies live in it"));
    }
    for s in shapes {
        let rel = Path::new(s);
        let inside = rel.components().count() == 2
            && rel.starts_with("shapes")
            && rel.components().all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside {
            return Err(bad(mpath, format!("the manifest names a shape outside the run directory's shapes/: {s:?}")));
        }
        swarm_experiment::input::read(&path.join(s), "copy of a shape", Follow::NoLinks)?;
    }
    Ok(())
}

/// The experiment as the run had it, from the stored config, overrides,
/// shapes and scenario (and nothing outside the directory).
fn reload(path: &Path, manifest: &Manifest) -> Result<(StoredOverrides, Experiment), InputError> {
    let opath = path.join(OVERRIDES);
    let text = read_in(&opath, "overrides")?;
    let overrides: StoredOverrides = values::from_json(&opath, &text)?;
    values::check_ranges(&opath, &text, &values::from_json(&opath, &text)?, &values::OVERRIDE_RANGES)?;
    let cpath = path.join(CONFIG);
    let src = read_in(&cpath, "config")?;
    check_shape_copies(path, &path.join(MANIFEST), &manifest.shapes)?;
    let spath = path.join(SCENARIO);
    let has_scenario = present(&spath);
    if has_scenario {
        // Read here, without following a link; the config loader follows one.
        read_in(&spath, "scenario")?;
    }
    let text = with_copied_shapes(&cpath, &src, &manifest.shapes, has_scenario)?;
    let over = Overrides {
        seed: overrides.seed,
        robots: overrides.robots,
        duration: overrides.duration,
        scenario: has_scenario.then_some(spath),
        ..Default::default()
    };
    let exp = config::parse(&cpath, &text, &over)?;
    Ok((overrides, exp))
}

/// `summary.json`: any JSON object for the report's table, whose fields of
/// the run summary have their types and ranges.
fn read_summary(spath: &Path) -> Result<serde_json::Value, InputError> {
    let text = read_in(spath, "summary")?;
    let value: serde_json::Value = values::from_json(spath, &text)?;
    values::from_json::<Summary>(spath, &text)?;
    values::check_ranges(spath, &text, &value, &values::SUMMARY_RANGES)?;
    Ok(value)
}

/// Reads a run directory. Missing, damaged or other-version directories are
/// bad input; a recording or metrics cut short by a crash are read as far as
/// they go (with a warning).
pub fn open(path: &Path) -> Result<RunDir, InputError> {
    if !path.is_dir() {
        return Err(bad(path, "no such run directory"));
    }
    let mpath = path.join(MANIFEST);
    if !present(&mpath) {
        return Err(bad(&mpath, "missing: not a run directory (swarm sim and swarm run write one with --out)"));
    }
    let manifest = read_manifest(&mpath)?;
    let (overrides, exp) = reload(path, &manifest)?;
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
    let samples = if present(&metrics_path) {
        Some(read_metrics(&metrics_path, &mut warnings)?)
    } else {
        warnings.push(format!("{}: missing; no metric figures", metrics_path.display()));
        None
    };
    let epath = path.join(EVENTS);
    let events = if present(&epath) { read_events(&epath, &mut warnings)? } else { Vec::new() };
    let spath = path.join(SUMMARY);
    let summary = if present(&spath) {
        Some(read_summary(&spath)?)
    } else {
        warnings.push(format!("{}: missing: the run did not finish", spath.display()));
        None
    };
    let lpath = path.join(LATENCY);
    let latency = if present(&lpath) { Some(read_in(&lpath, "latency histograms")?) } else { None };
    let series_path = path.join(LATENCY_SERIES);
    let latency_series =
        if present(&series_path) { Some(read_latency_series(&series_path, &mut warnings)?) } else { None };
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
        latency_series,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_respect_quotes() {
        assert_eq!(csv_fields("1,a,\"b,c\",\"say \"\"hi\"\"\","), vec!["1", "a", "b,c", "say \"hi\"", ""]);
        let text = "time,a,b,c\n1,ab,\"c,d\",e\n2,é,\"x\"\"y\",z\n3,cut";
        let mut warnings = Vec::new();
        let rows = csv_rows(Path::new("x.csv"), text, &mut warnings).unwrap();
        let cols: Vec<(usize, Vec<usize>)> =
            rows.iter().map(|r| (r.line, r.fields.iter().map(|(c, _)| *c).collect())).collect();
        assert_eq!(cols, vec![(2, vec![1, 3, 6, 12]), (3, vec![1, 3, 5, 12])]);
        assert_eq!(rows[1].fields[2].1, "x\"y");
        assert_eq!(warnings, vec!["x.csv:4: the last line is cut short (the run ended inside it): left out"]);
    }

    #[test]
    fn metrics_rows_read_back_bit_for_bit_with_or_without_groups() {
        let samples = [
            Sample {
                time: 0.1,
                robots: 3,
                entering: 1.0,
                coverage: 1e-7,
                uniformity: 123_456_789.125,
                min_distance: None,
                contacts: 0,
                collisions: 2,
                negotiation_error: f64::MIN_POSITIVE,
                mean_speed: 5e-324,
                groups: Some(Groups { count: 2, largest: 2, robots: 3 }),
            },
            Sample {
                time: 0.30000000000000004,
                robots: 0,
                entering: 0.0,
                coverage: 0.999_999_999_999_999_9,
                uniformity: 1e300,
                min_distance: Some(2.0 / 3.0),
                contacts: 7,
                collisions: u64::MAX,
                negotiation_error: 0.0,
                mean_speed: 1.5,
                groups: Some(Groups { count: 0, largest: 0, robots: 0 }),
            },
        ];
        let mut text = format!("{METRICS_HEADER}\n");
        for s in &samples {
            let row = String::from_utf8(super::super::metrics_row(s).unwrap()).unwrap();
            // The format the rows had when they were written by hand.
            let md = s.min_distance.map_or(String::new(), |v| v.to_string());
            let g = s.groups.unwrap();
            let old = format!(
                "{},{},{},{},{},{md},{},{},{},{},{},{}\n",
                s.time,
                s.robots,
                s.entering,
                s.coverage,
                s.uniformity,
                s.contacts,
                s.collisions,
                s.negotiation_error,
                s.mean_speed,
                g.count,
                g.largest
            );
            assert_eq!(row, old);
            text.push_str(&row);
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(METRICS);
        std::fs::write(&path, &text).unwrap();
        let back = read_metrics(&path, &mut Vec::new()).unwrap();
        let bits = |s: &Sample| {
            [
                s.time,
                s.entering,
                s.coverage,
                s.uniformity,
                s.min_distance.unwrap_or(-1.0),
                s.negotiation_error,
                s.mean_speed,
            ]
            .map(f64::to_bits)
        };
        assert_eq!(back.len(), samples.len());
        for (b, s) in back.iter().zip(&samples) {
            assert_eq!(bits(b), bits(s));
            assert_eq!((b.robots, b.contacts, b.collisions), (s.robots, s.contacts, s.collisions));
            assert_eq!(b.groups, s.groups);
        }
        // Written before the groups were counted: the same rows without
        // them still read, with no groups.
        let before: String = text
            .lines()
            .enumerate()
            .map(|(k, l)| {
                let cut =
                    if k == 0 { METRICS_HEADER_BEFORE_GROUPS.len() } else { l.rmatch_indices(',').nth(1).unwrap().0 };
                format!("{}\n", &l[..cut])
            })
            .collect();
        std::fs::write(&path, &before).unwrap();
        let back = read_metrics(&path, &mut Vec::new()).unwrap();
        assert_eq!(back.iter().map(|s| s.groups).collect::<Vec<_>>(), vec![None, None]);
        assert_eq!(bits(&back[1]), bits(&samples[1]));
        // More groups (or a larger group) than robots is refused in place.
        std::fs::write(&path, format!("{METRICS_HEADER}\n0.1,3,1,1,0,,0,0,0,0,4,1\n")).unwrap();
        let e = read_metrics(&path, &mut Vec::new()).unwrap_err().to_string();
        assert!(e.contains(":2:") && e.contains("`groups` must be at most the row's robots (3)"), "{e}");
    }

    #[test]
    fn shapes_point_at_the_copies_and_lines_stay() {
        let src = "[run]\nrobots = 3\n\n[formation]\nshape = \"../a.txt\" # first\n\n[[formation.switch]]\nat = 1.0\nshape = \"../b.txt\"\n";
        let p = Path::new("config.toml");
        let out = with_copied_shapes(p, src, &["shapes/0-a.txt".into(), "shapes/1-b.txt".into()], false).unwrap();
        assert!(out.contains("shape = \"shapes/0-a.txt\" # first\n"), "{out}");
        assert!(out.contains("shape = \"shapes/1-b.txt\""), "{out}");
        assert!(!out.contains("../"), "{out}");
        assert_eq!(out.lines().count(), src.lines().count());
        // A switch without its copy would be read from outside.
        let e = with_copied_shapes(p, src, &["shapes/0-a.txt".into()], false).unwrap_err();
        assert!(e.to_string().starts_with("config.toml:4:1: the config names 2 shape files"), "{e}");
        let e = with_copied_shapes(p, "[run]\nscenario = \"/etc/x\"\n", &[], false).unwrap_err();
        assert!(e.to_string().starts_with("config.toml:2:12: the config names a scenario"), "{e}");
    }

    #[test]
    fn a_broken_config_is_one_placed_line() {
        let e = with_copied_shapes(Path::new("config.toml"), "[run]\nrobots = = 3\n", &[], false).unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(10)), "{e}");
        assert!(!e.to_string().contains('\n'), "{e}");
    }
}
