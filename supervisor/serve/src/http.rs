//! The HTTP side: the page, its API and the frame stream, on a current-thread
//! tokio runtime on the server's own thread.
//!
//! | route | what |
//! |---|---|
//! | `GET /`, `/app.js`, `/app.css` | the page (embedded; no token needed) |
//! | `GET /api/state` | the run, its shapes, the actions applied, counters (the connections' too) |
//! | `GET /api/events` | the actions applied, with the tick of each |
//! | `POST /api/action` | one action as a scenario event in JSON: 202, or 4xx/503 with `{"error": ...}` |
//! | `GET /api/frames` | WebSocket: one JSON frame per 1/30 s of simulated time |
//!
//! Every `/api` route needs the token: `Authorization: Bearer TOKEN`, or
//! `?token=TOKEN` (a browser's WebSocket cannot send headers); a request
//! that names the server by another name than its own (`Host`: its address
//! or a loopback name of its port, unless it listens on every address) or
//! comes from another site's page (`Origin`) gets 403 whatever it carries.
//! A request with more than one `Host` gets 400 on every route (which name
//! it meant is not for the server to guess).
//!
//! Connections go through [`Capped`]: at most [`MAX_CONNECTIONS`] at once
//! (more are closed at once), and an `accept` that fails is retried after a
//! wait on the runtime's timer, so a flood neither ends the server nor takes
//! its process's descriptors.

use crate::listener::{Capped, MAX_CONNECTIONS};
use crate::state::{Queued, Shared};
use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderMap, StatusCode, Uri, header};
use axum::middleware::{Next, from_fn_with_state};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::mpsc::TrySendError;
use tokio::sync::broadcast::error::RecvError;

/// Largest request body: a 128×128 drawing is about 17 KB.
const BODY_LIMIT: usize = 256 * 1024;

const INDEX: &str = include_str!("page/index.html");
const APP_JS: &str = include_str!("page/app.js");
const APP_CSS: &str = include_str!("page/app.css");

/// Runs the server until `stop` fires (or its sender is gone), then drops
/// every connection with the runtime. The runtime has a timer: the
/// listener waits on it after a failed accept.
pub fn serve(listener: std::net::TcpListener, shared: Arc<Shared>, stop: tokio::sync::oneshot::Receiver<()>) {
    let rt = match tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build() {
        Ok(rt) => rt,
        Err(e) => return eprintln!("error: the live server cannot start: {e}"),
    };
    let app = Router::new()
        .route("/", get(|| async { page(INDEX, "text/html; charset=utf-8") }))
        .route("/app.js", get(|| async { page(APP_JS, "text/javascript; charset=utf-8") }))
        .route("/app.css", get(|| async { page(APP_CSS, "text/css; charset=utf-8") }))
        .route("/api/state", get(state))
        .route("/api/events", get(events))
        .route("/api/action", axum::routing::post(action))
        .route("/api/frames", get(frames))
        .fallback(|| async {
            error(StatusCode::NOT_FOUND, "no such page: the API is /api/state, /api/events, /api/action, /api/frames")
        })
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(from_fn_with_state(shared.clone(), one_host))
        .with_state(shared.clone());
    rt.block_on(async move {
        let listener = match tokio::net::TcpListener::from_std(listener) {
            Ok(l) => Capped::new(l, MAX_CONNECTIONS, shared.connections.clone()),
            Err(e) => return eprintln!("error: the live server cannot listen: {e}"),
        };
        let server = tokio::spawn(async move { axum::serve(listener, app).await });
        let _ = stop.await;
        server.abort();
    });
}

