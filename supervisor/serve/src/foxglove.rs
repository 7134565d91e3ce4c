//! `--foxglove [ADDR]`: the run, live, for the Foxglove app, over the
//! Foxglove WebSocket protocol (the `foxglove.websocket.v1` spec; the SDK's
//! own servers call the same protocol `foxglove.sdk.v1`, and either name is
//! accepted).
//!
//! The messages are the Foxglove SDK's (`foxglove::messages`, protobuf, the
//! SDK's schemas), built by the same code as `swarm export --mcap`
//! ([`swarm_output::foxglove::scene`]) from the same recorded frame:
//!
//! | channel | schema | when |
//! |---|---|---|
//! | `/robots` | `foxglove.SceneUpdate` | every 1/30 s of simulated time; frozen and inert robots drawn apart |
//! | `/shape` | `foxglove.SceneUpdate` | with each `/robots` |
//! | `/latency` | `swarm.Latency` (JSON) | `swarm run` only: every tick, the control loop's latency of the robots that answered it |
//!
//! The SDK's own WebSocket server is not used: it cannot refuse a
//! connection (no token, no `Origin` check). This server speaks the part of
//! the protocol a viewer needs (`serverInfo`, `advertise`, `subscribe`,
//! `unsubscribe`, binary `messageData`, `status`) on axum, behind the live
//! page's rules ([`Gate`]): the printed token (`?token=` in the URL), the
//! server's own names in `Host`, and an `Origin` that is absent, this
//! server, or Foxglove's web app ([`FOXGLOVE_APP`]). At most
//! [`MAX_CONNECTIONS`] at once.
//!
//! The tick never waits for a viewer: frames go through a bounded broadcast
//! queue, and a client that falls behind loses the oldest (counted).

use crate::gate::Gate;
use crate::listener::{Capped, Connections, MAX_CONNECTIONS};
use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Request, State};
use axum::http::{HeaderMap, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use base64::Engine;
use foxglove::Encode;
use foxglove::messages::SceneUpdate;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use swarm_experiment::config::Experiment;
use swarm_experiment::drive::{Hook, Shown};
use swarm_experiment::scenario::{Action, Event};
use swarm_output::foxglove::{ROBOTS, SHAPE, nanos, scene};
use swarm_output::rundir::frame_of;
use swarm_shape::gray::GrayShape;
use tokio::sync::broadcast::error::RecvError;

/// The subprotocols accepted: the spec's name, and the SDK's.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];
/// The Foxglove web app's origin, admitted beside this server's own.
pub const FOXGLOVE_APP: &str = "https://app.foxglove.dev";
/// The latency channel (`swarm run`).
pub const LATENCY: &str = "/latency";
/// Its schema's name.
pub const LATENCY_SCHEMA_NAME: &str = "swarm.Latency";
/// Foxglove's usual port, taken when `--foxglove` names no address.
pub const DEFAULT_PORT: u16 = 8765;

/// `/latency`'s JSON Schema.
pub const LATENCY_SCHEMA: &str = concat!(
    r#"{"title":"swarm.Latency","description":"One tick of swarm run: the control loop's latency (sense out to command in) over the robots that answered","type":"object","properties":{"#,
    r#""tick":{"type":"integer"},"time_s":{"type":"number"},"robots":{"type":"integer"},"#,
    r#""p50_us":{"type":"number"},"p99_us":{"type":"number"},"max_us":{"type":"number"}},"#,
    r#""required":["tick","time_s","robots","p50_us","p99_us","max_us"]}"#
);

/// Frames per second of simulated time on `/robots` and `/shape`, at most.
const FPS: f64 = 30.0;
/// Messages in flight per client: past that it loses the oldest.
const QUEUE: usize = 64;
/// Subscriptions one client may hold.
const SUBSCRIPTIONS: usize = 64;
/// Largest message a client may send (a subscribe is a few dozen bytes).
const CLIENT_MESSAGE: usize = 64 * 1024;

/// How to serve.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub addr: SocketAddr,
    /// Sleep so simulated time keeps to wall time.
    pub paced: bool,
    /// Offer `/latency` (`swarm run`: a loop to time).
    pub latency: bool,
}

