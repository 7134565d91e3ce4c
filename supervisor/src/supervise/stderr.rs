//! Each robot process's stderr, kept in the run directory: one file per
//! slot (`stderr/robot-<slot>.txt`), so a robot's traceback can be read
//! whole after the run.
//!
//! A process's stderr is a pipe that a thread of its own drains as fast as
//! the process writes, so a robot that prints forever neither blocks on a
//! full pipe nor fills the disk: the file keeps a process's first
//! [`HEAD`] bytes and its last [`TAIL`] (where a traceback is), with a line
//! saying how many bytes between were not kept, and a slot's file (a
//! restarted slot's processes follow one another in it) stops growing at
//! [`SLOT_MOST`]. A standby process does not know its slot until it is
//! activated: what it writes before is held (within the same bounds) and
//! goes into its slot's file then; one never activated keeps its output in
//! `stderr/standby-<pid>.txt`, if it wrote any.

use crossbeam_channel::{Receiver, Sender, unbounded};
use std::collections::{HashMap, VecDeque};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// The first bytes of a process's stderr that are kept.
pub const HEAD: usize = 32 * 1024;
/// The last bytes of a process's stderr that are kept.
pub const TAIL: usize = 32 * 1024;
/// A slot's file takes no process's output once it is this long.
pub const SLOT_MOST: u64 = 256 * 1024;
/// Lines of a process's stderr a failure message shows.
const SHOWN_LINES: usize = 6;

/// Where a process's stderr file is: its slot's, or a standby's own.
pub fn path_of(dir: &Path, slot: Option<usize>, pid: u32) -> PathBuf {
    match slot {
        Some(slot) => dir.join(format!("robot-{slot}.txt")),
        None => dir.join(format!("standby-{pid}.txt")),
    }
}

/// What one process wrote on stderr, once it has closed it.
#[derive(Clone, Debug)]
pub struct Captured {
    pub pid: u32,
    /// The file it went to; `None` if it wrote nothing (or it could not be written).
    pub path: Option<PathBuf>,
    /// Its first lines, for a message.
    pub first_lines: Vec<String>,
    /// Bytes it wrote that the file does not hold.
    pub dropped: u64,
    /// Why the file could not be written, if it could not.
    pub error: Option<String>,
}

/// The slot a process is activated for, told to the thread that keeps its
/// stderr.
#[derive(Clone, Debug, Default)]
pub struct SlotCell(Arc<OnceLock<usize>>);

impl SlotCell {
    pub fn tell(&self, slot: usize) {
        let _ = self.0.set(slot);
    }
}

/// Starts a thread per robot process that keeps its stderr (the launcher
/// holds one; cloned into each thread).
#[derive(Clone, Debug)]
pub struct Keeper {
    dir: PathBuf,
    done: Sender<Captured>,
    started: Arc<AtomicUsize>,
}

/// The receiving end: what each process's thread reports when its pipe
/// closes.
pub struct Kept {
    done: Receiver<Captured>,
    started: Arc<AtomicUsize>,
}

/// A keeper writing into `run_dir/stderr` (made now if missing; the run
/// directory's preparation removed an earlier run's files, and refused a
/// link there).
pub fn keeper(run_dir: &Path) -> std::io::Result<(Keeper, Kept)> {
    let dir = run_dir.join(swarm_output::rundir::STDERR);
    match std::fs::create_dir(&dir) {
        Err(e) if e.kind() != std::io::ErrorKind::AlreadyExists => return Err(e),
        _ => {}
    }
    let (done, rx) = unbounded();
    let started = Arc::new(AtomicUsize::new(0));
    Ok((Keeper { dir, done, started: started.clone() }, Kept { done: rx, started }))
}

