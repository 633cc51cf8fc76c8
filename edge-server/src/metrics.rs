//! The edge's `/metrics` page (OpenMetrics text, `prometheus-client`).
//!
//! Rendered at each scrape from the same [`Accounting`] the report comes
//! from, under the same lock, so a scrape and a report taken at the same
//! moment agree to the task: the counters are not a second tally. Names
//! follow the Prometheus conventions (`a2uav_` prefix, `_total` on
//! counters, seconds as the base unit). Per target and per origin UAV are
//! separate families (`a2uav_target_tasks_*`, `a2uav_uav_tasks_*`) because
//! the report keeps the two slices, not their product; summing either one
//! gives the fleet's total (`a2uav_tasks_*`).

use a2uav_common::wire::admission::Refusal;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric, NoLabelSet};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};

use crate::fleet_controller::UavStatus;
use crate::report::{
    Accounting, BATCH_SIZE_BUCKETS, Buckets, Counts, Inference, LATENCY_BUCKETS_S, Report,
};

/// What the serve loop knows beyond the tally.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Live {
    /// Tasks received and waiting for an inference worker.
    pub queue_depth: u64,
    /// The queue's bound (`serve --queue`).
    pub queue_capacity: u64,
    pub workers: u64,
    /// The control plane's view of each UAV (empty without a mission).
    pub fleet: Vec<UavStatus>,
}

#[derive(Debug)]
struct Snapshot {
    report: Report,
    arrival: Buckets,
    completion: Buckets,
    inference: Inference,
    events: std::collections::BTreeMap<String, u64>,
    live: Live,
}

/// The exposition text for the tally `acc` and the serve loop's state.
pub fn render(acc: &Accounting, live: Live) -> String {
    let (arrival, completion) = acc.latency_buckets();
    let snap = Snapshot {
        report: acc.report(),
        arrival: arrival.clone(),
        completion: completion.clone(),
        inference: acc.inference_stats().clone(),
        events: a2uav_common::events::counts(),
        live,
    };
    let mut registry = Registry::default();
    registry.register_collector(Box::new(snap));
    let mut out = String::new();
    // Writing into a String cannot fail.
    let _ = prometheus_client::encoding::text::encode(&mut out, &registry);
    out
}

/// One counter of [`Counts`]: its name's end, help text and value.
type CountField = (&'static str, &'static str, fn(&Counts) -> u64);

/// The counters of [`Counts`] exposed.
const COUNTS: [CountField; 5] = [
    ("delivered", "Tasks that reached the edge", |c| c.delivered),
    (
        "accomplished",
        "Tasks on time and classified correctly",
        |c| c.accomplished,
    ),
    ("expired", "Tasks past their deadline", |c| c.expired),
    (
        "misclassified",
        "Tasks on time but classified wrongly",
        |c| c.misclassified,
    ),
    (
        "undecodable",
        "Tasks whose payload was not a decodable image",
        |c| c.undecodable,
    ),
];

type Result = std::result::Result<(), std::fmt::Error>;

fn counter(enc: &mut DescriptorEncoder<'_>, name: &str, help: &str, v: u64) -> Result {
    ConstCounter::new(v).encode(enc.encode_descriptor(name, help, None, MetricType::Counter)?)
}

fn gauge(enc: &mut DescriptorEncoder<'_>, name: &str, help: &str, v: u64) -> Result {
    ConstGauge::new(i64::try_from(v).unwrap_or(i64::MAX)).encode(enc.encode_descriptor(
        name,
        help,
        None,
        MetricType::Gauge,
    )?)
}

fn histogram(enc: &mut DescriptorEncoder<'_>, name: &str, help: &str, b: &Buckets) -> Result {
    let bounds = LATENCY_BUCKETS_S.iter().copied().chain([f64::MAX]);
    let buckets: Vec<(f64, u64)> = bounds.zip(b.counts.iter().copied()).collect();
    enc.encode_descriptor(name, help, Some(&Unit::Seconds), MetricType::Histogram)?
        .encode_histogram::<NoLabelSet>(b.sum_us as f64 / 1e6, b.count, &buckets, None)
}

/// The batch-size histogram (no unit: tasks per batch).
fn batch_sizes(enc: &mut DescriptorEncoder<'_>, i: &Inference) -> Result {
    let bounds = BATCH_SIZE_BUCKETS.iter().copied().chain([f64::MAX]);
    let buckets: Vec<(f64, u64)> = bounds.zip(i.sizes.iter().copied()).collect();
    enc.encode_descriptor(
        "a2uav_inference_batch_size",
        "Tasks per inference batch",
        None,
        MetricType::Histogram,
    )?
    .encode_histogram::<NoLabelSet>(i.tasks as f64, i.batches, &buckets, None)
}

