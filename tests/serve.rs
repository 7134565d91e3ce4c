//! `swarm sim --serve` and `swarm run --serve`: every endpoint of the live
//! interface, bad input included, and a live session replayed to its
//! checksum.
//! Each test runs its own served sim on a free port, in its own temp dir,
//! killed on drop even if the test fails.

mod common;
mod served;

use served::{Flood, Served, Session, http, http_with};
use std::time::Duration;

/// The page is shown where each quadrotor leans (the horizontal part of its
/// thrust axis, never more than its 20° limit allows); a double integrator's
/// frames say level.
#[test]
fn a_served_quadrotor_run_shows_each_robots_lean() {
    let s = Served::of_config("configs/flight/tie.toml", 7, &["--duration", "30"]);
    let mut ws = served::ws(&s.addr, Some(s.token.as_str())).expect("frames with the token");
    let lean = |f: &serde_json::Value| -> f64 {
        let robots = f["robots"].as_array().unwrap();
        robots.iter().map(|r| r[5].as_f64().unwrap().hypot(r[6].as_f64().unwrap())).fold(0.0, f64::max)
    };
    let most = (0..200).map(|_| lean(&served::next_frame(&mut ws))).find(|l| *l > 0.0);
    let most = most.expect("a quadrotor leaning within 200 frames");
    assert!(most <= 20f64.to_radians().sin() + 1e-12, "leans {most}");
    let d = Served::start(&["--duration", "30"]);
    let mut ws = served::ws(&d.addr, Some(d.token.as_str())).expect("frames with the token");
    assert_eq!(lean(&served::next_frame(&mut ws)), 0.0, "double integrators are level");
}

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

/// Two `Host` headers: 400 on every route, whichever of them is the
/// server's own (the first used to be read, the second ignored).
#[test]
fn a_request_with_two_host_headers_gets_400() {
    let s = Served::start(&["--duration", "60"]);
    let (addr, token) = (&s.addr, &s.token);
    let port = addr.rsplit_once(':').unwrap().1;
    let evil = format!("evil.example:{port}");
    for (first, second) in [(addr.as_str(), evil.as_str()), (evil.as_str(), addr.as_str()), (addr, addr)] {
        for path in ["/", "/api/state", &format!("/api/frames?token={token}")] {
            let request = format!(
                "GET {path} HTTP/1.1\r\nHost: {first}\r\nHost: {second}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
            );
            assert_eq!(raw_status(addr, &request), 400, "{path} named {first} and {second}");
        }
    }
    let once = format!(
        "GET /api/state HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
    );
    assert_eq!(raw_status(addr, &once), 200, "one Host, the server's own");
    let state = Session::open(addr, token).state();
    assert_eq!(state["rejected"], 9, "each counted as refused: {state}");
}

