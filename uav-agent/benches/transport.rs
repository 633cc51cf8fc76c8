//! TCP vs TLS on TCP vs QUIC on loopback through the real uplinks and relay
//! listener: per-hop added latency and relay throughput for 5 KB and 100 KB
//! tasks, and the time to set up a connection (TCP connect, TLS 1.3 mutual
//! handshake, QUIC handshake).
//!
//! `cargo bench -p a2uav-agent --bench transport`
//!
//! Path: source uplink (UAV 2) → [relay UAV 1: listener + uplink] → sink σ.
//! The sink timestamps each frame on arrival; "direct" skips the relay, and
//! the difference is what one hop adds. QUIC and TLS run with the fleet's
//! mutual TLS (a throwaway CA in a temp folder); QUIC with one stream per
//! task, TLS with the relay's origin check on every frame.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use a2uav_agent::relay;
use a2uav_agent::stats::StatsHandle;
use a2uav_agent::uplink::{self, QueuedTask, UplinkConfig, Upstream};
use a2uav_agent::uplink_quic;
use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::planning::vocabulary::NextHop;
use a2uav_common::wire::admission::Routes;
use a2uav_common::wire::connection::FrameReader;
use a2uav_common::wire::pki::{FleetTls, Identity, certs};
use a2uav_common::wire::quic::{OnRefused, QuicFrame, receive};
use a2uav_common::wire::tls::TcpTls;
use a2uav_common::wire::uav_to_edge::{Limits, Task, TaskHeader, encode, peek_route};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Tcp,
    /// TCP with TLS 1.3 (`[tcp] tls = true`).
    Tls,
    Quic,
}

fn tcp_tls(who: Identity) -> TcpTls {
    TcpTls::new(&FleetTls::load(&certs_dir(), who).expect("tls")).expect("tcp tls")
}

fn frame(id: u64, size: usize) -> QueuedTask {
    let created_us = now_us();
    QueuedTask {
        frame: encode(&Task {
            header: TaskHeader {
                task_id: id,
                origin_uav: 2,
                target_id: 1,
                level: CompressionLevel::new(10).expect("level"),
                created_us,
                scenario: "bench".into(),
                ground_truth: None,
            },
            payload: vec![0xAB; size],
        }),
        created_us,
        origin: 2,
    }
}

fn certs_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("a2uav-bench-certs-{}", std::process::id()));
    if !d.join("ca.pem").exists() {
        certs::init(&d, 1).expect("ca");
        for who in [Identity::Edge, Identity::Uav(1), Identity::Uav(2)] {
            certs::issue(&d, who, 1).expect("cert");
        }
    }
    d
}

/// The relay's view: UAV 2 hands its tasks to relay 1. (The sink checks
/// nothing: "direct" runs skip the relay.)
fn routes() -> Routes {
    Routes::tree([(1, NextHop::Edge), (2, NextHop::Uav(1))]).at(NextHop::Uav(1))
}

/// A sink σ: returns its address and a channel of arrival latencies (µs).
async fn sink(kind: Kind) -> (SocketAddr, mpsc::Receiver<u64>) {
    let (tx, rx) = mpsc::channel(100_000);
    match kind {
        Kind::Tcp | Kind::Tls => {
            let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
            let addr = l.local_addr().expect("addr");
            let tls = (kind == Kind::Tls).then(|| tcp_tls(Identity::Edge));
            tokio::spawn(async move {
                while let Ok((s, _)) = l.accept().await {
                    let tx = tx.clone();
                    let tls = tls.clone();
                    tokio::spawn(async move {
                        let stream: Box<dyn tokio::io::AsyncRead + Unpin + Send> = match tls {
                            None => Box::new(s),
                            Some(t) => Box::new(t.accept(s).await.expect("handshake").0),
                        };
                        let mut r = FrameReader::new(stream, Limits::default());
                        loop {
                            match r.next_frame().await {
                                Ok(Some(f)) => {
                                    let (_, _, c) = peek_route(&f).expect("header");
                                    let _ = tx.send(now_us().saturating_sub(c)).await;
                                }
                                Ok(None) => break,
                                Err(e) => panic!("sink: {e}"),
                            }
                        }
                    });
                }
            });
            (addr, rx)
        }
        Kind::Quic => {
            let tls = FleetTls::load(&certs_dir(), Identity::Edge).expect("tls");
            let ep = quinn::Endpoint::server(
                tls.server_config(&Limits::default()).expect("server"),
                "127.0.0.1:0".parse().expect("addr"),
            )
            .expect("endpoint");
            let addr = ep.local_addr().expect("addr");
            let (ftx, mut frx) = mpsc::channel::<QuicFrame>(1024);
            tokio::spawn(async move {
                while let Some(f) = frx.recv().await {
                    let _ = tx.send(now_us().saturating_sub(f.created_us)).await;
                }
            });
            let refused: OnRefused = std::sync::Arc::new(|why| panic!("refused: {why}"));
            tokio::spawn(async move {
                while let Some(inc) = ep.accept().await {
                    tokio::spawn(receive(
                        inc,
                        Limits::default(),
                        Routes::default(),
                        ftx.clone(),
                        refused.clone(),
                    ));
                }
            });
            (addr, rx)
        }
    }
}