/// A channel as advertised.
#[derive(Clone, Debug, Serialize)]
#[serde(rename_all = "camelCase")]
struct Channel {
    id: u32,
    topic: &'static str,
    encoding: String,
    schema_name: String,
    /// A protobuf schema base64-encoded, a JSON Schema as text.
    schema: String,
    schema_encoding: String,
}

const ROBOTS_ID: u32 = 1;
const SHAPE_ID: u32 = 2;
const LATENCY_ID: u32 = 3;

fn channels(latency: bool) -> Vec<Channel> {
    let schema = SceneUpdate::get_schema().expect("the SDK's SceneUpdate has a schema");
    let scene = |id, topic| Channel {
        id,
        topic,
        encoding: SceneUpdate::get_message_encoding(),
        schema_name: schema.name.clone(),
        schema: base64::engine::general_purpose::STANDARD.encode(&schema.data),
        schema_encoding: schema.encoding.clone(),
    };
    let mut all = vec![scene(ROBOTS_ID, ROBOTS), scene(SHAPE_ID, SHAPE)];
    if latency {
        all.push(Channel {
            id: LATENCY_ID,
            topic: LATENCY,
            encoding: "json".into(),
            schema_name: LATENCY_SCHEMA_NAME.into(),
            schema: LATENCY_SCHEMA.into(),
            schema_encoding: "jsonschema".into(),
        });
    }
    all
}

/// One message for every client subscribed to its channel.
#[derive(Clone, Debug)]
struct Published {
    channel: u32,
    /// Simulated time, ns.
    time: u64,
    data: Arc<[u8]>,
}

/// What the server's and the tick's sides share.
struct Shared {
    gate: Gate,
    channels: Vec<Channel>,
    messages: tokio::sync::broadcast::Sender<Published>,
    connections: Arc<Connections>,
    counters: Counters,
}

/// What the server counted.
#[derive(Default)]
pub struct Counters {
    pub sent: AtomicU64,
    /// Messages a slow client did not get.
    pub lost: AtomicU64,
    /// Connections refused: by their name, page or token, or their subprotocol.
    pub refused: AtomicU64,
}

