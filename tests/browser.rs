//! The live page in a real browser: Debian's chromium, headless,
//! driven over the DevTools protocol (a WebSocket, JSON commands), draws a
//! shape in the grid editor, sends it, kills robots in a rectangle drawn on
//! the view, and the run's events, its live-scenario.toml and a screenshot
//! show it happened. Where chromium cannot start, the test says
//! "skipped: ..." and checks nothing, except on CI (CI=true), where that
//! is a failure (`.ci/run` installs chromium).
//! `SWARM_SCREENSHOT=path` keeps the sim's screenshot (docs/live-ui.png is
//! one), `SWARM_RUN_SCREENSHOT=path` the run's (docs/live-ui-run.png).

mod common;
mod served;

use serde_json::{Value, json};
use served::{Served, http};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A headless chromium, killed on drop.
struct Chromium {
    child: Child,
    _profile: tempfile::TempDir,
}

impl Drop for Chromium {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts chromium; its DevTools WebSocket address, or why not.
fn chromium() -> Result<(Chromium, String), String> {
    let profile = tempfile::Builder::new().prefix("swarm-browser-test-").tempdir().map_err(|e| e.to_string())?;
    let mut child = Command::new("chromium")
        .args(["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--remote-debugging-port=0"])
        .args(["--window-size=1400,900", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("about:blank")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run chromium: {e}"))?;
    let err = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if let Some(url) = line.strip_prefix("DevTools listening on ") {
                let _ = tx.send(url.to_string());
            }
        }
    });
    let browser = Chromium { child, _profile: profile };
    let url =
        rx.recv_timeout(Duration::from_secs(30)).map_err(|_| "chromium printed no DevTools address".to_string())?;
    Ok((browser, url))
}

/// A DevTools session on one page.
struct Cdp {
    ws: tungstenite::WebSocket<TcpStream>,
    next: u64,
    session: Option<String>,
}

