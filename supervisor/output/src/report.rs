//! `swarm report RUN_DIR`: figures (PNG and SVG) and `report.md` linking them
//! with the summary table.

use super::figures::{self, Fates, HopHistogram, Negotiation, Tilt, Timeline};
use super::files::{self, WriteError};
use super::marks;
use super::rundir::{self, RunDir};
use crate::figure;
use std::fmt::Write as _;
use swarm_core::Dynamics;
use swarm_experiment::config::InitialHeading;

pub use super::rundir::REPORT;

/// The default snapshot times ([`marks::snapshot_times`]): the start, the
/// end, the last frame before each shape switch (the previous shape at its
/// best), and the story of each event: the last frame before it and a
/// second after it (the middle too, for a run without events); at most
/// [`marks::MAX_SNAPSHOTS`].
pub fn default_times(rd: &RunDir) -> Vec<f64> {
    let frames = &rd.recording.frames;
    let end = frames[frames.len() - 1].time;
    let mut before_switches = Vec::new();
    for &(tick, _) in &rd.exp.formation.targets {
        let at = tick as f64 * rd.exp.run.dt;
        // The last recorded frame before the switch.
        if at < end
            && let Some(f) = frames.iter().rev().find(|f| f.tick < tick)
        {
            before_switches.push(f.time);
        }
    }
    let times: Vec<f64> = frames.iter().map(|f| f.time).collect();
    marks::snapshot_times(&times, &before_switches, &marks::marks(&rd.events, end))
}

/// Indices of the frames nearest `times`, in time order, without repeats.
pub fn frames_at(rd: &RunDir, times: &[f64]) -> Vec<usize> {
    let frames = &rd.recording.frames;
    let mut idx: Vec<usize> = times
        .iter()
        .map(|&t| {
            let k = frames.partition_point(|f| f.time < t);
            match k {
                0 => 0,
                k if k >= frames.len() => frames.len() - 1,
                k if (frames[k].time - t).abs() < (t - frames[k - 1].time).abs() => k,
                k => k - 1,
            }
        })
        .collect();
    idx.sort_unstable();
    idx.dedup();
    idx
}

fn b64_value(c: u8) -> Option<u32> {
    Some(match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => return None,
    } as u32)
}

/// Standard base64 (with padding) to bytes.
pub fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let s = s.trim().trim_end_matches('=');
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for c in s.bytes() {
        acc = (acc << 6) | b64_value(c)?;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Some(out)
}

/// The cookie of an uncompressed HDR V2 histogram (what swarm writes).
const HDR_V2_COOKIE: u32 = 0x1c84_9303 | 0x10;
/// Bytes of an HDR V2 histogram before its counts.
const HDR_V2_HEADER: usize = 40;
/// Most hops `latency.hdr` holds (swarm writes six).
pub const MAX_HOPS: usize = 64;

/// Whether `bytes` are an uncompressed HDR V2 histogram whose payload is
/// there: hdrhistogram allocates the payload length a histogram claims
/// (up to 4 GiB) before it reads a byte of it, and the compressed form
/// claims the length of what it inflates to.
fn hdr_whole(bytes: &[u8]) -> bool {
    let word = |k: usize| bytes.get(k..k + 4).map(|w| u32::from_be_bytes([w[0], w[1], w[2], w[3]]));
    match (word(0), word(4)) {
        (Some(HDR_V2_COOKIE), Some(len)) => len as usize <= bytes.len().saturating_sub(HDR_V2_HEADER),
        _ => false,
    }
}

