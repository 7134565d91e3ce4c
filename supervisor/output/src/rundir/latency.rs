//! `latency.csv` (`swarm run` only): the control loop's latency over time,
//! one row per metric sample: the p50 and p99 (µs) of the loop latencies
//! (sense published -> command received) recorded since the row before, and
//! how many there were. Physics writes it when the run ends, beside
//! `latency.hdr` (the whole run's histograms).

use super::read::{csv_rows, fields, read_in};
use crate::files::{self, WriteError};
use std::path::Path;
use swarm_core::latency::{LatencyRow, Percentiles};
use swarm_experiment::error::InputError;

pub const LATENCY_SERIES: &str = "latency.csv";
pub const LATENCY_SERIES_HEADER: &str = "time_s,p50_us,p99_us,count";

/// The file's bytes. Floats are formatted by `Display` (see
/// [`csv_record`](super::csv_record)).
fn text_of(rows: &[LatencyRow]) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(LATENCY_SERIES_HEADER.split(','))?;
    for r in rows {
        let (p50, p99) = r.loop_us.map_or((String::new(), String::new()), |p| (p.p50.to_string(), p.p99.to_string()));
        w.write_record([r.time.to_string(), p50, p99, r.count.to_string()])?;
    }
    w.into_inner().map_err(|e| csv::Error::from(e.into_error()))
}

/// Why `latency.csv` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteLatencyError {
    #[error("{LATENCY_SERIES}: {0}")]
    Encode(#[from] csv::Error),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Writes `latency.csv` into `dir`, never through a link.
pub fn write_latency_series(dir: &Path, rows: &[LatencyRow]) -> Result<(), WriteLatencyError> {
    Ok(files::replace(&dir.join(LATENCY_SERIES), &text_of(rows)?)?)
}

/// Reads `latency.csv` as untrusted data: its header, each row's field
/// count, finite non-negative percentiles with p50 <= p99 (both empty when
/// the count is 0), times strictly increasing.
pub(super) fn read_latency_series(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<LatencyRow>, InputError> {
    let text = read_in(path, "loop latency series")?;
    if text.lines().next().unwrap_or_default().trim() != LATENCY_SERIES_HEADER {
        return Err(InputError::at(path, 1, 1, format!("the header is not {LATENCY_SERIES_HEADER:?}")));
    }
    let names: Vec<&str> = LATENCY_SERIES_HEADER.split(',').collect();
    let mut out: Vec<LatencyRow> = Vec::new();
    for row in csv_rows(path, &text, warnings)? {
        let line = row.line;
        let f = fields(path, row, &names)?;
        let time = f[0].non_negative()?;
        if let Some(prev) = out.last()
            && time <= prev.time
        {
            let what =
                format!("`time_s` {time} does not come after the row before's {} (rows out of order)", prev.time);
            return Err(InputError::at(path, line, f[0].column, what));
        }
        let count = f[3].count()?;
        let empty = f[1].text.trim().is_empty() && f[2].text.trim().is_empty();
        let loop_us = match (count, empty) {
            (0, true) => None,
            (0, false) => {
                return Err(InputError::at(path, line, f[1].column, "percentiles of no latency: leave them empty"));
            }
            (_, _) => {
                let (p50, p99) = (f[1].non_negative()?, f[2].non_negative()?);
                if p50 > p99 {
                    let what = format!("`p50_us` {p50} is above `p99_us` {p99}");
                    return Err(InputError::at(path, line, f[1].column, what));
                }
                Some(Percentiles { p50, p99 })
            }
        };
        out.push(LatencyRow { time, count, loop_us });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Vec<LatencyRow>, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(LATENCY_SERIES);
        std::fs::write(&path, text).unwrap();
        read_latency_series(&path, &mut Vec::new()).map_err(|e| {
            let s = e.to_string();
            s.strip_prefix(&format!("{}:", path.display())).map_or(s.clone(), str::to_string)
        })
    }

    #[test]
    fn latency_rows_round_trip_through_their_file() {
        let rows = [
            LatencyRow { time: 0.1, count: 80, loop_us: Some(Percentiles { p50: 41.5, p99: 120.25 }) },
            LatencyRow { time: 0.2, count: 0, loop_us: None },
            LatencyRow { time: 0.30000000000000004, count: 3, loop_us: Some(Percentiles { p50: 7.0, p99: 7.0 }) },
        ];
        let dir = tempfile::tempdir().unwrap();
        write_latency_series(dir.path(), &rows).unwrap();
        let back = read_latency_series(&dir.path().join(LATENCY_SERIES), &mut Vec::new()).unwrap();
        assert_eq!(back, rows);
    }

    #[test]
    fn a_hostile_latency_series_is_refused_at_its_line() {
        let head = format!("{LATENCY_SERIES_HEADER}\n");
        let cases = [
            ("0.1,NaN,3,5\n", "2:5: `p50_us` must be a number from 0 up"),
            ("0.1,1,inf,5\n", "2:7: `p99_us` must be a number from 0 up"),
            ("0.1,1,2\n", "2:1: 3 fields where the header has 4"),
            ("0.1,1,2,5,9\n", "2:1: 5 fields where the header has 4"),
            ("0.1,1,2,5\n0.1,1,2,5\n", "3:1: `time_s` 0.1 does not come after"),
            ("0.1,3,2,5\n", "2:5: `p50_us` 3 is above `p99_us` 2"),
            ("0.1,1,2,-5\n", "2:9: `count` must be a whole number from 0 up"),
            ("0.1,1,2,0\n", "2:5: percentiles of no latency"),
            ("-0.1,1,2,5\n", "2:1: `time_s` must be a number from 0 up"),
        ];
        for (rows, want) in cases {
            let e = read(&format!("{head}{rows}")).unwrap_err();
            assert!(e.starts_with(want), "{rows:?}: {e}");
        }
        let e = read("time,p50,p99,count\n").unwrap_err();
        assert!(e.starts_with("1:1: the header is not"), "{e}");
    }
}
