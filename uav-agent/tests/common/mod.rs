//! What the uplink tests share: a task of UAV 2 for target 1.

use std::time::Duration;

use a2uav_agent::stats::{DropReason, StatsHandle};
use a2uav_agent::uplink::QueuedTask;
use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};
use tokio::sync::{mpsc, watch};

/// Task `seq` of UAV 2, created now, with a payload of `bytes`.
pub fn task(seq: u64, bytes: usize) -> QueuedTask {
    let created_us = now_us();
    QueuedTask {
        frame: encode(&Task {
            header: TaskHeader {
                task_id: seq,
                origin_uav: 2,
                target_id: 1,
                level: CompressionLevel::new(10).unwrap(),
                created_us,
                scenario: "all".into(),
                ground_truth: None,
            },
            payload: vec![7; bytes],
        }),
        created_us,
        origin: 2,
    }
}

/// Feeds `up`, an uplink whose next hop is down, without letting up (a
/// relay's children); once it waits out a backoff with a full queue, raises
/// the stop. The uplink must end within 4 s (its flush time is 200 ms; one
/// capped backoff is 5 s, so a stop seen only after a backoff fails here),
/// send nothing, and count every task it took as dropped for shutdown.
pub async fn stop_while_the_hop_is_down(
    up: tokio::task::JoinHandle<()>,
    tx: mpsc::Sender<QueuedTask>,
    stop_tx: watch::Sender<bool>,
    stats: &StatsHandle,
) {
    let producer = tokio::spawn(async move {
        let mut taken = 0u64;
        while tx.send(task(taken, 1000)).await.is_ok() {
            taken += 1;
        }
        taken
    });
    tokio::time::timeout(
        Duration::from_secs(30),
        stats.wait_for(|s| s.link.queued >= 3),
    )
    .await
    .unwrap_or_else(|_| panic!("the queue never filled: {:?}", stats.snapshot()));
    let _ = stop_tx.send(true);
    tokio::time::timeout(Duration::from_secs(4), up)
        .await
        .unwrap_or_else(|_| panic!("the uplink ignored the stop: {:?}", stats.snapshot()))
        .unwrap();
    let taken = producer.await.unwrap();
    let st = stats.snapshot();
    assert_eq!(st.sent, 0, "{st:?}");
    assert_eq!(
        st.dropped.get(&DropReason::Shutdown).copied().unwrap_or(0),
        taken,
        "every task taken ended as dropped for shutdown: {st:?}"
    );
}