impl Collector for Snapshot {
    fn encode(&self, mut enc: DescriptorEncoder<'_>) -> Result {
        let r = &self.report;
        for (what, help, get) in COUNTS {
            counter(
                &mut enc,
                &format!("a2uav_tasks_{what}"),
                &format!("{help} (the whole fleet)"),
                get(&r.overall),
            )?;
            let name = format!("a2uav_target_tasks_{what}");
            let mut fam = enc.encode_descriptor(
                &name,
                &format!("{help}, per target"),
                None,
                MetricType::Counter,
            )?;
            for (t, c) in &r.per_target {
                let labels = [("target", t.to_string())];
                ConstCounter::new(get(c)).encode(fam.encode_family(&labels)?)?;
            }
            if !r.other_targets.is_zero() {
                let labels = [("target", "other".to_string())];
                ConstCounter::new(get(&r.other_targets)).encode(fam.encode_family(&labels)?)?;
            }
            let name = format!("a2uav_uav_tasks_{what}");
            let mut fam = enc.encode_descriptor(
                &name,
                &format!("{help}, per origin UAV"),
                None,
                MetricType::Counter,
            )?;
            for (u, c) in &r.per_uav {
                let labels = [("uav", u.to_string())];
                ConstCounter::new(get(c)).encode(fam.encode_family(&labels)?)?;
            }
            if !r.other_uavs.is_zero() {
                let labels = [("uav", "other".to_string())];
                ConstCounter::new(get(&r.other_uavs)).encode(fam.encode_family(&labels)?)?;
            }
        }
        // A gauge: a late task fills its gap, so the count can fall.
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_tasks_missing",
            "Task ids below an origin's highest received that have not arrived (dropped on the way, lost in a UAV, or still late)",
            None,
            MetricType::Gauge,
        )?;
        for (u, s) in &r.sequences {
            let labels = [("uav", u.to_string())];
            ConstGauge::new(i64::try_from(s.missing).unwrap_or(i64::MAX))
                .encode(fam.encode_family(&labels)?)?;
        }
        histogram(
            &mut enc,
            "a2uav_task_arrival_latency",
            "Task creation to arrival at the edge",
            &self.arrival,
        )?;
        histogram(
            &mut enc,
            "a2uav_task_completion_latency",
            "Task creation to the end of its inference",
            &self.completion,
        )?;
        batch_sizes(&mut enc, &self.inference)?;
        histogram(
            &mut enc,
            "a2uav_inference_duration",
            "ONNX Runtime's run of one batch (the model alone, without decoding)",
            &self.inference.run,
        )?;
        counter(
            &mut enc,
            "a2uav_bad_connections",
            "Connections closed for a malformed frame, plus refused TLS and QUIC handshakes and streams",
            r.bad_connections,
        )?;
        let mut fam = enc.encode_descriptor(
            "a2uav_refusals",
            "TLS and QUIC connections and streams refused, by reason",
            None,
            MetricType::Counter,
        )?;
        for (why, n) in &r.refusals {
            let labels = [("reason", Refusal::as_str(*why))];
            ConstCounter::new(*n).encode(fam.encode_family(&labels)?)?;
        }
        gauge(
            &mut enc,
            "a2uav_edge_queue_depth",
            "Tasks received and waiting for an inference worker",
            self.live.queue_depth,
        )?;
        gauge(
            &mut enc,
            "a2uav_edge_queue_capacity",
            "Bound of the inference queue",
            self.live.queue_capacity,
        )?;
        gauge(
            &mut enc,
            "a2uav_edge_inference_workers",
            "Inference worker threads",
            self.live.workers,
        )?;
        self.encode_fleet(&mut enc)?;
        let mut fam = enc.encode_descriptor(
            "a2uav_events",
            "Events the edge emitted, by name: plan, plan_pushed, repair (a re-plan), uav_lost, level_changed, …",
            None,
            MetricType::Counter,
        )?;
        for (name, n) in &self.events {
            let labels = [("event", name.clone())];
            ConstCounter::new(*n).encode(fam.encode_family(&labels)?)?;
        }
        ConstGauge::new(r.deadline_ms / 1000.0).encode(enc.encode_descriptor(
            "a2uav_deadline",
            "The deadline Δ tasks are judged against",
            Some(&Unit::Seconds),
            MetricType::Gauge,
        )?)
    }
}

