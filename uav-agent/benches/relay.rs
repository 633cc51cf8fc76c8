//! Relay forwarding on loopback: throughput and added latency per hop, for
//! 5 KB and 100 KB tasks.
//!
//! `cargo bench -p a2uav-agent --bench relay`
//!
//! A sink stands in for the edge and timestamps each frame as it arrives.
//! Latency is measured for a direct source → sink path and for source →
//! relay → sink with the real relay listener and uplink; the difference is
//! what one hop adds. Throughput sends back to back through the relay.

use std::time::{Duration, Instant};

use a2uav_agent::relay;
use a2uav_agent::stats::StatsHandle;
use a2uav_agent::uplink::{self, UplinkConfig, Upstream};
use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::wire::connection::FrameReader;
use a2uav_common::wire::uav_to_edge::{Limits, Task, TaskHeader, encode, peek_route};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};

fn frame(id: u64, size: usize) -> Vec<u8> {
    encode(&Task {
        header: TaskHeader {
            task_id: id,
            origin_uav: 1,
            target_id: 1,
            level: CompressionLevel::new(10).expect("level"),
            created_us: now_us(),
            scenario: "bench".into(),
            ground_truth: None,
        },
        payload: vec![0xAB; size],
    })
}

/// Counts frames and records creation→arrival latency in µs.
async fn sink(listener: TcpListener, n: usize) -> (Vec<u64>, Instant) {
    let (stream, _) = listener.accept().await.expect("accept");
    let mut r = FrameReader::new(stream, Limits::default());
    let mut lat = Vec::with_capacity(n);
    while lat.len() < n {
        let f = r.next_frame().await.expect("read").expect("frame");
        let (_, _, created) = peek_route(&f).expect("header");
        lat.push(now_us().saturating_sub(created));
    }
    (lat, Instant::now())
}

async fn start_relay(upstream: String) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr").to_string();
    let (tx, rx) = mpsc::channel(64);
    let (_stop_tx, stop_rx) = watch::channel(false);
    let stats = StatsHandle::default();
    let cfg = UplinkConfig {
        deadline_us: 60_000_000,
        flush: Duration::from_secs(1),
        tls: None,
        queue: 64,
        hopeless_drop: true,
    };
    // The next hop never changes here; a dropped sender means "keep it".
    let (_, up_rx) = watch::channel(Upstream {
        addr: upstream,
        hop: a2uav_common::planning::vocabulary::NextHop::Edge,
    });
    tokio::spawn(uplink::run(cfg, up_rx, rx, stop_rx.clone(), stats.clone()));
    tokio::spawn(relay::accept(
        listener,
        tx,
        Limits::default(),
        None,
        stop_rx,
        stats,
    ));
    std::mem::forget(_stop_tx);
    addr
}

fn pct(v: &mut [u64], q: f64) -> f64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q) as usize] as f64 / 1000.0
}

async fn latency(size: usize, hops: usize, n: usize) -> (f64, f64) {
    let sink_l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let mut addr = sink_l.local_addr().expect("addr").to_string();
    let sink_task = tokio::spawn(sink(sink_l, n));
    for _ in 0..hops {
        addr = start_relay(addr).await;
    }
    let mut s = TcpStream::connect(&addr).await.expect("connect");
    s.set_nodelay(true).expect("nodelay");
    for i in 0..n {
        s.write_all(&frame(i as u64, size)).await.expect("write");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let (mut lat, _) = sink_task.await.expect("sink");
    (pct(&mut lat, 0.5), pct(&mut lat, 0.99))
}

async fn throughput(size: usize, n: usize) -> (f64, f64) {
    let sink_l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = start_relay(sink_l.local_addr().expect("addr").to_string()).await;
    let sink_task = tokio::spawn(sink(sink_l, n));
    let frames: Vec<Vec<u8>> = (0..n).map(|i| frame(i as u64, size)).collect();
    let mut s = TcpStream::connect(&addr).await.expect("connect");
    let start = Instant::now();
    for f in &frames {
        s.write_all(f).await.expect("write");
    }
    let (_, end) = sink_task.await.expect("sink");
    let secs = (end - start).as_secs_f64();
    (n as f64 / secs, (n * size) as f64 / secs / 1e6)
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    println!(
        "| task size | direct p50 / p99 (ms) | via 1 relay p50 / p99 (ms) | added per hop p50 (ms) | relay throughput (tasks/s, MB/s) |"
    );
    println!("|---|---|---|---|---|");
    for (label, size, n) in [("5 KB", 5_000, 2000), ("100 KB", 100_000, 1000)] {
        rt.block_on(async {
            let (d50, d99) = latency(size, 0, 500).await;
            let (r50, r99) = latency(size, 1, 500).await;
            let (tps, mbps) = throughput(size, n).await;
            println!(
                "| {label} | {d50:.3} / {d99:.3} | {r50:.3} / {r99:.3} | {:.3} | {tps:.0}, {mbps:.0} |",
                r50 - d50
            );
        });
    }
}
