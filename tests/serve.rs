//! `swarm sim --serve` and `swarm run --serve`: every endpoint of the live
//! interface, bad input included, and a live session replayed to its
//! checksum.
//! Each test runs its own served sim on a free port, in its own temp dir,
//! killed on drop even if the test fails.

mod common;
mod served;

use served::{Served, http, http_with};
use std::time::Duration;

#[test]
fn every_endpoint_answers_and_bad_input_gets_a_4xx() {
    let s = Served::start(&["--duration", "60"]);
    let (status, kind, body) = http(&s.addr, "GET", "/", None, "");
    assert_eq!((status, kind.as_str()), (200, "text/html; charset=utf-8"));
    assert!(body.contains("<canvas id=\"view\""), "{body}");
    assert!(!body.contains("https://"), "nothing from a CDN");
    assert!(http(&s.addr, "GET", "/app.js", None, "").2.contains("/api/frames"));
    assert_eq!(http(&s.addr, "GET", "/app.css", None, "").1, "text/css; charset=utf-8");
    assert_eq!(http(&s.addr, "GET", "/nothing", None, "").0, 404);

    // Without the token, or with a wrong one: 401 on every API route.
    for path in ["/api/state", "/api/events"] {
        assert_eq!(http(&s.addr, "GET", path, None, "").0, 401, "{path}");
        assert_eq!(http(&s.addr, "GET", path, Some("0123"), "").0, 401, "{path}");
    }
    assert_eq!(http(&s.addr, "POST", "/api/action", None, r#"{"action": "stop"}"#).0, 401);
    assert!(served::ws(&s.addr, None).is_err(), "frames need the token");
    // Another site's page: 403, even with the token; this server's own: fine.
    let t = Some(s.token.as_str());
    let evil = "Origin: http://evil.example\r\n";
    assert_eq!(http_with(&s.addr, "GET", "/api/state", t, "", evil).0, 403);
    assert_eq!(http_with(&s.addr, "POST", "/api/action", t, r#"{"action": "stop"}"#, evil).0, 403);
    let own = format!("Origin: http://{}\r\n", s.addr);
    assert_eq!(http_with(&s.addr, "GET", "/api/state", t, "", &own).0, 200);
    // A page that rebinds its own name to 127.0.0.1 names itself in Host
    // and Origin alike: refused by name; the frame stream too.
    let port = s.addr.rsplit_once(':').unwrap().1;
    let token = &s.token;
    let rebound = format!(
        "GET /api/state HTTP/1.1\r\nHost: evil.example:{port}\r\nOrigin: http://evil.example:{port}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
    );
    assert_eq!(raw_status(&s.addr, &rebound), 403);
    let local = format!(
        "GET /api/state HTTP/1.1\r\nHost: localhost:{port}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
    );
    assert_eq!(raw_status(&s.addr, &local), 200, "a loopback name of the port is this server's");
    let upgrade = "Connection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";
    let ws_evil = format!(
        "GET /api/frames?token={token} HTTP/1.1\r\nHost: {}\r\nOrigin: http://evil.example\r\n{upgrade}\r\n",
        s.addr
    );
    assert_eq!(raw_status(&s.addr, &ws_evil), 403, "frames to another site's page");

    let t = Some(s.token.as_str());
    let (status, _, state) = http(&s.addr, "GET", "/api/state", t, "");
    assert_eq!(status, 200);
    let state: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(state["run"]["robots"], 12);
    assert!(!state["run"]["shapes"][0]["black"].as_array().unwrap().is_empty());
    let bad: &[(&str, u16, &str)] = &[
        ("{\"action\": ", 400, "malformed JSON"),
        ("[1, 2]", 400, "not an action"),
        (r#"{"action": "dance"}"#, 400, "unknown variant `dance`"),
        (r#"{"action": "kill", "colour": 2}"#, 400, "unknown field `colour`"),
        (r#"{"action": "kill", "at": 1.0}"#, 400, "next tick boundary"),
        (r#"{"action": "link", "percent": 50, "drop": 2.0, "duration": 1}"#, 400, "probability"),
        (r#"{"action": "add", "count": 1000}"#, 400, "beyond the configured maximum"),
        (r#"{"action": "partition", "line": [0, 0, 0, 0], "duration": 1}"#, 400, "two different points"),
        (r#"{"action": "shape", "grid": ["..", ".."]}"#, 400, "no black cell"),
    ];
    for (body, code, what) in bad {
        let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, body);
        assert_eq!(status, *code, "{body}: {answer}");
        assert!(answer.contains(what), "{body}: {answer}");
    }
    let huge = format!(r#"{{"action": "shape", "grid": [{}]}}"#, vec![format!("\"{}\"", "#".repeat(129)); 3].join(","));
    let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, &huge);
    assert_eq!(status, 400);
    assert!(answer.contains("draw at most 128x128"), "{answer}");
    let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, &"x".repeat(300 * 1024));
    assert_eq!(status, 413, "{answer}");

    // The frame stream.
    let mut ws = served::ws(&s.addr, t).expect("frames with the token");
    let frame = served::next_frame(&mut ws);
    assert_eq!(frame["robots"].as_array().unwrap().len(), 12);
    assert!(frame["shape"]["cell"].as_f64().unwrap() > 0.0);

    let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, r#"{"action": "kill", "count": 2}"#);
    assert_eq!(status, 202, "{answer}");
    let applied = s.wait_applied(1);
    assert_eq!(applied[0]["action"], "kill");
    let (_, _, state) = http(&s.addr, "GET", "/api/state", t, "");
    let state: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(state["rejected"], 2 * 2 + 2 + 2 + 2 + bad.len() + 2, "every refusal counted");
    assert_eq!(state["accepted"], 1);

    assert_eq!(http(&s.addr, "POST", "/api/action", t, r#"{"action": "stop"}"#).0, 202);
    let out = s.finish(Duration::from_secs(30));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(out.stderr.contains("2 actions applied"), "{}", out.stderr);
    assert_eq!(out.summary["robots"], 10);
}

#[test]
fn a_live_session_replays_to_its_checksum() {
    let s = Served::start(&["--duration", "3"]);
    let t = Some(s.token.as_str());
    let actions = [
        r#"{"action": "kill", "count": 2}"#,
        "{\"action\": \"shape\", \"grid\": [\"###.\", \"####\", \".###\"]}",
        r#"{"action": "freeze", "region": [-100, -100, 100, 0], "duration": 0.5}"#,
        r#"{"action": "link", "percent": 50, "drop": 0.3, "duration": 0.5}"#,
        r#"{"action": "partition", "line": [0, -50, 0, 50], "duration": 0.4}"#,
        r#"{"action": "add", "count": 2}"#,
        r#"{"action": "reference", "trajectory": {"kind": "fixed", "position": [1.5, -0.5], "heading": 0.7}}"#,
    ];
    for (i, a) in actions.iter().enumerate() {
        let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, a);
        assert_eq!(status, 202, "{a}: {answer}");
        s.wait_applied(i + 1);
    }
    let out = s.finish(Duration::from_secs(30));
    let dir = out.dir.path().join("run");
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let live = dir.join("live-scenario.toml");
    let text = std::fs::read_to_string(&live).unwrap();
    assert_eq!(text.matches("[[event]]").count(), actions.len(), "{text}");
    let replay = served::replay(&dir, "3");
    assert_eq!(replay["checksum"], out.summary["checksum"], "the replay ends where the live session did");
    assert_eq!(replay["robots_added"], 2);
    assert_eq!(replay["robots_killed"], out.summary["robots_killed"]);
}

/// `swarm run --serve`: the same page and API on the physics process's tick
/// boundary; the page sees the loop's latency and who is frozen; a drawn
/// shape reaches every robot process (a joining one too); the session
/// replays under `swarm sim` to the run's checksum (lockstep).
#[test]
fn a_served_run_shows_its_loop_and_replays_to_its_checksum() {
    let s = Served::run(12, &["--duration", "4", "--seed", "1", "--mode", "lockstep"]);
    let t = Some(s.token.as_str());
    let mut ws = served::ws(&s.addr, t).expect("frames with the token");
    let mut frame = served::next_frame(&mut ws);
    while frame["loop_us"].is_null() {
        frame = served::next_frame(&mut ws);
    }
    let loop_us = frame["loop_us"].as_array().unwrap();
    let (p50, p99, n) = (loop_us[0].as_f64().unwrap(), loop_us[1].as_f64().unwrap(), loop_us[2].as_f64().unwrap());
    assert!(p50 > 0.0 && p99 >= p50 && n >= 12.0, "{frame}");
    let actions = [
        r#"{"action": "kill", "count": 2}"#,
        "{\"action\": \"shape\", \"grid\": [\"###.\", \"####\", \".###\"]}",
        r#"{"action": "freeze", "region": [-100, -100, 100, 100], "duration": 1.5}"#,
        r#"{"action": "add", "count": 2}"#,
        r#"{"action": "link", "percent": 50, "drop": 0.3, "duration": 0.5}"#,
        r#"{"action": "partition", "line": [0, -50, 0, 50], "duration": 0.4}"#,
        r#"{"action": "reference", "trajectory": {"kind": "fixed", "position": [1.5, -0.5], "heading": 0.7}}"#,
    ];
    for (i, a) in actions.iter().enumerate() {
        let (status, _, answer) = http(&s.addr, "POST", "/api/action", t, a);
        assert_eq!(status, 202, "{a}: {answer}");
        s.wait_applied(i + 1);
    }
    // Frozen robots are told apart on the page (the freeze lasts 1.5 s).
    let applied = s.wait_applied(actions.len());
    let frozen_at = applied[2]["time"].as_f64().unwrap();
    let mut seen_frozen = false;
    for _ in 0..400 {
        let f = served::next_frame(&mut ws);
        if f["time"].as_f64().unwrap() > frozen_at + 1.4 {
            break;
        }
        seen_frozen |= f["robots"].as_array().unwrap().iter().any(|r| r[4] == 1.0);
    }
    drop(ws);
    let out = s.finish(Duration::from_secs(60));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let dir = out.dir.path().join("run");
    let events = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    assert!(!events.contains("ignored"), "every action took effect in the run: {events}");
    assert_eq!(out.summary["processes_alive_at_end"], 0, "{}", out.summary);
    assert_eq!(out.summary["shm_objects_left"], 0, "{}", out.summary);
    assert_eq!(out.summary["deadline_misses"], 0, "lockstep: {}", out.summary);
    let replay = served::replay(&dir, "4");
    assert_eq!(replay["checksum"], out.summary["checksum"], "the run's session replays in process to the bit");
    assert_eq!(replay["robots_added"], 2);
    assert!(seen_frozen, "a frame during the freeze marks frozen robots");
}

/// Sends `request` as it is; the status of the answer.
fn raw_status(addr: &str, request: &str) -> u16 {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut head = [0u8; 64];
    let n = s.read(&mut head).unwrap();
    let line = String::from_utf8_lossy(&head[..n]).into_owned();
    line.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or_else(|| panic!("no status: {line:?}"))
}
