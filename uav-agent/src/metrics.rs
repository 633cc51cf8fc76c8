//! The agent's `/metrics` page (OpenMetrics text, `prometheus-client`),
//! rendered at each scrape from the same [`AgentStats`] the agent's final
//! `stats` event reports, so the two agree. Every sample carries the UAV's
//! id (`uav`), so a fleet's agents can be summed without relabelling.

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};

use crate::stats::{AgentStats, DropReason};

/// What the agent knows beyond its counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Live {
    /// Tasks waiting in the uplink queue.
    pub queue_depth: u64,
    pub queue_capacity: u64,
    /// (target, compression level) while this UAV watches a target.
    pub watching: Option<(u32, u8)>,
}

#[derive(Debug)]
struct Snapshot {
    stats: AgentStats,
    uav: String,
    live: Live,
}

/// The exposition text for UAV `uav`.
pub fn render(stats: &AgentStats, uav: u32, live: Live) -> String {
    let mut registry = Registry::default();
    registry.register_collector(Box::new(Snapshot {
        stats: stats.clone(),
        uav: uav.to_string(),
        live,
    }));
    let mut out = String::new();
    // Writing into a String cannot fail.
    let _ = prometheus_client::encoding::text::encode(&mut out, &registry);
    out
}

/// The label value of a drop reason (its JSON name).
pub fn reason_label(r: DropReason) -> &'static str {
    match r {
        DropReason::Expired => "expired",
        DropReason::ExpiredInFlight => "expired_in_flight",
        DropReason::Refused => "refused",
        DropReason::Shutdown => "shutdown",
        DropReason::EncodeFailed => "encode_failed",
        DropReason::Hopeless => "hopeless",
    }
}

type Result = std::result::Result<(), std::fmt::Error>;

impl Snapshot {
    fn one(
        &self,
        enc: &mut DescriptorEncoder<'_>,
        (name, help, unit, kind): (&str, &str, Option<&Unit>, MetricType),
        v: u64,
    ) -> Result {
        let mut fam = enc.encode_descriptor(name, help, unit, kind)?;
        let labels = [("uav", self.uav.as_str())];
        let m = fam.encode_family(&labels)?;
        match kind {
            MetricType::Gauge => ConstGauge::new(i64::try_from(v).unwrap_or(i64::MAX)).encode(m),
            _ => ConstCounter::new(v).encode(m),
        }
    }
}