/// `/latency`'s message.
#[derive(Debug, Serialize)]
struct LatencyRow {
    tick: u64,
    time_s: f64,
    robots: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

/// The server's thread; [`Server::stop`] ends it.
pub struct Server {
    addr: SocketAddr,
    token: String,
    shared: Arc<Shared>,
    thread: crate::ServerThread,
}

/// The loop's [`Hook`] under `--foxglove`: paces the run, publishes frames.
pub struct Viewer {
    shared: Arc<Shared>,
    pacer: crate::Pacer,
    latency: bool,
    every: u64,
    r_body: f64,
    exp: Experiment,
    stop: Option<Arc<AtomicBool>>,
    stopping: bool,
}

/// Binds `opts.addr` and starts the server on its own thread; hands back
/// the tick's side ([`Viewer`]). Fails if the address cannot be bound.
pub fn start(exp: &Experiment, opts: &Options) -> Result<(Server, Viewer), crate::StartError> {
    use crate::StartError;
    let listen = |addr: SocketAddr| move |source| StartError::Listen { addr, source };
    let listener = std::net::TcpListener::bind(opts.addr).map_err(listen(opts.addr))?;
    let addr = listener.local_addr().map_err(listen(opts.addr))?;
    listener.set_nonblocking(true).map_err(listen(addr))?;
    let token = crate::state::token()?;
    let (messages, _) = tokio::sync::broadcast::channel(QUEUE);
    let shared = Arc::new(Shared {
        gate: Gate::new(token.clone(), addr),
        channels: channels(opts.latency),
        messages,
        connections: Arc::default(),
        counters: Counters::default(),
    });
    let viewer = Viewer {
        shared: shared.clone(),
        pacer: crate::Pacer::new(opts.paced),
        latency: opts.latency,
        every: ((1.0 / FPS / exp.run.dt).round() as u64).max(1),
        r_body: exp.robot.r_body,
        exp: exp.clone(),
        stop: None,
        stopping: false,
    };
    let on_thread = shared.clone();
    let thread = crate::ServerThread::spawn("foxglove", move |stopped| serve(listener, on_thread, stopped))?;
    Ok((Server { addr, token, shared, thread }, viewer))
}

impl Server {
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The address to give the Foxglove app ("Open connection", Foxglove
    /// WebSocket), with the token in its query.
    pub fn url(&self) -> String {
        format!("ws://{}/?token={}", self.addr, self.token)
    }

    /// (messages sent, messages a slow client lost, connections refused).
    pub fn counters(&self) -> (u64, u64, u64) {
        let c = &self.shared.counters;
        (c.sent.load(Relaxed), c.lost.load(Relaxed), c.refused.load(Relaxed))
    }

    /// Ends the server: open connections are dropped, the thread joined.
    pub fn stop(self) {
        drop(self.thread);
    }
}

fn serve(listener: std::net::TcpListener, shared: Arc<Shared>, stop: tokio::sync::oneshot::Receiver<()>) {
    let rt = match tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build() {
        Ok(rt) => rt,
        Err(e) => return eprintln!("error: the Foxglove server cannot start: {e}"),
    };
    let app = Router::new().route("/", get(connect)).with_state(shared.clone());
    rt.block_on(async move {
        let listener = match tokio::net::TcpListener::from_std(listener) {
            Ok(l) => Capped::new(l, MAX_CONNECTIONS, shared.connections.clone()),
            Err(e) => return eprintln!("error: the Foxglove server cannot listen: {e}"),
        };
        let server = tokio::spawn(async move { axum::serve(listener, app).await });
        let _ = stop.await;
        server.abort();
    });
}

fn refuse(sh: &Shared, status: StatusCode, msg: &str) -> Response {
    sh.counters.refused.fetch_add(1, Relaxed);
    (status, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], format!("{msg}\n")).into_response()
}

/// Why a connection is refused, if it is.
fn refusal(sh: &Shared, headers: &HeaderMap, uri: &Uri) -> Option<(StatusCode, &'static str)> {
    if headers.get_all(header::HOST).iter().nth(1).is_some() {
        return Some((StatusCode::BAD_REQUEST, "a request names its host once: this one has two Host headers"));
    }
    if sh.gate.cross_site(headers, &[FOXGLOVE_APP]) {
        return Some((
            StatusCode::FORBIDDEN,
            "refused: a page of another site, or a name that is not this server's (use the printed URL)",
        ));
    }
    if !sh.gate.authorised(headers, uri) {
        return Some((StatusCode::UNAUTHORIZED, "this needs the run's token: the ?token= of the URL swarm printed"));
    }
    None
}

async fn connect(State(sh): State<Arc<Shared>>, request: Request) -> Response {
    let (mut parts, _) = request.into_parts();
    if let Some((status, msg)) = refusal(&sh, &parts.headers, &parts.uri) {
        return refuse(&sh, status, msg);
    }
    let ws = match WebSocketUpgrade::from_request_parts(&mut parts, &()).await {
        Ok(ws) => ws.protocols(SUBPROTOCOLS).max_message_size(CLIENT_MESSAGE),
        Err(e) => return refuse(&sh, e.status(), "this is a Foxglove WebSocket server: open it in the Foxglove app"),
    };
    if ws.selected_protocol().is_none() {
        return refuse(
            &sh,
            StatusCode::BAD_REQUEST,
            "offer the subprotocol foxglove.websocket.v1 (or foxglove.sdk.v1)",
        );
    }
    let rx = sh.messages.subscribe();
    ws.on_upgrade(move |socket| session(socket, rx, sh))
}

use axum::extract::FromRequestParts;

/// What a client may send.
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

fn status(level: u8, message: &str) -> Message {
    let body = serde_json::json!({ "op": "status", "level": level, "message": message });
    Message::Text(body.to_string().into())
}

/// A client's subscriptions: subscription id -> channel id.
#[derive(Default)]
struct Subscriptions(HashMap<u32, u32>);

impl Subscriptions {
    /// Applies a client's text message; what to tell it, if anything.
    fn apply(&mut self, text: &str, channels: &[Channel]) -> Option<Message> {
        let op = match serde_json::from_str::<ClientOp>(text) {
            Ok(op) => op,
            Err(e) => return Some(status(1, &format!("ignored: this server takes subscribe and unsubscribe ({e})"))),
        };
        match op {
            ClientOp::Subscribe { subscriptions } => {
                for s in subscriptions {
                    if !channels.iter().any(|c| c.id == s.channel_id) {
                        return Some(status(2, &format!("no channel {}", s.channel_id)));
                    }
                    if self.0.len() >= SUBSCRIPTIONS && !self.0.contains_key(&s.id) {
                        return Some(status(2, &format!("at most {SUBSCRIPTIONS} subscriptions")));
                    }
                    self.0.insert(s.id, s.channel_id);
                }
            }
            ClientOp::Unsubscribe { subscription_ids } => {
                for id in subscription_ids {
                    self.0.remove(&id);
                }
            }
        }
        None
    }
}

/// `messageData`: opcode 1, the subscription, the time, the message.
fn message_data(subscription: u32, m: &Published) -> Message {
    let mut b = Vec::with_capacity(13 + m.data.len());
    b.push(1);
    b.extend_from_slice(&subscription.to_le_bytes());
    b.extend_from_slice(&m.time.to_le_bytes());
    b.extend_from_slice(&m.data);
    Message::Binary(b.into())
}

/// One client: the server's info and channels, then its subscriptions'
/// messages until either side is gone.
async fn session(mut socket: WebSocket, mut rx: tokio::sync::broadcast::Receiver<Published>, sh: Arc<Shared>) {
    let info = serde_json::json!({
        "op": "serverInfo",
        "name": "swarm",
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": sh.gate.token.get(..8).unwrap_or_default(),
    });
    let advertise = serde_json::json!({ "op": "advertise", "channels": sh.channels });
    for m in [info, advertise] {
        if socket.send(Message::Text(m.to_string().into())).await.is_err() {
            return;
        }
    }
    let mut subs = Subscriptions::default();
    loop {
        tokio::select! {
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    if let Some(reply) = subs.apply(&text, &sh.channels)
                        && socket.send(reply).await.is_err()
                    {
                        return;
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    if socket.send(status(1, "ignored: this server takes no client data")).await.is_err() {
                        return;
                    }
                }
                Some(Ok(_)) => {}
                Some(Err(_)) | None => return,
            },
            m = rx.recv() => match m {
                Ok(m) => {
                    for (&id, _) in subs.0.iter().filter(|(_, c)| **c == m.channel) {
                        if socket.send(message_data(id, &m)).await.is_err() {
                            return;
                        }
                        sh.counters.sent.fetch_add(1, Relaxed);
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    sh.counters.lost.fetch_add(n, Relaxed);
                }
                Err(RecvError::Closed) => return,
            },
        }
    }
}

impl Viewer {
    /// Ends the run at the next boundary once `flag` is set (SIGINT).
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    /// Queues `data` on `channel`; never waits (a full queue drops the
    /// oldest message for a lagging client).
    fn publish(&self, channel: u32, time: f64, data: Vec<u8>) {
        let _ = self.shared.messages.send(Published { channel, time: nanos(time), data: data.into() });
    }

