//! A served `swarm sim` or `swarm run` for tests: started on a free port in
//! a temp dir, killed on drop (a run's iceoryx2 namespace removed too); a raw
//! HTTP/1.1 client and a WebSocket client for it.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use crate::common::{kill_run, remove_namespace};

pub const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/live/steer.toml");

pub struct Served {
    child: Option<Child>,
    /// The swarm process: a run's namespace is named after it.
    pid: u32,
    pub addr: String,
    pub token: String,
    stderr: Arc<Mutex<String>>,
    dir: Option<tempfile::TempDir>,
}

pub struct Finished {
    /// The temp dir the run directory is in (`run`), removed on drop.
    pub dir: tempfile::TempDir,
    pub code: Option<i32>,
    pub summary: serde_json::Value,
    pub stderr: String,
}

impl Served {
    /// `swarm sim CONFIG --robots 12 --serve 127.0.0.1:0 --json` with `args`.
    pub fn start(args: &[&str]) -> Served {
        Served::with_robots(12, args)
    }

    pub fn with_robots(robots: usize, args: &[&str]) -> Served {
        Served::spawn("sim", robots, None, args)
    }

    /// `swarm run CONFIG --robots N --serve 127.0.0.1:0 --json` with `args`.
    pub fn run(robots: usize, args: &[&str]) -> Served {
        Served::spawn("run", robots, None, args)
    }

    /// [`Served::start`] or [`Served::run`] (`executor`) with the soft
    /// RLIMIT_NOFILE set to `soft` first (the hard one as it is: `swarm run`
    /// raises its soft limit to what its robots and the page need).
    pub fn with_nofile(executor: &str, robots: usize, soft: u64, args: &[&str]) -> Served {
        Served::spawn(executor, robots, Some(soft), args)
    }

    /// `swarm sim` of another config (a path from the repository's root).
    pub fn of_config(config: &str, robots: usize, args: &[&str]) -> Served {
        let config = format!("{}/../{config}", env!("CARGO_MANIFEST_DIR"));
        Served::spawn_config(&config, "sim", robots, None, args)
    }

    fn spawn(executor: &str, robots: usize, soft_nofile: Option<u64>, args: &[&str]) -> Served {
        Served::spawn_config(CONFIG, executor, robots, soft_nofile, args)
    }

    fn spawn_config(config: &str, executor: &str, robots: usize, soft_nofile: Option<u64>, args: &[&str]) -> Served {
        let dir = tempfile::Builder::new().prefix("swarm-serve-test-").tempdir().unwrap();
        let swarm = env!("CARGO_BIN_EXE_swarm");
        // The shell execs swarm: the child's pid is swarm's, and so its
        // run's namespace is named after it.
        let mut command = match soft_nofile {
            None => Command::new(swarm),
            Some(n) => {
                let mut c = Command::new("sh");
                c.args(["-c", "ulimit -S -n \"$0\" && exec \"$@\"", &n.to_string(), swarm]);
                c
            }
        };
        let mut child = command
            .args([executor, config, "--robots", &robots.to_string(), "--json", "--serve", "127.0.0.1:0", "--out"])
            .arg(dir.path().join("run"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = Arc::new(Mutex::new(String::new()));
        let (tx, rx) = mpsc::channel();
        let (err, all) = (child.stderr.take().unwrap(), stderr.clone());
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("live view: http://") {
                    let _ = tx.send(url.to_string());
                }
                all.lock().unwrap().push_str(&format!("{line}\n"));
            }
        });
        let pid = child.id();
        let mut served =
            Served { child: Some(child), pid, addr: String::new(), token: String::new(), stderr, dir: Some(dir) };
        let url = rx.recv_timeout(Duration::from_secs(30)).unwrap_or_else(|_| {
            panic!("no URL printed: {}", served.stderr.lock().unwrap());
        });
        let (addr, token) = url.split_once("/#token=").expect("URL with a token");
        (served.addr, served.token) = (addr.to_string(), token.to_string());
        served
    }

    pub fn run_dir(&self) -> PathBuf {
        self.dir.as_ref().expect("not finished").path().join("run")
    }

    /// Waits until `n` actions have taken effect; their records.
    pub fn wait_applied(&self, n: usize) -> Vec<serde_json::Value> {
        let until = Instant::now() + crate::common::HANG_GUARD;
        loop {
            let (_, _, body) = http(&self.addr, "GET", "/api/events", Some(&self.token), "");
            let v: serde_json::Value = serde_json::from_str(&body).unwrap();
            let applied = v["applied"].as_array().unwrap().clone();
            if applied.len() >= n {
                return applied;
            }
            assert!(Instant::now() < until, "only {} of {n} actions applied", applied.len());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the run to end (killing it past `limit`).
    pub fn finish(mut self, limit: Duration) -> Finished {
        let mut child = self.child.take().unwrap();
        let mut out = String::new();
        let mut stdout = child.stdout.take().unwrap();
        let reader = std::thread::spawn(move || {
            let _ = stdout.read_to_string(&mut out);
            out
        });
        let until = Instant::now() + limit;
        let code = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break st.code();
            }
            if Instant::now() > until {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the served sim did not end: {}", self.stderr.lock().unwrap());
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let out = reader.join().unwrap();
        let stderr = self.stderr.lock().unwrap().clone();
        let summary = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{stderr}"));
        Finished { dir: self.dir.take().expect("finished once"), code, summary, stderr }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        // A run's physics and robots die with it; then its shared memory goes.
        match self.child.take() {
            Some(mut c) => kill_run(&mut c),
            None => remove_namespace(self.pid),
        }
    }
}

/// One HTTP/1.1 request (Connection: close): status, content type, body.
pub fn http(addr: &str, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, String, String) {
    http_with(addr, method, path, token, body, "")
}

/// [`http`] with more header lines (each ending in CRLF).
pub fn http_with(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
    headers: &str,
) -> (u16, String, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}{headers}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(req.as_bytes()).unwrap();
    // A server may answer (413) before reading a large body: a failed write is fine.
    let _ = s.write_all(body.as_bytes());
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let raw = String::from_utf8_lossy(&raw).into_owned();
    let (head, rest) = raw.split_once("\r\n\r\n").unwrap_or_else(|| panic!("no response: {raw:?}"));
    let status = head.split(' ').nth(1).and_then(|c| c.parse().ok()).expect("a status line");
    let kind = head
        .lines()
        .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-type: ").map(str::to_string))
        .unwrap_or_default();
    let body =
        if head.to_ascii_lowercase().contains("transfer-encoding: chunked") { unchunk(rest) } else { rest.into() };
    (status, kind, body)
}

