//! The dashboard's HTTP routes on the edge's `--http` listener (beside
//! `/metrics`):
//!
//! | route | what |
//! |---|---|
//! | `GET /` | the page (HTML, script and style embedded in the binary: nothing is fetched from elsewhere, so it works on an air-gapped edge) |
//! | `GET /api/state` | the [`super::State`] document, JSON |
//! | `GET /api/events` | the same document pushed as server-sent events (`event: state`), once a second |
//! | `POST /api/mission` | an operator command ([`OperatorCommand`], JSON), with `Authorization: Bearer TOKEN` |
//!
//! Read-only by default: a write needs the token of `http_token_file`
//! (401 without it or with a wrong one, 403 when no token is configured),
//! and goes to the same queue as the control socket's commands. A request
//! body is bounded ([`MAX_BODY`], 413 beyond); a body that is not a command
//! is a 400 that names what is wrong; at most [`MAX_STREAMS`] event streams
//! are open at once (503 beyond), and at most [`MAX_STREAMS_PER_PEER`] from
//! one IP address (429 beyond), so one client cannot take every stream and
//! lock the others out. Nothing a request does reaches the
//! mission unless it is an authorised, well-formed command.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{ConnectInfo, DefaultBodyLimit, State as Ctx};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde_json::{Value, json};
use tokio::sync::{mpsc, oneshot, watch};

use super::Live;
use crate::control::FleetState;
use crate::mission_edit::OperatorCommand;
use crate::operator::Request;

/// Largest request body read, bytes (a command is well under 1 kB).
pub const MAX_BODY: usize = 16 * 1024;
/// Event streams open at once.
pub const MAX_STREAMS: usize = 16;
/// Event streams open at once from one IP address (a few tabs of one
/// operator's browser).
pub const MAX_STREAMS_PER_PEER: usize = 4;
/// How long a write waits for room in the operator queue.
pub const QUEUE_WAIT: Duration = Duration::from_secs(5);

const INDEX: &str = include_str!("../../assets/dashboard/index.html");
const SCRIPT: &str = include_str!("../../assets/dashboard/app.js");
const STYLE: &str = include_str!("../../assets/dashboard/style.css");

/// What the routes read and where writes go.
#[derive(Clone, Debug)]
pub struct Context {
    pub live: Live,
    /// The control plane's view of the fleet (a mission only).
    pub fleet: Option<FleetState>,
    /// The operator command queue (a mission only).
    pub operator: Option<mpsc::Sender<Request>>,
    /// The write token; `None`: read-only.
    pub token: Option<String>,
    /// The newest state document, replaced once a second; the streams end
    /// when its sender (the sampler) does.
    pub states: watch::Receiver<Arc<str>>,
    pub streams: Arc<StreamSlots>,
    /// How long a write waits for room in the operator queue, then for
    /// the mission's answer ([`QUEUE_WAIT`], [`ANSWER_TIMEOUT`]).
    pub waits: (Duration, Duration),
}

/// The open event streams, in all and per peer address.
#[derive(Debug)]
pub struct StreamSlots {
    total: usize,
    per_peer: usize,
    open: Mutex<HashMap<IpAddr, usize>>,
}

/// Why a stream was refused.
#[derive(Debug, PartialEq, Eq)]
pub enum Full {
    /// Every slot is taken.
    All,
    /// This peer holds its share.
    Peer,
}

/// One open stream's slot, given back when dropped.
#[derive(Debug)]
pub struct Slot {
    slots: Arc<StreamSlots>,
    peer: IpAddr,
}

impl StreamSlots {
    pub fn new(total: usize, per_peer: usize) -> Arc<Self> {
        Arc::new(Self {
            total,
            per_peer,
            open: Mutex::new(HashMap::new()),
        })
    }

    /// A slot for a stream from `peer`, if both bounds allow one.
    pub fn take(self: &Arc<Self>, peer: IpAddr) -> Result<Slot, Full> {
        let mut open = self.open.lock().unwrap_or_else(PoisonError::into_inner);
        if open.values().sum::<usize>() >= self.total {
            return Err(Full::All);
        }
        let mine = open.entry(peer).or_default();
        if *mine >= self.per_peer {
            return Err(Full::Peer);
        }
        *mine += 1;
        Ok(Slot {
            slots: self.clone(),
            peer,
        })
    }

