//! The relay listener: children connect here and their task frames are
//! forwarded upstream byte for byte (no re-encoding, no re-stamping).
//!
//! A child that sends garbage, an oversized length or an unknown version is
//! logged by address and disconnected; the listener and every other child
//! keep going. Frames accepted before the bad one stay queued.
//!
//! With `[tcp] tls = true` a child must first complete a TLS 1.3 handshake
//! with a fleet certificate (bounded in time) and may then hand over only
//! frames whose route reaches this relay through it
//! ([`a2uav_common::wire::tls`]; with plans over MAVLink the relay knows
//! only the fleet's members and leaves that check to the edge).

use std::net::SocketAddr;

use std::sync::Arc;

use a2uav_common::wire::connection::FrameReader;
use a2uav_common::wire::pki::Identity;
use a2uav_common::wire::tls::{TcpTls, admit};
use tokio::io::AsyncRead;

use a2uav_common::wire::admission::Routes;
use a2uav_common::wire::quic::{OnRefused, QuicFrame, receive};
use a2uav_common::wire::uav_to_edge::{Limits, peek_route};
use tokio::net::TcpListener;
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
    tls: Option<(TcpTls, Routes)>,
    mut stop: watch::Receiver<bool>,
    stats: StatsHandle,
) -> JoinSet<()> {
    let mut readers = JoinSet::new();
    loop {
        tokio::select! {
            r = listener.accept() => match r {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    let (tx, stats) = (tx.clone(), stats.clone());
                    match tls.clone() {
                        None => {
                            readers.spawn(read_child(stream, peer, None, tx, limits, stats));
                        }
                        Some((t, routes)) => {
                            readers.spawn(async move {
                                match t.accept(stream).await {
                                    Ok((s, id)) => read_child(s, peer, Some((id, routes)), tx, limits, stats).await,
                                    Err(r) => {
                                        warn!(%peer, why = %r.why, error = %r.detail, "TLS child refused");
                                        stats.update(|s| s.bad_child_connections += 1);
                                    }
                                }
                            });
                        }
                    }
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

/// Accepts QUIC children until `stop` is raised: each authenticated UAV's
/// streams become frames for the uplink (see [`a2uav_common::wire::quic::receive`]).
pub async fn accept_quic(
    endpoint: quinn::Endpoint,
    tx: mpsc::Sender<QueuedTask>,
    limits: Limits,
    routes: Routes,
    mut stop: watch::Receiver<bool>,
    stats: StatsHandle,
) -> JoinSet<()> {
    let mut readers = JoinSet::new();
    let (frames_tx, mut frames_rx) = mpsc::channel::<QuicFrame>(64);
    let refused: OnRefused = {
        let stats = stats.clone();
        Arc::new(move |_why| stats.update(|s| s.bad_child_connections += 1))
    };
    {
        let stats = stats.clone();
        let ep = endpoint.clone();
        readers.spawn(async move {
            // Holds the endpoint open while children drain after `stop`.
            let _ep = ep;
            while let Some(f) = frames_rx.recv().await {
                debug!(origin = f.origin, task_id = f.task_id, "relaying (QUIC)");
                stats.update(|s| s.relayed_in += 1);
                let t = QueuedTask {
                    frame: f.frame,
                    created_us: f.created_us,
                    origin: f.origin,
                };
                if tx.send(t).await.is_err() {
                    stats.drop_task(crate::stats::DropReason::Shutdown, Some(f.origin));
                }
            }
        });
    }
    loop {
        tokio::select! {
            Some(incoming) = endpoint.accept() => {
                readers.spawn(receive(incoming, limits, routes.clone(), frames_tx.clone(), refused.clone()));
            }
            _ = stop.changed() => break,
        }
        while readers.try_join_next().is_some() {}
    }
    // No new children; those connected may drain until the readers stop.
    endpoint.set_server_config(None);
    readers
}

async fn read_child<S: AsyncRead + Unpin>(
    stream: S,
    peer: SocketAddr,
    authenticated: Option<(Identity, Routes)>,
    tx: mpsc::Sender<QueuedTask>,
    limits: Limits,
    stats: StatsHandle,
) {
    match &authenticated {
        Some((id, _)) => info!(%peer, identity = %id, "child connected (TLS)"),
        None => info!(%peer, "child connected"),
    }
    let mut reader = FrameReader::new(stream, limits);
    loop {
        match reader.next_frame().await {
            Ok(Some(frame)) => {
                if let Some((id, routes)) = &authenticated {
                    if let Err(r) = admit(routes, *id, &frame) {
                        warn!(%peer, identity = %id, why = %r.why, error = %r.detail, "frame refused; closing child connection");
                        stats.update(|s| s.bad_child_connections += 1);
                        return;
                    }
                }
                let Some((origin, task_id, created_us)) = peek_route(&frame) else {
                    continue;
                };
                debug!(%peer, origin, task_id, "relaying");
                stats.update(|s| s.relayed_in += 1);
                let t = QueuedTask {
                    frame,
                    created_us,
                    origin,
                };
                if tx.send(t).await.is_err() {
                    // Uplink closed for shutdown; it counts what it could not send.
                    stats.drop_task(crate::stats::DropReason::Shutdown, Some(origin));
                    return;
                }
            }
            Ok(None) => {
                info!(%peer, "child disconnected");
                return;
            }
            Err(e) => {
                let identity = authenticated.as_ref().map(|(id, _)| id.to_string());
                warn!(%peer, identity = identity.as_deref().unwrap_or("-"), error = %e, "closing child connection");
                stats.update(|s| s.bad_child_connections += 1);
                return;
            }
        }
    }
}
