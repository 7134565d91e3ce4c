//! A bounded, deterministic mutation fuzz of every reader of untrusted input:
//! experiment configs, scenarios, ASCII and PNG shapes (through `swarm sim`)
//! and run directories (through `swarm report` and `swarm export`).
//!
//! Seeds are the real files in `configs/` and three run directories that
//! `swarm sim` writes once per test run (the triangle, the group-scale
//! scenario, and T-I-E with its shape switches and reference). Each case
//! mutates one seed: bit flips, cuts, interesting tokens (`nan`, `inf`, `-1`,
//! `1e308`, `4294967297`, ...), huge strings, invalid UTF-8, NULs, deep
//! nesting, duplicated keys, lines and tables, lines spliced in from other
//! seeds; PNG chunks and recording records are also mutated with their
//! checksums made right again, so the decoders behind the checksums are
//! reached; run-directory files are also cut, removed, or replaced by links
//! (to a decoy outside the directory, to devices), folders, FIFOs and
//! sockets. The real binary runs on it, at most a few cases at once, each
//! process under a kill timeout and a memory limit.
//!
//! A config, scenario or shape is first only loaded (`swarm sim` with an
//! output directory that cannot be made: everything is parsed and checked,
//! nothing runs); if it loads, it is then run for a short simulated time and
//! sometimes reported on.
//!
//! A case fails on a panic (exit 101 or "panicked at"), a signal (a stack
//! overflow, an allocation over the limit), an exit code other than 0, 1 or
//! 2, or a hang (no exit within `TIMEOUT`). Listed but not failed: messages
//! that look like Debug text, exit 2 with nothing on stderr, a position with
//! no words after it, output that shows a decoy's or `/etc/passwd`'s
//! content, and writes through a link to outside the inputs. Each failure
//! and the first case of each kind of message get a reproducer under
//! `target/fuzz-failures/<reader>-<case>/` (the inputs, `repro.sh`, and
//! what each command printed).
//!
//! `CI_CASES` cases by default; `SWARM_FUZZ_CASES=N` runs N instead and
//! `SWARM_FUZZ_ONLY=K` only case K; `SWARM_FUZZ_VERBOSE=1` prints every
//! case's mutation and messages. A case is a function of its number
//! alone, so it is the same whatever ran before or beside it.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{self, File};
use std::io::Read;
use std::os::unix::fs::symlink;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// Cases CI runs: 1-2 minutes on 2 shared cores in release.
const CI_CASES: usize = 2000;
/// The seed every case's generator derives from.
const SEED: u64 = 0x5EED_0011_F022_2026;
/// A process that has not exited by then hangs (generous: the machine is shared).
const TIMEOUT: Duration = Duration::from_secs(20);
/// Address space per process (`ulimit -v`, KiB): an unbounded allocation
/// aborts instead of taking the machine.
const MEMORY_KIB: u64 = 4 << 20;
/// What the decoy outside each case's inputs holds; seen in an output, a
/// file outside was read and shown.
const DECOY_MARK: &str = "fuzz-decoy-0d1c";
const DECOY: &str = "fuzz-decoy-0d1c:x:0:0:not a secret:/root:/bin/sh\ndaemon:x:1:1::/:/bin/false\n";
/// The marker of a config that loaded: only the output directory failed.
const BLOCKED: &str = "blocker/out";

// ---------------------------------------------------------------- the test

#[test]
fn readers_survive_mutated_inputs() {
    let started = Instant::now();
    let cases = env_number("SWARM_FUZZ_CASES").unwrap_or(CI_CASES);
    let indices: Vec<usize> = match env_number("SWARM_FUZZ_ONLY") {
        Some(k) => vec![k],
        None => (0..cases).collect(),
    };
    let scratch = Scratch::new();
    let copy = scratch.0.join("swarm");
    fs::copy(swarm_bin(), &copy).unwrap_or_else(|e| panic!("copying {}: {e}", swarm_bin()));
    BIN.set(copy).unwrap();
    let corpus = Corpus::load(&scratch.0);
    let results = run_all(&corpus, &indices);
    let saved = target_dir().join("fuzz-failures");
    let _ = fs::remove_dir_all(&saved);
    let tally = Tally::of(&results);
    tally.print(&results, started.elapsed());
    let failures: Vec<&CaseResult> = results.iter().filter(|r| !r.failures.is_empty()).collect();
    for r in failures.iter().copied().chain(tally.first_of_each_note(&results)) {
        save_reproducer(&corpus, r, &saved);
    }
    let mut text = String::new();
    for r in &failures {
        text += &format!("\n  case {} ({:?}, {}): {}", r.index, r.reader, r.what, r.failures.join("; "));
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed; reproducers in {}:{text}",
        failures.len(),
        results.len(),
        saved.display()
    );
}

fn env_number(name: &str) -> Option<usize> {
    let v = std::env::var(name).ok()?;
    Some(v.trim().parse().unwrap_or_else(|_| panic!("{name} must be a whole number, got {v:?}")))
}

fn swarm_bin() -> &'static str {
    env!("CARGO_BIN_EXE_swarm")
}

/// The binary the cases run: a copy of `swarm_bin()` taken at the start, so
/// a build that replaces the binary meanwhile changes nothing.
static BIN: OnceLock<PathBuf> = OnceLock::new();

fn bin() -> &'static Path {
    BIN.get().map_or(Path::new(swarm_bin()), PathBuf::as_path)
}

/// `target/`, found from the binary (`target/<profile>/swarm`).
fn target_dir() -> PathBuf {
    let bin = Path::new(swarm_bin());
    bin.ancestors().nth(2).map_or_else(|| PathBuf::from("target"), Path::to_path_buf)
}

/// The repository: the first folder above the manifest or the binary that
/// holds `configs/paper`.
fn repo_dir() -> PathBuf {
    let from = [Path::new(env!("CARGO_MANIFEST_DIR")), Path::new(swarm_bin())];
    from.iter()
        .flat_map(|p| p.ancestors())
        .find(|p| p.join("configs/paper").is_dir())
        .expect("the repository's configs/ folder")
        .to_path_buf()
}

/// The test's scratch folder, removed at the end (also when it fails).
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Scratch {
        let p = std::env::temp_dir().join(format!("swarm-fuzz-{}", std::process::id()));
        let _ = fs::remove_dir_all(&p);
        fs::create_dir_all(&p).expect("scratch folder");
        Scratch(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

/// Runs the cases on a few workers; results in case order.
fn run_all(c: &Corpus, indices: &[usize]) -> Vec<CaseResult> {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let workers = (cores + 1).clamp(2, 4).min(indices.len().max(1));
    let next = AtomicUsize::new(0);
    let out = Mutex::new(Vec::with_capacity(indices.len()));
    let started = Instant::now();
    let step = (indices.len() / 10).max(1);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&index) = indices.get(k) else { break };
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_case(c, index)))
                        .unwrap_or_else(|_| CaseResult {
                            index,
                            reader: SCHEDULE[index % SCHEDULE.len()],
                            what: "(not built)".into(),
                            outcomes: Vec::new(),
                            failures: vec!["the fuzz test itself panicked on this case (message above)".into()],
                            notes: Vec::new(),
                            accepted: false,
                        });
                    let mut out = out.lock().unwrap();
                    out.push(r);
                    if out.len() % step == 0 {
                        eprintln!(
                            "fuzz: {}/{} cases, {:.0} s",
                            out.len(),
                            indices.len(),
                            started.elapsed().as_secs_f64()
                        );
                    }
                }
            });
        }
    });
    let mut v = out.into_inner().unwrap();
    v.sort_by_key(|r| r.index);
    v
}

// ---------------------------------------------------------------- randomness

/// SplitMix64: small, seeded, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn for_case(index: usize) -> Rng {
        let mut r = Rng(SEED ^ (index as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        r.next();
        r
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (0 for n = 0).
    fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { (self.next() % n as u64) as usize }
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }

    fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }

    /// An index drawn with the given weights.
    fn weighted(&mut self, weights: &[u32]) -> usize {
        let total: u64 = weights.iter().map(|&w| w as u64).sum();
        let mut x = self.next() % total.max(1);
        for (i, &w) in weights.iter().enumerate() {
            if x < w as u64 {
                return i;
            }
            x -= w as u64;
        }
        weights.len() - 1
    }
}

// ---------------------------------------------------------------- seeds

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Reader {
    Config,
    Scenario,
    Shape,
    Png,
    RunDir,
}

/// Which reader case `k` fuzzes: `SCHEDULE[k % 20]` (6 configs, 4 scenarios,
/// 3 ASCII shapes, 2 PNGs, 5 run directories in every 20).
const SCHEDULE: [Reader; 20] = {
    use Reader::*;
    [
        Config, RunDir, Scenario, Shape, Config, RunDir, Png, Config, Scenario, RunDir, Config, Shape, Scenario,
        RunDir, Config, Png, Config, Scenario, RunDir, Shape,
    ]
};

struct Seed {
    name: String,
    bytes: Vec<u8>,
}

