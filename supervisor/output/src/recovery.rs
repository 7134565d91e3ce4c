//! The recovery table of `swarm trials --scenario` and `swarm compare` with a
//! scenario: per event, how often the swarm recovered, how fast, how deep
//! the dip went and how long detection took (min / median / p90 / max over
//! the trials), as text, Markdown and CSV.

use crate::files::{self, WriteError};
use std::path::Path;
use swarm_experiment::recovery::Quantiles;
use swarm_experiment::trials::EventRow;

/// The CSV's file name, in a trials or compare directory.
pub const CSV: &str = "recovery.csv";

/// Writing the recovery CSV failed.
#[derive(Debug, thiserror::Error)]
pub enum RecoveryCsvError {
    #[error("recovery table: {0}")]
    Csv(#[from] csv::Error),
    #[error(transparent)]
    Write(#[from] WriteError),
}

fn q(v: Option<Quantiles>, scale: f64, digits: usize) -> String {
    match v {
        Some(q) => format!(
            "{:.d$} / {:.d$} / {:.d$} / {:.d$}",
            q.min * scale,
            q.median * scale,
            q.p90 * scale,
            q.max * scale,
            d = digits
        ),
        None => "-".into(),
    }
}

/// The columns of every table: label, then the cells of one row.
const HEADER: [&str; 6] =
    ["event", "recovered", "time to recover s", "dip entering %", "dip coverage %", "detection ms"];

fn cells(r: &EventRow) -> [String; 6] {
    [
        format!("{} @ {:.1} s", r.label, r.start_s),
        format!("{}/{}", r.recovered, r.trials),
        q(r.recovery_s, 1.0, 2),
        q(r.dip_entering, 100.0, 1),
        q(r.dip_coverage, 100.0, 1),
        q(r.detection_s, 1000.0, 1),
    ]
}

/// A plain-text table (`config` heads each block when there are several).
pub fn table(blocks: &[(&str, &[EventRow])]) -> String {
    let mut rows: Vec<[String; 6]> = vec![HEADER.map(String::from)];
    let mut heads = Vec::new();
    for (name, events) in blocks {
        heads.push((rows.len(), *name));
        rows.extend(events.iter().map(cells));
    }
    let width: Vec<usize> = (0..6).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
    let mut out = String::from("  values: min / median / p90 / max over the trials\n");
    for (i, r) in rows.iter().enumerate() {
        if let Some((_, name)) = heads.iter().find(|h| h.0 == i).filter(|_| blocks.len() > 1) {
            out.push_str(&format!("  {name}\n"));
        }
        let line: Vec<String> = r.iter().zip(&width).map(|(c, w)| format!("{c:<w$}")).collect();
        out.push_str(&format!("  {}\n", line.join("  ").trim_end()));
    }
    out
}

/// The same as a Markdown table, a `config` column first.
pub fn markdown(blocks: &[(&str, &[EventRow])]) -> String {
    let mut out = format!("| config | {} |\n|{}\n", HEADER.join(" | "), "---|".repeat(HEADER.len() + 1));
    for (name, events) in blocks {
        for r in *events {
            out.push_str(&format!("| {name} | {} |\n", cells(r).join(" | ")));
        }
    }
    out
}

/// One CSV row per config and event: each figure's four quantiles in
/// columns of their own (empty where there is none), shares as 0–1, times in s.
pub fn write_csv(path: &Path, blocks: &[(&str, &[EventRow])]) -> Result<(), RecoveryCsvError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> =
        ["config", "event", "firing", "label", "action", "start_s", "trials", "recovered"].map(String::from).to_vec();
    for f in ["recovery_s", "dip_entering", "dip_coverage", "detection_s"] {
        header.extend(["min", "median", "p90", "max"].map(|s| format!("{f}_{s}")));
    }
    w.write_record(&header)?;
    for (name, events) in blocks {
        for r in *events {
            let mut rec: Vec<String> = vec![
                name.to_string(),
                (r.event + 1).to_string(),
                (r.firing + 1).to_string(),
                r.label.clone(),
                r.action.clone(),
                r.start_s.to_string(),
                r.trials.to_string(),
                r.recovered.to_string(),
            ];
            for v in [r.recovery_s, r.dip_entering, r.dip_coverage, r.detection_s] {
                match v {
                    Some(q) => rec.extend([q.min, q.median, q.p90, q.max].map(|x| x.to_string())),
                    None => rec.extend(std::iter::repeat_n(String::new(), 4)),
                }
            }
            w.write_record(&rec)?;
        }
    }
    let bytes = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(files::replace(path, &bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> EventRow {
        let q = |a: f64| Some(Quantiles { min: a, median: a + 1.0, p90: a + 2.0, max: a + 3.0 });
        EventRow {
            event: 0,
            firing: 0,
            label: "kill-30".into(),
            action: "kill".into(),
            start_s: 10.0,
            end_s: None,
            trials: 20,
            recovered: 19,
            recovery_s: q(1.0),
            recovery_each_s: Vec::new(),
            dip_entering: q(0.5),
            dip_coverage: None,
            detection_s: q(0.001),
        }
    }

    #[test]
    fn the_table_shows_recovered_k_of_n_and_four_quantiles() {
        let rows = [row()];
        let t = table(&[("letter-g", &rows)]);
        assert!(t.contains("kill-30 @ 10.0 s"), "{t}");
        assert!(t.contains("19/20"), "{t}");
        assert!(t.contains("1.00 / 2.00 / 3.00 / 4.00"), "{t}");
        assert!(t.contains("50.0 / 150.0 / 250.0 / 350.0"), "{t}");
        let md = markdown(&[("letter-g", &rows)]);
        assert!(md.starts_with("| config | event |"), "{md}");
        assert!(md.contains("| letter-g | kill-30 @ 10.0 s | 19/20 |"), "{md}");
    }

    #[test]
    fn the_csv_has_a_column_per_quantile_and_empty_cells_for_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CSV);
        write_csv(&path, &[("a", &[row()])]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(head.len(), 8 + 16);
        assert_eq!(head[8], "recovery_s_min");
        let cells: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(cells[..8], ["a", "1", "1", "kill-30", "kill", "10", "20", "19"]);
        assert_eq!(cells[16..20], ["", "", "", ""], "no coverage dip");
    }
}
