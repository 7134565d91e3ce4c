//! The server's listener: at most [`MAX_CONNECTIONS`] connections at once,
//! and `accept` errors waited out, never fatal.
//!
//! A local process can open connections before it shows any token, so the
//! server cannot tell a flood from the page until it reads a request. It
//! therefore caps what it holds: a connection over the cap is accepted and
//! closed at once (told 503 if its socket takes the bytes), and the ones it
//! holds, the page's frame stream among them, go on. A failed `accept` that
//! says the process or the system is out of something (descriptors, memory)
//! is retried after a wait that doubles from [`FIRST_WAIT`] to
//! [`LONGEST_WAIT`] while the failures go on, on the runtime's timer: a
//! sleep, never a spin. One the peer caused (it left before the accept) is
//! passed over at once.

use axum::serve::Listener;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// Connections the server holds at once: a browser's tabs many times over
/// (each page keeps a frame stream and a few requests open). Past it a
/// connection is closed at once.
pub const MAX_CONNECTIONS: usize = 256;

/// The most descriptors the server holds at once: a connection each, the
/// listener, the runtime's poll and wake-up descriptors, the one a refused
/// connection holds for a moment, and room to spare. Under `swarm run`
/// physics is given these on top of its robots' (it runs the server).
pub const DESCRIPTORS: u64 = MAX_CONNECTIONS as u64 + 16;

/// The first wait after a failed accept.
pub const FIRST_WAIT: Duration = Duration::from_millis(10);
/// The longest: the server answers again at most this long after
/// descriptors are free.
pub const LONGEST_WAIT: Duration = Duration::from_secs(1);

/// What the page's status shows of the server's connections.
#[derive(Debug, Default)]
pub struct Connections {
    /// Held now.
    pub open: AtomicUsize,
    /// Closed at once: the server held [`MAX_CONNECTIONS`].
    pub refused: AtomicU64,
    /// Failed `accept` calls (descriptors or memory exhausted, a peer that
    /// left before it was accepted, ...).
    pub accept_errors: AtomicU64,
}

/// What to do after a failed accept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Retry {
    /// The peer's doing (the connection went before it was accepted): the
    /// next one may be fine.
    Now,
    /// The process or the system is short of something, or the error is
    /// unknown: wait for it to pass (retrying at once would spin).
    Later,
}

impl Retry {
    pub fn after(e: &io::Error) -> Retry {
        use io::ErrorKind::*;
        match e.kind() {
            ConnectionAborted | ConnectionReset | ConnectionRefused | Interrupted | NetworkDown
            | NetworkUnreachable | HostUnreachable => Retry::Now,
            _ => Retry::Later,
        }
    }
}

/// The wait after each of a run of failed accepts: [`FIRST_WAIT`], doubled
/// each time up to [`LONGEST_WAIT`], from the start again after an accept.
#[derive(Debug)]
pub struct Backoff {
    next: Duration,
}

impl Default for Backoff {
    fn default() -> Backoff {
        Backoff { next: FIRST_WAIT }
    }
}

impl Backoff {
    pub fn wait(&mut self) -> Duration {
        let now = self.next;
        self.next = (now * 2).min(LONGEST_WAIT);
        now
    }

    pub fn reset(&mut self) {
        self.next = FIRST_WAIT;
    }
}

/// Where connections come from: a TCP listener, or a test's script.
pub trait Source: Send + 'static {
    type Io: AsyncRead + AsyncWrite + Unpin + Send + 'static;

    fn accept(&mut self) -> impl Future<Output = io::Result<(Self::Io, SocketAddr)>> + Send;

    fn local_addr(&self) -> io::Result<SocketAddr>;

    /// Closes a connection the server will not hold, after telling it why
    /// if it can do so without waiting.
    fn turn_away(io: Self::Io);
}