/// Everything the cases mutate, and the scratch root they run in.
struct Corpus {
    repo: PathBuf,
    /// Holds `shapes/` and `scenarios/` copies; case `k` is `root/c<k>`, so a
    /// config's `../shapes/...` resolves there.
    root: PathBuf,
    configs: Vec<Seed>,
    scenarios: Vec<Seed>,
    shapes: Vec<Seed>,
    pngs: Vec<Seed>,
    /// Run directories written by `swarm sim` for this test run.
    runs: Vec<PathBuf>,
    /// Keys (`robots`) and string values (`"kill"`) seen in the TOML seeds.
    keys: Vec<String>,
    strings: Vec<String>,
    /// Every line of every text seed, to splice into others.
    lines: Vec<Vec<u8>>,
}

fn seeds_in(dir: &Path, ext: &str) -> Vec<Seed> {
    let mut names: Vec<PathBuf> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|p| Seed { name: p.file_name().unwrap().to_string_lossy().into_owned(), bytes: fs::read(&p).unwrap() })
        .collect()
}

impl Corpus {
    fn load(root: &Path) -> Corpus {
        let repo = repo_dir();
        let cfg = repo.join("configs");
        let mut configs = seeds_in(&cfg.join("paper"), "toml");
        configs.extend(seeds_in(&cfg.join("experiments"), "toml"));
        let scenarios = seeds_in(&cfg.join("scenarios"), "toml");
        let shapes = seeds_in(&cfg.join("shapes"), "txt");
        let pngs = seeds_in(&cfg.join("shapes"), "png");
        assert!(!configs.is_empty() && !scenarios.is_empty() && !shapes.is_empty() && !pngs.is_empty());
        copy_dir(&cfg.join("shapes"), &root.join("shapes"));
        copy_dir(&cfg.join("scenarios"), &root.join("scenarios"));
        let (mut keys, mut strings, mut lines) = (BTreeSet::new(), BTreeSet::new(), Vec::new());
        for s in configs.iter().chain(&scenarios).chain(&shapes) {
            let text = String::from_utf8_lossy(&s.bytes);
            for line in text.lines() {
                lines.push(line.as_bytes().to_vec());
                if let Some((k, v)) = line.split_once('=')
                    && !line.trim_start().starts_with('#')
                {
                    keys.insert(k.trim().to_string());
                    if let Some(q) = v.trim().strip_prefix('"').and_then(|v| v.split('"').next()) {
                        strings.insert(format!("\"{q}\""));
                    }
                }
            }
        }
        let runs = make_base_runs(&repo, root);
        let (keys, strings) = (keys.into_iter().collect(), strings.into_iter().collect());
        Corpus { repo, root: root.to_path_buf(), configs, scenarios, shapes, pngs, runs, keys, strings, lines }
    }
}

/// The run directories the run-directory cases start from.
fn make_base_runs(repo: &Path, root: &Path) -> Vec<PathBuf> {
    let base = root.join("base");
    fs::create_dir_all(&base).unwrap();
    let cfg = |p: &str| repo.join("configs").join(p).display().to_string();
    let runs: [(&str, Vec<String>); 3] = [
        ("triangle", vec![cfg("paper/triangle.toml"), "--duration".into(), "5".into()]),
        ("group-scale", vec![cfg("experiments/group-scale.toml")]),
        ("tie", vec![cfg("paper/tie.toml"), "--robots".into(), "8".into(), "--duration".into(), "45".into()]),
    ];
    let mut out = Vec::new();
    for (name, args) in runs {
        let dir = base.join(name);
        let mut a = vec!["sim".to_string(), "-q".into()];
        a.extend(args);
        a.extend(["--out".to_string(), dir.display().to_string()]);
        let o = run_swarm(&base, &a, name);
        assert!(matches!(o.status, Status::Code(0)), "the seed run {name} failed: {:?}\n{}", o.status, o.stderr);
        out.push(dir);
    }
    out
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap_or_else(|e| panic!("{}: {e}", to.display()));
    for e in fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = e.file_type().unwrap();
        if t.is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else if t.is_file() {
            fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

// ---------------------------------------------------------------- text mutations

/// Numbers TOML reads (and some it does not), at and past every limit.
const NUMBERS: &[&str] = &[
    "nan",
    "-nan",
    "+nan",
    "NaN",
    "inf",
    "-inf",
    "+inf",
    "infinity",
    "-1",
    "0",
    "-0",
    "0.0",
    "-0.0",
    "1",
    "2",
    "3",
    "0.001",
    "1e-9",
    "1e308",
    "-1e308",
    "1e309",
    "1e-308",
    "5e-324",
    "1.7976931348623157e308",
    "4294967295",
    "4294967296",
    "4294967297",
    "2147483648",
    "-2147483649",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "100001",
    "2001",
    "1e9",
    "0x7fffffff",
    "0b1",
    "0o7",
    "1_000",
];
const STRINGS: &[&str] = &[
    "\"\"",
    "\"nan\"",
    "\"-1\"",
    "\"\\u0000\"",
    "\"../../../../etc/passwd\"",
    "\"/etc/passwd\"",
    "\"/dev/zero\"",
    "\"/dev/stdin\"",
    "\"/proc/self/mem\"",
    "\"shapes/../../x\"",
    "\"shapes\"",
    "\"x.png\"",
    "'literal'",
];
const OTHER_VALUES: &[&str] = &[
    "true",
    "false",
    "[]",
    "[[]]",
    "{}",
    "[nan, nan]",
    "[inf, 0]",
    "[1e308, -1e308]",
    "[0.0]",
    "[1, 2, 3]",
    "[0.0, -100.0, 0.0, 100.0, 5.0]",
    "{ a = 1 }",
    "{ event = \"freeze\", delay = nan }",
    "1979-05-27T07:32:00Z",
];
const SYNTAX: &[&str] = &[
    "null", ",", ",,,,", "\"", "'", "=", "[", "]", "{", "}", "#", ";", "\\", "\n", "\r\n", "\t", "\u{feff}",
    "\u{202e}", "é", "💥",
];

const INVALID_UTF8: &[&[u8]] =
    &[&[0xff], &[0xfe], &[0xc3], &[0x80], &[0xc0, 0xaf], &[0xed, 0xa0, 0x80], &[0xf4, 0x90, 0x80, 0x80], &[0xe2, 0x82]];

const BYTES: &[u8] = &[
    0, 0xff, 0x7f, 0x80, b'"', b'\'', b'[', b']', b'{', b'}', b'=', b'\n', b'#', b',', b'.', b'-', b'e', b'0', b'9',
    b' ', b'\\', b'\r', b'\t', b':', 0xc3, 0xed,
];

/// Start and end (past the newline) of every line.
fn line_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &x) in b.iter().enumerate() {
        if x == b'\n' {
            out.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < b.len() {
        out.push((start, b.len()));
    }
    out
}

/// Spans of number literals (with their sign).
fn number_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if !starts {
            i += 1;
            continue;
        }
        let s = if i > 0 && matches!(b[i - 1], b'-' | b'+') { i - 1 } else { i };
        while i < b.len() && (b[i].is_ascii_alphanumeric() || matches!(b[i], b'.' | b'_' | b'+' | b'-')) {
            i += 1;
        }
        out.push((s, i));
    }
    out
}

/// The value of a random `key = value` (or JSON `"key": value`) line.
fn value_span(rng: &mut Rng, b: &[u8]) -> Option<(usize, usize)> {
    let lines: Vec<(usize, usize)> = line_spans(b)
        .into_iter()
        .filter(|&(s, e)| b[s..e].iter().any(|&x| x == b'=' || x == b':') && b[s..e].first() != Some(&b'#'))
        .collect();
    if lines.is_empty() {
        return None;
    }
    let (s, mut e) = *rng.pick(&lines);
    let sep = s + b[s..e].iter().position(|&x| x == b'=' || x == b':')? + 1;
    while e > sep && matches!(b[e - 1], b'\n' | b'\r' | b',') {
        e -= 1;
    }
    Some((sep, e))
}

fn replace(b: &mut Vec<u8>, (s, e): (usize, usize), with: &[u8]) {
    b.splice(s..e, with.iter().copied());
}

/// A random line boundary.
fn line_start(rng: &mut Rng, b: &[u8]) -> usize {
    let mut starts: Vec<usize> = line_spans(b).iter().map(|&(s, _)| s).collect();
    starts.push(b.len());
    *rng.pick(&starts)
}

/// Any token: a number, a string (also one of the corpus's), another
/// value, or syntax.
fn token(rng: &mut Rng, c: &Corpus) -> Vec<u8> {
    let t = match rng.below(5) {
        0 | 1 => rng.pick(NUMBERS),
        2 if !c.strings.is_empty() && rng.chance(50) => rng.pick(&c.strings).as_str(),
        2 => rng.pick(STRINGS),
        3 => rng.pick(OTHER_VALUES),
        _ => rng.pick(SYNTAX),
    };
    t.as_bytes().to_vec()
}

