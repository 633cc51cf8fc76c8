//! The uplink over QUIC: one connection to the next hop, one
//! unidirectional stream per task.
//!
//! Same queue and the same accounting as the TCP uplink ([`crate::uplink`]),
//! but a task is no longer stuck behind the one before it: each stream is
//! independent, streams are prioritised by deadline (earliest first), and a
//! stream still unacknowledged when its task's deadline passes is reset, so
//! its bytes stop competing with tasks that can still make it. Those count
//! as `expired_in_flight`. A task whose stream fails because the connection
//! was lost goes back to the front of the line for the next connection.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use a2uav_common::clock::now_us;
use a2uav_common::planning::deadline::on_time;
use a2uav_common::planning::vocabulary::NextHop;
use a2uav_common::wire::pki::{FleetTls, Identity};
use a2uav_common::wire::quic::{RESET_EXPIRED, STOP_REFUSED};
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::{Instant, sleep, sleep_until, timeout};
use tracing::{debug, info, warn};

use crate::stats::{DropReason, StatsHandle};
use crate::uplink::{Backoff, QueuedTask, UplinkConfig, Upstream};

/// Streams in flight at once (the connection allows 256).
const IN_FLIGHT: usize = 128;

async fn resolve(addr: &str) -> Option<SocketAddr> {
    tokio::net::lookup_host(addr).await.ok()?.next()
}

enum Outcome {
    Delivered(usize),
    Expired,
    /// The next hop stopped the stream with `STOP_REFUSED` (over its limits).
    Refused,
    /// Connection lost before the peer had it: try again.
    Retry(QueuedTask),
    Shutdown,
}

async fn send_one(
    conn: quinn::Connection,
    task: QueuedTask,
    deadline_us: u64,
    base_us: u64,
    hard_stop: watch::Receiver<bool>,
) -> Outcome {
    let left = (task.created_us + deadline_us).saturating_sub(now_us());
    let expires = Instant::now() + Duration::from_micros(left);
    let mut stream = match conn.open_uni().await {
        Ok(s) => s,
        Err(_) => return Outcome::Retry(task),
    };
    // Earliest deadline first: later tasks get lower priority.
    let prio = -(((task.created_us + deadline_us).saturating_sub(base_us) / 1000) as i64)
        .clamp(0, i64::from(i32::MAX)) as i32;
    let _ = stream.set_priority(prio);
    let len = task.frame.len();
    let mut hard_stop = hard_stop;
    // Err(Some(code)): the next hop stopped the stream with `code`.
    let delivered = async {
        match stream.write_all(&task.frame).await {
            Ok(()) => {}
            Err(quinn::WriteError::Stopped(code)) => return Err(Some(code)),
            Err(_) => return Err(None),
        }
        stream.finish().map_err(|_| None)?;
        match stream.stopped().await {
            Ok(None) => Ok(()),
            Ok(Some(code)) => Err(Some(code)),
            Err(_) => Err(None),
        }
    };
    tokio::select! {
        r = delivered => match r {
            Ok(()) => Outcome::Delivered(len),
            Err(Some(code)) if code == STOP_REFUSED.into() => Outcome::Refused,
            Err(_) if conn.close_reason().is_some() => Outcome::Retry(task),
            Err(_) => Outcome::Expired,
        },
        () = sleep_until(expires) => {
            let _ = stream.reset(RESET_EXPIRED.into());
            Outcome::Expired
        }
        _ = hard_stop.changed() => {
            let _ = stream.reset(RESET_EXPIRED.into());
            Outcome::Shutdown
        }
    }
}