impl Snapshot {
    /// Per UAV the control plane hears: liveness, heartbeat age, battery
    /// and losses (a mission only; nothing without one).
    fn encode_fleet(&self, enc: &mut DescriptorEncoder<'_>) -> Result {
        let fleet = &self.live.fleet;
        if fleet.is_empty() {
            return Ok(());
        }
        let label = |u: &UavStatus| [("uav", u.id.to_string())];
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_alive",
            "1 while the UAV's heartbeats arrive, 0 once it is declared lost",
            None,
            MetricType::Gauge,
        )?;
        for u in fleet {
            ConstGauge::new(i64::from(u.alive)).encode(fam.encode_family(&label(u))?)?;
        }
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_heartbeat_age",
            "Time since the UAV's last MAVLink heartbeat",
            Some(&Unit::Seconds),
            MetricType::Gauge,
        )?;
        // A UAV never heard has no age yet (and `inf` is not OpenMetrics).
        for u in fleet.iter().filter(|u| u.silent_s.is_finite()) {
            ConstGauge::new(u.silent_s).encode(fam.encode_family(&label(u))?)?;
        }
        let ratio = Unit::Other("ratio".into());
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_battery",
            "Battery remaining as reported in SYS_STATUS, 0 to 1 (UAVs that report it)",
            Some(&ratio),
            MetricType::Gauge,
        )?;
        for u in fleet {
            if let Some(p) = u.battery_percent.filter(|p| *p >= 0) {
                ConstGauge::new(f64::from(p) / 100.0).encode(fam.encode_family(&label(u))?)?;
            }
        }
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_battery_left",
            "Time until the battery is empty at the measured drain (once measured)",
            Some(&Unit::Seconds),
            MetricType::Gauge,
        )?;
        for u in fleet {
            if let Some(s) = u.battery_s_left {
                ConstGauge::new(s).encode(fam.encode_family(&label(u))?)?;
            }
        }
        let mut fam = enc.encode_descriptor(
            "a2uav_uav_losses",
            "Times the UAV was declared lost",
            None,
            MetricType::Counter,
        )?;
        for u in fleet {
            ConstCounter::new(u64::from(u.losses)).encode(fam.encode_family(&label(u))?)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::Outcome;
    use a2uav_common::planning::deadline::DeadlineMode;

    fn outcome(uav: u32, id: u64, target: u32, latency_us: u64, right: bool) -> Outcome {
        Outcome {
            origin_uav: uav,
            task_id: id,
            target_id: target,
            created_us: 1_000_000,
            arrival_us: 1_000_000 + latency_us,
            completion_us: 1_000_000 + latency_us + 5_000,
            predicted: Some(if right { 7 } else { 8 }),
            ground_truth: Some(7),
        }
    }

    #[test]
    fn the_page_holds_the_reports_counts_and_exact_buckets() {
        let mut acc = Accounting::new(100_000, DeadlineMode::Arrival);
        acc.record(&outcome(3, 0, 1, 40_000, true)); // on time, right
        acc.record(&outcome(3, 2, 1, 100_000, false)); // on time (= Δ), wrong
        acc.record(&outcome(4, 0, 2, 250_000, true)); // late
        acc.refused(Refusal::TooLong);
        a2uav_common::events::emit("metrics_test_event", serde_json::json!({}));
        acc.inference(1, 8_000);
        acc.inference(3, 30_000);
        let page = render(
            &acc,
            Live {
                queue_depth: 2,
                queue_capacity: 64,
                workers: 1,
                fleet: vec![
                    uav(3, true, 0.5, Some(76), Some(512.5)),
                    uav(4, false, 7.25, None, None),
                    uav(5, true, f64::INFINITY, None, None),
                ],
            },
        );
        for line in [
            "a2uav_tasks_delivered_total 3",
            "a2uav_tasks_accomplished_total 1",
            "a2uav_tasks_expired_total 1",
            "a2uav_tasks_misclassified_total 1",
            "a2uav_target_tasks_delivered_total{target=\"1\"} 2",
            "a2uav_target_tasks_accomplished_total{target=\"2\"} 0",
            "a2uav_uav_tasks_delivered_total{uav=\"4\"} 1",
            "a2uav_uav_tasks_missing{uav=\"3\"} 1",
            "a2uav_refusals_total{reason=\"too_long\"} 1",
            "a2uav_bad_connections_total 1",
            "a2uav_edge_queue_depth 2",
            "a2uav_deadline_seconds 0.1",
            // 40 ms and exactly 100 ms fall in le=0.1; 250 ms in le=0.3.
            "a2uav_task_arrival_latency_seconds_bucket{le=\"0.05\"} 1",
            "a2uav_task_arrival_latency_seconds_bucket{le=\"0.1\"} 2",
            "a2uav_task_arrival_latency_seconds_bucket{le=\"0.2\"} 2",
            "a2uav_task_arrival_latency_seconds_bucket{le=\"0.3\"} 3",
            "a2uav_task_arrival_latency_seconds_bucket{le=\"+Inf\"} 3",
            "a2uav_task_arrival_latency_seconds_count 3",
            "a2uav_task_arrival_latency_seconds_sum 0.39",
            "# TYPE a2uav_task_arrival_latency_seconds histogram",
            "# UNIT a2uav_task_arrival_latency_seconds seconds",
            // Two batches, of 1 and 3 tasks, run in 8 and 30 ms.
            "# TYPE a2uav_inference_batch_size histogram",
            "a2uav_inference_batch_size_bucket{le=\"1.0\"} 1",
            "a2uav_inference_batch_size_bucket{le=\"+Inf\"} 2",
            "# TYPE a2uav_inference_duration_seconds histogram",
            "# UNIT a2uav_inference_duration_seconds seconds",
            "a2uav_inference_duration_seconds_bucket{le=\"+Inf\"} 2",
            "a2uav_inference_batch_size_bucket{le=\"2.0\"} 1",
            "a2uav_inference_batch_size_bucket{le=\"4.0\"} 2",
            "a2uav_inference_batch_size_count 2",
            "a2uav_inference_batch_size_sum 4.0",
            "a2uav_inference_duration_seconds_bucket{le=\"0.01\"} 1",
            "a2uav_inference_duration_seconds_bucket{le=\"0.025\"} 1",
            "a2uav_inference_duration_seconds_bucket{le=\"0.05\"} 2",
            "a2uav_inference_duration_seconds_count 2",
            "a2uav_inference_duration_seconds_sum 0.038",
            // The control plane's fleet: UAV 3 heard, UAV 4 lost twice.
            "a2uav_uav_alive{uav=\"3\"} 1",
            "a2uav_uav_alive{uav=\"4\"} 0",
            "# TYPE a2uav_uav_heartbeat_age_seconds gauge",
            "# UNIT a2uav_uav_heartbeat_age_seconds seconds",
            "a2uav_uav_heartbeat_age_seconds{uav=\"3\"} 0.5",
            "a2uav_uav_heartbeat_age_seconds{uav=\"4\"} 7.25",
            "# UNIT a2uav_uav_battery_ratio ratio",
            "# TYPE a2uav_uav_losses counter",
            "a2uav_uav_battery_ratio{uav=\"3\"} 0.76",
            "a2uav_uav_battery_left_seconds{uav=\"3\"} 512.5",
            "a2uav_uav_losses_total{uav=\"4\"} 2",
            "a2uav_events_total{event=\"metrics_test_event\"} 1",
        ] {
            assert!(
                page.lines().any(|l| l == line),
                "no line {line:?} in\n{page}"
            );
        }
        assert!(page.ends_with("# EOF\n"));
        // A UAV that reports no battery gets no battery series, one never
        // heard no heartbeat age (never `inf`).
        assert!(
            !page.contains("a2uav_uav_battery_ratio{uav=\"4\"}"),
            "{page}"
        );
        assert!(
            !page.contains("a2uav_uav_battery_left_seconds{uav=\"4\"}"),
            "{page}"
        );
        assert!(!page.contains("heartbeat_age_seconds{uav=\"5\"}"), "{page}");
        assert!(!page.lines().any(|l| l.ends_with(" inf")), "{page}");
        // Without a mission there is no fleet family at all.
        let bare = render(&acc, Live::default());
        assert!(!bare.contains("a2uav_uav_alive"), "{bare}");
    }

    #[test]
    fn ids_past_the_tallys_bound_are_one_other_series() {
        let mut acc = Accounting::new(100_000, DeadlineMode::Arrival);
        let n = u32::try_from(crate::report::MAX_SLICES).unwrap() + 3;
        for i in 0..n {
            acc.record(&outcome(i, 0, i, 1_000, true));
        }
        let page = render(&acc, Live::default());
        let series = |family: &str| page.lines().filter(|l| l.starts_with(family)).count();
        // One series per kept id plus `other`, however many ids were sent.
        let bound = crate::report::MAX_SLICES + 1;
        assert_eq!(series("a2uav_uav_tasks_delivered_total{"), bound);
        assert_eq!(series("a2uav_target_tasks_delivered_total{"), bound);
        assert_eq!(series("a2uav_uav_tasks_missing{"), bound - 1);
        for line in [
            "a2uav_uav_tasks_delivered_total{uav=\"other\"} 3",
            "a2uav_target_tasks_accomplished_total{target=\"other\"} 3",
        ] {
            assert!(page.lines().any(|l| l == line), "no line {line:?}");
        }
        // Below the bound there is no `other` series.
        let mut small = Accounting::new(100_000, DeadlineMode::Arrival);
        small.record(&outcome(1, 0, 1, 1_000, true));
        assert!(!render(&small, Live::default()).contains("\"other\""));
    }

    fn uav(
        id: u8,
        alive: bool,
        silent_s: f64,
        battery: Option<i8>,
        left: Option<f64>,
    ) -> UavStatus {
        UavStatus {
            id,
            alive,
            silent_s,
            position: None,
            battery_percent: battery,
            on_station: true,
            clock_offset_ms: None,
            losses: if alive { 0 } else { 2 },
            excluded: false,
            available: alive,
            battery_s_left: left,
        }
    }
}
