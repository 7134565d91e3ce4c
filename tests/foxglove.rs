//! `swarm sim --foxglove` and `swarm run --foxglove`: a real Foxglove
//! WebSocket client (`@foxglove/ws-protocol`'s `FoxgloveClient` over `ws`,
//! tests/foxglove-client, installed by `npm ci` in `.ci/run`) connects to a
//! served run with the printed URL, subscribes to `/robots` (and, under
//! `swarm run`, `/latency`) and gets messages of the SDK's schema. Without
//! node or the client's packages the client tests say they skipped, except
//! on CI (CI=true), where that fails. Every run is killed on drop, even when
//! a test fails.

mod common;

use common::{kill_run, remove_namespace, repo, run, skip_without_tool, stderr};
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A served run, killed (with its robots and namespace) on drop.
struct Viewed {
    child: Option<Child>,
    pid: u32,
    /// `127.0.0.1:PORT`, and the token, from the printed URL.
    addr: String,
    token: String,
    _dir: tempfile::TempDir,
}

impl Viewed {
    /// `swarm EXECUTOR triangle --foxglove 127.0.0.1:0` with `args`; waits
    /// for its `foxglove: ws://...` line.
    fn start(executor: &str, args: &[&str]) -> Viewed {
        let dir = tempfile::tempdir().unwrap();
        let config = repo().join("configs/paper/triangle.toml");
        let mut child = Command::new(env!("CARGO_BIN_EXE_swarm"))
            .args([executor, config.to_str().unwrap(), "--foxglove", "127.0.0.1:0", "--quiet", "--out"])
            .arg(dir.path().join("run"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id();
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let mut viewed = Viewed { child: Some(child), pid, addr: String::new(), token: String::new(), _dir: dir };
        let mut said = String::new();
        let url = loop {
            match rx.recv_timeout(common::HANG_GUARD) {
                Ok(line) => match line.strip_prefix("foxglove: ws://") {
                    Some(url) => break url.to_string(),
                    None => said.push_str(&format!("{line}\n")),
                },
                Err(_) => panic!("no ws:// URL printed: {said}"),
            }
        };
        let (addr, token) = url.split_once("/?token=").expect("a URL with its token");
        (viewed.addr, viewed.token) = (addr.to_string(), token.to_string());
        viewed
    }

    fn url(&self) -> String {
        format!("ws://{}/?token={}", self.addr, self.token)
    }
}

impl Drop for Viewed {
    fn drop(&mut self) {
        match self.child.take() {
            Some(mut c) => kill_run(&mut c),
            None => remove_namespace(self.pid),
        }
    }
}

/// The client's folder, if node and its packages are there; otherwise the
/// test says it skipped (fails on CI).
fn client(test: &str) -> Option<std::path::PathBuf> {
    let dir = repo().join("tests/foxglove-client");
    let node = Command::new("node").arg("--version").output();
    if !node.is_ok_and(|o| o.status.success()) {
        skip_without_tool(test, "node not found", "install Node.js");
        return None;
    }
    if !dir.join("node_modules/@foxglove/ws-protocol").is_dir() {
        skip_without_tool(test, "tests/foxglove-client has no node_modules", "run `npm ci` in tests/foxglove-client");
        return None;
    }
    Some(dir)
}

/// Runs the Node client against `url` until it has `count` messages on
/// `/robots` and one on each of `topics`; what it saw (its JSON line). The
/// client is killed if it outlives the hang guard.
fn watch(dir: &std::path::Path, url: &str, count: usize, topics: &[&str]) -> serde_json::Value {
    let mut c = Command::new("node")
        .arg(dir.join("client.js"))
        .arg(url)
        .arg(count.to_string())
        .args(topics)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + common::HANG_GUARD;
    while matches!(c.try_wait(), Ok(None)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50));
    }
    if matches!(c.try_wait(), Ok(None)) {
        let _ = c.kill();
    }
    let o = c.wait_with_output().unwrap();
    assert!(o.status.success(), "the client failed ({:?}): {}", o.status, stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)))
}

/// What a client must see of `/robots` whichever executor served it.
fn check_robots(seen: &serde_json::Value, count: u64) {
    assert_eq!(seen["subprotocol"], "foxglove.websocket.v1", "{seen}");
    assert_eq!(seen["server"], "swarm");
    let robots = &seen["channels"]["/robots"];
    assert_eq!(robots["schemaName"], "foxglove.SceneUpdate", "{seen}");
    assert_eq!(robots["encoding"], "protobuf");
    assert_eq!(robots["schemaEncoding"], "protobuf");
    assert_eq!(seen["channels"]["/shape"]["schemaName"], "foxglove.SceneUpdate");
    assert!(seen["messages"]["/robots"].as_u64().unwrap() >= count, "{seen}");
    // Every /robots message names its robots.
    assert_eq!(seen["robotIds"], seen["messages"]["/robots"], "{seen}");
}

