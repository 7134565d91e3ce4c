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
    /// Bad input with no place in a file; `message` is anything that says
    /// what is wrong (a string, or a typed error's words).
    pub fn new(file: Option<&Path>, message: impl fmt::Display) -> InputError {
        InputError { file: file.map(Path::to_path_buf), line: None, column: None, message: message.to_string() }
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

/// What is wrong, in words, for a TOML error at `e.span()` in `src`: one
/// line, never empty. toml's own message is empty for some syntax errors (a
/// file that ends after `key =`, a control character in a comment) and
/// misleading for others (`expected newline, `#`` at a control character),
/// so those are described from the text at the error's position.
pub fn toml_message(src: &str, e: &toml::de::Error) -> String {
    toml_words(src, e.span(), e.message())
}

/// [`toml_message`] for any TOML reader's error (a `toml_edit::TomlError`
/// too): its span and its own message.
pub fn toml_words(src: &str, span: Option<std::ops::Range<usize>>, message: &str) -> String {
    let own: Vec<&str> = message.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let own = own.join("; ");
    match span {
        Some(span) => describe_toml_error(src, span.start, &own),
        None if own.is_empty() => "the file is not valid TOML".into(),
        None => own,
    }
}

fn describe_toml_error(src: &str, offset: usize, own: &str) -> String {
    let offset = offset.min(src.len());
    let (before, after) = src.split_at(src.floor_char_boundary(offset));
    let line_before = &before[before.rfind('\n').map_or(0, |i| i + 1)..];
    let next = after.chars().next();
    // A control character: TOML allows none but tab, and CR only before LF.
    if let Some(c) = next
        && (c.is_control() && c != '\t' && c != '\n' && !(c == '\r' && after[1..].starts_with('\n')))
    {
        if c == '\r' {
            return "a carriage return (0x0d) not followed by a line feed is not allowed here".into();
        }
        let place = match toml_context(line_before) {
            Context::Comment => "in a comment",
            // A multi-line string opened on an earlier line: toml says so.
            Context::Code if !own.contains("string") => "here",
            _ => "in a string (write it as an escape such as \\u0001)",
        };
        return format!("a control character (0x{:02x}) is not allowed {place}", c as u32);
    }
    // A bare word where a value goes: toml says "invalid string".
    let word = after.split(|c: char| !c.is_alphanumeric() && c != '_' && c != '-').next().unwrap_or("");
    if own.starts_with("invalid string") && word.starts_with(char::is_alphabetic) {
        return format!("`{word}` is not a value: quote a string (\"{word}\"), or write a number, true or false");
    }
    // `key =` and then nothing on the line (or a comment, or the file ends).
    if line_before.trim_end().ends_with('=')
        && toml_context(line_before) == Context::Code
        && next.is_none_or(|c| matches!(c, '\n' | '\r' | '#' | ',' | '}'))
    {
        let key = line_before.trim_end().trim_end_matches('=').trim();
        let key = key.rsplit([',', '{']).next().unwrap_or(key).trim();
        return if key.is_empty() {
            "a value is missing after `=`".into()
        } else {
            format!("a value is missing after `{key} =`")
        };
    }
    if !own.is_empty() {
        return own.to_string();
    }
    match next {
        None => "the file ends where more was expected".into(),
        Some(c) => format!("{c:?} is not expected here"),
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Context {
    Code,
    String,
    Comment,
}

/// Whether the end of `line` (one line's text up to a point) is inside a
/// string, a comment, or neither. Multi-line strings opened on an earlier
/// line are not seen: a guess for words, not for parsing.
fn toml_context(line: &str) -> Context {
    let mut quote: Option<char> = None;
    let mut escaped = false;
    for c in line.chars() {
        match quote {
            Some('"') if escaped => escaped = false,
            Some('"') if c == '\\' => escaped = true,
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '#' => return Context::Comment,
            None if c == '"' || c == '\'' => quote = Some(c),
            None => {}
        }
    }
    if quote.is_some() { Context::String } else { Context::Code }
}

/// Finds the span of `path` (keys; numbers index arrays of tables) in a TOML
/// document, as a 1-based (line, column). Parses `src` each call: a reader
/// that places many errors or warnings keeps one [`Places`].
pub fn locate(src: &str, path: &[&str]) -> Option<(usize, usize)> {
    Places::new(src).locate(path)
}

/// A TOML document parsed once, with where each of its lines starts, so
/// each place found in it costs its path's depth and a binary search, not
/// another parse and count of the text before it.
pub struct Places<'a> {
    doc: Option<toml_edit::ImDocument<&'a str>>,
    /// The byte offset each line starts at.
    lines: Vec<usize>,
}

impl<'a> Places<'a> {
    pub fn new(src: &'a str) -> Places<'a> {
        let lines = std::iter::once(0).chain(src.match_indices('\n').map(|(i, _)| i + 1)).collect();
        Places { doc: toml_edit::ImDocument::parse(src).ok(), lines }
    }

    /// The document, if it parses.
    pub fn doc(&self) -> Option<&toml_edit::ImDocument<&'a str>> {
        self.doc.as_ref()
    }

    /// How many lines the text has (its steps to index, for a count of work).
    pub fn lines(&self) -> usize {
        self.lines.len()
    }

    /// 1-based line and column of byte `offset`, as [`line_col`].
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let line = self.lines.partition_point(|&start| start <= offset);
        (line, offset - self.lines[line - 1] + 1)
    }

    /// [`locate`] in this document.
    pub fn locate(&self, path: &[&str]) -> Option<(usize, usize)> {
        let doc = self.doc.as_ref()?;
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
        span.map(|s| self.line_col(s.start))
    }
}

/// Whether the table keys of `path` are all written in a TOML document
/// (unlike [`locate`], which falls back to the nearest enclosing key).
pub fn present(src: &str, path: &[&str]) -> bool {
    let Ok(doc) = toml_edit::ImDocument::parse(src) else { return false };
    let mut table: &dyn toml_edit::TableLike = doc.as_table();
    for (i, seg) in path.iter().enumerate() {
        let Some(v) = table.get(seg) else { return false };
        if i + 1 == path.len() {
            return true;
        }
        match v.as_table_like() {
            Some(t) => table = t,
            None => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn present_sees_written_keys_only() {
        let src = "[a]\nb = 1\nc = { d = 2 }\n";
        assert!(present(src, &["a", "b"]) && present(src, &["a", "c", "d"]) && present(src, &["a"]));
        assert!(!present(src, &["a", "x"]) && !present(src, &["b"]) && !present(src, &["a", "b", "c"]));
        assert_eq!(locate(src, &["a", "x"]), locate(src, &["a"]), "locate falls back; present does not");
    }

    #[test]
    fn places_are_found_in_one_parse() {
        let src = "a = 1\n[[event]]\nat = 1.0\n\n[[event]]\n  at = 2.0 # x\nname = \"é\"\n";
        let places = Places::new(src);
        let cases: [(&[&str], (usize, usize)); 5] = [
            (&["a"], (1, 5)),
            (&["event", "0", "at"], (3, 6)),
            (&["event", "1", "at"], (6, 8)),
            (&["event", "1", "name"], (7, 8)),
            (&["event", "1", "colour"], (5, 1)),
        ];
        for (path, want) in cases {
            assert_eq!(places.locate(path), Some(want), "{path:?}");
        }
        assert_eq!(places.lines(), 8);
        for offset in (0..=src.len()).filter(|&o| src.is_char_boundary(o)) {
            assert_eq!(places.line_col(offset), line_col(src, offset), "{offset}");
        }
    }

    #[test]
    fn line_col_counts_from_one() {
        let s = "ab\ncd\n";
        assert_eq!(line_col(s, 0), (1, 1));
        assert_eq!(line_col(s, 1), (1, 2));
        assert_eq!(line_col(s, 3), (2, 1));
        assert_eq!(line_col(s, 4), (2, 2));
    }

    fn toml_error(src: &str) -> (usize, usize, String) {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Doc {
            run: Option<Run>,
        }
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Run {
            robots: Option<i64>,
            name: Option<String>,
            x: Option<toml::Value>,
        }
        let e = toml::from_str::<Doc>(src).unwrap_err();
        let (l, c) = line_col(src, e.span().unwrap().start);
        (l, c, toml_message(src, &e))
    }

    #[test]
    fn a_missing_value_is_said_in_words() {
        // toml's own message is empty for these.
        assert_eq!(toml_error("[run]\nrobots = "), (2, 10, "a value is missing after `robots =`".into()));
        // And "invalid string; expected `\"`, `'`" for these.
        assert_eq!(toml_error("[run]\nrobots = \n").2, "a value is missing after `robots =`");
        assert_eq!(toml_error("[run]\nrobots =  # none\n").2, "a value is missing after `robots =`");
        assert_eq!(toml_error("[run]\nx = { a = }\n").2, "a value is missing after `a =`");
    }

    #[test]
    fn a_control_character_is_named() {
        assert_eq!(
            toml_error("# \x7f\n[run]\n"),
            (1, 3, "a control character (0x7f) is not allowed in a comment".into())
        );
        assert_eq!(
            toml_error("[run]\nrobots = 1 # \x01\n").2,
            "a control character (0x01) is not allowed in a comment"
        );
        let (l, c, m) = toml_error("[run]\nname = \"a\x01b\"\n");
        assert_eq!((l, c), (2, 10));
        assert!(m.starts_with("a control character (0x01) is not allowed in a string"), "{m}");
        assert_eq!(
            toml_error("[run]\r\x0b").2,
            "a carriage return (0x0d) not followed by a line feed is not allowed here"
        );
        let m = toml_error("[run]\nname = \"\"\"\n\x01\"\"\"\n").2;
        assert!(m.starts_with("a control character (0x01) is not allowed in a string"), "{m}");
        assert_eq!(
            toml_error("[run]\nrobots = tru\n").2,
            "`tru` is not a value: quote a string (\"tru\"), or write a number, true or false"
        );
        // Windows line ends are fine.
        assert!(toml::from_str::<toml::Value>("[run]\r\nrobots = 1\r\n").is_ok());
    }

    #[test]
    fn every_toml_error_has_words() {
        let bad = [
            "[run]\nrobots = ",
            "# \x7f\n[run]\n",
            "[run]\nrobots",
            "[run\n",
            "[run]\nname = \"abc",
            "[run]\nrobots = 3 4\n",
            "[run]\nrobots = 99999999999999999999\n",
            "[run]\nrobots = [1,\n",
            "[run]\nrobots = 1\nrobots = 2\n",
            "\x00",
            "[run]\nname = \"\\q\"\n",
            "[run]\nrobots = tru\n",
            "[run]\n\"",
            "[run]\nrobots = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[\n",
            "run = 3\n",
        ];
        for src in bad {
            let (_, _, m) = toml_error(src);
            assert!(m.chars().any(char::is_alphabetic) && !m.contains('\n'), "{src:?}: {m:?}");
        }
        // toml_edit's errors (the run directory's reader) alike.
        let src = "# \x7f\n";
        let e = src.parse::<toml_edit::DocumentMut>().unwrap_err();
        assert_eq!(e.message(), "");
        assert_eq!(toml_words(src, e.span(), e.message()), "a control character (0x7f) is not allowed in a comment");
        assert_eq!(toml_words("", None, ""), "the file is not valid TOML");
        // A message over several lines becomes one.
        assert_eq!(toml_error("[run\n").2, "invalid table header; expected `.`, `]`");
    }
}