fn page(body: &'static str, kind: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

fn json(status: StatusCode, body: String) -> Response {
    (status, [(header::CONTENT_TYPE, "application/json")], body).into_response()
}

fn error(status: StatusCode, msg: &str) -> Response {
    json(status, serde_json::json!({ "error": msg }).to_string())
}

/// A refused request: counted, and told why.
fn refuse(sh: &Shared, status: StatusCode, msg: &str) -> Response {
    sh.counters.rejected.fetch_add(1, Relaxed);
    error(status, msg)
}

/// Refuses (400) a request that names its host twice, on every route:
/// [`crate::gate::Gate::cross_site`] reads one `Host`, and which of two a request meant is
/// not for the server to guess.
async fn one_host(State(sh): State<Arc<Shared>>, request: Request, next: Next) -> Response {
    if request.headers().get_all(header::HOST).iter().nth(1).is_some() {
        return refuse(&sh, StatusCode::BAD_REQUEST, "a request names its host once: this one has two Host headers");
    }
    next.run(request).await
}

/// Refuses a cross-site request (403) or one without the token (401).
fn admit(sh: &Shared, headers: &HeaderMap, uri: &Uri) -> Option<Response> {
    if sh.gate.cross_site(headers, &[]) {
        return Some(refuse(
            sh,
            StatusCode::FORBIDDEN,
            "refused: a request from another site's page, or by a name that is not this server's (use the printed URL)",
        ));
    }
    (!sh.gate.authorised(headers, uri)).then(|| refuse(sh, StatusCode::UNAUTHORIZED, NO_TOKEN))
}

const NO_TOKEN: &str = "this needs the run's token (the one in the URL swarm printed): Authorization: Bearer TOKEN";

async fn state(State(sh): State<Arc<Shared>>, headers: HeaderMap, uri: Uri) -> Response {
    if let Some(no) = admit(&sh, &headers, &uri) {
        return no;
    }
    let status = sh.status().clone();
    let (c, conn) = (&sh.counters, &sh.connections);
    let body = serde_json::json!({
        "run": status,
        "accepted": c.accepted.load(Relaxed),
        "rejected": c.rejected.load(Relaxed),
        "frames_sent": c.frames_sent.load(Relaxed),
        "frames_lost": c.frames_lost.load(Relaxed),
        "connections": {
            "open": conn.open.load(Relaxed),
            "cap": MAX_CONNECTIONS,
            "refused": conn.refused.load(Relaxed),
            "accept_errors": conn.accept_errors.load(Relaxed),
        },
    });
    json(StatusCode::OK, body.to_string())
}

async fn events(State(sh): State<Arc<Shared>>, headers: HeaderMap, uri: Uri) -> Response {
    if let Some(no) = admit(&sh, &headers, &uri) {
        return no;
    }
    let applied = sh.status().applied.clone();
    json(StatusCode::OK, serde_json::json!({ "applied": applied }).to_string())
}

async fn action(
    State(sh): State<Arc<Shared>>,
    headers: HeaderMap,
    uri: Uri,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    if let Some(no) = admit(&sh, &headers, &uri) {
        return no;
    }
    let body = match body {
        Ok(b) => b,
        Err(e) => {
            return refuse(&sh, e.status(), &format!("{} (an action is at most {BODY_LIMIT} bytes)", e.body_text()));
        }
    };
    if sh.status().ended {
        return refuse(&sh, StatusCode::CONFLICT, "the run has ended");
    }
    let mut checker = sh.checker();
    let event = match checker.check(&body) {
        Ok(e) => e,
        Err(e) => return refuse(&sh, StatusCode::BAD_REQUEST, &e.to_string()),
    };
    let name = event.action.name();
    let id = sh.counters.accepted.load(Relaxed) + 1;
    match sh.control.try_send(Queued { id, event }) {
        Ok(()) => {
            sh.counters.accepted.store(id, Relaxed);
            json(StatusCode::ACCEPTED, serde_json::json!({ "id": id, "action": name }).to_string())
        }
        Err(e) => {
            checker.forget_last();
            match e {
                TrySendError::Full(_) => refuse(
                    &sh,
                    StatusCode::SERVICE_UNAVAILABLE,
                    "too many actions waiting for the next tick: try again",
                ),
                TrySendError::Disconnected(_) => refuse(&sh, StatusCode::CONFLICT, "the run has ended"),
            }
        }
    }
}

async fn frames(State(sh): State<Arc<Shared>>, headers: HeaderMap, uri: Uri, ws: WebSocketUpgrade) -> Response {
    if let Some(no) = admit(&sh, &headers, &uri) {
        return no;
    }
    let rx = sh.frames.subscribe();
    ws.on_upgrade(move |socket| stream(socket, rx, sh))
}

/// Sends frames to one client until either side is gone; a client that
/// falls behind the queue skips to the newest, and the frames it missed are
/// counted.
async fn stream(
    mut socket: WebSocket,
    mut rx: tokio::sync::broadcast::Receiver<axum::extract::ws::Utf8Bytes>,
    sh: Arc<Shared>,
) {
    loop {
        match rx.recv().await {
            Ok(frame) => {
                if socket.send(Message::Text(frame)).await.is_err() {
                    break;
                }
            }
            Err(RecvError::Lagged(n)) => {
                sh.counters.frames_lost.fetch_add(n, Relaxed);
            }
            Err(RecvError::Closed) => break,
        }
    }
}