/// An uplink for UAV `me` toward `to` (hop `hop`); returns its queue.
fn uplink_to(kind: Kind, me: u32, to: SocketAddr, hop: NextHop) -> mpsc::Sender<QueuedTask> {
    let (tx, rx) = mpsc::channel(1024);
    let (stop_tx, stop_rx) = watch::channel(false);
    std::mem::forget(stop_tx); // runs for the whole benchmark
    let (up_tx, up_rx) = watch::channel(Upstream {
        addr: to.to_string(),
        hop,
    });
    std::mem::forget(up_tx);
    let cfg = UplinkConfig {
        deadline_us: 60_000_000,
        flush: Duration::from_secs(1),
        tls: (kind == Kind::Tls).then(|| tcp_tls(Identity::Uav(me))),
        queue: 1024,
        hopeless_drop: true,
    };
    let stats = StatsHandle::default();
    match kind {
        Kind::Tcp | Kind::Tls => drop(tokio::spawn(uplink::run(cfg, up_rx, rx, stop_rx, stats))),
        Kind::Quic => {
            let tls = FleetTls::load(&certs_dir(), Identity::Uav(me)).expect("tls");
            drop(tokio::spawn(uplink_quic::run(
                cfg, tls, up_rx, rx, stop_rx, stats,
            )));
        }
    }
    tx
}

/// A relay (UAV 1) forwarding to `to`; returns its listen address.
async fn relay_to(kind: Kind, to: SocketAddr) -> SocketAddr {
    let tx = uplink_to(kind, 1, to, NextHop::Edge);
    let (stop_tx, stop_rx) = watch::channel(false);
    std::mem::forget(stop_tx);
    let stats = StatsHandle::default();
    match kind {
        Kind::Tcp | Kind::Tls => {
            let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
            let addr = l.local_addr().expect("addr");
            let tls = (kind == Kind::Tls).then(|| (tcp_tls(Identity::Uav(1)), routes()));
            tokio::spawn(relay::accept(l, tx, Limits::default(), tls, stop_rx, stats));
            addr
        }
        Kind::Quic => {
            let tls = FleetTls::load(&certs_dir(), Identity::Uav(1)).expect("tls");
            let ep = quinn::Endpoint::server(
                tls.server_config(&Limits::default()).expect("server"),
                "127.0.0.1:0".parse().expect("addr"),
            )
            .expect("endpoint");
            let addr = ep.local_addr().expect("addr");
            tokio::spawn(relay::accept_quic(
                ep,
                tx,
                Limits::default(),
                routes(),
                stop_rx,
                stats,
            ));
            addr
        }
    }
}

/// The next arrival; a frame that never arrives stops the benchmark with
/// a message instead of hanging it.
async fn arrival(arrivals: &mut mpsc::Receiver<u64>) -> u64 {
    tokio::time::timeout(Duration::from_secs(10), arrivals.recv())
        .await
        .expect("no frame arrived at the sink within 10 s")
        .expect("sink gone")
}

fn pct(v: &mut [u64], q: f64) -> f64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q) as usize] as f64 / 1000.0
}