/// 3 000 connections held at once against a served run, more than physics
/// has descriptors for (`swarm run` gives it what 64 robots and the page
/// need, about 1 200; the server used to end at the first `accept` that
/// failed for want of one, and refuse every connection after): the server
/// holds `MAX_CONNECTIONS` and closes the rest at once with a 503; the
/// page's open frame stream and keep-alive connection go on, its robots
/// still join, and once the flood is gone the page answers new connections
/// and ends the run, which ends clean.
#[test]
fn a_flood_of_connections_is_refused_over_the_cap_and_the_run_goes_on() {
    const FLOOD: usize = 3000;
    swarm_transport::sys::raise_nofile(FLOOD as u64 + 1024);
    let s = Served::with_nofile("run", 12, 1024, &["--duration", "600", "--mode", "lockstep"]);
    let (addr, token) = (s.addr.clone(), s.token.clone());
    let mut ws = served::ws(&addr, Some(&token)).expect("frames with the token");
    served::next_frame(&mut ws);
    let mut page = Session::open(&addr, &token);
    page.state();

    let flood = Flood::open(&addr, FLOOD);
    assert!(flood.failed.is_empty(), "{} of {FLOOD} refused by the kernel: {:?}", flood.failed.len(), flood.failed[0]);
    // A connection over the cap is told at once (it sent nothing: no race
    // with a reset).
    let mut over = std::net::TcpStream::connect(&addr).unwrap();
    over.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut answer = String::new();
    std::io::Read::read_to_string(&mut over, &mut answer).unwrap();
    assert!(answer.starts_with("HTTP/1.1 503 "), "{answer:?}");
    // The page's own connections go on, and robots join.
    let (status, body) = page.request("POST", "/api/action", r#"{"action": "add", "count": 2}"#);
    assert_eq!(status, 202, "{body}");
    common::wait_until("the add applied", || page.state()["run"]["applied"].as_array().unwrap().len() == 1);
    served::next_frame(&mut ws);
    let state = page.state();
    let held = state["connections"]["open"].as_u64().unwrap();
    assert_eq!(held, swarm_serve::MAX_CONNECTIONS as u64, "{state}");
    drop(flood);

    // Every connection the server held of the flood's it has seen close.
    let state = common::wait_for("the flood's connections closed", || {
        let state = page.state();
        (state["connections"]["open"] == 2).then_some(state)
    });
    let refused = state["connections"]["refused"].as_u64().unwrap();
    eprintln!("{FLOOD} connections: {refused} refused over the cap; {}", state["connections"]);
    assert_eq!(refused, (FLOOD + 1 - (swarm_serve::MAX_CONNECTIONS - 2)) as u64, "{state}");
    assert_eq!(state["connections"]["accept_errors"], 0, "the cap kept physics within its descriptors: {state}");
    drop((ws, page));
    let (status, _, body) = http(&addr, "GET", "/api/state", Some(&token), "");
    assert_eq!(status, 200, "a new connection: {body}");
    assert_eq!(http(&addr, "POST", "/api/action", Some(&token), r#"{"action": "stop"}"#).0, 202);
    let out = s.finish(Duration::from_secs(60));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_eq!(out.summary["robots_added"], 2, "{}", out.summary);
    assert_eq!(out.summary["processes_alive_at_end"], 0, "{}", out.summary);
    assert_eq!(out.summary["shm_objects_left"], 0, "{}", out.summary);
}

/// A served sim with 64 descriptors: waves of connections, each more than
/// it has descriptors for, so its `accept` fails (EMFILE) in every wave
/// (it used to end the server there). It waits each out, the page's open
/// connections go on meanwhile, and after each wave the page answers a new
/// connection; 3 000 connections in all.
#[test]
fn a_server_out_of_descriptors_waits_and_serves_again() {
    // 150 > 64 descriptors, and within what the server holds plus its
    // listen backlog (128): every connect completes.
    const WAVE: usize = 150;
    const WAVES: usize = 20;
    swarm_transport::sys::raise_nofile(WAVE as u64 + 1024);
    let s = Served::with_nofile("sim", 12, 64, &["--duration", "600"]);
    let (addr, token) = (s.addr.clone(), s.token.clone());
    let mut ws = served::ws(&addr, Some(&token)).expect("frames with the token");
    let mut page = Session::open(&addr, &token);
    let errors = |page: &mut Session| page.state()["connections"]["accept_errors"].as_u64().unwrap();
    for wave in 0..WAVES {
        let before = errors(&mut page);
        let flood = Flood::open(&addr, WAVE);
        assert!(flood.failed.is_empty(), "wave {wave}: {:?}", flood.failed);
        // The server runs out of descriptors (the page's connections go on).
        common::wait_until("accept to fail", || errors(&mut page) > before);
        served::next_frame(&mut ws);
        drop(flood);
        let (status, _, body) = http(&addr, "GET", "/api/state", Some(&token), "");
        assert_eq!(status, 200, "wave {wave}, then a new connection: {body}");
    }
    let state = page.state();
    eprintln!("{} connections in {WAVES} waves: {}", WAVE * WAVES, state["connections"]);
    assert_eq!(state["connections"]["refused"], 0, "never at the cap: the descriptors ran out first");
    drop((ws, page));
    assert_eq!(http(&addr, "POST", "/api/action", Some(&token), r#"{"action": "stop"}"#).0, 202);
    let out = s.finish(Duration::from_secs(60));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(out.stderr.contains("live view: 1 actions applied"), "the stop: {}", out.stderr);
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