#[test]
fn a_foxglove_client_gets_the_robots_of_a_served_sim() {
    let test = "a_foxglove_client_gets_the_robots_of_a_served_sim";
    let Some(dir) = client(test) else { return };
    let v = Viewed::start("sim", &["--robots", "8", "--duration", "30"]);
    let seen = watch(&dir, &v.url(), 10, &[]);
    check_robots(&seen, 10);
    // No loop to time in one process: no latency channel.
    assert!(seen["channels"].get("/latency").is_none(), "{seen}");
}

#[test]
fn a_foxglove_client_gets_the_robots_and_the_loop_latency_of_a_served_run() {
    let test = "a_foxglove_client_gets_the_robots_and_the_loop_latency_of_a_served_run";
    let Some(dir) = client(test) else { return };
    let v = Viewed::start("run", &["--robots", "6", "--duration", "30", "--mode", "lockstep"]);
    let seen = watch(&dir, &v.url(), 5, &["/latency"]);
    check_robots(&seen, 5);
    let latency = &seen["channels"]["/latency"];
    assert_eq!((&latency["schemaName"], &latency["encoding"]), (&"swarm.Latency".into(), &"json".into()), "{seen}");
    assert!(seen["messages"]["/latency"].as_u64().unwrap() >= 1);
}

/// The status of a WebSocket upgrade of `/` offering `protocol`, sent
/// with `extra` headers.
fn upgrade_status(addr: &str, query: &str, protocol: &str, extra: &str) -> u16 {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(common::HANG_GUARD)).unwrap();
    let request = format!(
        "GET /{query} HTTP/1.1\r\nHost: {addr}\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Protocol: {protocol}\r\n{extra}\r\n"
    );
    s.write_all(request.as_bytes()).unwrap();
    let mut head = [0u8; 64];
    let n = s.read(&mut head).unwrap();
    let line = String::from_utf8_lossy(&head[..n]).into_owned();
    line.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or_else(|| panic!("no status: {line:?}"))
}

/// The live page's rules: the token, this server's names in `Host`, and an
/// `Origin` that is this server or Foxglove's web app; the right
/// subprotocol.
#[test]
fn a_connection_without_the_token_or_from_another_page_is_refused() {
    let v = Viewed::start("sim", &["--robots", "4", "--duration", "30"]);
    let (addr, token) = (v.addr.as_str(), format!("?token={}", v.token));
    let ours = "foxglove.websocket.v1";
    assert_eq!(upgrade_status(addr, &token, ours, ""), 101);
    assert_eq!(upgrade_status(addr, &token, "foxglove.sdk.v1", ""), 101);
    assert_eq!(upgrade_status(addr, &token, ours, "Origin: https://app.foxglove.dev\r\n"), 101);
    assert_eq!(upgrade_status(addr, "", ours, ""), 401);
    assert_eq!(upgrade_status(addr, "?token=0000", ours, ""), 401);
    assert_eq!(upgrade_status(addr, &token, ours, "Origin: https://evil.example\r\n"), 403);
    assert_eq!(upgrade_status(addr, &token, ours, "Origin: http://localhost:1\r\n"), 403);
    assert_eq!(upgrade_status(addr, &token, "chat", ""), 400);
}

#[test]
fn foxglove_on_an_address_that_cannot_be_bound_exits_2_saying_why() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let config = repo().join("configs/paper/triangle.toml");
    for executor in ["sim", "run"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let o = run(&[executor, config.to_str().unwrap(), "--foxglove", &addr, "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{executor}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(&format!("--foxglove: cannot listen on {addr}")), "{executor}: {err}");
        let o = run(&[executor, config.to_str().unwrap(), "--foxglove", "nowhere:1"]);
        assert_eq!(o.status.code(), Some(2), "{executor}: {}", stderr(&o));
        assert!(stderr(&o).contains("--foxglove takes an address"), "{}", stderr(&o));
    }
    // The page and Foxglove are one viewer at a time.
    let o = run(&["sim", config.to_str().unwrap(), "--foxglove", "--serve"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
