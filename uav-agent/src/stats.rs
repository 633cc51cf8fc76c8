//! What happened to every task this agent created or relayed.
//!
//! Every task ends in exactly one bucket: sent upstream, or dropped with a
//! reason; both are also counted per origin UAV (and sends per next hop).
//! The end-to-end tests add these up across the fleet and check them
//! against the edge's report, so a task can never silently vanish: one
//! that never arrived was dropped by a UAV that says so, or died inside a
//! UAV that no longer reports ([`lost_in`]).

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;
use tokio::sync::watch;

/// Why a task was dropped at this UAV.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, serde::Deserialize)]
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
    /// Its remaining slack was below the time this hop is measured to
    /// need for its bytes ([`crate::uplink_policy`]): not sent.
    Hopeless,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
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
    /// What the uplink's hop carries and what waits for it (updated at
    /// every send and drop).
    #[serde(default)]
    pub link: crate::uplink_policy::LinkStats,
    /// The same tasks by origin UAV: where each origin's tasks went from
    /// here. With the edge's per-UAV counts this attributes a task that
    /// never arrived to the UAV it died in (`a2uav_agent::stats::lost_in`).
    #[serde(default)]
    pub by_origin: BTreeMap<u32, OriginStats>,
}

/// One origin UAV's tasks at this agent.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct OriginStats {
    /// Written to each next hop: `"edge"` or the UAV's id.
    pub sent_to: BTreeMap<String, u64>,
    /// Dropped here, for any [`DropReason`].
    pub dropped: u64,
}

/// The key of a next hop in [`OriginStats::sent_to`].
pub fn hop_key(hop: a2uav_common::planning::vocabulary::NextHop) -> String {
    match hop {
        a2uav_common::planning::vocabulary::NextHop::Edge => "edge".into(),
        a2uav_common::planning::vocabulary::NextHop::Uav(id) => id.to_string(),
    }
}

/// Where one origin's tasks that never reached the edge died.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct LostTasks {
    /// Dropped, with a reason, by a UAV that still reports: UAV → count.
    pub dropped_at: BTreeMap<u32, u64>,
    /// Neither delivered nor dropped by a survivor: handed to a UAV that no
    /// longer reports (killed, crashed) and lost inside it.
    pub in_dead: u64,
    /// The UAVs that no longer report and were handed this origin's
    /// tasks: where `in_dead` died (with several, their shares are not
    /// known separately).
    pub dead_hops: Vec<u32>,
}

/// Accounts for origin `origin`'s tasks: `generated` by it, `delivered` at
/// the edge, and the final stats of every UAV that still reports
/// (`alive`). What the survivors neither delivered nor dropped was written
/// to a hop that is not among them: it died there.
pub fn lost_in(
    origin: u32,
    generated: u64,
    delivered: u64,
    alive: &BTreeMap<u32, AgentStats>,
) -> LostTasks {
    let mut dropped_at = BTreeMap::new();
    let mut dead_hops = Vec::new();
    for (id, s) in alive {
        let Some(o) = s.by_origin.get(&origin) else {
            continue;
        };
        if o.dropped > 0 {
            dropped_at.insert(*id, o.dropped);
        }
        for hop in o.sent_to.keys() {
            if let Ok(h) = hop.parse::<u32>() {
                if !alive.contains_key(&h) && !dead_hops.contains(&h) {
                    dead_hops.push(h);
                }
            }
        }
    }
    dead_hops.sort_unstable();
    let dropped: u64 = dropped_at.values().sum();
    LostTasks {
        dropped_at,
        in_dead: generated.saturating_sub(delivered + dropped),
        dead_hops,
    }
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

    /// A task of `origin` (when known) dropped here.
    pub fn drop_task(&self, reason: DropReason, origin: Option<u32>) {
        self.update(|s| {
            *s.dropped.entry(reason).or_default() += 1;
            if let Some(o) = origin {
                s.by_origin.entry(o).or_default().dropped += 1;
            }
        });
    }

    /// A task of `origin`, `bytes` long, written to next hop `hop`.
    pub fn sent_task(
        &self,
        origin: u32,
        hop: a2uav_common::planning::vocabulary::NextHop,
        bytes: usize,
    ) {
        self.update(|s| {
            s.sent += 1;
            s.bytes_sent += bytes as u64;
            *s.by_origin
                .entry(origin)
                .or_default()
                .sent_to
                .entry(hop_key(hop))
                .or_default() += 1;
        });
    }

    pub fn snapshot(&self) -> AgentStats {
        self.0.borrow().clone()
    }

    /// What the uplink measures now (no copy of the rest).
    pub fn link(&self) -> crate::uplink_policy::LinkStats {
        self.0.borrow().link.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(sent_to: &[(&str, u64)], dropped: u64) -> AgentStats {
        let mut s = AgentStats::default();
        s.by_origin.insert(
            3,
            OriginStats {
                sent_to: sent_to.iter().map(|(h, n)| (h.to_string(), *n)).collect(),
                dropped,
            },
        );
        s
    }

    #[test]
    fn a_task_that_never_arrived_is_attributed_to_the_dead_hop_it_was_handed_to() {
        // UAV 3 watched through relay 2 (killed), then through relay 5.
        let alive = BTreeMap::from([
            (3, at(&[("2", 50), ("5", 40)], 4)),
            (5, at(&[("edge", 38)], 2)),
        ]);
        let l = lost_in(3, 100, 80, &alive);
        assert_eq!(l.dropped_at, BTreeMap::from([(3, 4), (5, 2)]));
        assert_eq!((l.in_dead, l.dead_hops.as_slice()), (14, &[2][..]));
        // With relay 2 alive and reporting, nothing is dead: a gap would be
        // the survivors' accounting error, and shows as `in_dead` alone.
        let mut all = alive.clone();
        all.insert(2, at(&[("edge", 36)], 0));
        let l = lost_in(3, 100, 80, &all);
        assert!(l.dead_hops.is_empty());
        // An origin nobody relayed: only its own drops count.
        assert_eq!(lost_in(9, 10, 10, &alive).in_dead, 0);
    }

    #[test]
    fn drops_and_sends_are_counted_per_origin_and_hop() {
        let h = StatsHandle::default();
        h.sent_task(3, a2uav_common::planning::vocabulary::NextHop::Uav(2), 100);
        h.sent_task(3, a2uav_common::planning::vocabulary::NextHop::Edge, 50);
        h.sent_task(4, a2uav_common::planning::vocabulary::NextHop::Edge, 10);
        h.drop_task(DropReason::Expired, Some(3));
        h.drop_task(DropReason::Shutdown, None);
        let s = h.snapshot();
        assert_eq!((s.sent, s.bytes_sent, s.dropped_total()), (3, 160, 2));
        assert_eq!(
            s.by_origin[&3].sent_to,
            BTreeMap::from([("2".to_string(), 1), ("edge".to_string(), 1)])
        );
        assert_eq!((s.by_origin[&3].dropped, s.by_origin[&4].dropped), (1, 0));
        // The final `stats` line reads back (the fleet tests do).
        let back: AgentStats = serde_json::from_value(serde_json::to_value(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