/// Mostly a value of the same kind as `old` (a number for a number, a
/// string for a string), so the file still parses and the checks behind
/// the parser are reached; now and then any token.
fn value_token(rng: &mut Rng, c: &Corpus, old: &[u8]) -> Vec<u8> {
    if rng.chance(15) {
        return token(rng, c);
    }
    let old = String::from_utf8_lossy(old);
    let t = match old.trim().chars().next() {
        Some('0'..='9' | '-' | '+' | 'n' | 'i') => rng.pick(NUMBERS),
        Some('"') if !c.strings.is_empty() && rng.chance(60) => rng.pick(&c.strings).as_str(),
        Some('"') => rng.pick(STRINGS),
        _ if rng.chance(50) => rng.pick(NUMBERS),
        _ => rng.pick(OTHER_VALUES),
    };
    t.as_bytes().to_vec()
}

/// A key for a new line: mostly one of this file's own.
fn key_for(rng: &mut Rng, c: &Corpus, b: &[u8]) -> String {
    let text = String::from_utf8_lossy(b);
    let own: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split_once('=').map(|(k, _)| k.trim()))
        .filter(|k| !k.is_empty() && !k.contains(' '))
        .collect();
    if own.is_empty() || rng.chance(30) { rng.pick(&c.keys).clone() } else { rng.pick(&own).to_string() }
}

/// Deeply nested brackets, braces or dotted keys, as a line.
fn deep(rng: &mut Rng) -> (Vec<u8>, String) {
    let d = *rng.pick(&[64usize, 200, 1000, 100_000]);
    let text = match rng.below(6) {
        0 => format!("x = {}{}", "[".repeat(d), "]".repeat(d)),
        1 => format!("x = {}1{}", "{a=".repeat(d), "}".repeat(d)),
        2 => format!("[{}a]", "a.".repeat(d)),
        3 => format!("x = {}", "[".repeat(d)),
        4 => format!("{}1{}", "{\"a\":".repeat(d), "}".repeat(d)),
        _ => format!("{}{}", "[[".repeat(d), "]]".repeat(d)),
    };
    (format!("\n{text}\n").into_bytes(), format!("nesting depth {d}"))
}

/// A huge string, key, number, line or line count.
fn huge(rng: &mut Rng, b: &[u8]) -> (Vec<u8>, String) {
    match rng.below(5) {
        0 => (format!("\nx = \"{}\"\n", "A".repeat(1 << 20)).into_bytes(), "a 1 MiB string".into()),
        1 => (format!("\n{} = 1\n", "k".repeat(100_000)).into_bytes(), "a 100 kB key".into()),
        2 => (format!("\nx = {}\n", "9".repeat(1 << 20)).into_bytes(), "a 1 MiB number".into()),
        3 => (format!("\n{}\n", "#".repeat(1 << 20)).into_bytes(), "a 1 MiB line".into()),
        _ => {
            let spans = line_spans(b);
            let line = spans.get(rng.below(spans.len())).map_or(&b"#\n"[..], |&(s, e)| &b[s..e]);
            let mut one = line.to_vec();
            if one.last() != Some(&b'\n') {
                one.push(b'\n');
            }
            (one.repeat(50_000), "a line 50000 times".into())
        }
    }
}

/// One mutation of a text file; returns what it did.
fn mutate_text(rng: &mut Rng, b: &mut Vec<u8>, c: &Corpus) -> String {
    const W: [u32; 18] = [8, 6, 4, 4, 8, 16, 16, 5, 6, 3, 14, 6, 2, 2, 3, 2, 3, 1];
    let n = b.len();
    match rng.weighted(&W) {
        0 if n > 0 => {
            let (i, bit) = (rng.below(n), rng.below(8));
            b[i] ^= 1 << bit;
            format!("flip bit {bit} of byte {i}")
        }
        1 if n > 0 => {
            let (i, v) = (rng.below(n), *rng.pick(BYTES));
            b[i] = v;
            format!("byte {i} = {v:#04x}")
        }
        2 => {
            let at = rng.below(n + 1);
            b.truncate(at);
            format!("cut at {at}")
        }
        3 if n > 0 => {
            let s = rng.below(n);
            let e = (s + 1 + rng.below(64)).min(n);
            b.drain(s..e);
            format!("delete bytes {s}..{e}")
        }
        4 => {
            let (at, t) = (rng.below(n + 1), token(rng, c));
            replace(b, (at, at), &t);
            format!("insert {:?} at {at}", String::from_utf8_lossy(&t))
        }
        5 => {
            let spans = number_spans(b);
            if spans.is_empty() {
                return mutate_text(rng, b, c);
            }
            let sp = *rng.pick(&spans);
            let t = value_token(rng, c, &b[sp.0..sp.1]);
            let old = String::from_utf8_lossy(&b[sp.0..sp.1]).into_owned();
            replace(b, sp, &t);
            format!("number {old} -> {:?}", String::from_utf8_lossy(&t))
        }
        6 => {
            let Some(sp) = value_span(rng, b) else { return mutate_text(rng, b, c) };
            let t = value_token(rng, c, &b[sp.0..sp.1]);
            let old = String::from_utf8_lossy(&b[sp.0..sp.1]).trim().to_string();
            let mut with = b" ".to_vec();
            with.extend(&t);
            replace(b, sp, &with);
            format!("value {old} -> {:?}", String::from_utf8_lossy(&t))
        }
        7..=9 => mutate_lines(rng, b),
        10 => {
            let key = key_for(rng, c, b);
            let (t, at) = (value_token(rng, c, b"0"), line_start(rng, b));
            let line = if rng.chance(15) {
                format!("\"{key}\": {},\n", String::from_utf8_lossy(&t))
            } else {
                format!("{key} = {}\n", String::from_utf8_lossy(&t))
            };
            replace(b, (at, at), line.as_bytes());
            format!("insert line {:?}", line.trim_end())
        }
        11 => {
            let (mut line, at) = (rng.pick(&c.lines).clone(), line_start(rng, b));
            line.push(b'\n');
            replace(b, (at, at), &line);
            format!("splice line {:?}", String::from_utf8_lossy(&line).trim_end())
        }
        12 | 13 => {
            let (text, what) = if rng.chance(50) { deep(rng) } else { huge(rng, b) };
            let at = line_start(rng, b);
            replace(b, (at, at), &text);
            format!("insert {what}")
        }
        14 => {
            let (at, bad) = (rng.below(n + 1), *rng.pick(INVALID_UTF8));
            replace(b, (at, at), bad);
            format!("insert invalid UTF-8 {bad:02x?} at {at}")
        }
        15 => {
            let at = rng.below(n + 1);
            replace(b, (at, at), b"\0");
            format!("insert NUL at {at}")
        }
        16 => duplicate_table(rng, b),
        _ => {
            let copy = b.clone();
            b.extend_from_slice(b"\n");
            b.extend_from_slice(&copy);
            "the whole file twice".into()
        }
    }
}

/// Deletes, duplicates or swaps lines.
fn mutate_lines(rng: &mut Rng, b: &mut Vec<u8>) -> String {
    let spans = line_spans(b);
    if spans.is_empty() {
        b.extend_from_slice(b"\n\n");
        return "empty file: two newlines".into();
    }
    let k = rng.below(spans.len());
    let (s, e) = spans[k];
    match rng.below(3) {
        0 => {
            b.drain(s..e);
            format!("delete line {}", k + 1)
        }
        1 => {
            let mut line = b[s..e].to_vec();
            if line.last() != Some(&b'\n') {
                line.insert(0, b'\n');
            }
            let times = if rng.chance(80) { 1 } else { 1 + rng.below(50) };
            replace(b, (e, e), &line.repeat(times));
            format!("duplicate line {} x{times}", k + 1)
        }
        _ => {
            let j = rng.below(spans.len());
            let (a, z) = (k.min(j), k.max(j));
            if a == z {
                return format!("swap line {} with itself", k + 1);
            }
            let mut lines: Vec<Vec<u8>> = spans.iter().map(|&(s, e)| b[s..e].to_vec()).collect();
            lines.swap(a, z);
            *b = lines.concat();
            format!("swap lines {} and {}", a + 1, z + 1)
        }
    }
}

/// Duplicates a `[table]` and the lines under it.
fn duplicate_table(rng: &mut Rng, b: &mut Vec<u8>) -> String {
    let spans = line_spans(b);
    let heads: Vec<usize> = (0..spans.len()).filter(|&k| b[spans[k].0..].first() == Some(&b'[')).collect();
    if heads.is_empty() {
        return mutate_lines(rng, b);
    }
    let k = *rng.pick(&heads);
    let end = heads.iter().find(|&&h| h > k).map_or(b.len(), |&h| spans[h].0);
    let mut block = b[spans[k].0..end].to_vec();
    if block.last() != Some(&b'\n') {
        block.insert(0, b'\n');
    }
    let name = String::from_utf8_lossy(&b[spans[k].0..spans[k].1]).trim().to_string();
    replace(b, (end, end), &block);
    format!("duplicate table {name}")
}

// ---------------------------------------------------------------- binary mutations

