//! The link to this UAV's next hop: one TCP connection, re-established with
//! exponential backoff, fed by a bounded queue.
//!
//! The queue is the only buffer between the sources (own camera, children)
//! and the radio. It is bounded, so a slow link pushes back on producers
//! instead of growing memory. Which task goes next, and which are dropped
//! instead of sent (expired, or hopeless at the hop's measured rate), is
//! the sans-IO [`crate::uplink_policy`] shared with the QUIC uplink: a
//! task sent after its deadline would only spend bandwidth other tasks
//! could still use. The socket's unsent bytes are bounded
//! ([`NOTSENT_LOWAT`]) so that the kernel's buffer does not become a
//! second, unordered queue.
//!
//! With `[tcp] tls = true` the connection is TLS 1.3 with the fleet CA
//! ([`a2uav_common::wire::tls`]), and the next hop must present the
//! certificate of the UAV (or edge) the plan names.

use std::time::Duration;

use a2uav_common::planning::deadline::on_time;
use a2uav_common::planning::vocabulary::NextHop;
use a2uav_common::wire::pki::Identity;
use a2uav_common::wire::tls::TcpTls;
use tokio::io::{AsyncWrite, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::{mpsc, watch};
use tokio::time::{Instant, sleep_until, timeout};
use tracing::{debug, info, warn};

use crate::stats::{DropReason, StatsHandle};
use crate::uplink_policy::{Next, UplinkPolicy};
use a2uav_common::clock::now_us;

/// A frame waiting to go upstream.
#[derive(Debug)]
pub struct QueuedTask {
    pub frame: Vec<u8>,
    pub created_us: u64,
    /// The UAV that created it.
    pub origin: u32,
}

/// Reconnect delays: 100 ms doubling to 5 s.
#[derive(Clone, Copy, Debug)]
pub struct Backoff {
    next: Duration,
}

impl Backoff {
    const FIRST: Duration = Duration::from_millis(100);
    const MAX: Duration = Duration::from_secs(5);

    pub fn new() -> Self {
        Self { next: Self::FIRST }
    }

    /// The delay to wait now; the following one doubles, up to 5 s.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(Self::MAX);
        d
    }

    pub fn reset(&mut self) {
        self.next = Self::FIRST;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new()
    }
}

/// Where the uplink sends: the next hop's address and who it is (QUIC
/// checks the certificate against it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Upstream {
    pub addr: String,
    pub hop: NextHop,
}

#[derive(Debug, Clone)]
pub struct UplinkConfig {
    pub deadline_us: u64,
    /// How long to keep sending after shutdown begins.
    pub flush: Duration,
    /// TLS on the TCP connection; `None`: plain TCP.
    pub tls: Option<TcpTls>,
    /// Tasks the policy holds (the agent's `queue`).
    pub queue: usize,
    /// Drop tasks the hop cannot carry in time ([`crate::uplink_policy`]).
    pub hopeless_drop: bool,
}

/// The connection to the next hop, plain or TLS.
type Conn = Box<dyn AsyncWrite + Unpin + Send>;

/// Unsent bytes the kernel may hold for the connection. Without a bound
/// the send buffer (autotuned to megabytes) would be a FIFO of seconds at
/// a cut link's rate, beyond the reach of deadline ordering and of the
/// rate measurement; with it a write completes when the kernel is nearly
/// done with the bytes before it.
pub const NOTSENT_LOWAT: u32 = 16 * 1024;

/// Bytes in `fd`'s TCP send queue, sent or not, not yet acknowledged
/// (`SIOCOUTQ`); 0 when it cannot be read.
fn send_queue_bytes(fd: std::os::fd::RawFd) -> u64 {
    let mut n: libc::c_int = 0;
    // SAFETY: `fd` is the socket of the connection the caller holds open,
    // and SIOCOUTQ (= TIOCOUTQ on Linux) writes one c_int through the
    // pointer, which points at `n`.
    #[allow(unsafe_code)]
    let r = unsafe { libc::ioctl(fd, libc::TIOCOUTQ, &mut n as *mut libc::c_int) };
    if r == 0 { n.max(0) as u64 } else { 0 }
}