    fn scene(&self, update: &SceneUpdate) -> Vec<u8> {
        let mut buf = Vec::with_capacity(update.encoded_len().unwrap_or(4096));
        // Into a Vec, protobuf encoding cannot run out of room.
        let _ = update.encode(&mut buf);
        buf
    }

    fn frames(&self, shown: &Shown<'_>, shapes: &[GrayShape]) {
        let seen = shown.seen;
        let frozen: Vec<bool> = shown.frozen.iter().map(|&f| f > 0).collect();
        let frame = frame_of(seen.tick, seen.time, seen.world, seen.broadcasts, seen.target, seen.reference, &frozen);
        self.publish(ROBOTS_ID, seen.time, self.scene(&scene::robots(&frame, self.r_body)));
        self.publish(SHAPE_ID, seen.time, self.scene(&scene::shape(&self.exp, shapes, &frame)));
    }
}

impl Hook for Viewer {
    fn boundary(&mut self, _tick: u64, time: f64) -> Vec<Event> {
        self.pacer.pace(time);
        if !self.stopping && self.stop.as_ref().is_some_and(|f| f.load(Relaxed)) {
            self.stopping = true;
            return vec![Event::at(time, Action::Stop)];
        }
        Vec::new()
    }

    fn shown(&mut self, shown: Shown<'_>) {
        let seen = shown.seen;
        // Drained every tick, watched or not, so each row is one tick's.
        let loop_us = if self.latency { (shown.loop_us)() } else { None };
        if self.shared.messages.receiver_count() == 0 {
            return;
        }
        if let Some(h) = loop_us {
            let row = LatencyRow {
                tick: seen.tick,
                time_s: seen.time,
                robots: h.count,
                p50_us: h.p50,
                p99_us: h.p99,
                max_us: h.max,
            };
            let json = serde_json::to_vec(&row).expect("a latency row serialises");
            self.publish(LATENCY_ID, seen.time, json);
        }
        if seen.tick.is_multiple_of(self.every) || seen.last {
            self.frames(&shown, seen.shapes);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subscriptions_follow_subscribe_and_unsubscribe() {
        let chans = channels(true);
        let mut subs = Subscriptions::default();
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1},{"id":8,"channelId":3}]}"#;
        assert!(subs.apply(sub, &chans).is_none());
        assert_eq!(subs.0.get(&7), Some(&1));
        assert_eq!(subs.0.get(&8), Some(&3));
        assert!(subs.apply(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#, &chans).is_none());
        assert!(!subs.0.contains_key(&7));
        // No such channel, an op it does not take, not JSON: told, nothing changed.
        for bad in [r#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":4}]}"#, r#"{"op":"advertise"}"#, "{"] {
            assert!(subs.apply(bad, &chans).is_some(), "{bad}");
        }
        assert_eq!(subs.0.len(), 1);
        // Without `swarm run`'s loop there is no latency channel.
        assert!(
            subs.apply(r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":3}]}"#, &channels(false)).is_some()
        );
    }

    #[test]
    fn a_message_is_framed_as_the_protocol_says() {
        let m = Published { channel: 1, time: 0x0102_0304_0506_0708, data: Arc::from(&b"abc"[..]) };
        let Message::Binary(b) = message_data(0x0a0b_0c0d, &m) else { panic!("binary") };
        assert_eq!(&b[..], &[1, 0x0d, 0x0c, 0x0b, 0x0a, 8, 7, 6, 5, 4, 3, 2, 1, b'a', b'b', b'c']);
    }

    #[test]
    fn the_latency_schema_is_json_titled_by_its_name() {
        let v: serde_json::Value = serde_json::from_str(LATENCY_SCHEMA).unwrap();
        assert_eq!(v["title"], LATENCY_SCHEMA_NAME);
        let row = LatencyRow { tick: 1, time_s: 0.01, robots: 3, p50_us: 1.0, p99_us: 2.0, max_us: 3.0 };
        let row = serde_json::to_value(&row).unwrap();
        for k in v["required"].as_array().unwrap() {
            assert!(row.get(k.as_str().unwrap()).is_some(), "{k}");
        }
    }
}
