//! The TCP uplink against a next hop that accepts and never reads: once
//! the socket buffers are full the write does not move, and the tasks
//! queued behind it must leave as they expire, so the camera that feeds
//! the uplink is never held up (a stalled relay on the emulated radio
//! testbed once held a watcher's generator for minutes). And against a
//! next hop that refuses every connection while producers keep the queue
//! full: shutdown still ends the uplink (it once retried for as long as
//! the hop stayed down, and a relay whose edge had died ignored SIGTERM).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use a2uav_agent::stats::{DropReason, StatsHandle};
use a2uav_agent::uplink::{self, QueuedTask, UplinkConfig, Upstream};
use a2uav_common::planning::vocabulary::NextHop;
use tokio::sync::{mpsc, watch};

const TASKS: u64 = 200;

fn task(seq: u64) -> QueuedTask {
    common::task(seq, BYTES)
}

/// 1 MB: a few of them fill any loopback socket buffer.
const BYTES: usize = 1 << 20;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hop_that_stops_reading_does_not_hold_up_the_camera() {
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    sock.bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let addr = sock.local_addr().unwrap();
    let listener = sock.listen(4).unwrap();
    // Accepts, then holds the connection open without reading a byte.
    let (held_tx, _held_rx) = mpsc::channel(1);
    tokio::spawn(async move {
        let (s, _) = listener.accept().await.unwrap();
        held_tx.send(s).await.unwrap();
        std::future::pending::<()>().await;
    });
    let (tx, rx) = mpsc::channel(4);
    let (stop_tx, stop_rx) = watch::channel(false);
    let (_up_tx, up_rx) = watch::channel(Upstream {
        addr: addr.to_string(),
        hop: NextHop::Edge,
    });
    let stats = StatsHandle::default();
    let cfg = UplinkConfig {
        deadline_us: 100_000,
        flush: Duration::from_millis(200),
        tls: None,
        queue: 4,
        hopeless_drop: false,
    };
    let up = tokio::spawn(uplink::run(cfg, up_rx, rx, stop_rx, stats.clone()));
    // (The uplink connects with its first task; the accepted socket waits
    // in `held_rx`, open and unread.)
    // The camera: every task must be taken; the bound turns a hang into a
    // failure (200 tasks past a 100 ms deadline take seconds, not 60).
    let camera = async {
        for i in 0..TASKS {
            tx.send(task(i)).await.unwrap();
        }
    };
    tokio::time::timeout(Duration::from_secs(60), camera)
        .await
        .unwrap_or_else(|_| panic!("the camera was held up: {:?}", stats.snapshot()));
    let st = tokio::time::timeout(
        Duration::from_secs(30),
        stats.wait_for(|s| s.dropped.get(&DropReason::Expired).copied().unwrap_or(0) > 0),
    )
    .await
    .unwrap_or_else(|_| panic!("nothing expired: {:?}", stats.snapshot()));
    // Most tasks never left: the hop took a few MB at most.
    assert!(st.sent < TASKS / 2, "{st:?}");
    let _ = stop_tx.send(true);
    drop(tx);
    up.await.unwrap();
    let st = stats.snapshot();
    assert_eq!(
        st.sent + st.dropped_total(),
        TASKS,
        "every task ended: {st:?}"
    );
}

/// A stop raised while the uplink retries a next hop that refuses, with the
/// queue full of tasks that will not expire: the uplink ends at its flush
/// time and counts every task it took as dropped for shutdown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_ends_the_uplink_while_the_next_hop_refuses() {
    // An address nothing listens on: every connect is refused.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let (tx, rx) = mpsc::channel(4);
    let (stop_tx, stop_rx) = watch::channel(false);
    let (_up_tx, up_rx) = watch::channel(Upstream {
        addr: addr.to_string(),
        hop: NextHop::Edge,
    });
    let stats = StatsHandle::default();
    let cfg = UplinkConfig {
        // Nothing expires: the queue stays full, so the uplink never idles.
        deadline_us: 600_000_000,
        flush: Duration::from_millis(200),
        tls: None,
        queue: 4,
        hopeless_drop: false,
    };
    let up = tokio::spawn(uplink::run(cfg, up_rx, rx, stop_rx, stats.clone()));
    // A producer that never lets up (a relay's children); it ends when the
    // uplink closes its queue.
    common::stop_while_the_hop_is_down(up, tx, stop_tx, &stats).await;
}
