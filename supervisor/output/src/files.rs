//! How every output file is written: never through a symbolic link.
//!
//! A run directory, `--out` or `--to` path may hold a link someone placed
//! there (`report.md -> ~/.bashrc`); writing through it would overwrite its
//! target. So a file is never opened for writing by its final name. It is
//! created fresh (`O_CREAT | O_EXCL`, which fails on any existing name, a
//! link included, and never follows one) under a temporary name in the same
//! folder, then renamed over its final name (`rename` replaces a name; it
//! does not follow a link there either). A link or a folder at the final
//! name is refused first, naming the path: bad input, exit 2.
//!
//! Files that grow while a run goes on (`recording.bin`, `metrics.csv`) keep
//! their final name from the start, so a crash leaves what was written:
//! [`create_fresh`] removes an earlier regular file and creates the name anew
//! with `O_EXCL`.

use std::fs::{File, OpenOptions};
use std::io::{Seek, Write};
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use swarm_experiment::error::InputError;

/// Bytes a run directory's streamed files buffer before they write (a
/// write per frame and per row cost the observer a system call each).
pub const WRITE_BUFFER: usize = 64 * 1024;

/// Permission bits of a new output file, before the umask.
pub const DEFAULT_MODE: u32 = 0o666;

/// Why an output file could not be written.
#[derive(Clone, Debug, PartialEq)]
pub enum WriteError {
    /// The output path is a symbolic link, a folder or another non-file:
    /// bad input (exit 2).
    Refused(InputError),
    /// Writing failed (no space, no permission, a figure that cannot be
    /// drawn): the command failed (exit 1).
    Failed(String),
}

impl std::fmt::Display for WriteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WriteError::Refused(e) => write!(f, "{e}"),
            WriteError::Failed(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for WriteError {}

impl From<WriteError> for String {
    fn from(e: WriteError) -> String {
        e.to_string()
    }
}

impl From<WriteError> for InputError {
    fn from(e: WriteError) -> InputError {
        match e {
            WriteError::Refused(e) => e,
            WriteError::Failed(m) => InputError::new(None, m),
        }
    }
}

fn failed(path: &Path, e: impl std::fmt::Display) -> WriteError {
    WriteError::Failed(format!("{}: {e}", path.display()))
}

/// Refuses `path` as an output unless it is missing or a regular file.
pub fn check_target(path: &Path) -> Result<(), WriteError> {
    let refuse = |why: &str| WriteError::Refused(InputError::new(Some(path), why.to_string()));
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(failed(path, e)),
        Ok(m) if m.file_type().is_symlink() => {
            Err(refuse("is a symbolic link: swarm never writes through a link (remove it, or write somewhere else)"))
        }
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(refuse("is not a regular file (a folder, FIFO or device): swarm writes only regular files there")),
    }
}

/// Removes an earlier output (a regular file) so the name can be made anew;
/// a link or a folder there is refused and left alone.
pub fn remove_stale(path: &Path) -> Result<(), WriteError> {
    check_target(path)?;
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(failed(path, e)),
        _ => Ok(()),
    }
}

fn create_new(path: &Path, mode: u32) -> std::io::Result<File> {
    let file = OpenOptions::new().write(true).create_new(true).mode(mode & 0o777).open(path)?;
    // `mode` went through the umask; a copy keeps the source's bits exactly.
    if mode != DEFAULT_MODE {
        file.set_permissions(std::fs::Permissions::from_mode(mode & 0o777))?;
    }
    Ok(file)
}

/// Creates `path` anew for a file that grows under its final name: an
/// earlier regular file is removed; a link or folder is refused.
pub fn create_fresh(path: &Path) -> Result<File, WriteError> {
    remove_stale(path)?;
    create_new(path, DEFAULT_MODE).map_err(|e| match e.kind() {
        // Something took the name between the removal and the creation.
        std::io::ErrorKind::AlreadyExists => WriteError::Refused(InputError::new(
            Some(path),
            "appeared while it was being created: swarm never writes through what it did not create",
        )),
        _ => failed(path, e),
    })
}

static UNIQUE: AtomicU64 = AtomicU64::new(0);

/// A name beside `path` no one uses: `.NAME.PID.N.tmp`.
fn temporary_beside(path: &Path, mode: u32) -> Result<(PathBuf, File), WriteError> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| {
        WriteError::Refused(InputError::new(Some(path), "names no file (give a file name, not a folder)"))
    })?;
    for _ in 0..64 {
        let n = UNIQUE.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".{}.{}.{n}.tmp", name.to_string_lossy(), std::process::id()));
        match create_new(&tmp, mode) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(failed(path, e)),
        }
    }
    Err(failed(path, "no free temporary name beside it"))
}