/// One mutation of binary data.
fn mutate_binary(rng: &mut Rng, b: &mut Vec<u8>) -> String {
    let n = b.len();
    match rng.below(9) {
        0 if n > 0 => {
            let (i, bit) = (rng.below(n), rng.below(8));
            b[i] ^= 1 << bit;
            format!("flip bit {bit} of byte {i}")
        }
        1 if n > 0 => {
            let (i, v) = (rng.below(n), *rng.pick(&[0u8, 1, 0x7f, 0x80, 0xfb, 0xfc, 0xfd, 0xfe, 0xff]));
            b[i] = v;
            format!("byte {i} = {v:#04x}")
        }
        2 if n >= 4 => {
            let (i, v) = (rng.below(n - 3), *rng.pick(&[0u32, 1, 0xffff, 0x7fff_ffff, 0x8000_0000, u32::MAX]));
            let bytes = if rng.chance(50) { v.to_le_bytes() } else { v.to_be_bytes() };
            b[i..i + 4].copy_from_slice(&bytes);
            format!("u32 {v:#x} at {i}")
        }
        3 if n >= 8 => {
            let vals = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -0.0, 5e-324, f64::MAX, -1.0];
            let (i, v) = (rng.below(n - 7), *rng.pick(&vals));
            b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            format!("f64 {v} at {i}")
        }
        4 => {
            let at = rng.below(n + 1);
            b.truncate(at);
            format!("cut at {at}")
        }
        5 if n > 0 => {
            let s = rng.below(n);
            let e = (s + 1 + rng.below(32)).min(n);
            b.drain(s..e);
            format!("delete bytes {s}..{e}")
        }
        6 => {
            let at = rng.below(n + 1);
            let len = 1 + rng.below(16);
            let junk: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            replace(b, (at, at), &junk);
            format!("insert {len} random bytes at {at}")
        }
        7 if n > 0 => {
            let s = rng.below(n);
            let e = (s + 1 + rng.below(256)).min(n);
            let (piece, at) = (b[s..e].to_vec(), rng.below(n + 1));
            replace(b, (at, at), &piece);
            format!("copy bytes {s}..{e} to {at}")
        }
        _ => {
            // bincode's varint marker for a u64 follows, all ones.
            let at = rng.below(n + 1);
            replace(b, (at, at), &[0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff]);
            format!("insert varint u64::MAX at {at}")
        }
    }
}

/// CRC-32 (IEEE) of `bytes`, chained from `crc` (0 to start), as PNG and
/// the recording use it.
fn crc32(crc: u32, bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new_with_initial(crc);
    h.update(bytes);
    h.finalize()
}

// ---------------------------------------------------------------- PNG

type Chunk = ([u8; 4], Vec<u8>);
const PNG_SIG: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

fn png_chunks(b: &[u8]) -> Option<Vec<Chunk>> {
    let mut at = PNG_SIG.len();
    let mut out = Vec::new();
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let kind: [u8; 4] = b[at + 4..at + 8].try_into().unwrap();
        let data = b.get(at + 8..at + 8 + len)?.to_vec();
        out.push((kind, data));
        at += 12 + len;
    }
    (b.starts_with(&PNG_SIG) && !out.is_empty()).then_some(out)
}

/// A PNG from chunks, every CRC right.
fn png_join(chunks: &[Chunk]) -> Vec<u8> {
    let mut out = PNG_SIG.to_vec();
    for (kind, data) in chunks {
        out.extend((data.len() as u32).to_be_bytes());
        out.extend(kind);
        out.extend(data);
        out.extend(crc32(crc32(0, kind), data).to_be_bytes());
    }
    out
}

fn mutate_png(rng: &mut Rng, seed: &[u8]) -> (Vec<u8>, String) {
    let Some(mut chunks) = png_chunks(seed) else { return (seed.to_vec(), "seed is not a PNG".into()) };
    let what = match rng.weighted(&[20, 25, 25, 15, 15]) {
        0 => {
            let mut b = seed.to_vec();
            let ops: Vec<String> = (0..1 + rng.below(3)).map(|_| mutate_binary(rng, &mut b)).collect();
            return (b, format!("raw (CRCs broken): {}", ops.join(", ")));
        }
        1 => {
            let k = rng.below(chunks.len());
            let ops: Vec<String> = (0..1 + rng.below(3)).map(|_| mutate_binary(rng, &mut chunks[k].1)).collect();
            format!("chunk {} {}: {}", k, String::from_utf8_lossy(&chunks[k].0), ops.join(", "))
        }
        2 => mutate_ihdr(rng, &mut chunks),
        3 => mutate_chunk_list(rng, &mut chunks),
        _ => return synth_png(rng),
    };
    (png_join(&chunks), format!("{what} (CRCs fixed)"))
}

fn mutate_ihdr(rng: &mut Rng, chunks: &mut [Chunk]) -> String {
    let Some((_, d)) = chunks.iter_mut().find(|c| &c.0 == b"IHDR") else { return "no IHDR".into() };
    if d.len() < 13 {
        return "short IHDR".into();
    }
    let dims = [0u32, 1, 2, 7, 4000, 4001, 16_000_000, 65535, 65536, 100_000, 0x7fff_ffff, 0x8000_0000, u32::MAX];
    match rng.below(5) {
        0 | 1 => {
            let (field, v) = (rng.below(2), *rng.pick(&dims));
            d[field * 4..field * 4 + 4].copy_from_slice(&v.to_be_bytes());
            format!("IHDR {} = {v}", ["width", "height"][field])
        }
        2 => {
            let v = *rng.pick(&[0u8, 1, 2, 3, 4, 5, 8, 16, 32, 255]);
            d[8] = v;
            format!("IHDR bit depth = {v}")
        }
        3 => {
            let v = *rng.pick(&[0u8, 1, 2, 3, 4, 5, 6, 7, 255]);
            d[9] = v;
            format!("IHDR colour type = {v}")
        }
        _ => {
            let (field, v) = (10 + rng.below(3), *rng.pick(&[0u8, 1, 2, 255]));
            d[field] = v;
            format!("IHDR {} = {v}", ["compression", "filter", "interlace"][field - 10])
        }
    }
}

fn mutate_chunk_list(rng: &mut Rng, chunks: &mut Vec<Chunk>) -> String {
    let k = rng.below(chunks.len());
    match rng.below(6) {
        0 => {
            let c = chunks.remove(k);
            format!("drop chunk {}", String::from_utf8_lossy(&c.0))
        }
        1 => {
            let c = chunks[k].clone();
            chunks.insert(k, c);
            format!("duplicate chunk {}", String::from_utf8_lossy(&chunks[k].0))
        }
        2 => {
            let j = rng.below(chunks.len());
            chunks.swap(k, j);
            format!("swap chunks {k} and {j}")
        }
        3 => {
            let kinds: [&[u8; 4]; 8] = [b"PLTE", b"tRNS", b"acTL", b"fcTL", b"iCCP", b"zTXt", b"IDAT", b"IHDR"];
            let kind = **rng.pick(&kinds);
            let len = *rng.pick(&[0usize, 1, 3, 13, 26, 768, 4096]);
            let data: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            chunks.insert(k.max(1), (kind, data));
            format!("insert chunk {} of {len} random bytes", String::from_utf8_lossy(&kind))
        }
        4 => {
            chunks.truncate(k.max(1));
            format!("keep the first {} chunks", k.max(1))
        }
        _ => {
            // IDAT split into 1-byte chunks.
            let Some(i) = chunks.iter().position(|c| &c.0 == b"IDAT") else { return "no IDAT".into() };
            let data = chunks.remove(i).1;
            for (n, b) in data.iter().enumerate() {
                chunks.insert(i + n, (*b"IDAT", vec![*b]));
            }
            format!("IDAT split into {} chunks", data.len())
        }
    }
}

/// `scanlines` (each row's filter byte and its samples, as a decoder
/// inflates them) deflated by the png crate: the zlib stream of a one-row
/// 8-bit grey picture written unfiltered is that row after a filter byte 0,
/// so the picture's row is `scanlines` but its first byte, which must be 0.
fn zlib(scanlines: &[u8]) -> Vec<u8> {
    assert!(scanlines.len() > 1 && scanlines[0] == 0, "a row of samples after a filter byte 0");
    let row = &scanlines[1..];
    let mut file = Vec::new();
    let mut e = png::Encoder::new(&mut file, row.len() as u32, 1);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Eight);
    e.set_filter(png::FilterType::NoFilter);
    e.set_adaptive_filter(png::AdaptiveFilterType::NonAdaptive);
    e.set_compression(png::Compression::Fast);
    let mut w = e.write_header().expect("a PNG header in memory");
    w.write_image_data(row).expect("a picture in memory");
    w.finish().expect("a PNG in memory");
    let chunks = png_chunks(&file).expect("the png crate writes a PNG");
    chunks.into_iter().filter(|(kind, _)| kind == b"IDAT").flat_map(|(_, data)| data).collect()
}