/// Connects to `target` (and, with TLS, authenticates it as `hop`).
async fn connect(
    target: &str,
    hop: NextHop,
    tls: Option<&TcpTls>,
) -> std::io::Result<(Conn, std::os::fd::RawFd)> {
    use std::os::fd::AsRawFd;
    let s = TcpStream::connect(target).await?;
    let fd = s.as_raw_fd();
    let _ = s.set_nodelay(true);
    if let Err(e) = socket2::SockRef::from(&s).set_tcp_notsent_lowat(NOTSENT_LOWAT) {
        debug!(error = %e, "TCP_NOTSENT_LOWAT not set");
    }
    let conn: Conn = match tls {
        None => Box::new(s),
        Some(t) => Box::new(t.connect(s, Identity::from(hop)).await?),
    };
    Ok((conn, fd))
}

/// When the uplink must give up: shutdown (`stop` raised) starts the
/// flush time, and the deadline is its end.
///
/// Every wait of the uplinks (idle, a write, a reconnect backoff) watches
/// it, and every pass of their loops [`polls`](Self::poll) it: a loop that
/// never waits (a relay's children keep the queue full while the next hop
/// refuses connections) would otherwise never see the stop, and the agent
/// would ignore SIGTERM for as long as the hop stays down.
pub(crate) struct Flush {
    stop: watch::Receiver<bool>,
    flush: Duration,
    deadline: Option<Instant>,
}

impl Flush {
    pub(crate) fn new(stop: watch::Receiver<bool>, flush: Duration) -> Self {
        Self {
            stop,
            flush,
            deadline: None,
        }
    }

    fn begin(&mut self) {
        if self.deadline.is_none() {
            self.deadline = Some(Instant::now() + self.flush);
        }
    }

    /// Notes a stop raised meanwhile (or its sender gone), without waiting.
    pub(crate) fn poll(&mut self) {
        if self.deadline.is_none() && (*self.stop.borrow() || self.stop.has_changed().is_err()) {
            self.begin();
        }
    }

    /// Runs `fut` for at most `limit`, and never past the flush time,
    /// noticing a stop raised meanwhile (which starts the flush time);
    /// `None` when the time ran out.
    pub(crate) async fn bounded<F: std::future::Future>(
        &mut self,
        limit: Duration,
        fut: F,
    ) -> Option<F::Output> {
        let give_up = Instant::now() + limit;
        tokio::pin!(fut);
        loop {
            let (stopping, until) = (self.stopping(), give_up.min(self.deadline()));
            tokio::select! {
                r = &mut fut => return Some(r),
                () = self.raised(), if !stopping => {}
                () = sleep_until(until) => return None,
            }
        }
    }

    pub(crate) fn stopping(&self) -> bool {
        self.deadline.is_some()
    }

    /// The end of the flush time; far in the future before shutdown.
    pub(crate) fn deadline(&self) -> Instant {
        self.deadline
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(86_400 * 365))
    }

    /// Resolves when shutdown begins (or the stop's sender is gone); only
    /// for a `select!` branch guarded by `!stopping()`.
    pub(crate) async fn raised(&mut self) {
        while !*self.stop.borrow_and_update() {
            if self.stop.changed().await.is_err() {
                break;
            }
        }
        self.begin();
    }
}

/// Tasks the channel in front of the uplink holds while the policy is
/// full: the bound on what waits at this UAV is `queue` + this.
pub const HANDOFF: usize = 8;

