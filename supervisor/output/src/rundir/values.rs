//! Values read back from a run directory, range-checked where they are read,
//! so an error names the file, line and column of the value.
//!
//! JSON is read typed through serde (serde_json places a wrong type), then
//! its numbers are checked against their [`Range`] and placed by key; CSV
//! fields are checked as [`Field`]s.

use serde::Deserialize;
use std::path::Path;
use swarm_experiment::error::{InputError, line_col};

/// Rates are fractions; rounding may put a sum of unit vectors a hair over 1.
const FRACTION_SLACK: f64 = 1e-9;

/// The range a number must be in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// In [0, 1].
    Fraction,
    /// From 0 up.
    NonNegative,
    /// Over 0.
    Positive,
    /// A whole number from 1 up.
    AtLeastOne,
}

impl Range {
    fn holds(self, x: f64) -> bool {
        x.is_finite()
            && match self {
                Range::Fraction => (0.0..=1.0 + FRACTION_SLACK).contains(&x),
                Range::NonNegative => x >= 0.0,
                Range::Positive => x > 0.0,
                Range::AtLeastOne => x >= 1.0 && x.fract() == 0.0,
            }
    }

    fn what(self) -> &'static str {
        match self {
            Range::Fraction => "a number between 0 and 1",
            Range::NonNegative => "a number from 0 up",
            Range::Positive => "a positive number",
            Range::AtLeastOne => "a whole number from 1 up",
        }
    }
}

/// `summary.json`'s figures that have a range (the type of every field of
/// the summary is checked against [`swarm_experiment::observer::Summary`]).
pub const SUMMARY_RANGES: [(&str, Range); 16] = [
    ("duration_s", Range::NonNegative),
    ("convergence_time_s", Range::NonNegative),
    ("entering_rate", Range::Fraction),
    ("coverage_rate", Range::Fraction),
    ("uniformity", Range::NonNegative),
    ("uniformity_per_robot", Range::NonNegative),
    ("min_distance_m", Range::NonNegative),
    ("negotiation_error_m", Range::NonNegative),
    ("negotiation_spread_m", Range::NonNegative),
    ("negotiation_settled_s", Range::NonNegative),
    ("negotiation_error_late_max_m", Range::NonNegative),
    ("polarisation", Range::Fraction),
    ("mean_speed_mps", Range::NonNegative),
    ("largest_group_share", Range::Fraction),
    ("largest_group_share_min", Range::Fraction),
    ("wall_s", Range::NonNegative),
];

/// `overrides.json`'s numbers that have a range.
pub const OVERRIDE_RANGES: [(&str, Range); 2] = [("duration", Range::Positive), ("robots", Range::AtLeastOne)];

