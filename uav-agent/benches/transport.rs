//! TCP vs QUIC on loopback through the real uplinks and relay listener:
//! per-hop added latency and relay throughput for 5 KB and 100 KB tasks.
//!
//! `cargo bench -p a2uav-agent --bench transport`
//!
//! Path: source uplink (UAV 2) → [relay UAV 1: listener + uplink] → sink σ.
//! The sink timestamps each frame on arrival; "direct" skips the relay, and
//! the difference is what one hop adds. QUIC runs with the fleet's mutual
//! TLS (a throwaway CA in a temp folder), one stream per task.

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
use a2uav_common::wire::uav_to_edge::{Limits, Task, TaskHeader, encode, peek_route};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Tcp,
    Quic,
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

fn routes() -> Routes {
    Routes::tree([(1, NextHop::Edge), (2, NextHop::Uav(1))])
}

/// A sink σ: returns its address and a channel of arrival latencies (µs).
async fn sink(kind: Kind) -> (SocketAddr, mpsc::Receiver<u64>) {
    let (tx, rx) = mpsc::channel(100_000);
    match kind {
        Kind::Tcp => {
            let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
            let addr = l.local_addr().expect("addr");
            tokio::spawn(async move {
                while let Ok((s, _)) = l.accept().await {
                    let tx = tx.clone();
                    tokio::spawn(async move {
                        let mut r = FrameReader::new(s, Limits::default());
                        while let Ok(Some(f)) = r.next_frame().await {
                            let (_, _, c) = peek_route(&f).expect("header");
                            let _ = tx.send(now_us().saturating_sub(c)).await;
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
                        routes(),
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
        tls: None,
    };
    let stats = StatsHandle::default();
    match kind {
        Kind::Tcp => drop(tokio::spawn(uplink::run(cfg, up_rx, rx, stop_rx, stats))),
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
        Kind::Tcp => {
            let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
            let addr = l.local_addr().expect("addr");
            tokio::spawn(relay::accept(
                l,
                tx,
                Limits::default(),
                None,
                stop_rx,
                stats,
            ));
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
        arrivals.recv().await.expect("arrival");
    }
    let mut lat = Vec::with_capacity(n);
    for i in 0..n {
        src.send(frame(i as u64, size)).await.expect("queue");
        lat.push(arrivals.recv().await.expect("arrival"));
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    (pct(&mut lat, 0.5), pct(&mut lat, 0.99))
}

async fn throughput(kind: Kind, size: usize, n: usize) -> (f64, f64) {
    let (sink_addr, mut arrivals) = sink(kind).await;
    let src = uplink_to(kind, 2, relay_to(kind, sink_addr).await, NextHop::Uav(1));
    for i in 0..20 {
        src.send(frame(i, size)).await.expect("queue");
        arrivals.recv().await.expect("arrival");
    }
    let frames: Vec<QueuedTask> = (0..n).map(|i| frame(i as u64, size)).collect();
    let start = Instant::now();
    let feeder = tokio::spawn(async move {
        for f in frames {
            src.send(f).await.expect("queue");
        }
    });
    for _ in 0..n {
        arrivals.recv().await.expect("arrival");
    }
    let secs = start.elapsed().as_secs_f64();
    let _ = feeder.await;
    (n as f64 / secs, (n * size) as f64 / secs / 1e6)
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    println!(
        "| transport | task size | direct p50 / p99 (ms) | via 1 relay p50 / p99 (ms) | added per hop p50 (ms) | relay throughput (tasks/s, MB/s) |"
    );
    println!("|---|---|---|---|---|---|");
    for (kind, name) in [(Kind::Tcp, "TCP"), (Kind::Quic, "QUIC")] {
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
    let _ = std::fs::remove_dir_all(certs_dir());
}