impl Keeper {
    /// Keeps `stderr`, the read end of process `pid`'s stderr pipe; `slot`
    /// says where it goes (told now, or later for a standby).
    pub fn keep(&self, pid: u32, stderr: std::process::ChildStderr, slot: &SlotCell) -> std::io::Result<()> {
        let (dir, done, slot) = (self.dir.clone(), self.done.clone(), slot.clone());
        std::thread::Builder::new().name("stderr".into()).stack_size(64 * 1024).spawn(move || {
            let captured = drain(stderr, &dir, pid, &slot);
            let _ = done.send(captured);
        })?;
        self.started.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
}

impl Kept {
    /// What every process's thread reported, by pid, waiting at most
    /// `within` for the last (a process's pipe closes when it and every
    /// process that inherited it have ended).
    pub fn collect(self, within: Duration) -> HashMap<u32, Captured> {
        let until = Instant::now() + within;
        let started = self.started.load(Ordering::Relaxed);
        let mut out = HashMap::with_capacity(started);
        while out.len() < started {
            match self.done.recv_deadline(until) {
                Ok(c) => drop(out.insert(c.pid, c)),
                Err(_) => break,
            }
        }
        out
    }
}

/// A process's stderr as it is kept: the head (written to the file once
/// the slot is known), the tail, and what fell between.
#[derive(Default)]
struct Bounded {
    head: Vec<u8>,
    /// Of `head`, the bytes already in the file.
    written: usize,
    tail: VecDeque<u8>,
    skipped: u64,
}

impl Bounded {
    fn push(&mut self, mut bytes: &[u8]) {
        let room = HEAD - self.head.len();
        let now = room.min(bytes.len());
        self.head.extend_from_slice(&bytes[..now]);
        bytes = &bytes[now..];
        if bytes.len() > TAIL {
            self.skipped += (self.tail.len() + bytes.len() - TAIL) as u64;
            self.tail.clear();
            bytes = &bytes[bytes.len() - TAIL..];
        }
        let over = (self.tail.len() + bytes.len()).saturating_sub(TAIL);
        self.tail.drain(..over);
        self.skipped += over as u64;
        self.tail.extend(bytes);
    }

    fn is_empty(&self) -> bool {
        self.head.is_empty()
    }