/// Sends queued frames over QUIC until the queue closes or, after `stop`,
/// the flush time runs out (see [`crate::uplink::run`]).
pub async fn run(
    cfg: UplinkConfig,
    tls: FleetTls,
    mut upstream: watch::Receiver<Upstream>,
    mut rx: mpsc::Receiver<QueuedTask>,
    mut stop: watch::Receiver<bool>,
    stats: StatsHandle,
) {
    let client = match tls.client_config() {
        Ok(c) => c,
        Err(e) => {
            warn!(error = %e, "QUIC client configuration failed; nothing will be sent");
            return;
        }
    };
    let bind: SocketAddr = ([0, 0, 0, 0], 0).into();
    let mut endpoint = match quinn::Endpoint::client(bind) {
        Ok(e) => e,
        Err(e) => {
            warn!(error = %e, "cannot open a QUIC endpoint; nothing will be sent");
            return;
        }
    };
    endpoint.set_default_client_config(client);
    let base_us = now_us();
    let mut target = upstream.borrow_and_update().clone();
    let mut conn: Option<quinn::Connection> = None;
    let mut backoff = Backoff::new();
    let (retry_tx, mut retry_rx) = mpsc::unbounded_channel::<QueuedTask>();
    let (kill_tx, kill_rx) = watch::channel(false);
    let slots = Arc::new(Semaphore::new(IN_FLIGHT));
    // Each stream's origin UAV and next hop, with its outcome.
    let mut streams: JoinSet<(u32, NextHop, Outcome)> = JoinSet::new();
    let mut hard_stop = Instant::now() + Duration::from_secs(86_400 * 365);
    let mut stopping = false;
    let mut queue_open = true;

    let account = |r: Result<(u32, NextHop, Outcome), tokio::task::JoinError>| match r {
        Ok((o, hop, Outcome::Delivered(n))) => stats.sent_task(o, hop, n),
        Ok((o, _, Outcome::Expired)) => stats.drop_task(DropReason::ExpiredInFlight, Some(o)),
        Ok((o, _, Outcome::Refused)) => stats.drop_task(DropReason::Refused, Some(o)),
        Ok((_, _, Outcome::Retry(t))) => {
            let _ = retry_tx.send(t);
        }
        Ok((o, _, Outcome::Shutdown)) => stats.drop_task(DropReason::Shutdown, Some(o)),
        // A stream task that panicked: its origin went with it.
        Err(_) => stats.drop_task(DropReason::Shutdown, None),
    };
    loop {
        while let Some(r) = streams.try_join_next() {
            account(r);
        }
        if !queue_open && streams.is_empty() && retry_rx.is_empty() {
            break;
        }
        let task = tokio::select! {
            biased;
            Some(t) = retry_rx.recv() => t,
            t = rx.recv(), if queue_open => match t {
                Some(t) => t,
                None => { queue_open = false; continue; }
            },
            Some(r) = streams.join_next(), if !streams.is_empty() => {
                account(r);
                continue;
            }
            _ = stop.changed(), if !stopping => {
                stopping = true;
                hard_stop = Instant::now() + cfg.flush;
                continue;
            }
            () = sleep_until(hard_stop) => break,
        };
        if upstream.has_changed().unwrap_or(false) {
            let next = upstream.borrow_and_update().clone();
            if next != target {
                info!(from = %target.addr, to = %next.addr, "next hop changed");
                if let Some(c) = conn.take() {
                    c.close(0u32.into(), b"next hop changed");
                }
                backoff.reset();
                target = next;
            }
        }
        if !on_time(task.created_us, now_us(), cfg.deadline_us) {
            stats.drop_task(DropReason::Expired, Some(task.origin));
            continue;
        }
        if conn.as_ref().is_some_and(|c| c.close_reason().is_some()) {
            warn!(upstream = %target.addr, "lost the QUIC next hop; reconnecting");
            stats.update(|s| s.reconnects += 1);
            conn = None;
        }
        if conn.is_none() {
            let name = Identity::from(target.hop).dns_name();
            let connected = match resolve(&target.addr).await {
                Some(a) => match endpoint.connect(a, &name) {
                    Ok(c) => timeout(Duration::from_secs(3), c)
                        .await
                        .ok()
                        .and_then(Result::ok),
                    Err(e) => {
                        warn!(upstream = %target.addr, error = %e, "cannot start a QUIC connection");
                        None
                    }
                },
                None => None,
            };
            match connected {
                Some(c) => {
                    info!(upstream = %target.addr, peer = %name, "QUIC connected to next hop");
                    backoff.reset();
                    conn = Some(c);
                }
                None => {
                    let d = backoff.next_delay();
                    debug!(upstream = %target.addr, retry_in = ?d, "next hop unreachable over QUIC");
                    if Instant::now() + d >= hard_stop {
                        stats.drop_task(DropReason::Shutdown, Some(task.origin));
                        break;
                    }
                    let _ = retry_tx.send(task);
                    sleep(d).await;
                    continue;
                }
            }
        }
        let Some(c) = conn.clone() else { continue };
        let Ok(permit) = slots.clone().acquire_owned().await else {
            break;
        };
        let (deadline_us, kill) = (cfg.deadline_us, kill_rx.clone());
        let (origin, hop) = (task.origin, target.hop);
        streams.spawn(async move {
            let r = send_one(c, task, deadline_us, base_us, kill).await;
            drop(permit);
            (origin, hop, r)
        });
    }
    // Out of time: reset whatever is still in flight, count what is left
    // (a stream that wants a retry now has nowhere to go: shutdown).
    let _ = kill_tx.send(true);
    while let Some(r) = streams.join_next().await {
        account(r);
    }
    while let Ok(t) = retry_rx.try_recv() {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    rx.close();
    while let Ok(t) = rx.try_recv() {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    if let Some(c) = conn {
        c.close(0u32.into(), b"bye");
    }
    let _ = timeout(Duration::from_millis(500), endpoint.wait_idle()).await;
}