    /// Streams open now.
    pub fn open(&self) -> usize {
        let open = self.open.lock().unwrap_or_else(PoisonError::into_inner);
        open.values().sum()
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut open = self
            .slots
            .open
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if let Some(n) = open.get_mut(&self.peer) {
            *n -= 1;
            if *n == 0 {
                open.remove(&self.peer);
            }
        }
    }
}

impl Context {
    /// The state document now, as JSON text.
    pub fn render(&self) -> String {
        let fleet = self
            .fleet
            .as_ref()
            .map(|f| {
                f.read()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .clone()
            })
            .unwrap_or_default();
        serde_json::to_string(&self.live.state(&fleet)).unwrap_or_else(|_| "{}".into())
    }
}

/// The dashboard's routes.
pub fn router(ctx: Context) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { page("text/html; charset=utf-8", INDEX) }),
        )
        .route(
            "/app.js",
            get(|| async { page("text/javascript; charset=utf-8", SCRIPT) }),
        )
        .route(
            "/style.css",
            get(|| async { page("text/css; charset=utf-8", STYLE) }),
        )
        .route("/api/state", get(state))
        .route("/api/events", get(events))
        .route("/api/mission", post(mission))
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .with_state(ctx)
}

fn page(kind: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn json_response(status: StatusCode, v: &Value) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "application/json")],
        v.to_string(),
    )
        .into_response()
}

/// The document of the last second (rendered once a second however many
/// clients ask, so requests cannot make the edge render more).
async fn state(Ctx(ctx): Ctx<Context>) -> Response {
    let doc = ctx.states.borrow().clone();
    (
        [(header::CONTENT_TYPE, "application/json")],
        doc.to_string(),
    )
        .into_response()
}

async fn events(Ctx(ctx): Ctx<Context>, ConnectInfo(peer): ConnectInfo<SocketAddr>) -> Response {
    let permit = match ctx.streams.take(peer.ip()) {
        Ok(slot) => slot,
        Err(Full::All) => {
            return json_response(
                StatusCode::SERVICE_UNAVAILABLE,
                &json!({ "error": format!("at most {} event streams at once", ctx.streams.total) }),
            );
        }
        Err(Full::Peer) => {
            return json_response(
                StatusCode::TOO_MANY_REQUESTS,
                &json!({ "error": format!("at most {} event streams at once from one address", ctx.streams.per_peer) }),
            );
        }
    };
    let mut states = ctx.states.clone();
    let first = states.borrow_and_update().to_string();
    // The current state at once, then each new one; the permit lives as
    // long as the stream.
    let stream = futures_util::stream::unfold(
        (Some(first), states, permit),
        |(first, mut states, permit)| async move {
            let text = match first {
                Some(t) => t,
                None => {
                    states.changed().await.ok()?;
                    states.borrow_and_update().to_string()
                }
            };
            let ev = Event::default().event("state").data(text);
            Some((
                Ok::<_, std::convert::Infallible>(ev),
                (None, states, permit),
            ))
        },
    );
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response()
}

/// Why a write was refused before its body is read.
fn authorised(ctx: &Context, headers: &HeaderMap) -> Result<(), Response> {
    let Some(want) = &ctx.token else {
        return Err(json_response(
            StatusCode::FORBIDDEN,
            &json!({ "error": "the dashboard is read-only: set http_token_file in edge.toml (or --http-token-file) to allow writes" }),
        ));
    };
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    if given.is_some_and(|g| same(g.as_bytes(), want.as_bytes())) {
        return Ok(());
    }
    let mut r = json_response(
        StatusCode::UNAUTHORIZED,
        &json!({ "error": "a write needs `Authorization: Bearer TOKEN` with the token of http_token_file" }),
    );
    r.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        header::HeaderValue::from_static("Bearer realm=\"a2uav-edge\""),
    );
    Err(r)
}

/// Compares in time that depends on the lengths only.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

