//! What happened to every task this agent created or relayed.
//!
//! Every task ends in exactly one bucket: sent upstream, or dropped with a
//! reason. The end-to-end test adds these up across the fleet and checks
//! them against the edge's report, so a task can never silently vanish.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};

use serde::Serialize;

/// Why a task was dropped at this UAV.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// Its deadline Δ had passed before it could be sent upstream.
    Expired,
    /// QUIC only: sent, but its deadline passed before the next hop had it
    /// all; the stream was reset.
    ExpiredInFlight,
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

/// Shared, cheaply cloned handle to the counters.
#[derive(Clone, Debug, Default)]
pub struct StatsHandle(Arc<Mutex<AgentStats>>);

impl StatsHandle {
    pub fn update(&self, f: impl FnOnce(&mut AgentStats)) {
        f(&mut self.0.lock().unwrap_or_else(PoisonError::into_inner));
    }

    pub fn drop_task(&self, reason: DropReason) {
        self.update(|s| *s.dropped.entry(reason).or_default() += 1);
    }

    pub fn snapshot(&self) -> AgentStats {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}