/// Where the value of the top-level key `key` starts in a JSON object's
/// text, as a 1-based (line, column).
pub fn json_value_at(text: &str, key: &str) -> Option<(usize, usize)> {
    let (mut depth, mut i) = (0usize, 0usize);
    let b = text.as_bytes();
    while i < b.len() {
        match b[i] {
            b'{' | b'[' => depth += 1,
            b'}' | b']' => depth = depth.saturating_sub(1),
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
                let name = text.get(start..i.min(b.len()))?;
                let after = text.get(i + 1..)?.trim_start();
                if depth == 1 && name == key && after.starts_with(':') {
                    let value = after[1..].trim_start();
                    return Some(line_col(text, text.len() - value.len()));
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

/// Checks the numbers of a JSON object's top-level keys against `ranges`
/// (missing keys and `null` are left to the typed read).
pub fn check_ranges(
    path: &Path,
    text: &str,
    value: &serde_json::Value,
    ranges: &[(&str, Range)],
) -> Result<(), InputError> {
    for &(key, range) in ranges {
        let Some(x) = value.get(key).and_then(|v| v.as_f64()) else { continue };
        if !range.holds(x) {
            let what = format!("`{key}` must be {}, got {x}", range.what());
            return Err(match json_value_at(text, key) {
                Some((line, column)) => InputError::at(path, line, column, what),
                None => InputError::new(Some(path), what),
            });
        }
    }
    Ok(())
}

/// A serde_json error as `file:line:column: what is wrong` (serde_json's own
/// text ends in "at line N column M"; that becomes the place).
pub fn json_error(path: &Path, e: &serde_json::Error) -> InputError {
    let text = e.to_string();
    let what = match text.rfind(" at line ") {
        Some(i) if e.line() > 0 => &text[..i],
        _ => &text,
    };
    let what = match e.classify() {
        serde_json::error::Category::Syntax => format!("not valid JSON: {what}"),
        serde_json::error::Category::Eof => format!("not valid JSON: it ends early ({what})"),
        _ => what.to_string(),
    };
    match e.line() {
        0 => InputError::new(Some(path), what),
        line => InputError::at(path, line, e.column(), what),
    }
}

/// Parses a JSON file's text as `T`, placing any error.
pub fn from_json<T: for<'de> Deserialize<'de>>(path: &Path, text: &str) -> Result<T, InputError> {
    serde_json::from_str(text).map_err(|e| json_error(path, &e))
}

/// One CSV field and where it starts.
pub struct Field<'a> {
    pub path: &'a Path,
    pub line: usize,
    /// 1-based, in characters.
    pub column: usize,
    /// The column's name, from the header.
    pub name: &'a str,
    pub text: String,
}

impl Field<'_> {
    fn err(&self, what: &str) -> InputError {
        InputError::at(
            self.path,
            self.line,
            self.column,
            format!("`{}` must be {what}, got {:?}", self.name, self.text),
        )
    }

    /// A finite number that satisfies `ok` (said as `what`).
    pub fn number(&self, ok: fn(f64) -> bool, what: &str) -> Result<f64, InputError> {
        match self.text.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && ok(x) => Ok(x),
            _ => Err(self.err(what)),
        }
    }

    pub fn fraction(&self) -> Result<f64, InputError> {
        self.number(|x| (0.0..=1.0 + FRACTION_SLACK).contains(&x), "a number between 0 and 1")
    }

    pub fn non_negative(&self) -> Result<f64, InputError> {
        self.number(|x| x >= 0.0, "a number from 0 up")
    }

    /// A whole number from 0 up.
    pub fn count(&self) -> Result<u64, InputError> {
        self.text.trim().parse::<u64>().map_err(|_| self.err("a whole number from 0 up"))
    }

    /// A whole number from 0 up to `most` (`of` says what `most` is).
    pub fn count_up_to(&self, most: u64, of: &str) -> Result<u64, InputError> {
        self.count().and_then(|n| if n <= most { Ok(n) } else { Err(self.err(&format!("at most {of} ({most})"))) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_errors_are_placed_without_serde_json_s_suffix() {
        let p = Path::new("summary.json");
        let text = "{\n  \"events\": [{\"entering_rate\": 0.5}],\n  \"entering_rate\": 1.5\n}";
        let v: serde_json::Value = from_json(p, text).unwrap();
        let e = check_ranges(p, text, &v, &SUMMARY_RANGES).unwrap_err();
        assert_eq!(e.to_string(), "summary.json:3:20: `entering_rate` must be a number between 0 and 1, got 1.5");
        let e = from_json::<swarm_experiment::observer::Summary>(p, "{\"duration_s\": \"long\"").unwrap_err();
        assert_eq!(e.to_string(), "summary.json:1:21: invalid type: string \"long\", expected f64");
        let e = from_json::<serde_json::Value>(p, "{\"a\": 1,").unwrap_err();
        assert!(e.to_string().starts_with("summary.json:1:8: not valid JSON: it ends early"), "{e}");
        let e = from_json::<serde_json::Value>(p, "{\"a\": 1e999}").unwrap_err();
        assert!(e.to_string().starts_with("summary.json:1:"), "{e}");
        assert!(!e.to_string().contains("at line"), "{e}");
        let o = "{\"robots\": 0, \"duration\": 2.0}";
        let e = check_ranges(Path::new("o.json"), o, &from_json(p, o).unwrap(), &OVERRIDE_RANGES).unwrap_err();
        assert_eq!(e.to_string(), "o.json:1:12: `robots` must be a whole number from 1 up, got 0");
    }

    #[test]
    fn csv_fields_are_checked_with_their_place() {
        let p = Path::new("metrics.csv");
        let f = |text: &str| Field { path: p, line: 4, column: 9, name: "coverage", text: text.into() };
        assert_eq!(f("0.5").fraction(), Ok(0.5));
        for bad in ["NaN", "inf", "-0.1", "1.5", "", "x"] {
            let e = f(bad).fraction().unwrap_err();
            assert!(e.to_string().starts_with("metrics.csv:4:9: `coverage` must be a number between 0 and 1"), "{e}");
        }
        assert!(f("3").count().is_ok() && f("-3").count().is_err() && f("1.5").count().is_err());
    }
}