async fn mission(Ctx(ctx): Ctx<Context>, request: axum::extract::Request) -> Response {
    // The token first: an unauthorised client gets nothing read.
    if let Err(r) = authorised(&ctx, request.headers()) {
        return r;
    }
    // A declared length over the limit is refused before any byte is read
    // (a body that lies about it is cut at the limit below).
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > MAX_BODY as u64) {
        return json_response(
            StatusCode::PAYLOAD_TOO_LARGE,
            &json!({ "error": format!("a command is at most {MAX_BODY} bytes") }),
        );
    }
    let body: Bytes = match axum::body::to_bytes(request.into_body(), MAX_BODY).await {
        Ok(b) => b,
        Err(_) => {
            return json_response(
                StatusCode::PAYLOAD_TOO_LARGE,
                &json!({ "error": format!("a command is at most {MAX_BODY} bytes") }),
            );
        }
    };
    let command: OperatorCommand = match serde_json::from_slice(&body) {
        Ok(c) => c,
        Err(e) => {
            return json_response(
                StatusCode::BAD_REQUEST,
                &json!({ "error": format!("not an operator command: {e} (expected e.g. {{\"cmd\": \"add_target\", \"x\": 30, \"y\": 28, \"scenario\": \"maritime\"}})") }),
            );
        }
    };
    let Some(queue) = &ctx.operator else {
        return json_response(
            StatusCode::SERVICE_UNAVAILABLE,
            &json!({ "error": "this edge serves no mission (start it with --mission)" }),
        );
    };
    let (reply, answer) = oneshot::channel();
    match tokio::time::timeout(ctx.waits.0, queue.send(Request { command, reply })).await {
        Ok(Ok(())) => {}
        Ok(Err(_)) => {
            return json_response(
                StatusCode::SERVICE_UNAVAILABLE,
                &json!({ "error": "the mission is shutting down" }),
            );
        }
        Err(_) => {
            return json_response(
                StatusCode::SERVICE_UNAVAILABLE,
                &json!({ "error": "other operator commands are waiting; try again" }),
            );
        }
    }
    match tokio::time::timeout(ctx.waits.1, answer).await {
        Ok(Ok(v)) if v.get("ok") == Some(&Value::Bool(true)) => json_response(StatusCode::OK, &v),
        Ok(Ok(v)) => json_response(StatusCode::UNPROCESSABLE_ENTITY, &v),
        // Queued commands are not withdrawn: it may still be applied.
        _ => json_response(
            StatusCode::GATEWAY_TIMEOUT,
            &json!({ "error": "the mission did not answer in time; the command may still be applied (check /api/state)" }),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    /// A listener on the dashboard's routes: `token`, `streams` open
    /// slots, and an operator queue that answers `{"ok": true}` (or none).
    async fn start(
        token: Option<&str>,
        streams: (usize, usize),
        operator: bool,
    ) -> (std::net::SocketAddr, watch::Sender<Arc<str>>) {
        let queue = operator.then(|| {
            let (q, mut requests) = mpsc::channel::<Request>(1);
            tokio::spawn(async move {
                while let Some(r) = requests.recv().await {
                    let _ = r
                        .reply
                        .send(json!({ "ok": true, "cmd": format!("{:?}", r.command) }));
                }
            });
            q
        });
        start_with(token, streams, queue).await
    }

    /// [`start`] with the given operator queue.
    async fn start_with(
        token: Option<&str>,
        streams: (usize, usize),
        queue: Option<mpsc::Sender<Request>>,
    ) -> (std::net::SocketAddr, watch::Sender<Arc<str>>) {
        let (tx, rx) = watch::channel::<Arc<str>>(Arc::from("{\"n\":0}"));
        let ctx = Context {
            live: Live::start(500.0),
            fleet: None,
            operator: queue,
            token: token.map(str::to_string),
            states: rx,
            streams: StreamSlots::new(streams.0, streams.1),
            waits: (Duration::from_millis(200), Duration::from_millis(200)),
        };
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move {
            let app = router(ctx).into_make_service_with_connect_info::<SocketAddr>();
            axum::serve(listener, app).await
        });
        (addr, tx)
    }

    /// One request; the answer must be complete (the connection closed)
    /// within 10 s.
    async fn exchange(addr: std::net::SocketAddr, head: &str, body: &[u8]) -> String {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(head.as_bytes()).await.unwrap();
        s.write_all(body).await.unwrap();
        let mut out = Vec::new();
        tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut out))
            .await
            .unwrap_or_else(|_| panic!("no complete answer to {head:?}"))
            .unwrap();
        String::from_utf8_lossy(&out).into_owned()
    }

    /// One read of an open stream; a stream that stalls fails the test.
    async fn read(s: &mut tokio::net::TcpStream, buf: &mut [u8]) -> usize {
        tokio::time::timeout(Duration::from_secs(10), s.read(buf))
            .await
            .expect("the stream stalled")
            .unwrap()
    }

    fn post(auth: Option<&str>, len: usize) -> String {
        let auth = auth.map_or(String::new(), |a| format!("Authorization: Bearer {a}\r\n"));
        format!(
            "POST /api/mission HTTP/1.1\r\nHost: x\r\nConnection: close\r\n{auth}Content-Length: {len}\r\n\r\n"
        )
    }

    const STATUS: &[u8] = br#"{"cmd": "status"}"#;
    const TOKEN: &str = "0123456789abcdef-token";

    #[tokio::test]
    async fn a_read_only_dashboard_refuses_every_write() {
        let (addr, _tx) = start(None, (1, 1), true).await;
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 403"), "{r}");
        assert!(r.contains("set http_token_file"), "{r}");
    }

    #[tokio::test]
    async fn the_token_is_checked_before_the_body_is_read() {
        let (addr, _tx) = start(Some(TOKEN), (1, 1), true).await;
        // No token, a body declared far over the limit: 401, not 413.
        let r = exchange(addr, &post(None, 10 << 20), b"").await;
        assert!(r.starts_with("HTTP/1.1 401"), "{r}");
        assert!(r.contains("www-authenticate: Bearer"), "{r}");
        let r = exchange(addr, &post(Some(TOKEN), MAX_BODY + 1), b"").await;
        assert!(r.starts_with("HTTP/1.1 413"), "{r}");
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 200"), "{r}");
        assert!(r.contains("Status"), "{r}");
    }

    #[tokio::test]
    async fn a_chunked_body_over_the_limit_is_a_413() {
        let (addr, _tx) = start(Some(TOKEN), (1, 1), true).await;
        // No declared length: the body is cut at the limit as it is read.
        let head = format!(
            "POST /api/mission HTTP/1.1\r\nHost: x\r\nConnection: close\r\nAuthorization: Bearer {TOKEN}\r\nTransfer-Encoding: chunked\r\n\r\n"
        );
        let chunk = vec![b' '; MAX_BODY + 1];
        let mut body = format!("{:x}\r\n", chunk.len()).into_bytes();
        body.extend_from_slice(&chunk);
        body.extend_from_slice(b"\r\n0\r\n\r\n");
        let r = exchange(addr, &head, &body).await;
        assert!(r.starts_with("HTTP/1.1 413"), "{r}");
        assert!(r.contains("at most 16384 bytes"), "{r}");
    }

    #[tokio::test]
    async fn a_write_while_the_mission_shuts_down_is_a_503() {
        let (queue, requests) = mpsc::channel::<Request>(1);
        drop(requests);
        let (addr, _tx) = start_with(Some(TOKEN), (1, 1), Some(queue)).await;
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 503"), "{r}");
        assert!(r.contains("shutting down"), "{r}");
    }

    #[tokio::test]
    async fn a_full_queue_is_a_503_and_a_silent_mission_a_504() {
        // A mission that takes one command and never answers it.
        let (queue, mut requests) = mpsc::channel::<Request>(1);
        let (addr, _tx) = start_with(Some(TOKEN), (1, 1), Some(queue)).await;
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 504"), "{r}");
        assert!(r.contains("may still be applied"), "{r}");
        // That command still waits in the queue (the mission never read
        // it), so the next finds no room.
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 503"), "{r}");
        assert!(r.contains("other operator commands are waiting"), "{r}");
        assert!(requests.try_recv().is_ok(), "the first command was queued");
    }

    #[tokio::test]
    async fn without_a_mission_a_good_write_is_a_503() {
        let (addr, _tx) = start(Some(TOKEN), (1, 1), false).await;
        let r = exchange(addr, &post(Some(TOKEN), STATUS.len()), STATUS).await;
        assert!(r.starts_with("HTTP/1.1 503"), "{r}");
        assert!(r.contains("serves no mission"), "{r}");
    }

    #[tokio::test]
    async fn streams_are_capped_and_state_is_the_last_rendered_document() {
        let (addr, tx) = start(None, (1, 1), false).await;
        tx.send_replace(Arc::from("{\"n\":1}"));
        let get = |p: &str| format!("GET {p} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
        let r = exchange(addr, &get("/api/state"), b"").await;
        assert!(r.ends_with("{\"n\":1}"), "{r}");
        // One stream open (it reads the current document at once) …
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(get("/api/events").as_bytes()).await.unwrap();
        let mut buf = vec![0u8; 4096];
        let mut seen = String::new();
        while !seen.contains("data: {\"n\":1}") {
            let n = read(&mut s, &mut buf).await;
            assert!(n > 0, "{seen}");
            seen += &String::from_utf8_lossy(&buf[..n]);
        }
        assert!(seen.contains("text/event-stream"), "{seen}");
        // … a second is refused …
        let r = exchange(addr, &get("/api/events"), b"").await;
        assert!(r.starts_with("HTTP/1.1 503"), "{r}");
        // … and the open one gets the next document, then ends with its sender.
        tx.send_replace(Arc::from("{\"n\":2}"));
        while !seen.contains("data: {\"n\":2}") {
            let n = read(&mut s, &mut buf).await;
            assert!(n > 0, "{seen}");
            seen += &String::from_utf8_lossy(&buf[..n]);
        }
        drop(tx);
        loop {
            let n = read(&mut s, &mut buf).await;
            if n == 0 {
                break;
            }
            seen += &String::from_utf8_lossy(&buf[..n]);
            if seen.ends_with("0\r\n\r\n") {
                break;
            }
        }
        let r = exchange(addr, &get("/nope"), b"").await;
        assert!(r.starts_with("HTTP/1.1 404"), "{r}");
        let r = exchange(addr, &get("/"), b"").await;
        assert!(
            r.starts_with("HTTP/1.1 200") && r.contains("<title>A²-UAV edge</title>"),
            "{r}"
        );
    }

    #[test]
    fn slots_bound_each_peer_and_the_whole() {
        let slots = StreamSlots::new(3, 2);
        let (a, b, c): (IpAddr, IpAddr, IpAddr) = (
            "10.0.0.1".parse().unwrap(),
            "10.0.0.2".parse().unwrap(),
            "10.0.0.3".parse().unwrap(),
        );
        let a1 = slots.take(a).unwrap();
        let a2 = slots.take(a).unwrap();
        assert_eq!(slots.take(a).unwrap_err(), Full::Peer);
        let b1 = slots.take(b).unwrap();
        assert_eq!(slots.open(), 3);
        assert_eq!(slots.take(c).unwrap_err(), Full::All);
        drop(a1);
        assert_eq!(slots.open(), 2);
        let c1 = slots.take(c).unwrap();
        assert_eq!(slots.take(a).unwrap_err(), Full::All);
        drop((a2, b1, c1));
        assert_eq!(slots.open(), 0);
        assert!(slots.open.lock().unwrap().is_empty(), "no peer left behind");
        let _a = slots.take(a).unwrap();
    }

    /// Opens `/api/events` from `from` and reads the head of the answer.
    async fn open_stream(
        addr: std::net::SocketAddr,
        from: &str,
    ) -> (tokio::net::TcpStream, String) {
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.bind(format!("{from}:0").parse().unwrap()).unwrap();
        let mut s = sock.connect(addr).await.unwrap();
        s.write_all(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        let mut buf = vec![0u8; 4096];
        let mut seen = String::new();
        while !seen.contains("\r\n\r\n") {
            let n = read(&mut s, &mut buf).await;
            assert!(n > 0, "{seen}");
            seen += &String::from_utf8_lossy(&buf[..n]);
        }
        (s, seen)
    }

    #[tokio::test]
    async fn one_address_cannot_take_every_stream() {
        let (addr, _tx) = start(None, (3, 2), false).await;
        let (_s1, h1) = open_stream(addr, "127.0.0.1").await;
        let (_s2, h2) = open_stream(addr, "127.0.0.1").await;
        assert!(
            h1.starts_with("HTTP/1.1 200") && h2.starts_with("HTTP/1.1 200"),
            "{h1}{h2}"
        );
        let (_s3, h3) = open_stream(addr, "127.0.0.1").await;
        assert!(h3.starts_with("HTTP/1.1 429"), "{h3}");
        assert!(h3.contains("from one address"), "{h3}");
        // Another address still gets the last slot; then every slot is taken.
        let (_s4, h4) = open_stream(addr, "127.0.0.2").await;
        assert!(h4.starts_with("HTTP/1.1 200"), "{h4}");
        let (_s5, h5) = open_stream(addr, "127.0.0.3").await;
        assert!(h5.starts_with("HTTP/1.1 503"), "{h5}");
    }

    #[test]
    fn tokens_compare_whole() {
        assert!(same(b"secret-token", b"secret-token"));
        assert!(!same(b"secret-token", b"secret-tokeN"));
        assert!(!same(b"secret", b"secret-token"));
        assert!(!same(b"", b"x"));
    }
}
