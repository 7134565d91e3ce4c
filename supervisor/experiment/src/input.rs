//! Reading input files as untrusted data: regular files only (a FIFO, a
//! device or a folder is refused, never waited on), of a bounded size, and
//! text that must be UTF-8 (the first bad byte is named by line and column).

use crate::error::{InputError, line_col};
use std::fs::OpenOptions;
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// Largest input file read, bytes.
pub const MAX_INPUT_BYTES: u64 = 64 << 20;

/// How far to trust the path itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Follow {
    /// A path the user typed: a symbolic link is followed (to a regular file).
    Links,
    /// A file inside a run directory: a symbolic link is refused.
    NoLinks,
}

/// Reads `path` (what it is: `what`, for the message).
pub fn read(path: &Path, what: &str, follow: Follow) -> Result<Vec<u8>, InputError> {
    let bad = |m: String| InputError::new(Some(path), m);
    let mut flags = libc::O_NONBLOCK | libc::O_CLOEXEC;
    if follow == Follow::NoLinks {
        flags |= libc::O_NOFOLLOW;
    }
    let file = OpenOptions::new().read(true).custom_flags(flags).open(path).map_err(|e| {
        if e.raw_os_error() == Some(libc::ELOOP) {
            bad(format!(
                "cannot read {what}: it is a symbolic link, and run directories are read without following links"
            ))
        } else {
            bad(format!("cannot read {what}: {e}"))
        }
    })?;
    let meta = file.metadata().map_err(|e| bad(format!("cannot read {what}: {e}")))?;
    if !meta.is_file() {
        return Err(bad(format!("cannot read {what}: not a regular file (give a file, not a FIFO, device or folder)")));
    }
    if meta.len() > MAX_INPUT_BYTES {
        return Err(bad(format!("the {what} is {} bytes: at most {MAX_INPUT_BYTES} are read", meta.len())));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(MAX_INPUT_BYTES + 1).read_to_end(&mut bytes).map_err(|e| bad(format!("cannot read {what}: {e}")))?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(bad(format!("the {what} grew past {MAX_INPUT_BYTES} bytes while it was read")));
    }
    Ok(bytes)
}

/// Reads `path` as UTF-8 text.
pub fn read_text(path: &Path, what: &str, follow: Follow) -> Result<String, InputError> {
    String::from_utf8(read(path, what, follow)?).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        // The text before the bad byte is valid: count lines and columns there.
        let before = String::from_utf8_lossy(&e.as_bytes()[..at]).into_owned();
        let (line, column) = line_col(&format!("{before} "), at);
        InputError::at(path, line, column, format!("the {what} is not UTF-8 text (a bad byte here)"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifos_and_folders_are_refused_at_once_and_links_in_run_dirs() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("fifo.toml");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success());
        // Opening a FIFO for reading would block until a writer comes.
        let e = read(&fifo, "config", Follow::Links).unwrap_err();
        assert!(e.message.contains("not a regular file"), "{e}");
        assert!(read(dir.path(), "config", Follow::Links).unwrap_err().message.contains("not a regular file"));
        let real = dir.path().join("real.toml");
        std::fs::write(&real, "x = 1\n").unwrap();
        let link = dir.path().join("link.toml");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        assert_eq!(read_text(&link, "config", Follow::Links).unwrap(), "x = 1\n");
        let e = read(&link, "config", Follow::NoLinks).unwrap_err();
        assert!(e.message.contains("symbolic link"), "{e}");
    }

    #[test]
    fn bad_utf8_is_placed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, b"a = 1\nb = \"x\xff\"\n").unwrap();
        let e = read_text(&p, "config", Follow::Links).unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(7)), "{e}");
    }
}