/// Reads `latency.hdr` (`name base64` per line, HDR V2) into histograms of
/// log-spaced buckets, µs. Hops with no samples are left out; unreadable
/// lines are skipped (with a warning), and so are lines past [`MAX_HOPS`].
pub fn latency_histograms(text: &str, warnings: &mut Vec<String>) -> Vec<HopHistogram> {
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.len() > MAX_HOPS {
        warnings.push(format!("latency.hdr: {} lines; only the first {MAX_HOPS} are read", lines.len()));
    }
    for line in lines.into_iter().take(MAX_HOPS) {
        let Some((name, data)) = line.split_once(' ') else {
            warnings.push(format!("latency.hdr: a line without `name data`: {line:.40}"));
            continue;
        };
        let h = base64_decode(data).filter(|bytes| hdr_whole(bytes)).and_then(|bytes| {
            hdrhistogram::serialization::Deserializer::new().deserialize::<u64, _>(&mut bytes.as_slice()).ok()
        });
        let Some(h) = h else {
            warnings.push(format!("latency.hdr: the histogram of {name} is unreadable"));
            continue;
        };
        if h.is_empty() {
            continue;
        }
        let us = |ns: u64| ns as f64 / 1e3;
        let (lo, hi) = (us(h.min().max(1)), us(h.max().max(1)).max(us(h.min().max(1)) * 1.0001));
        let bins = 48;
        let ratio = (hi / lo).powf(1.0 / bins as f64);
        let mut buckets: Vec<(f64, f64, u64)> =
            (0..bins).map(|i| (lo * ratio.powi(i), lo * ratio.powi(i + 1), 0)).collect();
        for v in h.iter_recorded() {
            let x = us(v.value_iterated_to());
            let i = (((x / lo).ln() / ratio.ln()).floor().max(0.0) as usize).min(bins as usize - 1);
            buckets[i].2 += v.count_at_value();
        }
        out.push(HopHistogram {
            name: name.to_string(),
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p99: us(h.value_at_quantile(0.99)),
            max: us(h.max()),
            buckets,
        });
    }
    out
}

fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "—".into(),
        serde_json::Value::Number(n) => match (n.as_u64(), n.as_i64(), n.as_f64()) {
            (Some(u), _, _) => u.to_string(),
            (_, Some(i), _) => i.to_string(),
            (_, _, Some(f)) if f != 0.0 && (f.abs() < 1e-3 || f.abs() >= 1e6) => format!("{f:.4e}"),
            (_, _, Some(f)) => format!("{f:.4}"),
            _ => n.to_string(),
        },
        serde_json::Value::String(s) => format!("`{s}`"),
        other => format!("`{other}`"),
    }
}

/// Table rows of a summary object: nested objects flattened as `a.b`.
fn rows(prefix: &str, v: &serde_json::Value, out: &mut String) {
    if let serde_json::Value::Object(m) = v {
        for (k, v) in m {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                serde_json::Value::Object(_) => rows(&key, v, out),
                _ => {
                    let _ = writeln!(out, "| {key} | {} |", cell(v));
                }
            }
        }
    }
}

/// The summary's headline figures: key, label, scale (`None`: as is), unit.
const KEY_FIGURES: [(&str, &str, Option<f64>, &str); 20] = [
    ("robots", "robots at the end", None, ""),
    ("duration_s", "simulated", Some(1.0), " s"),
    ("convergence_time_s", "convergence time (100 % entering)", Some(1.0), " s"),
    ("entering_rate", "entering rate", Some(100.0), " %"),
    ("coverage_rate", "coverage rate", Some(100.0), " %"),
    ("uniformity", "uniformity", Some(1.0), " m²"),
    ("min_distance_m", "min distance over the run", Some(1.0), " m"),
    ("collisions", "collisions (contact onsets)", None, ""),
    ("negotiation_error_m", "negotiation error", Some(1.0), " m"),
    ("negotiation_settled_s", "negotiation settled (< 0.1 m) from", Some(1.0), " s"),
    ("heading_error_rad", "heading error", Some(1.0), " rad"),
    ("mean_speed_mps", "mean speed", Some(1.0), " m/s"),
    ("groups", "sensing groups at the end", None, ""),
    ("groups_max", "sensing groups at most", None, ""),
    ("invalid_commands", "invalid commands", None, ""),
    ("mode", "runtime mode", None, ""),
    ("deadline_misses", "deadline misses", None, ""),
    ("robots_lost", "robots lost", None, ""),
    ("tick_latency_us.p99", "tick latency p99", Some(1.0), " µs"),
    ("checksum", "checksum of the final state", None, ""),
];

