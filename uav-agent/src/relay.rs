//! The relay listener: children connect here and their task frames are
//! forwarded upstream byte for byte (no re-encoding, no re-stamping).
//!
//! A child that sends garbage, an oversized length or an unknown version is
//! logged by address and disconnected; the listener and every other child
//! keep going. Frames accepted before the bad one stay queued.

use std::net::SocketAddr;

use a2uav_common::connection::FrameReader;
use a2uav_common::uav_to_edge::{Limits, peek_route};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tracing::{debug, info, warn};

use crate::stats::StatsHandle;
use crate::uplink::QueuedTask;

/// Accepts children until `stop` is raised; returns the readers still
/// running so the caller can bound how long they may drain.
pub async fn accept(
    listener: TcpListener,
    tx: mpsc::Sender<QueuedTask>,
    limits: Limits,
    mut stop: watch::Receiver<bool>,
    stats: StatsHandle,
) -> JoinSet<()> {
    let mut readers = JoinSet::new();
    loop {
        tokio::select! {
            r = listener.accept() => match r {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    readers.spawn(read_child(stream, peer, tx.clone(), limits, stats.clone()));
                }
                Err(e) => warn!(error = %e, "accept failed"),
            },
            _ = stop.changed() => break,
        }
        // Reap finished readers so the set does not grow with churn.
        while readers.try_join_next().is_some() {}
    }
    readers
}

async fn read_child(
    stream: TcpStream,
    peer: SocketAddr,
    tx: mpsc::Sender<QueuedTask>,
    limits: Limits,
    stats: StatsHandle,
) {
    info!(%peer, "child connected");
    let mut reader = FrameReader::new(stream, limits);
    loop {
        match reader.next_frame().await {
            Ok(Some(frame)) => {
                let Some((origin, task_id, created_us)) = peek_route(&frame) else {
                    continue;
                };
                debug!(%peer, origin, task_id, "relaying");
                stats.update(|s| s.relayed_in += 1);
                if tx.send(QueuedTask { frame, created_us }).await.is_err() {
                    // Uplink closed for shutdown; it counts what it could not send.
                    stats.drop_task(crate::stats::DropReason::Shutdown);
                    return;
                }
            }
            Ok(None) => {
                info!(%peer, "child disconnected");
                return;
            }
            Err(e) => {
                warn!(%peer, error = %e, "closing child connection");
                stats.update(|s| s.bad_child_connections += 1);
                return;
            }
        }
    }
}