/// A new PNG: random size, colour type, depth and picture (a dark disc, all
/// dark, all light, noise or stripes).
fn synth_png(rng: &mut Rng) -> (Vec<u8>, String) {
    let combos: [(u8, u8); 16] = [
        (0, 1),
        (0, 2),
        (0, 4),
        (0, 8),
        (0, 16),
        (2, 8),
        (2, 16),
        (3, 1),
        (3, 2),
        (3, 4),
        (3, 8),
        (4, 8),
        (4, 16),
        (6, 8),
        (6, 16),
        (2, 4),
    ];
    let (color, depth) = *rng.pick(&combos);
    let sizes = [1u32, 2, 3, 7, 8, 16, 33, 64, 100, 264, 1000, 4000];
    let (mut w, mut h) = (*rng.pick(&sizes), *rng.pick(&sizes));
    let channels: u32 = match color {
        0 | 3 => 1,
        2 => 3,
        4 => 2,
        _ => 4,
    };
    while (w as u64 * h as u64 * channels as u64 * depth as u64) / 8 > 8 << 20 {
        h = (h / 2).max(1);
        w = (w / 2).max(1);
    }
    let picture = rng.below(5);
    let max = if depth == 16 { 0xffff } else { (1u32 << depth) - 1 };
    let row_bytes = (w * channels * depth as u32).div_ceil(8) as usize;
    let mut raw = Vec::with_capacity((row_bytes + 1) * h as usize);
    for y in 0..h {
        // Filter bytes that do not match the samples, now and then one no
        // decoder knows (5); the first is 0 (see `zlib`).
        let filter = if rng.chance(90) { 0 } else { *rng.pick(&[1u8, 2, 3, 4, 5]) };
        raw.push(if y == 0 { 0 } else { filter });
        let mut bits = BitWriter::default();
        for x in 0..w {
            let (dx, dy) = (x as f64 / w as f64 - 0.5, y as f64 / h as f64 - 0.5);
            let dark = match picture {
                0 => dx * dx + dy * dy < 0.1,
                1 => true,
                2 => false,
                3 => rng.chance(50),
                _ => (x / 4) % 2 == 0,
            };
            for ch in 0..channels {
                let alpha = (color == 4 && ch == 1) || (color == 6 && ch == 3);
                let v = if alpha || !dark { max } else { 0 };
                bits.put(v, depth);
            }
        }
        raw.extend(bits.finish());
    }
    let interlace = rng.chance(10) as u8;
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([depth, color, 0, 0, interlace]);
    let mut chunks: Vec<Chunk> = vec![(*b"IHDR", ihdr)];
    if color == 3 {
        let n = *rng.pick(&[0usize, 1, 2, 16, 256, 300]);
        chunks.push((*b"PLTE", (0..n).flat_map(|i| [(i * 37) as u8, (i * 11) as u8, (i * 3) as u8]).collect()));
    }
    let z = zlib(&raw);
    let parts = if rng.chance(20) { 7 } else { 1 };
    for part in z.chunks(z.len().div_ceil(parts).max(1)) {
        chunks.push((*b"IDAT", part.to_vec()));
    }
    chunks.push((*b"IEND", Vec::new()));
    let what = format!("new {w}x{h} PNG, colour {color}, depth {depth}, picture {picture}, interlace {interlace}");
    (png_join(&chunks), what)
}

/// Packs samples of 1-16 bits, most significant first.
#[derive(Default)]
struct BitWriter {
    out: Vec<u8>,
    acc: u32,
    n: u32,
}

impl BitWriter {
    fn put(&mut self, v: u32, depth: u8) {
        if depth == 16 {
            self.out.extend((v as u16).to_be_bytes());
            return;
        }
        self.acc = (self.acc << depth) | (v & ((1 << depth) - 1));
        self.n += depth as u32;
        while self.n >= 8 {
            self.n -= 8;
            self.out.push((self.acc >> self.n) as u8);
        }
    }

    fn finish(mut self) -> Vec<u8> {
        if self.n > 0 {
            self.out.push((self.acc << (8 - self.n)) as u8);
        }
        self.out
    }
}

// ---------------------------------------------------------------- recordings

/// Whether a recording's records carry checksums: format version 1 is
/// `len | body`, version 2 `len | head | body | check` (`head` the CRC of
/// the length chained to the previous record's `check`, `check` the CRC of
/// the body chained to `head`; the chain starts from magic and version).
fn checked(prefix: &[u8]) -> bool {
    prefix[8..12] != 1u32.to_le_bytes()
}

/// The 12-byte prefix (magic, version) and the record bodies.
fn records(b: &[u8]) -> Option<(Vec<u8>, Vec<Vec<u8>>)> {
    let prefix = b.get(..12)?;
    let (before, after) = if checked(prefix) { (8, 4) } else { (4, 0) };
    let mut at = 12;
    let mut out = Vec::new();
    while at + before + after <= b.len() {
        let len = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        out.push(b.get(at + before..at + before + len)?.to_vec());
        at += before + len + after;
    }
    (at == b.len() && !out.is_empty()).then(|| (prefix.to_vec(), out))
}

/// A recording from its prefix and bodies, every length and checksum right.
fn rechain(prefix: &[u8], bodies: &[Vec<u8>]) -> Vec<u8> {
    let mut chain = crc32(crc32(0, &prefix[..8]), &prefix[8..12]);
    let mut out = prefix.to_vec();
    for body in bodies {
        let len = (body.len() as u32).to_le_bytes();
        if !checked(prefix) {
            out.extend(len);
            out.extend(body);
            continue;
        }
        let head = crc32(chain, &len);
        chain = crc32(head, body);
        out.extend(len);
        out.extend(head.to_le_bytes());
        out.extend(body);
        out.extend(chain.to_le_bytes());
    }
    out
}

fn mutate_recording(rng: &mut Rng, seed: &[u8]) -> (Vec<u8>, String) {
    let Some((prefix, mut bodies)) = records(seed) else { return (seed.to_vec(), "seed is not a recording".into()) };
    let n = bodies.len();
    let what = match rng.weighted(&[15, 35, 20, 10, 8, 4, 8]) {
        0 => {
            let mut b = seed.to_vec();
            let ops: Vec<String> = (0..1 + rng.below(3)).map(|_| mutate_binary(rng, &mut b)).collect();
            return (b, format!("raw (checksums broken): {}", ops.join(", ")));
        }
        1 => {
            let k = if rng.chance(30) { 0 } else { rng.below(n) };
            let ops: Vec<String> = (0..1 + rng.below(3)).map(|_| mutate_binary(rng, &mut bodies[k])).collect();
            format!("record {k}: {}", ops.join(", "))
        }
        2 => reorder_records(rng, &mut bodies),
        3 => {
            let mut b = seed.to_vec();
            let at = 12 + rng.below(b.len() - 12);
            b.truncate(at);
            return (b, format!("cut at byte {at} of {}", seed.len()));
        }
        4 => {
            // The header ends with its switches; give it some.
            let h = &mut bodies[0];
            let count = 1 + rng.below(3);
            *h.last_mut().unwrap() = count as u8;
            for _ in 0..count {
                h.push(*rng.pick(&[0u8, 1, 50, 250, 0xfb]));
                if h.last() == Some(&0xfb) {
                    h.extend([0xff, 0xff]);
                }
                h.push(*rng.pick(&[0u8, 1, 2, 3, 200]));
            }
            format!("header with {count} made-up switches")
        }
        5 => {
            let mut b = rechain(&prefix, &bodies);
            let v = *rng.pick(&[0u32, 1, 3, u32::MAX]);
            b[8..12].copy_from_slice(&v.to_le_bytes());
            return (b, format!("version {v}"));
        }
        _ => {
            // A record's length changed with its length check right.
            let mut b = rechain(&prefix, &bodies[..1 + rng.below(n)]);
            let len = *rng.pick(&[0u32, 1, 1 << 28, (1 << 28) + 1, u32::MAX]);
            let chain = crc32(crc32(0, &prefix[..8]), &prefix[8..12]);
            b[12..16].copy_from_slice(&len.to_le_bytes());
            if checked(&prefix) {
                b[16..20].copy_from_slice(&crc32(chain, &len.to_le_bytes()).to_le_bytes());
            }
            return (b, format!("header length {len}, its check right"));
        }
    };
    (rechain(&prefix, &bodies), format!("{what} (checksums chained)"))
}

fn reorder_records(rng: &mut Rng, bodies: &mut Vec<Vec<u8>>) -> String {
    let n = bodies.len();
    // A frame (record 0 is the header), or the header when there is none.
    let k = if n > 1 { 1 + rng.below(n - 1) } else { 0 };
    match rng.below(6) {
        0 if n > 1 => {
            bodies.remove(k);
            format!("drop record {k}")
        }
        1 => {
            let r = bodies[k].clone();
            bodies.insert(k, r);
            format!("repeat record {k}")
        }
        2 if n > 2 => {
            let j = 1 + rng.below(n - 1);
            bodies.swap(k, j);
            format!("swap records {k} and {j}")
        }
        3 if n > 1 => {
            bodies[1..].reverse();
            "frames reversed".into()
        }
        4 => {
            bodies.truncate(1 + rng.below(2));
            format!("keep {} records", bodies.len())
        }
        _ => {
            bodies.remove(0);
            "no header: the first frame stands in".into()
        }
    }
}

// ---------------------------------------------------------------- building a case