    /// The first lines of the head, for a message.
    fn first_lines(&self) -> Vec<String> {
        String::from_utf8_lossy(&self.head).lines().take(SHOWN_LINES).map(str::to_string).collect()
    }
}

/// The file a process's stderr goes to, opened when first needed.
struct Sink {
    file: Option<std::fs::File>,
    path: Option<PathBuf>,
    /// The slot's file was full when it was opened: nothing more is written.
    full: bool,
    error: Option<String>,
}

impl Sink {
    fn open(path: PathBuf) -> Sink {
        // A slot's first process makes its file; a restarted one's appends
        // to what this run made (never through a link).
        let opened = std::fs::OpenOptions::new().create_new(true).append(true).open(&path).or_else(|e| {
            match std::fs::symlink_metadata(&path) {
                Ok(m) if e.kind() == std::io::ErrorKind::AlreadyExists && m.is_file() => {
                    std::fs::OpenOptions::new().append(true).open(&path)
                }
                _ => Err(e),
            }
        });
        match opened {
            Ok(file) => {
                let full = file.metadata().is_ok_and(|m| m.len() >= SLOT_MOST);
                Sink { file: Some(file), path: Some(path), full, error: None }
            }
            Err(e) => Sink { file: None, path: None, full: true, error: Some(format!("{}: {e}", path.display())) },
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        if self.full || bytes.is_empty() {
            return;
        }
        if let Some(f) = &mut self.file
            && let Err(e) = f.write_all(bytes)
        {
            self.error = Some(e.to_string());
            self.full = true;
        }
    }
}

/// Reads `stderr` to its end, keeping it bounded, into the file of the
/// slot `slot` is told (or a standby's own).
fn drain(mut stderr: impl Read, dir: &Path, pid: u32, slot: &SlotCell) -> Captured {
    let mut kept = Bounded::default();
    let mut sink: Option<Sink> = None;
    let mut buf = vec![0u8; 8192];
    loop {
        let n = match stderr.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) => break,
        };
        kept.push(&buf[..n]);
        if sink.is_none()
            && let Some(&s) = slot.0.get()
        {
            sink = Some(Sink::open(path_of(dir, Some(s), pid)));
        }
        if let Some(sink) = &mut sink {
            sink.write(&kept.head[kept.written..]);
            kept.written = kept.head.len();
        }
    }
    if sink.is_none() && !kept.is_empty() {
        sink = Some(Sink::open(path_of(dir, slot.0.get().copied(), pid)));
    }
    let Some(mut sink) = sink else {
        return Captured { pid, path: None, first_lines: Vec::new(), dropped: 0, error: None };
    };
    let was_full = sink.full;
    sink.write(&kept.head[kept.written..]);
    if kept.skipped > 0 {
        sink.write(format!("\n[swarm: {} bytes of this process's stderr not kept]\n", kept.skipped).as_bytes());
    }
    let (a, b) = kept.tail.as_slices();
    sink.write(a);
    sink.write(b);
    let dropped = kept.skipped + if was_full { (kept.head.len() + kept.tail.len()) as u64 } else { 0 };
    Captured { pid, path: sink.path, first_lines: kept.first_lines(), dropped, error: sink.error }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A process that writes far more than is kept leaves its first and
    /// last bytes in its slot's file, the count of the rest between.
    #[test]
    fn a_flood_keeps_its_head_and_tail_and_counts_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let slot = SlotCell::default();
        slot.tell(3);
        let mut text = b"first line\n".to_vec();
        text.extend(std::iter::repeat_n(b'x', 200_000));
        text.extend(b"\nTraceback: the end\n");
        let c = drain(text.as_slice(), dir.path(), 42, &slot);
        let path = dir.path().join("robot-3.txt");
        assert_eq!(c.path.as_deref(), Some(path.as_path()));
        let kept = std::fs::read_to_string(&path).unwrap();
        let skipped = text.len() - HEAD - TAIL;
        assert!(kept.starts_with("first line\n"), "{:.40}", kept);
        assert!(kept.ends_with("\nTraceback: the end\n"));
        assert!(kept.contains(&format!("[swarm: {skipped} bytes of this process's stderr not kept]")));
        assert_eq!(c.dropped, skipped as u64);
        assert_eq!(c.first_lines[0], "first line");
    }

    /// What a standby writes before its activation goes to the slot it is
    /// given; one never given a slot keeps a file of its own, and one that
    /// wrote nothing leaves none.
    #[test]
    fn a_standby_writes_into_the_slot_it_is_given() {
        let dir = tempfile::tempdir().unwrap();
        let slot = SlotCell::default();
        let (r, mut w) = std::io::pipe().unwrap();
        let cell = slot.clone();
        let d = dir.path().to_path_buf();
        let t = std::thread::spawn(move || drain(r, &d, 7, &cell));
        w.write_all(b"warming up\n").unwrap();
        std::thread::sleep(Duration::from_millis(20));
        slot.tell(5);
        w.write_all(b"ValueError: my bug\n").unwrap();
        drop(w);
        let c = t.join().unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join("robot-5.txt")).unwrap(),
            "warming up\nValueError: my bug\n"
        );
        assert_eq!(c.first_lines, ["warming up", "ValueError: my bug"]);
        let c = drain(b"no slot\n".as_slice(), dir.path(), 8, &SlotCell::default());
        assert_eq!(std::fs::read_to_string(dir.path().join("standby-8.txt")).unwrap(), "no slot\n");
        assert!(c.path.is_some());
        let c = drain(b"".as_slice(), dir.path(), 9, &SlotCell::default());
        assert!(c.path.is_none() && !dir.path().join("standby-9.txt").exists());
    }

    /// A slot restarted over and over stops growing its file at
    /// [`SLOT_MOST`]; what is not kept is counted.
    #[test]
    fn a_slots_file_stops_growing_when_full() {
        let dir = tempfile::tempdir().unwrap();
        let slot = SlotCell::default();
        slot.tell(0);
        let chunk = vec![b'y'; HEAD + TAIL];
        let mut last = None;
        for pid in 0..6 {
            last = Some(drain(chunk.as_slice(), dir.path(), pid, &slot));
        }
        let len = std::fs::metadata(dir.path().join("robot-0.txt")).unwrap().len();
        assert_eq!(len, 4 * (HEAD + TAIL) as u64, "four processes fit in {SLOT_MOST}");
        assert_eq!(last.unwrap().dropped, (HEAD + TAIL) as u64);
    }
}
