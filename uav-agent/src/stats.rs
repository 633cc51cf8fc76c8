//! What happened to every task this agent created or relayed.
//!
//! Every task ends in exactly one bucket: sent upstream, or dropped with a
//! reason. The end-to-end test adds these up across the fleet and checks
//! them against the edge's report, so a task can never silently vanish.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;
use tokio::sync::watch;

/// Why a task was dropped at this UAV.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// Its deadline Δ had passed before it could be sent upstream.
    Expired,
    /// QUIC only: sent, but its deadline passed before the next hop had it
    /// all; the stream was reset.
    ExpiredInFlight,
    /// QUIC only: the next hop stopped the stream with `STOP_REFUSED`
    /// (the frame is over its limits, or malformed).
    Refused,
    /// Still queued when the shutdown flush time ran out.
    Shutdown,
    /// The JPEG encoder failed on the frame.
    EncodeFailed,
}

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct AgentStats {
    /// Tasks created by this UAV's own source.
    pub generated: u64,
    /// Frames received from children.
    pub relayed_in: u64,
    /// Frames written to the next hop.
    pub sent: u64,
    pub bytes_sent: u64,
    pub dropped: BTreeMap<DropReason, u64>,
    /// Connections from children closed because they sent a bad frame.
    pub bad_child_connections: u64,
    pub reconnects: u64,
}

impl AgentStats {
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

/// Shared, cheaply cloned handle to the counters. Every update is an event
/// that [`StatsHandle::wait_for`] can wait on, so callers (and tests)
/// synchronise on what happened, not on a timer.
#[derive(Clone, Debug)]
pub struct StatsHandle(Arc<watch::Sender<AgentStats>>);

impl Default for StatsHandle {
    fn default() -> Self {
        Self(Arc::new(watch::Sender::new(AgentStats::default())))
    }
}

impl StatsHandle {
    pub fn update(&self, f: impl FnOnce(&mut AgentStats)) {
        self.0.send_modify(f);
    }

    /// Waits until the counters satisfy `done` and returns them then.
    pub async fn wait_for(&self, mut done: impl FnMut(&AgentStats) -> bool) -> AgentStats {
        let mut rx = self.0.subscribe();
        match rx.wait_for(|s| done(s)).await {
            Ok(s) => s.clone(),
            // The sender lives in `self`, so the channel cannot close here.
            Err(_) => self.snapshot(),
        }
    }

    pub fn drop_task(&self, reason: DropReason) {
        self.update(|s| *s.dropped.entry(reason).or_default() += 1);
    }

    pub fn snapshot(&self) -> AgentStats {
        self.0.borrow().clone()
    }
}