/// What a refused connection is told (if its socket takes it at once).
pub const TURNED_AWAY: &[u8] = b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n\
Content-Length: 81\r\nConnection: close\r\n\r\n\
{\"error\": \"the live server holds as many connections as it may: try again later\"}";

impl Source for tokio::net::TcpListener {
    type Io = tokio::net::TcpStream;

    async fn accept(&mut self) -> io::Result<(Self::Io, SocketAddr)> {
        tokio::net::TcpListener::accept(self).await
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        tokio::net::TcpListener::local_addr(self)
    }

    fn turn_away(io: Self::Io) {
        use std::io::Write;
        // As a std stream it is still non-blocking: the write takes what
        // the socket's buffer takes (all of it, on a fresh connection), or
        // nothing.
        if let Ok(s) = io.into_std() {
            let _ = (&s).write(TURNED_AWAY);
        }
    }
}

/// axum's listener for the server: [`Source`]'s connections, at most `cap`
/// at once, with accept errors waited out.
pub struct Capped<S> {
    source: S,
    cap: usize,
    backoff: Backoff,
    counts: Arc<Connections>,
}

impl<S: Source> Capped<S> {
    pub fn new(source: S, cap: usize, counts: Arc<Connections>) -> Capped<S> {
        Capped { source, cap, backoff: Backoff::default(), counts }
    }

    /// A slot for one more connection, if fewer than `cap` are held. Only
    /// the accept loop adds, so a load then an add cannot overshoot.
    fn slot(&self) -> Option<Slot> {
        if self.counts.open.load(Relaxed) >= self.cap {
            return None;
        }
        self.counts.open.fetch_add(1, Relaxed);
        Some(Slot(self.counts.clone()))
    }
}

impl<S: Source> Listener for Capped<S> {
    type Io = Held<S::Io>;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, SocketAddr) {
        loop {
            match self.source.accept().await {
                Ok((io, addr)) => {
                    self.backoff.reset();
                    match self.slot() {
                        Some(slot) => return (Held { io, _slot: slot }, addr),
                        None => {
                            self.counts.refused.fetch_add(1, Relaxed);
                            S::turn_away(io);
                        }
                    }
                }
                Err(e) => {
                    self.counts.accept_errors.fetch_add(1, Relaxed);
                    if Retry::after(&e) == Retry::Later {
                        tokio::time::sleep(self.backoff.wait()).await;
                    }
                }
            }
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.source.local_addr()
    }
}

/// One held connection's place under the cap, given back when it drops.
struct Slot(Arc<Connections>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.open.fetch_sub(1, Relaxed);
    }
}

/// A held connection: its slot goes when the connection does (a WebSocket
/// keeps it as long as it streams).
pub struct Held<Io> {
    io: Io,
    _slot: Slot,
}

impl<Io: AsyncRead + Unpin> AsyncRead for Held<Io> {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_read(cx, buf)
    }
}

