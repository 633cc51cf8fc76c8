//! Clock offset estimation with MAVLink `TIMESYNC`, sans-IO.
//!
//! Deadlines are checked at the edge against creation times stamped on the
//! UAV, so the two clocks must agree to well under Δ (60–500 ms). The edge
//! sends `TIMESYNC { tc1: 0, ts1: t0 }` (its own time, ns); the agent answers
//! `TIMESYNC { tc1: its time, ts1: t0 }`; on receipt at t3 the offset
//! (UAV − edge) is `tc1 − (t0 + t3)/2`, exact when the two legs take equally
//! long and off by at most RTT/2 otherwise. As in NTP's clock filter the
//! estimate is the sample with the smallest round trip among the last
//! [`WINDOW`], so one sample delayed by a queue does not move it.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, PoisonError, RwLock};

/// Samples kept per UAV.
pub const WINDOW: usize = 8;
/// Replies with a longer round trip are discarded (a stale or looped reply).
pub const MAX_RTT_NS: i64 = 2_000_000_000;

/// One UAV's offset estimate.
#[derive(Clone, Debug, Default)]
pub struct OffsetEstimator {
    /// (round trip ns, offset ns), newest last.
    samples: VecDeque<(i64, i64)>,
}

impl OffsetEstimator {
    /// Records a reply: we sent at `t0_ns`, the UAV stamped `tc1_ns`, it
    /// arrived at `t3_ns` (all in ns; ours are edge time). Returns false for
    /// an implausible reply (negative or too long round trip), which is ignored.
    pub fn add(&mut self, t0_ns: i64, tc1_ns: i64, t3_ns: i64) -> bool {
        let rtt = t3_ns - t0_ns;
        if !(0..=MAX_RTT_NS).contains(&rtt) {
            return false;
        }
        let offset = tc1_ns - t0_ns - rtt / 2;
        if self.samples.len() == WINDOW {
            self.samples.pop_front();
        }
        self.samples.push_back((rtt, offset));
        true
    }

    /// UAV clock minus edge clock, ns, from the best sample.
    pub fn offset_ns(&self) -> Option<i64> {
        self.samples.iter().min_by_key(|(rtt, _)| *rtt).map(|s| s.1)
    }

    /// The round trip of the sample the estimate comes from, ns.
    pub fn rtt_ns(&self) -> Option<i64> {
        self.samples.iter().map(|s| s.0).min()
    }

    /// A UAV-clock time in µs expressed on the edge clock.
    pub fn to_edge_us(&self, uav_us: u64) -> u64 {
        match self.offset_ns() {
            Some(o) => (uav_us as i64 - o / 1000).max(0) as u64,
            None => uav_us,
        }
    }
}

/// Per-UAV clock offsets, shared by the control plane (which feeds them)
/// and the task listener (which puts creation times on the edge clock).
#[derive(Clone, Debug, Default)]
pub struct ClockOffsets(Arc<RwLock<HashMap<u32, OffsetEstimator>>>);

impl ClockOffsets {
    /// A UAV-clock timestamp (µs) on the edge clock; unchanged for a UAV
    /// with no estimate yet.
    pub fn to_edge_us(&self, uav: u32, uav_us: u64) -> u64 {
        let m = self.0.read().unwrap_or_else(PoisonError::into_inner);
        m.get(&uav).map_or(uav_us, |e| e.to_edge_us(uav_us))
    }

    /// Records a TIMESYNC reply (see [`OffsetEstimator::add`]); the new
    /// offset in ns when the reply was plausible and an estimate exists.
    pub fn add(&self, uav: u32, t0: i64, tc1: i64, t3: i64) -> Option<i64> {
        let mut m = self.0.write().unwrap_or_else(PoisonError::into_inner);
        let e = m.entry(uav).or_default();
        e.add(t0, tc1, t3).then(|| e.offset_ns()).flatten()
    }

    /// UAV − edge offset in ns, if estimated.
    pub fn offset_ns(&self, uav: u32) -> Option<i64> {
        let m = self.0.read().unwrap_or_else(PoisonError::into_inner);
        m.get(&uav).and_then(OffsetEstimator::offset_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_delay_gives_the_exact_offset() {
        let mut e = OffsetEstimator::default();
        // UAV clock 250 ms ahead, 10 ms each way.
        let (t0, leg, skew) = (1_000_000_000i64, 10_000_000, 250_000_000);
        assert!(e.add(t0, t0 + leg + skew, t0 + 2 * leg));
        assert_eq!(e.offset_ns(), Some(skew));
        assert_eq!(e.to_edge_us(5_000_000), 5_000_000 - 250_000);
    }

    #[test]
    fn the_fastest_sample_wins_and_old_ones_age_out() {
        let mut e = OffsetEstimator::default();
        let skew = -40_000_000i64;
        // A queued reply: 80 ms out, 2 ms back, biases by 39 ms.
        e.add(0, 80_000_000 + skew, 82_000_000);
        // A quick one: 1 ms each way.
        e.add(100_000_000, 101_000_000 + skew, 102_000_000);
        assert_eq!(e.offset_ns(), Some(skew));
        assert_eq!(e.rtt_ns(), Some(2_000_000));
        for i in 0..WINDOW as i64 {
            let t0 = 1_000_000_000 + i * 1_000_000_000;
            e.add(t0, t0 + 5_000_000 + skew + 7, t0 + 10_000_000);
        }
        // The quick sample fell out of the window.
        assert_eq!(e.offset_ns(), Some(skew + 7));
    }

    #[test]
    fn implausible_replies_are_ignored() {
        let mut e = OffsetEstimator::default();
        assert!(!e.add(10, 5, 5), "reply before the request");
        assert!(!e.add(0, 0, MAX_RTT_NS + 1), "stale reply");
        assert_eq!(e.offset_ns(), None);
        assert_eq!(e.to_edge_us(42), 42);
    }
}
