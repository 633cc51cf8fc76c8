//! The uplink over QUIC: one connection to the next hop, one
//! unidirectional stream per task.
//!
//! Same policy ([`crate::uplink_policy`]) and the same accounting as the
//! TCP uplink ([`crate::uplink`]), but a task is no longer stuck behind the one before it: each stream is
//! independent, streams are prioritised by deadline (earliest first), and a
//! stream still unacknowledged when its task's deadline passes is reset, so
//! its bytes stop competing with tasks that can still make it. Those count
//! as `expired_in_flight`. A task whose stream fails because the connection
//! was lost goes back to the front of the line for the next connection.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use a2uav_common::clock::now_us;
use a2uav_common::planning::vocabulary::NextHop;
use a2uav_common::wire::pki::{FleetTls, Identity};
use a2uav_common::wire::quic::{RESET_EXPIRED, STOP_REFUSED};
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::{Instant, sleep_until, timeout};
use tracing::{debug, info, warn};

use crate::stats::{DropReason, StatsHandle};
use crate::uplink::{
    Backoff, Flush, QueuedTask, UplinkConfig, Upstream, intake, publish, wait_out_backoff,
};
use crate::uplink_policy::{Next, UplinkPolicy};

/// Streams in flight at once (the connection allows 256).
const IN_FLIGHT: usize = 128;

async fn resolve(addr: &str) -> Option<SocketAddr> {
    tokio::net::lookup_host(addr).await.ok()?.next()
}

enum Outcome {
    /// The peer acknowledged the whole stream: bytes, and the µs the
    /// send began and ended (for the link meter).
    Delivered(usize, u64, u64),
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
    let start_us = now_us();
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
            Ok(()) => Outcome::Delivered(len, start_us, now_us()),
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
/// the flush time runs out (see [`crate::uplink::run`]). Tasks move from
/// the channel into the [`UplinkPolicy`], which picks the next one
/// whenever a stream slot is free (and drops the expired and hopeless).
pub async fn run(
    cfg: UplinkConfig,
    tls: FleetTls,
    mut upstream: watch::Receiver<Upstream>,
    mut rx: mpsc::Receiver<QueuedTask>,
    stop: watch::Receiver<bool>,
    stats: StatsHandle,
) {
    let mut flush = Flush::new(stop, cfg.flush);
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
    let mut policy = UplinkPolicy::new(cfg.deadline_us, cfg.queue, cfg.hopeless_drop);
    let mut target = upstream.borrow_and_update().clone();
    let mut conn: Option<quinn::Connection> = None;
    let mut backoff = Backoff::new();
    let (kill_tx, kill_rx) = watch::channel(false);
    let slots = Arc::new(Semaphore::new(IN_FLIGHT));
    // Each stream's origin UAV and next hop, with its outcome.
    let mut streams: JoinSet<(u32, NextHop, Outcome)> = JoinSet::new();
    let mut open = true;

    let account = |policy: &mut UplinkPolicy,
                   r: Result<(u32, NextHop, Outcome), tokio::task::JoinError>| {
        match r {
            Ok((o, hop, Outcome::Delivered(n, start, end))) => {
                policy.sent(n, start, end);
                stats.sent_task(o, hop, n);
            }
            Ok((o, _, Outcome::Expired)) => stats.drop_task(DropReason::ExpiredInFlight, Some(o)),
            Ok((o, _, Outcome::Refused)) => stats.drop_task(DropReason::Refused, Some(o)),
            // Back into the queue, for the next connection.
            Ok((_, _, Outcome::Retry(t))) => policy.push(t, now_us()),
            Ok((o, _, Outcome::Shutdown)) => stats.drop_task(DropReason::Shutdown, Some(o)),
            // A stream task that panicked: its origin went with it.
            Err(_) => stats.drop_task(DropReason::Shutdown, None),
        }
        publish(&stats, policy);
    };
    loop {
        while let Some(r) = streams.try_join_next() {
            account(&mut policy, r);
        }
        intake(&mut rx, &mut policy, &mut open);
        if !open && streams.is_empty() && policy.is_empty() {
            break;
        }
        // The select below is biased towards work: a stop raised while
        // there always is some must be seen here.
        flush.poll();
        let (stopping, hard_stop) = (flush.stopping(), flush.deadline());
        if Instant::now() >= hard_stop {
            break;
        }
        let permit = tokio::select! {
            biased;
            Some(r) = streams.join_next(), if !streams.is_empty() => {
                account(&mut policy, r);
                continue;
            }
            p = slots.clone().acquire_owned(), if !policy.is_empty() => match p {
                Ok(p) => p,
                Err(_) => break,
            },
            t = rx.recv(), if open && policy.has_room() => {
                match t {
                    Some(t) => policy.push(t, now_us()),
                    None => open = false,
                }
                continue;
            }
            () = flush.raised(), if !stopping => continue,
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
        if conn.as_ref().is_some_and(|c| c.close_reason().is_some()) {
            warn!(upstream = %target.addr, "lost the QUIC next hop; reconnecting");
            stats.update(|s| s.reconnects += 1);
            conn = None;
        }
        if conn.is_none() {
            let name = Identity::from(target.hop).dns_name();
            // The lookup and the handshake end with the flush time too.
            let attempt = async {
                let a = resolve(&target.addr).await?;
                match endpoint.connect(a, &name) {
                    Ok(c) => c.await.ok(),
                    Err(e) => {
                        warn!(upstream = %target.addr, error = %e, "cannot start a QUIC connection");
                        None
                    }
                }
            };
            let connected = flush
                .bounded(Duration::from_secs(3), attempt)
                .await
                .flatten();
            match connected {
                Some(c) => {
                    info!(upstream = %target.addr, peer = %name, "QUIC connected to next hop");
                    backoff.reset();
                    conn = Some(c);
                }
                None => {
                    let d = backoff.next_delay();
                    debug!(upstream = %target.addr, retry_in = ?d, "next hop unreachable over QUIC");
                    if Instant::now() + d >= flush.deadline() {
                        break;
                    }
                    // The queue keeps its tasks, less those that die
                    // meanwhile, and keeps taking new ones.
                    wait_out_backoff(d, &mut rx, &mut policy, &mut open, &stats, &mut flush).await;
                    continue;
                }
            }
        }
        let task = match policy.next(now_us()) {
            Next::Send(t) => t,
            Next::Drop(t, reason) => {
                stats.drop_task(reason, Some(t.origin));
                publish(&stats, &mut policy);
                continue;
            }
            Next::Idle => continue,
        };
        let Some(c) = conn.clone() else {
            policy.push(task, now_us());
            continue;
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
        account(&mut policy, r);
    }
    for t in policy.drain() {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    rx.close();
    while let Some(t) = rx.recv().await {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    publish(&stats, &mut policy);
    if let Some(c) = conn {
        c.close(0u32.into(), b"bye");
    }
    let _ = timeout(Duration::from_millis(500), endpoint.wait_idle()).await;
}
