//! The QUIC uplink against a real quinn peer: every task is one stream and
//! arrives whole; a task the next hop has not acknowledged in full by its
//! deadline (here: a stalled peer that grants 4 KiB per stream and never
//! reads) is reset and counted `expired_in_flight`; a task the project's
//! own receiver refuses (over its payload limit) is counted `refused`.
//! A stop raised while no next hop answers ends the uplink at its flush
//! time, though its queue is never empty.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::Arc;
use std::time::Duration;

use a2uav_agent::stats::{DropReason, StatsHandle};
use a2uav_agent::uplink::{QueuedTask, UplinkConfig, Upstream};
use a2uav_agent::uplink_quic;
use a2uav_common::planning::vocabulary::NextHop;
use a2uav_common::wire::admission::Routes;
use a2uav_common::wire::pki::{FleetTls, Identity, certs};
use a2uav_common::wire::quic::{OnRefused, receive};
use a2uav_common::wire::uav_to_edge::Limits;
use tokio::sync::{mpsc, watch};

fn task(seq: u64) -> QueuedTask {
    common::task(seq, BYTES)
}

const BYTES: usize = 20_000;

/// The next hop the uplink talks to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Peer {
    /// Reads every stream.
    Reads,
    /// 4 KiB of credit per stream, never read.
    Stalls,
    /// The project's own receiver (`quic::receive`) with a 4 KiB payload
    /// limit: every 20 kB task is over it.
    Refuses,
}