async fn latency(kind: Kind, size: usize, relayed: bool, n: usize) -> (f64, f64) {
    let (sink_addr, mut arrivals) = sink(kind).await;
    let (to, hop) = if relayed {
        (relay_to(kind, sink_addr).await, NextHop::Uav(1))
    } else {
        (sink_addr, NextHop::Edge)
    };
    let src = uplink_to(kind, 2, to, hop);
    // Warm up the connections.
    for i in 0..20 {
        src.send(frame(i, size)).await.expect("queue");
        arrival(&mut arrivals).await;
    }
    let mut lat = Vec::with_capacity(n);
    for i in 0..n {
        src.send(frame(i as u64, size)).await.expect("queue");
        lat.push(arrival(&mut arrivals).await);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    (pct(&mut lat, 0.5), pct(&mut lat, 0.99))
}

async fn throughput(kind: Kind, size: usize, n: usize) -> (f64, f64) {
    let (sink_addr, mut arrivals) = sink(kind).await;
    let src = uplink_to(kind, 2, relay_to(kind, sink_addr).await, NextHop::Uav(1));
    for i in 0..20 {
        src.send(frame(i, size)).await.expect("queue");
        arrival(&mut arrivals).await;
    }
    let frames: Vec<QueuedTask> = (0..n).map(|i| frame(i as u64, size)).collect();
    let start = Instant::now();
    let feeder = tokio::spawn(async move {
        for f in frames {
            src.send(f).await.expect("queue");
        }
    });
    for _ in 0..n {
        arrival(&mut arrivals).await;
    }
    let secs = start.elapsed().as_secs_f64();
    let _ = feeder.await;
    (n as f64 / secs, (n * size) as f64 / secs / 1e6)
}

/// Connection set-up, UAV 2 → σ, `n` times: (p50, p99) in ms, from the
/// first SYN (or QUIC Initial) to a connection ready to carry a task.
async fn setup_time(kind: Kind, n: usize) -> (f64, f64) {
    let mut ms = Vec::with_capacity(n);
    match kind {
        Kind::Tcp | Kind::Tls => {
            let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
            let addr = l.local_addr().expect("addr");
            let server = (kind == Kind::Tls).then(|| tcp_tls(Identity::Edge));
            tokio::spawn(async move {
                while let Ok((s, _)) = l.accept().await {
                    let server = server.clone();
                    tokio::spawn(async move {
                        if let Some(t) = server {
                            let _held = t.accept(s).await;
                        }
                    });
                }
            });
            let client = tcp_tls(Identity::Uav(2));
            for _ in 0..n {
                let t0 = Instant::now();
                let s = tokio::net::TcpStream::connect(addr).await.expect("connect");
                if kind == Kind::Tls {
                    let _ = client.connect(s, Identity::Edge).await.expect("handshake");
                }
                ms.push(t0.elapsed().as_micros() as u64);
            }
        }
        Kind::Quic => {
            let server = FleetTls::load(&certs_dir(), Identity::Edge).expect("tls");
            let ep = quinn::Endpoint::server(
                server.server_config(&Limits::default()).expect("server"),
                "127.0.0.1:0".parse().expect("addr"),
            )
            .expect("endpoint");
            let addr = ep.local_addr().expect("addr");
            tokio::spawn(async move {
                while let Some(inc) = ep.accept().await {
                    tokio::spawn(async move {
                        if let Ok(c) = inc.await {
                            c.closed().await;
                        }
                    });
                }
            });
            let tls = FleetTls::load(&certs_dir(), Identity::Uav(2)).expect("tls");
            let mut cep =
                quinn::Endpoint::client("127.0.0.1:0".parse().expect("addr")).expect("ep");
            cep.set_default_client_config(tls.client_config().expect("client"));
            for _ in 0..n {
                let t0 = Instant::now();
                let c = cep
                    .connect(addr, "edge.a2uav")
                    .expect("connect")
                    .await
                    .expect("handshake");
                ms.push(t0.elapsed().as_micros() as u64);
                c.close(0u32.into(), b"");
            }
        }
    }
    (pct(&mut ms, 0.5), pct(&mut ms, 0.99))
}

fn main() {
    a2uav_common::daemon::init_tracing("warn", false);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    println!(
        "| transport | task size | direct p50 / p99 (ms) | via 1 relay p50 / p99 (ms) | added per hop p50 (ms) | relay throughput (tasks/s, MB/s) |"
    );
    println!("|---|---|---|---|---|---|");
    let kinds = [
        (Kind::Tcp, "TCP"),
        (Kind::Tls, "TLS 1.3 on TCP"),
        (Kind::Quic, "QUIC"),
    ];
    for (kind, name) in kinds {
        for (label, size, n) in [("5 KB", 5_000, 3000), ("100 KB", 100_000, 1000)] {
            rt.block_on(async {
                let (d50, d99) = latency(kind, size, false, 300).await;
                let (r50, r99) = latency(kind, size, true, 300).await;
                let (tps, mbps) = throughput(kind, size, n).await;
                println!(
                    "| {name} | {label} | {d50:.3} / {d99:.3} | {r50:.3} / {r99:.3} | {:.3} | {tps:.0}, {mbps:.0} |",
                    r50 - d50
                );
            });
        }
    }
    println!();
    println!("| transport | connection set-up p50 / p99 (ms) |");
    println!("|---|---|");
    for (kind, name) in kinds {
        let (p50, p99) = rt.block_on(setup_time(kind, 300));
        println!("| {name} | {p50:.3} / {p99:.3} |");
    }
    let _ = std::fs::remove_dir_all(certs_dir());
}
