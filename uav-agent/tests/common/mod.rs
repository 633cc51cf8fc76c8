//! What the uplink tests share: a task of UAV 2 for target 1.

use a2uav_agent::uplink::QueuedTask;
use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};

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
