//! A watcher's task generator: frames from the source, JPEG at the assigned
//! level, stamped at capture, queued for the uplink.
//!
//! Runs on its own thread because encoding is CPU work. Paced at the
//! configured frame rate without drift (`next += period`, never catching up
//! with a burst after a stall), optionally stopping after a fixed number of
//! tasks, as the paper's experiments do (500 per target).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

use crate::encoder::JpegEncoder;
use crate::source::FrameSource;
use crate::stats::{DropReason, StatsHandle};
use crate::uplink::QueuedTask;

#[derive(Debug, Clone)]
pub struct GeneratorConfig {
    pub uav_id: u32,
    pub fps: f64,
    /// Scale frames down to this shorter side before encoding
    /// ([`JpegEncoder::with_shorter_side`]).
    pub encode_shorter_side: Option<u32>,
    /// Stop after this many tasks (`None` = until shutdown).
    pub tasks: Option<u64>,
}

/// What to watch now; the control plane changes it when a plan arrives.
#[derive(Debug, Clone, PartialEq)]
pub struct Watching {
    pub target_id: u32,
    pub scenario: String,
    pub level: CompressionLevel,
}

/// Opens the frame source for a scenario.
pub type OpenSource<'a> = dyn FnMut(&str) -> Option<Box<dyn FrameSource>> + 'a;

/// Generates tasks until `stop` is set, the task budget is spent or the
/// queue closes; pauses while `watching` is `None` and reopens the source
/// when the scenario changes. Returns how many tasks were created.
pub fn run(
    cfg: &GeneratorConfig,
    watching: &watch::Receiver<Option<Watching>>,
    open: &mut OpenSource<'_>,
    tx: &mpsc::Sender<QueuedTask>,
    stop: &Arc<AtomicBool>,
    stats: &StatsHandle,
) -> u64 {
    let mut encoder = match JpegEncoder::new() {
        Ok(e) => e.with_shorter_side(cfg.encode_shorter_side),
        Err(e) => {
            warn!(error = %e, "cannot start the JPEG encoder; generating nothing");
            return 0;
        }
    };
    let period = Duration::from_secs_f64(1.0 / cfg.fps);
    let mut next = Instant::now();
    let mut created = 0u64;
    let mut current: Option<(String, Box<dyn FrameSource>)> = None;
    while !stop.load(Ordering::Relaxed) && cfg.tasks.is_none_or(|n| created < n) {
        let Some(w) = watching.borrow().clone() else {
            std::thread::sleep(Duration::from_millis(20));
            next = Instant::now();
            continue;
        };
        if current.as_ref().is_none_or(|(s, _)| *s != w.scenario) {
            match open(&w.scenario) {
                Some(src) => {
                    info!(source = %src.describe(), scenario = %w.scenario, level = %w.level, target = w.target_id, "watching");
                    current = Some((w.scenario.clone(), src));
                }
                None => {
                    std::thread::sleep(Duration::from_millis(200));
                    continue;
                }
            }
        }
        let Some((_, source)) = current.as_mut() else {
            continue;
        };
        let frame = source.next_frame();
        let created_us = now_us();
        let task_id = created;
        created += 1;
        stats.update(|s| s.generated += 1);
        let payload = match encoder.encode(frame.image, w.level) {
            Ok(p) => p,
            Err(e) => {
                warn!(error = %e, task_id, "encode failed");
                stats.drop_task(DropReason::EncodeFailed, Some(cfg.uav_id));
                continue;
            }
        };
        let frame = encode(&Task {
            header: TaskHeader {
                task_id,
                origin_uav: cfg.uav_id,
                target_id: w.target_id,
                level: w.level,
                created_us,
                scenario: w.scenario.clone(),
                ground_truth: frame.ground_truth,
            },
            payload,
        });
        // Blocks while the queue is full: backpressure from the link.
        let task = QueuedTask {
            frame,
            created_us,
            origin: cfg.uav_id,
        };
        if tx.blocking_send(task).is_err() {
            stats.drop_task(DropReason::Shutdown, Some(cfg.uav_id));
            break;
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    created
}