/// The summary's headline figures, then every field, as Markdown.
fn summary_section(md: &mut String, summary: Option<&serde_json::Value>) {
    let _ = writeln!(md, "## Summary\n");
    match summary {
        Some(s) => {
            let _ = writeln!(md, "| figure | value |\n|---|---|");
            for (key, label, scale, unit) in KEY_FIGURES {
                let v = key.split('.').try_fold(s, |v, k| v.get(k));
                if let Some(v) = v {
                    let text = match (v.as_f64(), scale) {
                        (Some(x), Some(k)) if x != 0.0 && (x * k).abs() < 0.01 => format!("{:.2e}{unit}", x * k),
                        (Some(x), Some(k)) => format!("{:.3}{unit}", x * k),
                        _ => format!("{}{}", cell(v), if v.is_null() { "" } else { unit }),
                    };
                    let _ = writeln!(md, "| {label} | {text} |");
                }
            }
            let _ = writeln!(
                md,
                "\n<details><summary>Every field of summary.json</summary>\n\n| field | value |\n|---|---|"
            );
            rows("", s, md);
            let _ = writeln!(md, "\n</details>\n\nThe same object is in [summary.json](summary.json).\n");
        }
        None => {
            let _ = writeln!(md, "The run did not finish: there is no summary.json.\n");
        }
    }
}

/// `swarm run`'s figures per robot program (`programs` of summary.json),
/// then the robot processes that failed, each linked to its stderr file.
/// The summary is untrusted: a field that is missing or of another type
/// reads as empty.
fn programs_section(md: &mut String, summary: Option<&serde_json::Value>, dir: &std::path::Path) {
    let Some(s) = summary else { return };
    let text = |v: &serde_json::Value| v.as_str().unwrap_or("").replace(['|', '`', '\n'], " ");
    let count = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let hop = |v: &serde_json::Value| {
        let f = |k: &str| v[k].as_f64().filter(|x| x.is_finite()).unwrap_or(0.0);
        if count(&v["count"]) == 0 {
            "–".to_string()
        } else {
            format!("{:.1} / {:.1} / {:.1}", f("p50"), f("p99"), f("max"))
        }
    };
    if let Some(programs) = s["programs"].as_array().filter(|p| !p.is_empty()) {
        let _ = writeln!(
            md,
            "## Robot programs\n\n| program | robots at start | processes | compute p50 / p99 / max µs | loop p50 / p99 / max µs | lost | invalid commands |\n|---|---|---|---|---|---|---|"
        );
        for p in programs {
            let _ = writeln!(
                md,
                "| `{}` | {} | {} | {} | {} | {} | {} |",
                text(&p["program"]),
                count(&p["robots_at_start"]),
                count(&p["robot_processes"]),
                hop(&p["compute_us"]),
                hop(&p["loop_us"]),
                count(&p["robots_lost"]),
                count(&p["invalid_commands"])
            );
        }
        md.push('\n');
    }
    if let Some(failed) = s["failed_robots"].as_array().filter(|f| !f.is_empty()) {
        let _ = writeln!(
            md,
            "## Failed robot processes\n\n| robot | program | ended | said READY | stderr |\n|---|---|---|---|---|"
        );
        for f in failed {
            let file = f["slot"].as_u64().map(|slot| format!("{}/robot-{slot}.txt", rundir::STDERR));
            let link = match file.filter(|file| dir.join(file).is_file()) {
                Some(file) => format!("[{file}]({file})"),
                None => "–".into(),
            };
            let who = f["slot"].as_u64().map_or_else(|| "a standby".to_string(), |slot| slot.to_string());
            let ready = if f["said_ready"].as_bool().unwrap_or(false) { "yes" } else { "no" };
            let _ = writeln!(md, "| {who} | `{}` | {} | {ready} | {link} |", text(&f["program"]), text(&f["ended"]));
        }
        md.push('\n');
    }
}