/// An output file being written under a temporary name; [`Pending::commit`]
/// puts it in place. Dropped uncommitted, it removes itself.
pub struct Pending {
    tmp: PathBuf,
    dest: PathBuf,
    file: Option<std::io::BufWriter<File>>,
}

impl Pending {
    /// Starts `path` with the permission bits `mode` (see [`DEFAULT_MODE`]).
    pub fn create(path: &Path, mode: u32) -> Result<Pending, WriteError> {
        check_target(path)?;
        let (tmp, file) = temporary_beside(path, mode)?;
        Ok(Pending { tmp, dest: path.to_path_buf(), file: Some(std::io::BufWriter::new(file)) })
    }

    /// Where the file goes.
    pub fn path(&self) -> &Path {
        &self.dest
    }

    /// The file, to write into (seekable: the MCAP writer goes back to fill
    /// in chunk lengths).
    pub fn writer(&mut self) -> &mut (impl Write + Seek) {
        self.file.as_mut().expect("an uncommitted file is open")
    }

    /// Writes `bytes`, with a message naming the final path on failure.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<(), WriteError> {
        let dest = self.dest.clone();
        self.writer().write_all(bytes).map_err(|e| failed(&dest, e))
    }

    /// Flushes and renames the file over its final name.
    pub fn commit(mut self) -> Result<(), WriteError> {
        let file = self.file.take().expect("committed once");
        file.into_inner().map_err(|e| failed(&self.dest, e.error()))?;
        // Checked again: a link may have been placed since `create`. (A
        // link placed after this check is replaced, never written through.)
        check_target(&self.dest)?;
        std::fs::rename(&self.tmp, &self.dest).map_err(|e| failed(&self.dest, e))
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` (see the module's notes) with the bits `mode`.
pub fn replace_with_mode(path: &Path, bytes: &[u8], mode: u32) -> Result<(), WriteError> {
    let mut p = Pending::create(path, mode)?;
    p.write_all(bytes)?;
    p.commit()
}

/// Writes `bytes` to `path`, never through a link.
pub fn replace(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    replace_with_mode(path, bytes, DEFAULT_MODE)
}

/// A private folder (mode 0700, made fresh) beside outputs, for writers that
/// insist on opening a path themselves (the PNG encoder): they write in
/// here, where no one else can place a link, and [`Staging::place`] renames
/// the result into place. Removed when dropped.
pub struct Staging {
    dir: PathBuf,
}

impl Staging {
    pub fn new(beside: &Path) -> Result<Staging, WriteError> {
        for _ in 0..64 {
            let n = UNIQUE.fetch_add(1, Ordering::Relaxed);
            let dir = beside.join(format!(".swarm-staging.{}.{n}", std::process::id()));
            match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
                Ok(()) => return Ok(Staging { dir }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(failed(beside, format!("cannot make a staging folder: {e}"))),
            }
        }
        Err(failed(beside, "no free staging folder name"))
    }

    /// A path inside the staging folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Moves the staged file `name` to `dest`, refusing a link at `dest`.
    pub fn place(&self, name: &str, dest: &Path) -> Result<(), WriteError> {
        check_target(dest)?;
        std::fs::rename(self.path(name), dest).map_err(|e| failed(dest, e))
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_at_the_output_is_refused_and_its_target_kept() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let out = dir.path().join("out.md");
        std::os::unix::fs::symlink(&victim, &out).unwrap();
        for e in [replace(&out, b"x").unwrap_err(), create_fresh(&out).map(drop).unwrap_err()] {
            assert!(matches!(&e, WriteError::Refused(i) if i.file.as_deref() == Some(out.as_path())), "{e}");
            assert!(e.to_string().contains("symbolic link"), "{e}");
        }
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        // A dangling link too: creating would make its target.
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
        assert!(replace(&dangling, b"x").is_err());
        assert!(!dir.path().join("nowhere").exists());
        // Nothing is left behind but the files.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 3, "{names:?}");
    }

    #[test]
    fn a_hard_link_at_the_output_is_replaced_not_written_through() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let out = dir.path().join("out.csv");
        std::fs::hard_link(&victim, &out).unwrap();
        replace(&out, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "new");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        std::fs::hard_link(&victim, dir.path().join("rec.bin")).unwrap();
        create_fresh(&dir.path().join("rec.bin")).unwrap().write_all(b"fresh").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    }

    #[test]
    fn copies_keep_their_mode_and_folders_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        replace_with_mode(&p, b"x", 0o600).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600);
        replace_with_mode(&p, b"y", 0o640).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o640);
        let e = replace(dir.path(), b"x").unwrap_err();
        assert!(matches!(e, WriteError::Refused(_)), "{e}");
    }
}