impl Cdp {
    fn connect(url: &str) -> Cdp {
        let addr = url.trim_start_matches("ws://").split('/').next().unwrap();
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let (ws, _) = tungstenite::client(url, stream).unwrap();
        Cdp { ws, next: 0, session: None }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next += 1;
        let mut msg = json!({ "id": self.next, "method": method, "params": params });
        if let Some(s) = &self.session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(tungstenite::Message::Text(msg.to_string().into())).unwrap();
        loop {
            let tungstenite::Message::Text(t) = self.ws.read().unwrap() else { continue };
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["id"] == self.next {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// Evaluates `js` in the page; its value.
    fn eval(&mut self, js: &str) -> Value {
        let r = self.call("Runtime.evaluate", json!({ "expression": js, "returnByValue": true, "awaitPromise": true }));
        assert!(r.get("exceptionDetails").is_none(), "{js}: {r}");
        r["result"]["value"].clone()
    }

    fn wait_for(&mut self, js: &str) {
        let until = Instant::now() + common::HANG_GUARD;
        // Before the page's script ran, its names are not there yet: false.
        let guarded = format!("(() => {{ try {{ return !!({js}); }} catch (e) {{ return false; }} }})()");
        while self.eval(&guarded) != json!(true) {
            assert!(Instant::now() < until, "never true: {js}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn mouse(&mut self, kind: &str, x: f64, y: f64) {
        let buttons = if kind == "mouseReleased" { 0 } else { 1 };
        self.call(
            "Input.dispatchMouseEvent",
            json!({ "type": kind, "x": x, "y": y, "button": "left", "buttons": buttons, "clickCount": 1 }),
        );
    }

    /// A press at `from`, moves in `steps` to `to`, a release there.
    fn drag(&mut self, from: (f64, f64), to: (f64, f64), steps: usize) {
        self.mouse("mousePressed", from.0, from.1);
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            self.mouse("mouseMoved", from.0 + f * (to.0 - from.0), from.1 + f * (to.1 - from.1));
        }
        self.mouse("mouseReleased", to.0, to.1);
    }

    /// The centre of element `id` and its size, in page pixels.
    fn rect(&mut self, id: &str) -> (f64, f64, f64, f64) {
        let r = self.eval(&format!(
            "(() => {{ const r = $('{id}').getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; }})()"
        ));
        let n = |i: usize| r[i].as_f64().unwrap();
        (n(0), n(1), n(2), n(3))
    }
}

fn base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let bytes: Vec<u8> = s.bytes().filter(|c| *c != b'=').map(val).collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for c in bytes.chunks(4) {
        let n = c.iter().enumerate().fold(0u32, |n, (i, &b)| n | (b as u32) << (18 - 6 * i));
        out.extend_from_slice(&n.to_be_bytes()[1..c.len()]);
    }
    out
}

#[test]
fn the_page_draws_a_shape_sends_it_and_kills_robots_in_a_rectangle() {
    session("the_page_draws_a_shape_sends_it_and_kills_robots_in_a_rectangle", Executor::Sim);
}

/// The same under `swarm run` (realtime): the robot processes get the drawn
/// shape, and the page shows the control loop's latency.
#[test]
fn the_page_steers_a_run_of_robot_processes_too() {
    session("the_page_steers_a_run_of_robot_processes_too", Executor::Run);
}

#[derive(Clone, Copy, PartialEq)]
enum Executor {
    Sim,
    Run,
}

fn session(test: &str, executor: Executor) {
    let (_browser, devtools) = match chromium() {
        Ok(b) => b,
        Err(why) => {
            common::skip_without_tool(test, &format!("chromium not available ({why})"), "install chromium");
            return;
        }
    };
    // SWARM_SCREENSHOT keeps the sim's screenshot, SWARM_RUN_SCREENSHOT the run's.
    let keep = std::env::var(if executor == Executor::Run { "SWARM_RUN_SCREENSHOT" } else { "SWARM_SCREENSHOT" }).ok();
    let robots = if keep.is_some() { 40 } else { 16 };
    let s = match executor {
        Executor::Sim => Served::with_robots(robots, &["--duration", "120"]),
        Executor::Run => Served::run(robots, &["--duration", "120", "--mode", "realtime"]),
    };
    let mut cdp = Cdp::connect(&devtools);
    let page = format!("http://{}/#token={}", s.addr, s.token);
    let target = cdp.call("Target.createTarget", json!({ "url": page }));
    let attached = cdp.call("Target.attachToTarget", json!({ "targetId": target["targetId"], "flatten": true }));
    cdp.session = Some(attached["sessionId"].as_str().unwrap().to_string());
    cdp.call(
        "Emulation.setDeviceMetricsOverride",
        json!({ "width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": false }),
    );
    cdp.wait_for("document.readyState === 'complete' && frame !== null && box !== null && run !== null");

    // Draw a block with a notch in the 16x16 editor: rows 4..10, columns 3..12.
    let (gx, gy, gw, _) = cdp.rect("grid");
    let k = gw / 16.0;
    let cell = |x: usize, y: usize| (gx + (x as f64 + 0.5) * k, gy + (y as f64 + 0.5) * k);
    for y in 4..11 {
        let to = if y < 7 { 12 } else { 8 };
        cdp.drag(cell(3, y), cell(to, y), 3 * (to - 3));
    }
    let rows = cdp.eval("cells.map(r => r.map(b => b ? '#' : '.').join(''))");
    let black: usize = rows.as_array().unwrap().iter().map(|r| r.as_str().unwrap().matches('#').count()).sum();
    assert_eq!(black, 3 * 10 + 4 * 6, "the drag painted the cells: {rows}");
    let (bx, by, bw, bh) = cdp.rect("send-shape");
    cdp.mouse("mousePressed", bx + bw / 2.0, by + bh / 2.0);
    cdp.mouse("mouseReleased", bx + bw / 2.0, by + bh / 2.0);
    assert_eq!(s.wait_applied(1)[0]["action"], "shape");
    cdp.wait_for("frame.shapes === 2 && run.shapes.length === 2 && frame.shape.index === 1");

    // Kill the robots left of the swarm's middle: a rectangle drawn on the view.
    let before = cdp.eval("frame.robots.length").as_u64().unwrap();
    let (vx, vy, vw, vh) = cdp.rect("view");
    let r = cdp.eval(
        "(() => { const xs = frame.robots.map(r => toScreen([r[0], r[1]])); const k = view.getBoundingClientRect().width / view.width; \
         const px = xs.map(p => p[0]).sort((a, b) => a - b); return [px[0] * k, px[Math.floor(px.length / 2)] * k]; })()",
    );
    let (left, mid) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
    cdp.drag((vx + left - 20.0, vy + 5.0), (vx + mid - 2.0, vy + vh - 5.0), 10);
    assert!(mid < vw, "the swarm is on the view");
    let applied = s.wait_applied(2);
    assert_eq!(applied[1]["action"], "kill");
    cdp.wait_for(&format!("frame.robots.length < {before} && frame.tick > {}", applied[1]["tick"]));
    let after = cdp.eval("frame.robots.length").as_u64().unwrap();
    assert!(after <= before - 3, "robots in the rectangle were killed: {before} -> {after}");
    // 1.5 s of the run after the kill, for paths to show (and 6 s, for the
    // docs, for the swarm to re-form).
    let settle = applied[1]["time"].as_f64().unwrap() + if keep.is_some() { 6.0 } else { 1.5 };
    cdp.wait_for(&format!("frame.time > {settle}"));
    cdp.wait_for("document.getElementById('log').children.length === 2");
    if executor == Executor::Run {
        cdp.wait_for("frame.loop_us !== null && document.getElementById('loop').textContent.includes('/')");
    }

    let shot = cdp.call("Page.captureScreenshot", json!({ "format": "png" }));
    let png = base64(shot["data"].as_str().unwrap());
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(png.len() > 20_000, "a screenshot with something on it ({} bytes)", png.len());
    if let Some(path) = keep {
        std::fs::write(&path, &png).unwrap();
    }

    assert_eq!(http(&s.addr, "POST", "/api/action", Some(&s.token), r#"{"action": "stop"}"#).0, 202);
    let out = s.finish(Duration::from_secs(30));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let run = out.dir.path().join("run");
    let events = std::fs::read_to_string(run.join("events.csv")).unwrap();
    assert!(events.contains(",shape_start,"), "{events}");
    assert!(events.lines().any(|l| l.contains(",kill_start,") && l.contains("region")), "{events}");
    let live = std::fs::read_to_string(run.join("live-scenario.toml")).unwrap();
    assert!(live.contains("grid = [") && live.contains("select = \"region\""), "{live}");
    assert_eq!(out.summary["robots"].as_u64().unwrap(), after);
    if executor == Executor::Run {
        assert!(!events.contains("ignored"), "the robot processes took the drawn shape: {events}");
        assert_eq!(out.summary["processes_alive_at_end"], 0, "{}", out.summary);
        assert_eq!(out.summary["shm_objects_left"], 0, "{}", out.summary);
    }
}