/// A warning for each file whose numbers reach past what a figure shows
/// ([`figures::PLOT_LIMIT`]): they are drawn at the figure's edge.
fn extreme_values(rd: &RunDir) -> Vec<String> {
    let frames = rd.recording.frames.iter().flat_map(|f| {
        let robots = f.robots.iter().flat_map(|r| {
            let i = r.interp.unwrap_or_default();
            [r.p[0], r.p[1], i.p[0], i.p[1], i.phi]
        });
        robots.chain(f.reference.into_iter().flatten()).chain([f.time])
    });
    let samples = rd.samples.iter().flatten().flat_map(|s| {
        [s.time, s.uniformity, s.min_distance.unwrap_or(0.0), s.negotiation_error, s.mean_speed, s.robots as f64]
    });
    let latency = rd.latency_series.iter().flatten().flat_map(|r| {
        let p = r.loop_us.map_or([0.0; 2], |p| [p.p50, p.p99]);
        [r.time, p[0], p[1]]
    });
    let events = rd.events.iter().map(|e| e.time);
    [
        ("recording.bin", figures::beyond(frames)),
        ("metrics.csv", figures::beyond(samples)),
        ("latency.csv", figures::beyond(latency)),
        ("events.csv", figures::beyond(events)),
    ]
    .into_iter()
    .filter_map(|(file, largest)| {
        largest.map(|v| {
            format!(
                "{file} holds values beyond what a figure shows (±{:e}; the largest {v:e}): they are drawn at the figure's edge",
                figures::PLOT_LIMIT
            )
        })
    })
    .collect()
}

/// What `report` wrote.
pub struct Written {
    /// Files written, relative to the run directory (`report.md` last).
    pub files: Vec<String>,
    pub warnings: Vec<String>,
}

/// The snapshots figure and its section.
fn snapshots_section(
    rd: &RunDir,
    idx: &[usize],
    tl: &Timeline,
    md: &mut String,
    warnings: &mut Vec<String>,
) -> Result<Vec<String>, WriteError> {
    let (dir, exp, frames) = (rd.path.as_path(), &rd.exp, &rd.recording.frames);
    let (cuts, unknown) = marks::partitions(&rd.events, tl.end, exp.scenario.as_ref(), rd.summary.as_ref());
    warnings.extend(unknown);
    if rd.recording.version < 3 && tl.marks.iter().any(|m| m.action() == "freeze") {
        warnings.push(format!(
            "recording.bin is in format version {}: it does not say which robots were frozen",
            rd.recording.version
        ));
    }
    let fates = Fates::of(frames, &tl.marks, cuts);
    let size = figures::snapshots_size(idx.len());
    let f = figure!(dir, "snapshots", size, figures::snapshots, exp, frames, idx, &fates)?;
    let times_s: Vec<String> = idx.iter().map(|&k| format!("{:.1} s", frames[k].time)).collect();
    let _ = writeln!(
        md,
        "## Snapshots\n\nAt {}: robots (dots), their paths since the previous snapshot (grey), and the target shape placed at the mean interpretation (blue cells){}. Robots that joined after the start are cyan, frozen ones blue with a ring, killed or removed ones a red × where they were last, inert bodies grey; a partition in force is a dashed purple line or box; the lasting events in force are named above each panel.\n\n![snapshots]({})\n\n[SVG]({})\n",
        times_s.join(", "),
        if frames.iter().any(|f| f.reference.is_some()) { "; the red cross in a ring is the reference" } else { "" },
        f[0],
        f[1]
    );
    Ok(f)
}

/// The metrics figure (with the loop latency over time if the directory has
/// it) and its section.
fn metrics_section(rd: &RunDir, tl: &Timeline, md: &mut String) -> Result<Vec<String>, WriteError> {
    let dir = rd.path.as_path();
    let Some(samples) = rd.samples.as_ref().filter(|s| !s.is_empty()) else {
        let _ = writeln!(md, "## Formation over time\n\nNo metric samples (metrics.csv is missing or empty).\n");
        return Ok(Vec::new());
    };
    let latency = rd.latency_series.as_deref().filter(|rows| !rows.is_empty());
    let size = figures::metrics_size(tl, latency.is_some());
    let f = figure!(dir, "metrics", size, figures::metrics, samples, latency, tl)?;
    let events = if tl.marks.is_empty() {
        String::new()
    } else {
        format!(
            "; the {} events of [events.csv](events.csv) are lines (instantaneous: add, kill, remove, restart, shape, reference, stop, a host's kill) or shaded bands from start to end (freeze, link, noise, partition, a host's partition or delay), each named above the charts where there is room and in the legend",
            tl.marks.len()
        )
    };
    let _ = writeln!(
        md,
        "## Formation over time\n\nEntering rate, coverage, uniformity and live robots, from [metrics.csv](metrics.csv){}; dashed lines are shape switches{events}.\n\n![metrics]({})\n\n[SVG]({})\n",
        if latency.is_some() {
            ", and the control loop's latency (p50 and p99 since the sample before, log scale) from [latency.csv](latency.csv)"
        } else {
            ""
        },
        f[0],
        f[1]
    );
    Ok(f)
}