/// Sends queued frames to `upstream` (`host:port` of the next hop's task
/// listener; a new value, from a new plan, moves the link to the new
/// parent) until the queue closes (every producer gone) or, once `stop` is
/// raised, the flush time runs out. Whatever is still queued then is
/// counted as dropped for shutdown.
///
/// What to send next, and what to drop, is the [`UplinkPolicy`]'s call;
/// tasks keep moving from the channel into it while a write is under way.
pub async fn run(
    cfg: UplinkConfig,
    mut upstream: watch::Receiver<Upstream>,
    mut rx: mpsc::Receiver<QueuedTask>,
    stop: watch::Receiver<bool>,
    stats: StatsHandle,
) {
    let mut policy = UplinkPolicy::new(cfg.deadline_us, cfg.queue, cfg.hopeless_drop);
    let mut flush = Flush::new(stop, cfg.flush);
    let mut conn: Option<Conn> = None;
    // The socket under `conn` (TLS included), for its send queue.
    let mut conn_fd: Option<std::os::fd::RawFd> = None;
    let Upstream {
        addr: mut target,
        mut hop,
    } = upstream.borrow_and_update().clone();
    let mut backoff = Backoff::new();
    let mut open = true;
    'tasks: loop {
        flush.poll();
        if Instant::now() >= flush.deadline() {
            break 'tasks;
        }
        intake(&mut rx, &mut policy, &mut open);
        let ahead = conn_fd.map_or(0, send_queue_bytes);
        let task = match policy.next_behind(now_us(), ahead) {
            Next::Send(t) => t,
            Next::Drop(t, reason) => {
                stats.drop_task(reason, Some(t.origin));
                publish(&stats, &mut policy);
                continue;
            }
            Next::Idle if !open => break 'tasks,
            Next::Idle => {
                let (stopping, hard_stop) = (flush.stopping(), flush.deadline());
                tokio::select! {
                    t = rx.recv() => match t {
                        Some(t) => policy.push(t, now_us()),
                        None => open = false,
                    },
                    () = flush.raised(), if !stopping => {}
                    () = sleep_until(hard_stop) => break 'tasks,
                }
                continue;
            }
        };
        if upstream.has_changed().unwrap_or(false) {
            let next = upstream.borrow_and_update().clone();
            if next.addr != target {
                info!(from = %target, to = %next.addr, "next hop changed");
                conn_fd = None;
                if let Some(mut s) = conn.take() {
                    let _ = timeout(Duration::from_millis(200), s.shutdown()).await;
                }
                backoff.reset();
                target = next.addr;
            }
            hop = next.hop;
        }
        loop {
            flush.poll();
            if !on_time(task.created_us, now_us(), cfg.deadline_us) {
                stats.drop_task(DropReason::Expired, Some(task.origin));
                continue 'tasks;
            }
            if conn.is_none() {
                // A connect attempt ends with the flush time too.
                let attempt = flush
                    .bounded(
                        Duration::from_secs(2),
                        connect(&target, hop, cfg.tls.as_ref()),
                    )
                    .await;
                if Instant::now() >= flush.deadline() {
                    stats.drop_task(DropReason::Shutdown, Some(task.origin));
                    break 'tasks;
                }
                match attempt {
                    Some(Ok((s, fd))) => {
                        info!(upstream = %target, tls = cfg.tls.is_some(), "connected to next hop");
                        backoff.reset();
                        conn = Some(s);
                        conn_fd = Some(fd);
                    }
                    Some(Err(e)) => {
                        let d = backoff.next_delay();
                        if e.kind() == std::io::ErrorKind::ConnectionRefused {
                            debug!(upstream = %target, error = %e, retry_in = ?d, "next hop unreachable");
                        } else {
                            // A TLS failure (wrong certificate, revoked) is worth a line.
                            warn!(upstream = %target, error = %e, retry_in = ?d, "cannot connect to the next hop");
                        }
                        if Instant::now() + d >= flush.deadline() {
                            stats.drop_task(DropReason::Shutdown, Some(task.origin));
                            break 'tasks;
                        }
                        wait_out_backoff(d, &mut rx, &mut policy, &mut open, &stats, &mut flush)
                            .await;
                        continue;
                    }
                    None => {
                        debug!(upstream = %target, "connect timed out");
                        // A link that drops packets rather than refusing:
                        // the same intake and expiry before the next try.
                        wait_out_backoff(
                            Duration::ZERO,
                            &mut rx,
                            &mut policy,
                            &mut open,
                            &stats,
                            &mut flush,
                        )
                        .await;
                        continue;
                    }
                }
            }
            let Some(stream) = conn.as_mut() else {
                continue;
            };
            let start_us = now_us();
            // TLS may hold the record's tail until flushed.
            let send = async {
                stream.write_all(&task.frame).await?;
                stream.flush().await
            };
            tokio::pin!(send);
            let wrote = loop {
                let taking = open && policy.has_room();
                let (stopping, hard_stop) = (flush.stopping(), flush.deadline());
                let recheck = Instant::now() + Duration::from_millis(50);
                tokio::select! {
                    r = &mut send => break Some(r),
                    // The queue is full behind a write that does not move
                    // (a stalled hop): tasks past their deadline leave it,
                    // as during a backoff, so the camera is not held up.
                    () = sleep_until(recheck), if !taking => {
                        while let Some(t) = policy.pop_expired(now_us()) {
                            stats.drop_task(DropReason::Expired, Some(t.origin));
                        }
                        publish(&stats, &mut policy);
                    }
                    t = rx.recv(), if taking => match t {
                        Some(t) => {
                            policy.push(t, now_us());
                            // A write stuck behind a cut link must not
                            // leave the stats (and the edge's A2_LINK
                            // report) saying the queue is empty.
                            publish(&stats, &mut policy);
                        }
                        None => open = false,
                    },
                    // Shutdown begins while a write is stuck: the flush
                    // time starts now, not when the write ends.
                    () = flush.raised(), if !stopping => {}
                    () = sleep_until(hard_stop) => break None,
                }
            };
            match wrote {
                Some(Ok(())) => {
                    policy.sent(task.frame.len(), start_us, now_us());
                    stats.sent_task(task.origin, hop, task.frame.len());
                    publish(&stats, &mut policy);
                    continue 'tasks;
                }
                Some(Err(e)) => {
                    warn!(upstream = %target, error = %e, "lost the next hop; reconnecting");
                    stats.update(|s| s.reconnects += 1);
                    conn = None;
                    conn_fd = None;
                }
                None => {
                    stats.drop_task(DropReason::Shutdown, Some(task.origin));
                    break 'tasks;
                }
            }
        }
    }
    for t in policy.drain() {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    // After close, `recv` still yields what a sender had room for, until
    // `None`: every task that entered the channel is counted.
    rx.close();
    while let Some(t) = rx.recv().await {
        stats.drop_task(DropReason::Shutdown, Some(t.origin));
    }
    publish(&stats, &mut policy);
    if let Some(mut s) = conn {
        let _ = timeout(Duration::from_millis(500), s.shutdown()).await;
    }
}

