//! Errors in what the user gave us: a file, a place in it, what is wrong.

use std::fmt;
use std::path::{Path, PathBuf};

/// Bad input: exit code 2.
#[derive(Debug, Clone, PartialEq)]
pub struct InputError {
    pub file: Option<PathBuf>,
    pub line: Option<usize>,
    pub column: Option<usize>,
    pub message: String,
}

impl InputError {
    pub fn new(file: Option<&Path>, message: impl Into<String>) -> InputError {
        InputError { file: file.map(Path::to_path_buf), line: None, column: None, message: message.into() }
    }

    pub fn at(file: &Path, line: usize, column: usize, message: impl Into<String>) -> InputError {
        InputError { file: Some(file.to_path_buf()), line: Some(line), column: Some(column), message: message.into() }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}", file.display())?;
            if let Some(l) = self.line {
                write!(f, ":{l}")?;
                if let Some(c) = self.column {
                    write!(f, ":{c}")?;
                }
            }
            write!(f, ": ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for InputError {}

/// 1-based line and column of byte `offset` in `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |nl| offset - nl - 1) + 1;
    (line, col)
}

/// Finds the span of `path` (keys; numbers index arrays of tables) in a TOML
/// document, as a 1-based (line, column).
pub fn locate(src: &str, path: &[&str]) -> Option<(usize, usize)> {
    let doc = toml_edit::ImDocument::parse(src).ok()?;
    let mut table: &dyn toml_edit::TableLike = doc.as_table();
    let mut array: Option<&toml_edit::ArrayOfTables> = None;
    let mut span = None;
    for seg in path {
        match (array, seg.parse::<usize>()) {
            (Some(a), Ok(i)) => {
                let Some(t) = a.get(i) else { break };
                span = t.span().or(span);
                table = t;
                array = None;
            }
            _ => {
                let Some((k, v)) = table.get_key_value(seg) else {
                    break;
                };
                span = v.span().or(k.span()).or(span);
                array = v.as_array_of_tables();
                match v.as_table_like() {
                    Some(t) => table = t,
                    None if array.is_some() => {}
                    None => break,
                }
            }
        }
    }
    span.map(|s| line_col(src, s.start))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_from_one() {
        let s = "ab\ncd\n";
        assert_eq!(line_col(s, 0), (1, 1));
        assert_eq!(line_col(s, 1), (1, 2));
        assert_eq!(line_col(s, 3), (2, 1));
        assert_eq!(line_col(s, 4), (2, 2));
    }
}