/// The report's heading: the run, what it recorded, the warnings.
fn heading(rd: &RunDir, end: f64, warnings: &[String], md: &mut String) {
    let m = &rd.manifest;
    let _ = writeln!(md, "# Run report: {} (`swarm {}`)\n", m.config_name, m.executor);
    let _ = writeln!(
        md,
        "Config `{}` · {} robots · seed {} · {:.2} s recorded ({} frames, every {} ticks of {} s) · written {} by swarm {}\n",
        m.config_path,
        rd.recording.header.robots,
        rd.recording.header.seed,
        end,
        rd.recording.frames.len(),
        rd.recording.header.record_every,
        rd.recording.header.dt,
        m.created_utc,
        m.swarm_version
    );
    if !warnings.is_empty() {
        let _ = writeln!(md, "**Warnings**\n");
        for w in warnings {
            let _ = writeln!(md, "- {w}");
        }
        let _ = writeln!(md);
    }
}

/// Writes every figure and `report.md` into the run directory, none through
/// a link (a link at an output's name is [`WriteError::Refused`]). `at`:
/// snapshot times in seconds (default: see [`default_times`]).
pub fn write(rd: &RunDir, at: Option<&[f64]>) -> Result<Written, WriteError> {
    let dir = rd.path.as_path();
    // Refused before any figure is drawn.
    files::check_target(&dir.join(REPORT))?;
    let exp = &rd.exp;
    let frames = &rd.recording.frames;
    let end = frames[frames.len() - 1].time;
    let mut warnings = rd.warnings.clone();
    warnings.extend(extreme_values(rd));
    let times = match at {
        Some(t) => {
            for x in t.iter().filter(|x| **x > end + 1e-9) {
                warnings.push(format!("--at {x}: after the recording's end ({end:.2} s): the last frame is shown"));
            }
            t.to_vec()
        }
        None => default_times(rd),
    };
    let idx = frames_at(rd, &times);
    let tl = Timeline::of(exp, &rd.events, end);
    let heading0 = match exp.init.heading {
        InitialHeading::Fixed(a) => a,
        InitialHeading::Random => 0.0,
    };
    let mut files = Vec::new();
    // The figures first: their warnings go into the heading.
    let mut body = String::new();
    files.extend(snapshots_section(rd, &idx, &tl, &mut body, &mut warnings)?);

    let f = figure!(dir, "trajectories", (820, 820), figures::trajectories, exp, frames)?;
    let _ = writeln!(
        body,
        "## Trajectories\n\nEvery robot from its start (hollow) to its end (filled; a red × for one that left before the end), over the final shape.\n\n![trajectories]({})\n\n[SVG]({})\n",
        f[0], f[1]
    );
    files.extend(f);
    files.extend(metrics_section(rd, &tl, &mut body)?);

    let neg = Negotiation::of(frames, heading0);
    let f = figure!(dir, "negotiation", (1000, 720), figures::negotiation, &neg, &tl)?;
    let _ = writeln!(
        body,
        "## Negotiation error\n\nEach robot's interpretation against {} (Fig. 3(e) of the paper), from the recording; the events marked as in the metrics figure.\n\n![negotiation]({})\n\n[SVG]({})\n",
        if neg.against_reference { "the reference" } else { "the mean interpretation (no reference in this run)" },
        f[0],
        f[1]
    );
    files.extend(f);

    if let Dynamics::Quadrotor(v) = exp.world.dynamics {
        let tilt = Tilt::of(frames, v.max_tilt);
        let f = figure!(dir, "tilt", (1000, 400), figures::tilt, &tilt, &tl)?;
        let _ = writeln!(
            body,
            "## Tilt\n\nEach quadrotor's lean from vertical (roll and pitch together), from the recording, against the vehicle's `max_tilt`.\n\n![tilt]({})\n\n[SVG]({})\n",
            f[0], f[1]
        );
        files.extend(f);
    }
    if let Some(text) = &rd.latency {
        let hops = latency_histograms(text, &mut warnings);
        if !hops.is_empty() {
            let f = figure!(dir, "latency", (1000, 210 * hops.len() as u32), figures::latency, &hops)?;
            let _ = writeln!(
                body,
                "## Loop latency\n\nHDR histograms of each hop of the control loop over the whole run, from [latency.hdr](latency.hdr).\n\n![latency]({})\n\n[SVG]({})\n",
                f[0], f[1]
            );
            files.extend(f);
        }
    }
    // The data files, those that exist (a crashed run may lack some).
    let data: Vec<String> =
        ["config.toml", "overrides.json", "scenario.toml", "metrics.csv", "events.csv", "latency.csv", "recording.bin"]
            .iter()
            .filter(|n| dir.join(n).is_file())
            .map(|n| format!("[{n}]({n})"))
            .collect();
    let _ =
        writeln!(body, "## Data\n\n{} (`swarm export RUN_DIR --csv` turns the recording into CSV)", data.join(" · "));
    let mut md = String::new();
    heading(rd, end, &warnings, &mut md);
    summary_section(&mut md, rd.summary.as_ref());
    programs_section(&mut md, rd.summary.as_ref(), dir);
    md.push_str(&body);
    files::replace(&dir.join(REPORT), md.as_bytes())?;
    files.push(REPORT.to_string());
    Ok(Written { files, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_decodes_the_standard() {
        assert_eq!(base64_decode("TWFu").unwrap(), b"Man");
        assert_eq!(base64_decode("TWE=").unwrap(), b"Ma");
        assert_eq!(base64_decode("TQ==").unwrap(), b"M");
        assert_eq!(base64_decode("T!=="), None);
    }

    /// A histogram claiming a 4 GiB payload it does not hold: hdrhistogram
    /// would allocate (and zero) it first.
    #[test]
    fn a_histogram_claiming_more_than_it_holds_is_skipped_with_a_warning() {
        let mut l = swarm_core::latency::Latency::new(1);
        l.record_loop(0, 1000);
        let good = l.serialize();
        let line = good.lines().find(|l| l.starts_with("loop ")).expect("the loop hop");
        let mut bytes = base64_decode(line.split_once(' ').unwrap().1).unwrap();
        assert!(hdr_whole(&bytes));
        bytes[4..8].copy_from_slice(&u32::MAX.to_be_bytes());
        let b64 = |b: &[u8]| {
            const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
            let mut s = String::new();
            for c in b.chunks(3) {
                let n = c.iter().enumerate().fold(0u32, |n, (i, &x)| n | (x as u32) << (16 - 8 * i));
                for k in 0..=c.len() {
                    s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
                }
            }
            s
        };
        let mut w = Vec::new();
        assert!(latency_histograms(&format!("loop {}\n", b64(&bytes)), &mut w).is_empty());
        assert_eq!(w, ["latency.hdr: the histogram of loop is unreadable"]);
        let mut w = Vec::new();
        let many = format!("{line}\n").repeat(MAX_HOPS + 1);
        assert_eq!(latency_histograms(&many, &mut w).len(), MAX_HOPS);
        assert_eq!(w, [format!("latency.hdr: {} lines; only the first {MAX_HOPS} are read", MAX_HOPS + 1)]);
    }

    #[test]
    fn latency_file_round_trips_through_hdr() {
        let mut l = swarm_core::latency::Latency::new(2);
        for i in 1..=500u64 {
            l.record_loop((i % 2) as usize, i * 1000);
        }
        let mut w = Vec::new();
        let hops = latency_histograms(&l.serialize(), &mut w);
        assert!(w.is_empty(), "{w:?}");
        let lp = hops.iter().find(|h| h.name == "loop").expect("loop hop");
        assert_eq!(lp.count, 500);
        assert_eq!(lp.buckets.iter().map(|b| b.2).sum::<u64>(), 500);
        assert!((lp.p50 - 250.0).abs() < 2.0, "{}", lp.p50);
    }
}