impl<Io: AsyncWrite + Unpin> AsyncWrite for Held<Io> {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().io).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().io).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;
    use tokio::io::{AsyncReadExt, DuplexStream};

    /// Accept results in order, then nothing (an accept that never ends).
    enum Step {
        Conn(io::Result<DuplexStream>),
        /// The next accept waits for this.
        Until(tokio::sync::oneshot::Receiver<()>),
    }

    struct Script(VecDeque<Step>);

    impl Source for Script {
        type Io = DuplexStream;

        async fn accept(&mut self) -> io::Result<(DuplexStream, SocketAddr)> {
            loop {
                match self.0.pop_front() {
                    Some(Step::Conn(r)) => return r.map(|io| (io, "127.0.0.1:9".parse().unwrap())),
                    Some(Step::Until(rx)) => rx.await.unwrap(),
                    None => std::future::pending().await,
                }
            }
        }

        fn local_addr(&self) -> io::Result<SocketAddr> {
            Ok("127.0.0.1:8".parse().unwrap())
        }

        fn turn_away(mut io: DuplexStream) {
            let mut cx = Context::from_waker(std::task::Waker::noop());
            let _ = Pin::new(&mut io).poll_write(&mut cx, TURNED_AWAY);
        }
    }

    fn script(steps: impl IntoIterator<Item = Step>) -> Script {
        Script(steps.into_iter().collect())
    }

    const EMFILE: i32 = 24;
    const ENFILE: i32 = 23;
    const ENOBUFS: i32 = 105;

    fn os(code: i32) -> Step {
        Step::Conn(Err(io::Error::from_raw_os_error(code)))
    }

    fn kind(kind: io::ErrorKind) -> Step {
        Step::Conn(Err(io::Error::from(kind)))
    }

    /// A connection and the client's end of it.
    fn pair() -> (Step, DuplexStream) {
        let (client, server) = tokio::io::duplex(1024);
        (Step::Conn(Ok(server)), client)
    }

    /// Runs `f` on a current-thread runtime whose clock is paused: a sleep
    /// advances it at once, by exactly the sleep, so the waits are read off
    /// it without a wall clock.
    fn paused<T>(f: impl Future<Output = T>) -> T {
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().start_paused(true).build().unwrap();
        rt.block_on(f)
    }

    #[test]
    fn descriptor_and_memory_shortages_wait_and_a_departed_peer_does_not() {
        for code in [EMFILE, ENFILE, ENOBUFS] {
            assert_eq!(Retry::after(&io::Error::from_raw_os_error(code)), Retry::Later, "errno {code}");
        }
        assert_eq!(Retry::after(&io::Error::from(io::ErrorKind::OutOfMemory)), Retry::Later);
        assert_eq!(Retry::after(&io::Error::other("unknown")), Retry::Later, "unknown: wait");
        for k in [io::ErrorKind::ConnectionAborted, io::ErrorKind::ConnectionReset, io::ErrorKind::Interrupted] {
            assert_eq!(Retry::after(&io::Error::from(k)), Retry::Now, "{k:?}");
        }
    }

    #[test]
    fn the_wait_doubles_up_to_its_longest_and_starts_again_after_an_accept() {
        let mut b = Backoff::default();
        let waits: Vec<u64> = (0..10).map(|_| b.wait().as_millis() as u64).collect();
        assert_eq!(waits, [10, 20, 40, 80, 160, 320, 640, 1000, 1000, 1000]);
        b.reset();
        assert_eq!(b.wait(), FIRST_WAIT);
    }

    #[test]
    fn a_refusal_is_a_whole_503_with_a_json_reason() {
        let text = std::str::from_utf8(TURNED_AWAY).unwrap();
        let (head, body) = text.split_once("\r\n\r\n").unwrap();
        assert!(head.starts_with("HTTP/1.1 503 "), "{head}");
        assert!(head.contains(&format!("\r\nContent-Length: {}\r\n", body.len())), "{head}");
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert!(v["error"].as_str().unwrap().contains("connections"), "{body}");
    }

    #[test]
    fn accept_errors_are_waited_out_and_the_connection_after_them_is_served() {
        let counts = Arc::new(Connections::default());
        let (ok, _client) = pair();
        let (ok2, _client2) = pair();
        let steps = [os(EMFILE), os(EMFILE), os(ENFILE), ok, os(EMFILE), ok2];
        let mut l = Capped::new(script(steps), 8, counts.clone());
        paused(async {
            let start = tokio::time::Instant::now();
            let _first = l.accept().await;
            assert_eq!(start.elapsed(), Duration::from_millis(10 + 20 + 40), "waited, doubling");
            let _second = l.accept().await;
            assert_eq!(start.elapsed(), Duration::from_millis(70 + 10), "from the first wait again after an accept");
            assert_eq!(counts.open.load(Relaxed), 2);
        });
        assert_eq!(counts.accept_errors.load(Relaxed), 4);
    }

    #[test]
    fn a_peer_gone_before_its_accept_is_passed_over_without_a_wait() {
        let counts = Arc::new(Connections::default());
        let (ok, _client) = pair();
        let steps = [kind(io::ErrorKind::ConnectionAborted), kind(io::ErrorKind::ConnectionReset), ok];
        let mut l = Capped::new(script(steps), 8, counts.clone());
        paused(async {
            let start = tokio::time::Instant::now();
            let _held = l.accept().await;
            assert_eq!(start.elapsed(), Duration::ZERO);
        });
        assert_eq!(counts.accept_errors.load(Relaxed), 2);
    }

    #[test]
    fn connections_over_the_cap_are_told_503_and_closed_until_a_held_one_ends() {
        let counts = Arc::new(Connections::default());
        let (mut steps, mut clients): (Vec<_>, Vec<_>) = (0..5).map(|_| pair()).unzip();
        let (ended, first_ended) = tokio::sync::oneshot::channel();
        steps.insert(4, Step::Until(first_ended));
        let mut l = Capped::new(script(steps), 2, counts.clone());
        paused(async {
            let first = l.accept().await;
            let _second = l.accept().await;
            assert_eq!(counts.open.load(Relaxed), 2);
            let refused: Vec<DuplexStream> = clients.drain(2..4).collect();
            let (held_clients, counts) = (clients, counts.clone());
            // The third and fourth come while two are held; the fifth
            // once the first has ended.
            let check = tokio::spawn(async move {
                for mut r in refused {
                    let mut answer = Vec::new();
                    r.read_to_end(&mut answer).await.unwrap();
                    assert_eq!(answer, TURNED_AWAY, "told why, then closed");
                }
                assert_eq!(counts.refused.load(Relaxed), 2);
                drop(first);
                ended.send(()).unwrap();
                held_clients
            });
            let _fifth = l.accept().await;
            check.await.unwrap();
        });
        assert_eq!(counts.refused.load(Relaxed), 2);
        assert_eq!(counts.open.load(Relaxed), 0, "every slot given back with its connection");
    }
}