/// Moves whatever the channel holds into the policy, as far as it has
/// room; `open` turns false when every producer is gone.
pub(crate) fn intake(
    rx: &mut mpsc::Receiver<QueuedTask>,
    policy: &mut UplinkPolicy,
    open: &mut bool,
) {
    while *open && policy.has_room() {
        match rx.try_recv() {
            Ok(t) => policy.push(t, now_us()),
            Err(mpsc::error::TryRecvError::Empty) => return,
            Err(mpsc::error::TryRecvError::Disconnected) => *open = false,
        }
    }
}

/// Waits out a reconnect backoff of `d` while still taking tasks from the
/// channel and dropping those that expire. A dead next hop must not stall
/// the producers (the generator, a relay's children): their tasks go on
/// entering the queue as it has room and leave it as `expired` when their
/// deadline passes, so generation keeps its pace and the drop is counted,
/// instead of every producer blocking until the hop comes back. While the
/// queue is full it looks again every 50 ms for a task that has expired.
/// Shutdown cuts the wait short: it returns when the stop is raised and at
/// the end of the flush time.
pub(crate) async fn wait_out_backoff(
    d: Duration,
    rx: &mut mpsc::Receiver<QueuedTask>,
    policy: &mut UplinkPolicy,
    open: &mut bool,
    stats: &StatsHandle,
    flush: &mut Flush,
) {
    let wake = (Instant::now() + d).min(flush.deadline());
    loop {
        while let Some(t) = policy.pop_expired(now_us()) {
            stats.drop_task(DropReason::Expired, Some(t.origin));
        }
        intake(rx, policy, open);
        publish(stats, policy);
        let taking = *open && policy.has_room();
        let recheck = Instant::now() + Duration::from_millis(50);
        let stopping = flush.stopping();
        tokio::select! {
            () = sleep_until(wake) => return,
            () = flush.raised(), if !stopping => return,
            t = rx.recv(), if taking => match t {
                Some(t) => policy.push(t, now_us()),
                None => *open = false,
            },
            () = sleep_until(recheck), if !taking => {}
        }
    }
}

/// Puts the link's measurements into the stats.
pub(crate) fn publish(stats: &StatsHandle, policy: &mut UplinkPolicy) {
    let link = policy.link(now_us());
    stats.update(|s| s.link = link);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_a_cap_and_resets() {
        let mut b = Backoff::new();
        let ms: Vec<u128> = (0..8).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(ms, vec![100, 200, 400, 800, 1600, 3200, 5000, 5000]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 100);
    }
}