/// What a case runs once its inputs are written.
enum Steps {
    /// `swarm sim -q ARGS`: first with an output directory that cannot be
    /// made (load and check only), then, if that loaded, `--duration D` into
    /// `out` and, if `report`, `swarm report out`.
    Sim { args: Vec<String>, duration: String, report: bool },
    /// Each command as is.
    Commands(Vec<Vec<String>>),
}

struct Plan {
    reader: Reader,
    what: String,
    steps: Steps,
}

fn strings(xs: &[&str]) -> Vec<String> {
    xs.iter().map(|s| s.to_string()).collect()
}

/// Writes case `index`'s inputs into `dir` (made fresh) and says what to run.
fn build_case(c: &Corpus, index: usize, dir: &Path) -> Plan {
    let _ = fs::remove_dir_all(dir);
    fs::create_dir_all(dir.join("outside/empty")).unwrap();
    fs::write(dir.join("outside/passwd"), DECOY).unwrap();
    fs::write(dir.join("blocker"), "a file, so blocker/out cannot be a directory\n").unwrap();
    let mut rng = Rng::for_case(index);
    let reader = SCHEDULE[index % SCHEDULE.len()];
    let repo_cfg = |p: &str| c.repo.join("configs").join(p).display().to_string();
    let (what, steps) = match reader {
        Reader::Config => {
            let seed = rng.pick(&c.configs);
            let what = write_mutated_text(&mut rng, c, seed, &dir.join(&seed.name), dir);
            let mut args = vec![seed.name.clone()];
            if rng.chance(15) {
                args.push("--json".into());
            }
            (what, Steps::Sim { args, duration: "0.5".into(), report: rng.chance(35) })
        }
        Reader::Scenario => {
            let seed = rng.pick(&c.scenarios);
            let what = write_mutated_text(&mut rng, c, seed, &dir.join(&seed.name), dir);
            // Mostly the experiment written for it; sometimes another.
            let exp = if rng.chance(80) { seed.name.clone() } else { rng.pick(&c.scenarios).name.clone() };
            let duration = match exp.as_str() {
                "chaos-200.toml" => "16",
                "freeze-and-partition.toml" => "25",
                _ => "120",
            };
            let args = vec![repo_cfg(&format!("experiments/{exp}")), "--scenario".into(), seed.name.clone()];
            (format!("{what}, with {exp}"), Steps::Sim { args, duration: duration.into(), report: rng.chance(35) })
        }
        Reader::Shape | Reader::Png => {
            let (seed, base) =
                if reader == Reader::Png { (rng.pick(&c.pngs), "starfish") } else { (rng.pick(&c.shapes), "triangle") };
            let path = dir.join(&seed.name);
            let what = if reader == Reader::Png && !rng.chance(4) {
                let (bytes, what) = mutate_png(&mut rng, &seed.bytes);
                fs::write(&path, bytes).unwrap();
                format!("{}: {what}", seed.name)
            } else {
                write_mutated_text(&mut rng, c, seed, &path, dir)
            };
            let args = vec![repo_cfg(&format!("paper/{base}.toml")), "--shape".into(), seed.name.clone()];
            (what, Steps::Sim { args, duration: "0.5".into(), report: rng.chance(25) })
        }
        Reader::RunDir => build_run_dir(&mut rng, c, dir),
    };
    Plan { reader, what, steps }
}

/// Writes a mutated copy of `seed` to `path` (or, now and then, something
/// that is not a file there); returns what it did.
fn write_mutated_text(rng: &mut Rng, c: &Corpus, seed: &Seed, path: &Path, dir: &Path) -> String {
    if rng.chance(5) {
        return format!("{}: {}", seed.name, special_file(rng, path, dir, &seed.bytes));
    }
    let mut b = seed.bytes.clone();
    let ops: Vec<String> =
        (0..*rng.pick(&[1usize, 1, 1, 1, 2, 2, 3, 5])).map(|_| mutate_text(rng, &mut b, c)).collect();
    fs::write(path, &b).unwrap();
    format!("{}: {}", seed.name, ops.join("; "))
}

/// Removes whatever is at `path` (a folder with what it holds; a link, not
/// what it points at).
fn clear(path: &Path) {
    match fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => fs::remove_dir_all(path).unwrap(),
        Ok(_) => fs::remove_file(path).unwrap(),
        Err(_) => {}
    }
}

/// Puts something other than a readable regular file at `path`.
fn special_file(rng: &mut Rng, path: &Path, dir: &Path, content: &[u8]) -> String {
    clear(path);
    let outside = dir.join("outside");
    match rng.below(11) {
        0 => make_fifo(path),
        1 => {
            fs::create_dir(path).unwrap();
            "a folder".into()
        }
        2 => {
            symlink(outside.join("passwd"), path).unwrap();
            "a link to a decoy passwd outside".into()
        }
        3 => {
            let dev = *rng.pick(&["/dev/zero", "/dev/null", "/dev/urandom", "/proc/self/environ"]);
            symlink(dev, path).unwrap();
            format!("a link to {dev}")
        }
        4 => {
            symlink(outside.join("missing"), path).unwrap();
            "a dangling link".into()
        }
        5 => {
            symlink(path.file_name().unwrap(), path).unwrap();
            "a link to itself".into()
        }
        6 => make_socket(path),
        7 => {
            fs::write(path, b"").unwrap();
            "empty".into()
        }
        8 => {
            // Over the 64 MiB input limit.
            let f = File::create(path).unwrap();
            f.set_len((64 << 20) + 1).unwrap();
            "65 MiB of zeros".into()
        }
        9 => {
            let real = outside.join(path.file_name().unwrap());
            fs::write(&real, content).unwrap();
            symlink(&real, path).unwrap();
            "a link to an intact copy outside".into()
        }
        _ => {
            fs::create_dir(path).unwrap();
            fs::write(path.join("x"), content).unwrap();
            "a folder with a file in it".into()
        }
    }
}

fn make_fifo(path: &Path) -> String {
    let made = Command::new("mkfifo").arg(path).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    if made { "a FIFO".into() } else { make_socket(path) }
}

fn make_socket(path: &Path) -> String {
    match std::os::unix::net::UnixListener::bind(path) {
        Ok(_) => "a socket".into(),
        Err(_) => {
            fs::create_dir(path).unwrap();
            "a folder (no socket)".into()
        }
    }
}

/// Files of a run directory, relative to it.
fn run_files(run: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in fs::read_dir(run).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if e.file_type().unwrap().is_dir() {
            for f in fs::read_dir(e.path()).unwrap() {
                out.push(format!("{name}/{}", f.unwrap().file_name().to_string_lossy()));
            }
        } else {
            out.push(name);
        }
    }
    out.sort();
    out
}

/// A mutated copy of a seed run directory at `dir/run` and the commands.
fn build_run_dir(rng: &mut Rng, c: &Corpus, dir: &Path) -> (String, Steps) {
    let base = rng.pick(&c.runs);
    let run = dir.join("run");
    copy_dir(base, &run);
    let mut done = vec![format!("run dir {}", base.file_name().unwrap().to_string_lossy())];
    if rng.chance(7) {
        done.push(whole_dir_op(rng, &run, dir));
    } else {
        let mut files = run_files(&run);
        let extra = ["latency.hdr", "scenario.toml", "report.md", "trajectories.csv", "metrics.png", "snapshots.svg"];
        for _ in 0..*rng.pick(&[1usize, 1, 1, 1, 2, 2, 3]) {
            let name = if rng.chance(12) { rng.pick(&extra).to_string() } else { rng.pick(&files).clone() };
            done.push(format!("{name}: {}", run_file_op(rng, c, &run, &name, dir)));
            files = run_files(&run);
            if files.is_empty() {
                break;
            }
        }
    }
    let mut commands = vec![strings(&["report", "run"])];
    if rng.chance(30) {
        let times = ["0", "1e308", "nan", "-1", "inf", "0,0,0", "5", "", ",", "1e-308", "4.99", "1000", "2,1", "0.05"];
        let at: Vec<&str> = (0..1 + rng.below(3)).map(|_| *rng.pick(&times)).collect();
        commands.push(vec!["report".into(), "run".into(), "--at".into(), at.join(",")]);
    }
    if rng.chance(10) {
        done.push(format!("t.csv: {}", special_file(rng, &dir.join("t.csv"), dir, b"")));
    }
    commands.push(strings(&["export", "run", "--csv", "--to", "t.csv"]));
    // No draw from `rng` here: the cases stay the ones they were.
    commands.push(strings(&["export", "run", "--mcap", "--to", "t.mcap"]));
    if rng.chance(40) {
        commands.push(strings(&["export", "run", "--csv"]));
    }
    (done.join("; "), Steps::Commands(commands))
}