fn unchunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((len, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(len.trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.push_str(&rest[..n]);
        s = &rest[n + 2..];
    }
    out
}

/// One keep-alive HTTP/1.1 connection with the token, as a page's fetches
/// keep one: opened once, each request on it after the last.
pub struct Session {
    stream: BufReader<TcpStream>,
    addr: String,
    token: String,
}

impl Session {
    pub fn open(addr: &str, token: &str) -> Session {
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        Session { stream: BufReader::new(stream), addr: addr.into(), token: token.into() }
    }

    /// `method path` with `body`: the status and the body of the answer
    /// (which must say its length: the connection stays open).
    pub fn request(&mut self, method: &str, path: &str, body: &str) -> (u16, String) {
        let (addr, token, len) = (&self.addr, &self.token, body.len());
        let req = format!(
            "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\nContent-Length: {len}\r\n\r\n{body}"
        );
        self.stream.get_mut().write_all(req.as_bytes()).unwrap();
        let mut line = String::new();
        self.stream.read_line(&mut line).unwrap();
        let status = line.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or_else(|| panic!("{line:?}"));
        let mut length = None;
        loop {
            line.clear();
            self.stream.read_line(&mut line).unwrap();
            if line == "\r\n" {
                break;
            }
            let lower = line.to_ascii_lowercase();
            if let Some(n) = lower.strip_prefix("content-length: ") {
                length = n.trim().parse::<usize>().ok();
            }
        }
        let mut answer = vec![0; length.expect("a Content-Length")];
        self.stream.read_exact(&mut answer).unwrap();
        (status, String::from_utf8(answer).unwrap())
    }

    /// `GET /api/state`, parsed; it must answer 200.
    pub fn state(&mut self) -> serde_json::Value {
        let (status, body) = self.request("GET", "/api/state", "");
        assert_eq!(status, 200, "{body}");
        serde_json::from_str(&body).unwrap()
    }
}

/// Connections opened to `addr` and held, none of them saying anything.
pub struct Flood {
    pub held: Vec<TcpStream>,
    /// Connections that could not be opened (refused: nothing listens).
    pub failed: Vec<std::io::Error>,
}

impl Flood {
    pub fn open(addr: &str, n: usize) -> Flood {
        let mut flood = Flood { held: Vec::with_capacity(n), failed: Vec::new() };
        for _ in 0..n {
            match TcpStream::connect(addr) {
                Ok(s) => flood.held.push(s),
                Err(e) => flood.failed.push(e),
            }
        }
        flood
    }
}

pub type Socket = tungstenite::WebSocket<TcpStream>;

/// The frame stream, with `token` if given.
pub fn ws(addr: &str, token: Option<&str>) -> Result<Socket, String> {
    let stream = TcpStream::connect(addr).map_err(|e| e.to_string())?;
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let q = token.map_or(String::new(), |t| format!("?token={t}"));
    tungstenite::client(format!("ws://{addr}/api/frames{q}"), stream).map(|(s, _)| s).map_err(|e| e.to_string())
}

pub fn next_frame(ws: &mut Socket) -> serde_json::Value {
    loop {
        if let tungstenite::Message::Text(t) = ws.read().unwrap() {
            return serde_json::from_str(&t).unwrap();
        }
    }
}

/// `swarm sim` of the served config (12 robots, seed 1, `duration` s) with
/// the session `dir/live-scenario.toml`, into `dir/../replay`: its summary.
pub fn replay(dir: &std::path::Path, duration: &str) -> serde_json::Value {
    let live = dir.join("live-scenario.toml");
    let out = dir.parent().unwrap().join("replay");
    let (live, out) = (live.to_str().unwrap(), out.to_str().unwrap());
    let args = ["--robots", "12", "--duration", duration, "--seed", "1", "--json", "-q"];
    swarm(&[&["sim", CONFIG][..], &args, &["--scenario", live, "--out", out]].concat())
}

/// Runs `swarm ARGS` to its end; its `--json` summary.
pub fn swarm(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_swarm")).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}