impl Collector for Snapshot {
    fn encode(&self, mut enc: DescriptorEncoder<'_>) -> Result {
        let s = &self.stats;
        let c = MetricType::Counter;
        for (name, help, v) in [
            (
                "a2uav_agent_tasks_generated",
                "Tasks created by this UAV's own camera or dataset",
                s.generated,
            ),
            (
                "a2uav_agent_tasks_relayed_in",
                "Tasks received from children",
                s.relayed_in,
            ),
            (
                "a2uav_agent_tasks_sent",
                "Tasks written to the next hop",
                s.sent,
            ),
            (
                "a2uav_agent_bad_child_connections",
                "Child connections closed for a bad frame",
                s.bad_child_connections,
            ),
            (
                "a2uav_agent_reconnects",
                "Uplink reconnections",
                s.reconnects,
            ),
        ] {
            self.one(&mut enc, (name, help, None, c), v)?;
        }
        self.one(
            &mut enc,
            (
                "a2uav_agent_sent",
                "Task bytes written to the next hop",
                Some(&Unit::Bytes),
                c,
            ),
            s.bytes_sent,
        )?;
        let mut fam = enc.encode_descriptor(
            "a2uav_agent_tasks_dropped",
            "Tasks dropped at this UAV, by reason",
            None,
            c,
        )?;
        for (r, n) in &s.dropped {
            let labels = [("uav", self.uav.as_str()), ("reason", reason_label(*r))];
            ConstCounter::new(*n).encode(fam.encode_family(&labels)?)?;
        }
        let g = MetricType::Gauge;
        self.one(
            &mut enc,
            (
                "a2uav_agent_queue_depth",
                "Tasks waiting in the uplink queue",
                None,
                g,
            ),
            self.live.queue_depth,
        )?;
        self.one(
            &mut enc,
            (
                "a2uav_agent_queue_capacity",
                "Bound of the uplink queue",
                None,
                g,
            ),
            self.live.queue_capacity,
        )?;
        // The uplink's measurements (no sample while nothing was sent in
        // the meter's window).
        let link = &s.link;
        for (name, help, v) in [
            (
                "a2uav_agent_uplink_goodput_bytes_per_second",
                "Bytes the next hop carried per second of busy time, over the last 2 s",
                link.goodput_bytes_per_s,
            ),
            (
                "a2uav_agent_uplink_queueing_delay_seconds",
                "Mean time a task waited at this UAV before its send began, over the last 2 s",
                link.queueing_delay_ms.map(|ms| ms / 1e3),
            ),
            (
                "a2uav_agent_uplink_send_seconds",
                "Mean time from the start of a task's send to its end, over the last 2 s",
                link.send_ms.map(|ms| ms / 1e3),
            ),
        ] {
            let mut fam = enc.encode_descriptor(name, help, None, g)?;
            if let Some(v) = v {
                let labels = [("uav", self.uav.as_str())];
                ConstGauge::new(v).encode(fam.encode_family(&labels)?)?;
            }
        }
        let mut fam = enc.encode_descriptor(
            "a2uav_agent_level",
            "Compression level this UAV encodes its target's frames at (1 best .. 100)",
            None,
            g,
        )?;
        if let Some((target, level)) = self.live.watching {
            let target = target.to_string();
            let labels = [("uav", self.uav.as_str()), ("target", target.as_str())];
            ConstGauge::new(i64::from(level)).encode(fam.encode_family(&labels)?)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_holds_the_stats() {
        let mut s = AgentStats {
            generated: 10,
            relayed_in: 4,
            sent: 12,
            bytes_sent: 123_456,
            reconnects: 1,
            ..AgentStats::default()
        };
        s.dropped.insert(DropReason::Expired, 2);
        s.link.goodput_bytes_per_s = Some(1.5e6);
        s.link.queueing_delay_ms = Some(20.0);
        let page = render(
            &s,
            3,
            Live {
                queue_depth: 5,
                queue_capacity: 64,
                watching: Some((2, 40)),
            },
        );
        for line in [
            "a2uav_agent_tasks_generated_total{uav=\"3\"} 10",
            "a2uav_agent_tasks_relayed_in_total{uav=\"3\"} 4",
            "a2uav_agent_tasks_sent_total{uav=\"3\"} 12",
            "a2uav_agent_sent_bytes_total{uav=\"3\"} 123456",
            "a2uav_agent_tasks_dropped_total{uav=\"3\",reason=\"expired\"} 2",
            "a2uav_agent_reconnects_total{uav=\"3\"} 1",
            "a2uav_agent_queue_depth{uav=\"3\"} 5",
            "a2uav_agent_level{uav=\"3\",target=\"2\"} 40",
            "a2uav_agent_uplink_goodput_bytes_per_second{uav=\"3\"} 1500000.0",
            "a2uav_agent_uplink_queueing_delay_seconds{uav=\"3\"} 0.02",
        ] {
            assert!(
                page.lines().any(|l| l == line),
                "no line {line:?} in\n{page}"
            );
        }
        // A relay watches nothing: the level family has no sample.
        let relay = render(&s, 3, Live::default());
        assert!(!relay.contains("a2uav_agent_level{"), "{relay}");
        // Nothing measured: the family is declared, without a sample.
        assert!(
            !relay.contains("a2uav_agent_uplink_send_seconds{"),
            "{relay}"
        );
    }

    #[test]
    fn every_drop_reason_has_its_json_name() {
        for r in [
            DropReason::Expired,
            DropReason::ExpiredInFlight,
            DropReason::Refused,
            DropReason::Shutdown,
            DropReason::EncodeFailed,
            DropReason::Hopeless,
        ] {
            assert_eq!(
                serde_json::to_value(r).unwrap(),
                serde_json::Value::from(reason_label(r))
            );
        }
    }
}