/// Runs the uplink of UAV 2 against `peer`; returns the stats and the
/// frames the server read whole.
async fn run(peer: Peer) -> (a2uav_agent::stats::AgentStats, usize) {
    let read = peer == Peer::Reads;
    let dir =
        std::env::temp_dir().join(format!("a2uav-quic-uplink-{}-{peer:?}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    certs::init(&dir, 1).unwrap();
    certs::issue(&dir, Identity::Edge, 1).unwrap();
    certs::issue(&dir, Identity::Uav(2), 1).unwrap();
    let server = FleetTls::load(&dir, Identity::Edge).unwrap();
    let small = Limits {
        max_payload: 4096,
        ..Limits::default()
    };
    let limits = if peer == Peer::Refuses {
        small
    } else {
        Limits::default()
    };
    let mut sc = server.server_config(&limits).unwrap();
    if peer == Peer::Stalls {
        // A stalled next hop: 4 KiB of credit per stream, never read, so no
        // 20 kB task can be acknowledged in full.
        let mut t = a2uav_common::wire::quic::transport_config();
        t.stream_receive_window(4096u32.into());
        sc.transport_config(std::sync::Arc::new(t));
    }
    let ep = quinn::Endpoint::server(sc, "127.0.0.1:0".parse().unwrap()).unwrap();
    let addr = ep.local_addr().unwrap();
    let (got_tx, mut got_rx) = mpsc::unbounded_channel::<usize>();
    tokio::spawn(async move {
        if peer == Peer::Refuses {
            let (frames, _keep) = mpsc::channel(64);
            let refused: OnRefused = Arc::new(|_| {});
            let incoming = ep.accept().await.unwrap();
            receive(incoming, small, Routes::members([2]), frames, refused).await;
            return;
        }
        let conn = ep.accept().await.unwrap().await.unwrap();
        let mut held = Vec::new();
        while let Ok(mut s) = conn.accept_uni().await {
            if read {
                let tx = got_tx.clone();
                tokio::spawn(async move {
                    if let Ok(b) = s.read_to_end(1 << 20).await {
                        let _ = tx.send(b.len());
                    }
                });
            } else {
                held.push(s); // taken, never read
            }
        }
    });
    let (tx, rx) = mpsc::channel(64);
    let (stop_tx, stop_rx) = watch::channel(false);
    let (_up_tx, up_rx) = watch::channel(Upstream {
        addr: addr.to_string(),
        hop: NextHop::Edge,
    });
    let stats = StatsHandle::default();
    // Reading: a deadline no loopback transfer misses, so every task must
    // arrive (or, refused, be refused rather than expire). Stalled: 2 s, far
    // beyond the connection set-up, so each task is sent before its
    // deadline and only then expires in flight.
    let cfg = UplinkConfig {
        deadline_us: if peer == Peer::Stalls {
            2_000_000
        } else {
            60_000_000
        },
        flush: Duration::from_secs(2),
        tls: None,
        queue: 64,
        hopeless_drop: true,
    };
    let tls = FleetTls::load(&dir, Identity::Uav(2)).unwrap();
    let up = tokio::spawn(uplink_quic::run(
        cfg,
        tls,
        up_rx,
        rx,
        stop_rx,
        stats.clone(),
    ));
    for i in 0..10 {
        tx.send(task(i)).await.unwrap();
    }
    // Stop once every task has reached its end (an event, not a timer; the
    // bound only turns a hang into a failure): read whole by the server, or
    // reset by the uplink and counted.
    let mut read_frames = 0;
    let settled = async {
        if read {
            while read_frames < 10 {
                let len = got_rx.recv().await.expect("server gone");
                assert_eq!(len, task(0).frame.len(), "a stream held one whole task");
                read_frames += 1;
            }
        }
        stats.wait_for(|s| s.sent + s.dropped_total() == 10).await
    };
    let st = tokio::time::timeout(Duration::from_secs(20), settled)
        .await
        .unwrap_or_else(|_| panic!("tasks did not settle: {:?}", stats.snapshot()));
    assert_eq!(st.sent + st.dropped_total(), 10);
    let _ = stop_tx.send(true);
    drop(tx);
    up.await.unwrap();
    while got_rx.try_recv().is_ok() {
        read_frames += 1;
    }
    let _ = std::fs::remove_dir_all(&dir);
    (stats.snapshot(), read_frames)
}

#[tokio::test]
async fn every_task_is_one_stream_and_arrives_whole() {
    let (st, read) = run(Peer::Reads).await;
    assert_eq!(st.sent, 10, "{st:?}");
    assert_eq!(read, 10);
    assert_eq!(st.dropped_total(), 0, "{st:?}");
}

#[tokio::test]
async fn streams_not_acknowledged_by_the_deadline_are_reset_and_counted() {
    let (st, _) = run(Peer::Stalls).await;
    assert_eq!(st.sent, 0, "{st:?}");
    assert_eq!(
        st.dropped.get(&DropReason::ExpiredInFlight),
        Some(&10),
        "{st:?}"
    );
}

#[tokio::test]
async fn frames_the_next_hop_refuses_are_counted_as_refused_not_expired() {
    let (st, _) = run(Peer::Refuses).await;
    assert_eq!(st.sent, 0, "{st:?}");
    assert_eq!(st.dropped.get(&DropReason::Refused), Some(&10), "{st:?}");
    assert_eq!(st.dropped_total(), 10, "{st:?}");
}

/// A stop raised while the uplink retries a next hop that never answers,
/// with producers keeping its queue full: the uplink ends at its flush time
/// (its work-first select once never looked at the stop) and counts every
/// task it took as dropped for shutdown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_ends_the_uplink_while_no_next_hop_answers() {
    let dir = std::env::temp_dir().join(format!("a2uav-quic-uplink-{}-silent", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    certs::init(&dir, 1).unwrap();
    certs::issue(&dir, Identity::Uav(2), 1).unwrap();
    // A UDP port held open and never read: every handshake times out.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = silent.local_addr().unwrap();
    let (tx, rx) = mpsc::channel(4);
    let (stop_tx, stop_rx) = watch::channel(false);
    let (_up_tx, up_rx) = watch::channel(Upstream {
        addr: addr.to_string(),
        hop: NextHop::Edge,
    });
    let stats = StatsHandle::default();
    let cfg = UplinkConfig {
        deadline_us: 600_000_000,
        flush: Duration::from_millis(200),
        tls: None,
        queue: 4,
        hopeless_drop: false,
    };
    let tls = FleetTls::load(&dir, Identity::Uav(2)).unwrap();
    let up = tokio::spawn(uplink_quic::run(
        cfg,
        tls,
        up_rx,
        rx,
        stop_rx,
        stats.clone(),
    ));
    common::stop_while_the_hop_is_down(up, tx, stop_tx, &stats).await;
    drop(silent);
    let _ = std::fs::remove_dir_all(&dir);
}