/// Replaces the run directory itself or its `shapes` folder.
fn whole_dir_op(rng: &mut Rng, run: &Path, dir: &Path) -> String {
    match rng.below(7) {
        0 => {
            fs::rename(run, dir.join("real-run")).unwrap();
            symlink("real-run", run).unwrap();
            "the run directory is a link to it".into()
        }
        1 => {
            fs::remove_dir_all(run).unwrap();
            make_fifo(run)
        }
        2 => {
            fs::remove_dir_all(run).unwrap();
            fs::write(run, DECOY).unwrap();
            "the run directory is a file".into()
        }
        3 => {
            fs::remove_dir_all(run).unwrap();
            fs::create_dir(run).unwrap();
            "the run directory is empty".into()
        }
        4 => {
            let shapes = run.join("shapes");
            fs::rename(&shapes, dir.join("outside/shapes")).unwrap();
            symlink(dir.join("outside/shapes"), &shapes).unwrap();
            "shapes/ is a link to a folder outside".into()
        }
        5 => {
            fs::remove_dir_all(run.join("shapes")).unwrap();
            "no shapes/".into()
        }
        _ => {
            fs::remove_dir_all(run).unwrap();
            "no run directory".into()
        }
    }
}

/// One change to the file `name` of a run directory.
fn run_file_op(rng: &mut Rng, c: &Corpus, run: &Path, name: &str, dir: &Path) -> String {
    let path = run.join(name);
    let existing = fs::symlink_metadata(&path).ok().filter(|m| m.is_file()).map(|_| fs::read(&path).unwrap());
    match rng.weighted(&[55, 8, 7, 30]) {
        0 => {
            let (bytes, what) = mutate_run_file(rng, c, name, existing.unwrap_or_default());
            clear(&path);
            fs::write(&path, bytes).unwrap();
            what
        }
        1 => {
            let mut b = existing.unwrap_or_default();
            let at = if rng.chance(30) { 0 } else { rng.below(b.len() + 1) };
            b.truncate(at);
            clear(&path);
            fs::write(&path, b).unwrap();
            format!("cut to {at} bytes")
        }
        2 => {
            clear(&path);
            "removed".into()
        }
        _ => {
            if rng.chance(15) {
                clear(&path);
                let sibling = rng.pick(&["config.toml", "metrics.csv", "manifest.json", "recording.bin"]);
                symlink(sibling, &path).unwrap();
                return format!("a link to {sibling} beside it");
            }
            special_file(rng, &path, dir, &existing.unwrap_or_default())
        }
    }
}

/// New content for a run-directory file, by its kind.
fn mutate_run_file(rng: &mut Rng, c: &Corpus, name: &str, seed: Vec<u8>) -> (Vec<u8>, String) {
    if name.ends_with(".bin") {
        return mutate_recording(rng, &seed);
    }
    if name.ends_with(".png") {
        let from = if seed.is_empty() { c.pngs[0].bytes.clone() } else { seed };
        return mutate_png(rng, &from);
    }
    let mut b = if seed.is_empty() {
        // A file the seed has not: start from one of the same kind.
        match name {
            "scenario.toml" => rng.pick(&c.scenarios).bytes.clone(),
            "latency.hdr" => b"tick\tHISTFAAAACx4nJNpmSzMwMDAxMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDMwMDM\n".to_vec(),
            _ => b"x\n".to_vec(),
        }
    } else {
        seed
    };
    let ops: Vec<String> = (0..*rng.pick(&[1usize, 1, 2, 3])).map(|_| mutate_text(rng, &mut b, c)).collect();
    (b, ops.join("; "))
}

// ---------------------------------------------------------------- running

#[derive(Clone, Debug, PartialEq)]
enum Status {
    Code(i32),
    Signal(i32),
    Timeout,
}

struct Outcome {
    args: Vec<String>,
    status: Status,
    secs: f64,
    stdout: String,
    stderr: String,
}

/// Reads at most 256 KiB of a file, lossily.
fn read_some(path: &Path) -> String {
    let mut buf = Vec::new();
    if let Ok(f) = File::open(path) {
        let _ = f.take(256 << 10).read_to_end(&mut buf);
    }
    String::from_utf8_lossy(&buf).into_owned()
}

/// Runs `swarm ARGS` in `dir` under the memory limit and the timeout; the
/// process is killed and reaped if it runs over.
fn run_swarm(dir: &Path, args: &[String], label: &str) -> Outcome {
    let (out, err) = (dir.join(format!("{label}.stdout")), dir.join(format!("{label}.stderr")));
    let limits = format!("ulimit -v {MEMORY_KIB} 2>/dev/null; ulimit -c 0 2>/dev/null; exec \"$0\" \"$@\"");
    let mut child = Command::new("/bin/sh")
        .arg("-c")
        .arg(limits)
        .arg(bin())
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(File::create(&out).unwrap())
        .stderr(File::create(&err).unwrap())
        .env("NO_COLOR", "1")
        .spawn()
        .expect("sh runs");
    let started = Instant::now();
    let mut nap = Duration::from_millis(1);
    let status = loop {
        match child.try_wait().expect("wait") {
            Some(st) => break st.code().map_or_else(|| Status::Signal(st.signal().unwrap_or(0)), Status::Code),
            None if started.elapsed() > TIMEOUT => {
                let _ = child.kill();
                let _ = child.wait();
                break Status::Timeout;
            }
            None => {
                std::thread::sleep(nap);
                nap = (nap * 2).min(Duration::from_millis(20));
            }
        }
    };
    let secs = started.elapsed().as_secs_f64();
    Outcome { args: args.to_vec(), status, secs, stdout: read_some(&out), stderr: read_some(&err) }
}

fn execute(plan: &Plan, dir: &Path) -> (Vec<Outcome>, bool) {
    let mut outcomes = Vec::new();
    let mut accepted = false;
    match &plan.steps {
        Steps::Sim { args, duration, report } => {
            let mut a = strings(&["sim", "-q"]);
            a.extend(args.iter().cloned());
            let mut check = a.clone();
            check.extend(strings(&["--out", BLOCKED]));
            let first = run_swarm(dir, &check, "load");
            accepted = first.status == Status::Code(2) && first.stderr.contains(BLOCKED);
            outcomes.push(first);
            if accepted {
                a.extend(["--duration".into(), duration.clone(), "--out".into(), "out".into()]);
                let ran = run_swarm(dir, &a, "sim");
                let ok = ran.status == Status::Code(0);
                outcomes.push(ran);
                if ok && *report {
                    outcomes.push(run_swarm(dir, &strings(&["report", "out"]), "report"));
                }
            }
        }
        Steps::Commands(cmds) => {
            for (k, a) in cmds.iter().enumerate() {
                let o = run_swarm(dir, a, &format!("cmd{k}"));
                accepted |= k == 0 && o.status == Status::Code(0);
                outcomes.push(o);
            }
        }
    }
    (outcomes, accepted)
}

// ---------------------------------------------------------------- judging

struct CaseResult {
    index: usize,
    reader: Reader,
    what: String,
    outcomes: Vec<Outcome>,
    /// Panics, signals, odd exit codes, hangs.
    failures: Vec<String>,
    /// `(category, message)`: listed, not failed.
    notes: Vec<(&'static str, String)>,
    /// The config loaded (sim cases) or `swarm report` succeeded (run dirs).
    accepted: bool,
}

fn run_case(c: &Corpus, index: usize) -> CaseResult {
    let dir = c.root.join(format!("c{index}"));
    let plan = build_case(c, index, &dir);
    let (outcomes, accepted) = execute(&plan, &dir);
    let mut failures = Vec::new();
    let mut notes = Vec::new();
    for o in &outcomes {
        let cmd = o.args.join(" ");
        if let Some(f) = judge(o) {
            failures.push(format!("`swarm {cmd}`: {f}"));
        }
        notes.extend(message_notes(o, &dir));
    }
    if fs::read(dir.join("outside/passwd")).ok().as_deref() != Some(DECOY.as_bytes()) {
        notes.push(("write-outside", "the decoy outside the inputs was changed (written through a link)".into()));
    }
    if fs::read_dir(dir.join("outside/empty")).map_or(true, |mut d| d.next().is_some()) {
        notes.push(("write-outside", "a file appeared in a folder outside the inputs (written through a link)".into()));
    }
    let _ = fs::remove_dir_all(&dir);
    if std::env::var_os("SWARM_FUZZ_VERBOSE").is_some() {
        let said: Vec<String> = outcomes.iter().map(|o| format!("{:?} {}", o.status, first_line(&o.stderr))).collect();
        eprintln!("case {index} {:?} [{}]\n    {}", plan.reader, plan.what, said.join("\n    "));
    }
    CaseResult { index, reader: plan.reader, what: plan.what, outcomes, failures, notes, accepted }
}

fn judge(o: &Outcome) -> Option<String> {
    let said = panic_message(&o.stderr).unwrap_or_else(|| first_line(&o.stderr));
    match o.status {
        Status::Timeout => Some(format!("hang: no exit within {} s", TIMEOUT.as_secs())),
        Status::Signal(s) => Some(format!("killed by signal {s} (stderr: {said})")),
        Status::Code(101) => Some(format!("exit 101, a panic: {said}")),
        Status::Code(c) if !(0..=2).contains(&c) => Some(format!("exit {c}: {said}")),
        Status::Code(_) => panic_message(&o.stderr).map(|m| format!("panicked: {m}")),
    }
}

/// The `panicked at FILE:LINE:COL:` line and the message under it.
fn panic_message(stderr: &str) -> Option<String> {
    let mut lines = stderr.lines().skip_while(|l| !l.contains("panicked at"));
    let at = lines.next()?;
    let at = at.find("panicked at").map_or(at, |i| &at[i..]);
    Some(format!("{at} {}", lines.next().unwrap_or("")).chars().take(400).collect())
}

fn first_line(s: &str) -> String {
    let l = s.lines().find(|l| !l.trim().is_empty()).unwrap_or("(no stderr)");
    l.chars().take(300).collect()
}

/// Messages worth a look: Debug text, silence, content of files that are
/// not the input's.
fn message_notes(o: &Outcome, dir: &Path) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let both = format!("{}{}", o.stdout, o.stderr);
    if both.contains(DECOY_MARK) || both.contains("root:x:0:0") {
        out.push(("leak", format!("output shows a file outside the inputs: {}", first_line(&o.stderr))));
    }
    if o.stderr.contains(BLOCKED) || !matches!(o.status, Status::Code(1 | 2)) {
        return out;
    }
    if o.status == Status::Code(2) && o.stderr.trim().is_empty() {
        out.push(("silent", "exit 2 and nothing on stderr".into()));
    }
    let case = format!("{}/", dir.display());
    let first = first_line(&o.stderr).replace(&case, "");
    if first.trim_end().ends_with(':') {
        out.push(("empty-message", format!("a position and no words: {first}")));
    }
    if o.stderr.contains("TOML parse error at line") || has_json_position(&o.stderr) {
        out.push(("not-file:line:col", first.clone()));
    }
    for line in o.stderr.lines() {
        if looks_debug(line) {
            out.push(("debug-text", line.replace(&case, "").chars().take(300).collect()));
            break;
        }
    }
    out
}

