//! The daemons' HTTP listener (`--http ADDR`, TOML `http_addr`): `GET
//! /metrics` in the OpenMetrics text format that Prometheus scrapes.
//!
//! Off unless an address is given. A daemon may merge routes of its own
//! (the edge's dashboard, `edge-server/src/dashboard/routes.rs`). The page is rendered at each scrape from
//! the daemon's own tallies (a closure), so what Prometheus sees is what the
//! daemon's report says, with no second set of counters to drift from it.
//! Anything but `GET /metrics` and the merged routes is answered by axum's
//! defaults (404 for an unknown path, 405 for another method); hyper bounds
//! the request head, and `/metrics` reads no request body. The listener stops with the daemon.

use std::future::Future;
use std::sync::Arc;

use axum::Router;
use axum::http::header;
use axum::routing::get;
use tokio::net::TcpListener;

/// Renders the exposition text (called once per scrape).
pub type Render = Arc<dyn Fn() -> String + Send + Sync>;

/// The OpenMetrics text format's content type.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// Checks a configured listener address (`http_addr`): an IP and a port.
pub fn validate_addr(addr: Option<&str>) -> Result<(), crate::config::FieldError> {
    match addr {
        Some(a) if a.parse::<std::net::SocketAddr>().is_err() => {
            Err(crate::config::FieldError::new(
                "http_addr",
                format!("expected IP:PORT like \"127.0.0.1:9100\", got {a:?}"),
            ))
        }
        _ => Ok(()),
    }
}

/// Binds `addr`; returns the listener and the address it is bound to (the
/// port filled in when `addr` asked for port 0).
pub async fn bind(addr: &str) -> std::io::Result<(TcpListener, String)> {
    let listener = TcpListener::bind(addr).await?;
    let at = listener
        .local_addr()
        .map_or_else(|_| addr.to_string(), |a| a.to_string());
    Ok((listener, at))
}

/// The routes: `/metrics` only.
pub fn router(render: Render) -> Router {
    Router::new().route(
        "/metrics",
        get(move || {
            let render = render.clone();
            async move { ([(header::CONTENT_TYPE, CONTENT_TYPE)], render()) }
        }),
    )
}

/// Serves `/metrics` (and, merged in, the daemon's `extra` routes) on
/// `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    render: Render,
    extra: Option<Router>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let routes = match extra {
        Some(r) => router(render).merge(r),
        None => router(render),
    };
    // The peer's address reaches the handlers (the dashboard caps event
    // streams per address).
    let app = routes.into_make_service_with_connect_info::<std::net::SocketAddr>();
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await
}

/// How long [`stop`] lets open scrapes finish.
pub const STOP_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// Stops a server started with [`serve`]: open requests get
/// [`STOP_GRACE`] to finish, then the rest (a client that opened a
/// connection and sends nothing) are cut, so a daemon's shutdown never
/// waits on a scraper.
pub async fn stop(
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    signal: tokio::sync::oneshot::Sender<()>,
) {
    let _ = signal.send(());
    let abort = server.abort_handle();
    if tokio::time::timeout(STOP_GRACE, server).await.is_err() {
        abort.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    async fn exchange(addr: std::net::SocketAddr, request: &[u8]) -> String {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(request).await.unwrap();
        let mut out = Vec::new();
        s.read_to_end(&mut out).await.unwrap();
        String::from_utf8_lossy(&out).into_owned()
    }

    #[test]
    fn an_address_must_be_ip_and_port() {
        assert!(validate_addr(None).is_ok());
        assert!(validate_addr(Some("127.0.0.1:9100")).is_ok());
        assert!(validate_addr(Some("[::1]:9100")).is_ok());
        let e = validate_addr(Some("localhost")).unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.message.as_str()),
            (
                "http_addr",
                "expected IP:PORT like \"127.0.0.1:9100\", got \"localhost\""
            )
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 1)]
    async fn serves_metrics_and_refuses_the_rest() {
        let (listener, at) = bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        assert_eq!(at, addr.to_string());
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let n = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counter = n.clone();
        let render: Render = Arc::new(move || {
            let k = counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            format!("# TYPE x counter\nx_total {k}\n# EOF\n")
        });
        let server = tokio::spawn(serve(listener, render, None, async {
            stop_rx.await.ok();
        }));
        let get = |path: &str| {
            format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").into_bytes()
        };
        let first = exchange(addr, &get("/metrics")).await;
        assert!(first.starts_with("HTTP/1.1 200"), "{first}");
        assert!(first.contains(CONTENT_TYPE), "{first}");
        assert!(first.ends_with("x_total 0\n# EOF\n"), "{first}");
        // Rendered anew at each scrape.
        assert!(
            exchange(addr, &get("/metrics"))
                .await
                .contains("x_total 1\n")
        );
        let unknown = exchange(addr, &get("/admin")).await;
        assert!(unknown.starts_with("HTTP/1.1 404"), "{unknown}");
        let post = exchange(
            addr,
            b"POST /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
        )
        .await;
        assert!(post.starts_with("HTTP/1.1 405"), "{post}");
        let garbage = exchange(addr, b"\x16\x03\x01 not http at all\r\n\r\n").await;
        assert!(garbage.starts_with("HTTP/1.1 400"), "{garbage}");
        let huge = format!(
            "GET /metrics HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
            "a".repeat(1 << 20)
        );
        let huge = exchange(addr, huge.as_bytes()).await;
        assert!(huge.starts_with("HTTP/1.1 431"), "{huge}");
        // None of that disturbed the listener.
        assert!(
            exchange(addr, &get("/metrics"))
                .await
                .contains("x_total 2\n")
        );
        // A client that connects and sends half a request head does not
        // hold the daemon's shutdown past the grace period.
        let mut silent = tokio::net::TcpStream::connect(addr).await.unwrap();
        silent.write_all(b"GET /metr").await.unwrap();
        let started = tokio::time::Instant::now();
        stop(server, stop_tx).await;
        assert!(started.elapsed() < STOP_GRACE + std::time::Duration::from_secs(1));
        drop(silent);
    }
}