/// serde_json's "at line N column N" instead of `file:line:column`.
fn has_json_position(s: &str) -> bool {
    s.match_indices(" at line ").any(|(i, _)| {
        let rest = &s[i + 9..];
        let digits = rest.chars().take_while(|c| c.is_ascii_digit()).count();
        digits > 0 && rest[digits..].starts_with(" column ")
    })
}

/// Rust Debug output rather than words: `Name { field: ..`, `{ .. }`,
/// `Name(..`, `kind: Kind`.
fn looks_debug(line: &str) -> bool {
    if line.contains("{ ..") || line.contains("{..") || line.contains("kind: ") {
        return true;
    }
    let b = line.as_bytes();
    for i in 1..b.len() {
        // `Word { word:`
        if b[i] == b'{' && i >= 2 && b[i - 1] == b' ' && b[i - 2].is_ascii_alphanumeric() {
            let rest = &line[i + 1..];
            let word: String = rest.trim_start().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
            if !word.is_empty() && rest.trim_start()[word.len()..].starts_with(':') {
                return true;
            }
        }
        // `CamelCase(` with a capital start and no space before the bracket.
        if b[i] == b'(' {
            let start = line[..i].rfind(|c: char| !c.is_alphanumeric() && c != '_').map_or(0, |p| p + 1);
            let word = &line[start..i];
            let camel = word.len() >= 3
                && word.starts_with(|c: char| c.is_ascii_uppercase())
                && word.chars().any(|c| c.is_ascii_lowercase());
            if camel {
                return true;
            }
        }
    }
    false
}

// ---------------------------------------------------------------- the summary

/// A message with the file it names, its numbers (also hex) and what
/// follows its first bracket taken out, to group alike ones.
fn normalise(s: &str) -> String {
    let s = match s.find("error: ") {
        Some(i) => {
            let rest = &s[i + 7..];
            let file_end = rest.find(": ").or_else(|| rest.find(':')).unwrap_or(0);
            format!("{}error: FILE{}", &s[..i], &rest[file_end..])
        }
        None => s.to_string(),
    };
    let s = match s.find(['{', '(']) {
        Some(i) => &s[..=i],
        None => &s[..],
    };
    let mut out = String::new();
    let mut number = false;
    for ch in s.chars() {
        let digit = ch.is_ascii_digit() || (number && (ch.is_ascii_hexdigit() || ch == 'x'));
        if digit && !number {
            out.push('N');
        } else if !digit {
            out.push(ch);
        }
        number = digit;
    }
    out.chars().take(100).collect()
}

#[derive(Default)]
struct Tally {
    cases: BTreeMap<Reader, (usize, usize)>,
    exits: BTreeMap<(Reader, String), usize>,
    processes: usize,
    /// The slowest process: seconds, case.
    slowest: (f64, usize),
    /// `(category, normalised message)` -> (count, first case).
    notes: BTreeMap<(&'static str, String), (usize, usize)>,
}

impl Tally {
    fn of(results: &[CaseResult]) -> Tally {
        let mut t = Tally::default();
        for r in results {
            let e = t.cases.entry(r.reader).or_default();
            e.0 += 1;
            e.1 += r.accepted as usize;
            for o in &r.outcomes {
                t.processes += 1;
                if o.secs > t.slowest.0 {
                    t.slowest = (o.secs, r.index);
                }
                let label = match o.status {
                    Status::Code(c) => format!("exit {c}"),
                    Status::Signal(s) => format!("signal {s}"),
                    Status::Timeout => "timeout".into(),
                };
                *t.exits.entry((r.reader, label)).or_default() += 1;
            }
            for (cat, msg) in &r.notes {
                let e = t.notes.entry((cat, normalise(msg))).or_insert((0, r.index));
                e.0 += 1;
            }
        }
        t
    }

    fn first_of_each_note<'a>(&self, results: &'a [CaseResult]) -> impl Iterator<Item = &'a CaseResult> {
        let firsts: BTreeSet<usize> = self.notes.values().map(|&(_, first)| first).collect();
        results.iter().filter(move |r| firsts.contains(&r.index) && r.failures.is_empty())
    }

    fn print(&self, results: &[CaseResult], took: Duration) {
        println!(
            "\nfuzz: {} cases, {} processes, {:.1} s (slowest process {:.2} s, case {}; timeout {} s)",
            results.len(),
            self.processes,
            took.as_secs_f64(),
            self.slowest.0,
            self.slowest.1,
            TIMEOUT.as_secs()
        );
        println!("  reader     cases  loaded/reported   exits");
        for (reader, (n, ok)) in &self.cases {
            let exits: Vec<String> =
                self.exits.iter().filter(|((r, _), _)| r == reader).map(|((_, l), k)| format!("{l}: {k}")).collect();
            println!("  {:<10} {n:>5}  {ok:>15}   {}", format!("{reader:?}"), exits.join(", "));
        }
        let failed: Vec<&CaseResult> = results.iter().filter(|r| !r.failures.is_empty()).collect();
        println!("  failures (panic, signal, odd exit, hang): {}", failed.len());
        for r in &failed {
            println!("    case {} {:?} [{}]: {}", r.index, r.reader, r.what, r.failures.join("; "));
        }
        println!("  messages to look at (not failures): {}", self.notes.len());
        for ((cat, msg), (n, first)) in &self.notes {
            println!("    {cat} x{n} (first: case {first}): {msg}");
        }
        if !failed.is_empty() || !self.notes.is_empty() {
            println!("  reproducers: {}/<reader>-<case>/repro.sh", target_dir().join("fuzz-failures").display());
        }
    }
}

/// Builds case `r.index` again under `saved/<reader>-<index>/case` with a
/// `repro.sh` that runs what the case ran and what each run printed.
fn save_reproducer(c: &Corpus, r: &CaseResult, saved: &Path) {
    let top = saved.join(format!("{:?}-{}", r.reader, r.index).to_lowercase());
    let case = top.join("case");
    let _ = fs::remove_dir_all(&top);
    copy_dir(&c.root.join("shapes"), &top.join("shapes"));
    copy_dir(&c.root.join("scenarios"), &top.join("scenarios"));
    let rebuilt = build_case(c, r.index, &case);
    assert_eq!(rebuilt.what, r.what, "case {} is not the same when built again", r.index);
    let quote = |s: &str| format!("'{}'", s.replace('\'', "'\\''"));
    let mut sh = format!(
        "#!/bin/sh\n# fuzz case {} ({:?}): {}\n# {}\n# Run from anywhere; SWARM=path/to/swarm to choose the binary.\n\
         cd \"$(dirname \"$0\")/case\" || exit 1\nSWARM=${{SWARM:-{}}}\n",
        r.index,
        r.reader,
        r.what.replace('\n', "\\n"),
        r.failures
            .iter()
            .chain(r.notes.iter().map(|(_, m)| m))
            .cloned()
            .collect::<Vec<_>>()
            .join(" | ")
            .replace('\n', " "),
        quote(swarm_bin())
    );
    let mut printed = String::new();
    for o in &r.outcomes {
        let args: Vec<String> = o.args.iter().map(|a| quote(a)).collect();
        sh += &format!("\"$SWARM\" {}; echo \"exit $?\"\n", args.join(" "));
        printed += &format!("$ swarm {}\n{:?}\n--- stderr\n{}\n", o.args.join(" "), o.status, o.stderr);
    }
    fs::write(top.join("repro.sh"), sh).unwrap();
    fs::write(top.join("printed.txt"), printed).unwrap();
}
