//! Accounting of accomplished tasks (paper, Definition 2), per target, per
//! UAV and overall. Sans-IO: outcomes come in with their timestamps, a
//! [`Report`] comes out.
//!
//! A task is *accomplished* when it is on time (arrival − creation ≤ Δ, or
//! completion − creation under [`DeadlineMode::Completion`]) and the DNN's
//! top-1 equals its ground truth. Tasks without ground truth (a live camera)
//! are counted as delivered and timed, but cannot be judged correct.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use a2uav_common::planning::deadline::{DeadlineMode, on_time};
use a2uav_common::wire::admission::Refusal;
use hdrhistogram::Histogram;
use serde::Serialize;

/// What the edge learned about one task.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub origin_uav: u32,
    /// The origin's task sequence number (0, 1, 2, … per agent run).
    pub task_id: u64,
    pub target_id: u32,
    pub created_us: u64,
    pub arrival_us: u64,
    pub completion_us: u64,
    /// `None` when the payload could not be decoded as an image.
    pub predicted: Option<u16>,
    pub ground_truth: Option<u16>,
}

/// Counters for one slice of the tasks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Counts {
    /// Tasks that reached the edge.
    pub delivered: u64,
    /// On time and correct.
    pub accomplished: u64,
    /// Past the deadline Δ (whatever the answer).
    pub expired: u64,
    /// On time but misclassified.
    pub misclassified: u64,
    /// Payload was not a decodable image.
    pub undecodable: u64,
    /// Classified tasks that carried a ground truth.
    pub labelled: u64,
    /// Classified correctly, on time or not.
    pub correct: u64,
}

impl Counts {
    pub fn is_zero(&self) -> bool {
        *self == Counts::default()
    }

    fn add(&mut self, on_time: bool, o: &Outcome) {
        self.delivered += 1;
        if !on_time {
            self.expired += 1;
        }
        let Some(pred) = o.predicted else {
            self.undecodable += 1;
            return;
        };
        if let Some(gt) = o.ground_truth {
            self.labelled += 1;
            let correct = pred == gt;
            self.correct += u64::from(correct);
            if on_time {
                if correct {
                    self.accomplished += 1;
                } else {
                    self.misclassified += 1;
                }
            }
        }
    }

    /// What was counted after `earlier` (an older snapshot of the same
    /// slice); 0 where a counter went backwards.
    pub fn since(&self, earlier: &Counts) -> Counts {
        Counts {
            delivered: self.delivered.saturating_sub(earlier.delivered),
            accomplished: self.accomplished.saturating_sub(earlier.accomplished),
            expired: self.expired.saturating_sub(earlier.expired),
            misclassified: self.misclassified.saturating_sub(earlier.misclassified),
            undecodable: self.undecodable.saturating_sub(earlier.undecodable),
            labelled: self.labelled.saturating_sub(earlier.labelled),
            correct: self.correct.saturating_sub(earlier.correct),
        }
    }

    /// Top-1 accuracy over labelled tasks, on time or not.
    pub fn accuracy(&self) -> Option<f64> {
        (self.labelled > 0).then(|| self.correct as f64 / self.labelled as f64)
    }
}

/// Top-1 tally for one ground-truth class.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ClassCounts {
    pub labelled: u64,
    pub correct: u64,
}

/// Latency summary in milliseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Latency {
    pub count: u64,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

fn summarize(h: &Histogram<u64>) -> Latency {
    let ms = |us: u64| us as f64 / 1000.0;
    Latency {
        count: h.len(),
        p50_ms: ms(h.value_at_quantile(0.5)),
        p90_ms: ms(h.value_at_quantile(0.9)),
        p99_ms: ms(h.value_at_quantile(0.99)),
        max_ms: ms(h.max()),
    }
}

/// Upper bounds (seconds) of the latency histograms' buckets on
/// `/metrics`, around the paper's deadlines (Δ = 0.06–0.5 s).
pub const LATENCY_BUCKETS_S: [f64; 14] = [
    0.01, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 2.5, 5.0, 10.0,
];

/// An exact fixed-bucket latency histogram for Prometheus (the HDR
/// histograms above keep the percentiles of the report).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Buckets {
    /// Per bucket of [`LATENCY_BUCKETS_S`], then the overflow (+Inf)
    /// bucket; not cumulative.
    pub counts: [u64; LATENCY_BUCKETS_S.len() + 1],
    pub sum_us: u128,
    pub count: u64,
}

impl Buckets {
    /// The observations made after `earlier` (an older snapshot).
    pub fn since(&self, earlier: &Buckets) -> Buckets {
        let mut out = Buckets::default();
        for (c, (n, o)) in out
            .counts
            .iter_mut()
            .zip(self.counts.iter().zip(&earlier.counts))
        {
            *c = n.saturating_sub(*o);
        }
        out.sum_us = self.sum_us.saturating_sub(earlier.sum_us);
        out.count = self.count.saturating_sub(earlier.count);
        out
    }

    fn observe(&mut self, us: u64) {
        let s = us as f64 / 1e6;
        let i = LATENCY_BUCKETS_S
            .iter()
            .position(|&b| s <= b)
            .unwrap_or(LATENCY_BUCKETS_S.len());
        self.counts[i] += 1;
        self.sum_us += u128::from(us);
        self.count += 1;
    }
}

/// Upper bounds of the inference batch-size histogram on `/metrics`.
pub const BATCH_SIZE_BUCKETS: [f64; 9] = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0];

/// The inference workers' batches: their sizes, and how long the session
/// took to run each (the model alone, without preprocessing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Inference {
    /// Batches run.
    pub batches: u64,
    /// Per bucket of [`BATCH_SIZE_BUCKETS`], then the overflow bucket; not
    /// cumulative.
    pub sizes: [u64; BATCH_SIZE_BUCKETS.len() + 1],
    /// Tasks in all batches (the size histogram's sum).
    pub tasks: u64,
    /// Seconds per batch run, in the buckets of [`LATENCY_BUCKETS_S`].
    pub run: Buckets,
}

impl Inference {
    fn observe(&mut self, size: usize, run_us: u64) {
        let i = BATCH_SIZE_BUCKETS
            .iter()
            .position(|&b| size as f64 <= b)
            .unwrap_or(BATCH_SIZE_BUCKETS.len());
        self.sizes[i] += 1;
        self.batches += 1;
        self.tasks += size as u64;
        self.run.observe(run_us);
    }
}

/// Distinct origin UAVs, and distinct targets, the tally keeps a slice of
/// each. Both ids come from the task frames, and a plain-TCP peer can
/// write any: without a bound each new id would grow the tally, the
/// report and `/metrics` by one series for as long as the edge runs.
/// MAVLink system ids bound a real fleet to 255 UAVs; the paper's largest
/// missions have 50 targets. Tasks beyond the bound count in the overall
/// figures and in one `other` slice per dimension. The fleet file's UAVs
/// are kept whatever arrives first ([`Accounting::keep_uavs`]), so made-up
/// origins cannot push the real fleet out of its slices.
pub const MAX_SLICES: usize = 1024;

/// The running tally.
#[derive(Debug)]
pub struct Accounting {
    deadline_us: u64,
    mode: DeadlineMode,
    overall: Counts,
    per_target: BTreeMap<u32, Counts>,
    per_uav: BTreeMap<u32, Counts>,
    /// Origins that get a slice past [`MAX_SLICES`] (the fleet's UAVs).
    kept_uavs: std::collections::BTreeSet<u32>,
    /// Tasks of targets, and of origins, past [`MAX_SLICES`].
    other_targets: Counts,
    other_uavs: Counts,
    per_class: BTreeMap<u16, ClassCounts>,
    arrival: Histogram<u64>,
    completion: Histogram<u64>,
    at_edge: Histogram<u64>,
    arrival_buckets: Buckets,
    completion_buckets: Buckets,
    bad_connections: u64,
    refusals: BTreeMap<Refusal, u64>,
    sequences: BTreeMap<u32, Sequence>,
    inference: Inference,
}

/// The slice of `id`, or `other` once `slices` holds [`MAX_SLICES`] others
/// (unless `id` is `kept`).
fn slice<'a>(
    slices: &'a mut BTreeMap<u32, Counts>,
    other: &'a mut Counts,
    id: u32,
    kept: bool,
) -> &'a mut Counts {
    if !kept && slices.len() >= MAX_SLICES && !slices.contains_key(&id) {
        return other;
    }
    slices.entry(id).or_default()
}

/// Which of one origin's task ids reached the edge. Agents number their
/// tasks 0, 1, 2, …, so an id below the highest one received that never
/// arrived is a task that ended elsewhere: dropped by a UAV on the way
/// (which counts it under its own reason) or lost inside a UAV that died.
/// Tasks after the highest id received are not visible here.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Sequence {
    pub highest_task_id: u64,
    pub received: u64,
    /// `highest_task_id + 1 − received`: ids that never arrived.
    pub missing: u64,
}

/// A snapshot, as written to JSON.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub deadline_ms: f64,
    pub deadline_mode: DeadlineMode,
    pub overall: Counts,
    pub accuracy: Option<f64>,
    pub per_target: BTreeMap<u32, Counts>,
    pub per_uav: BTreeMap<u32, Counts>,
    /// Tasks of targets past the first [`MAX_SLICES`] distinct ones
    /// (absent while zero).
    #[serde(skip_serializing_if = "Counts::is_zero")]
    pub other_targets: Counts,
    /// Tasks of origin UAVs past the first [`MAX_SLICES`] distinct ones
    /// (absent while zero; their task ids are not followed).
    #[serde(skip_serializing_if = "Counts::is_zero")]
    pub other_uavs: Counts,
    /// Top-1 per ground-truth class index: which classes suffer from compression.
    pub per_class: BTreeMap<u16, ClassCounts>,
    /// Creation → arrival at the edge.
    pub arrival_latency: Latency,
    /// Creation → end of inference.
    pub completion_latency: Latency,
    /// Arrival → end of inference: the time a task spent at the edge,
    /// queued for a worker, decoded and classified. When the edge falls
    /// behind its fleet, this is what grows.
    pub edge_latency: Latency,
    /// Connections closed because the peer sent a malformed frame, plus
    /// QUIC handshakes and streams and TLS connections refused.
    pub bad_connections: u64,
    /// The QUIC and TLS refusals among those, by reason (`too_long`,
    /// `handshake`, `revoked`, `slow_handshake`, `wrong_origin`, …).
    pub refusals: BTreeMap<Refusal, u64>,
    /// Per origin UAV: task ids received and missing ([`Sequence`]).
    pub sequences: BTreeMap<u32, Sequence>,
}

impl Accounting {
    pub fn new(deadline_us: u64, mode: DeadlineMode) -> Self {
        // 1 µs .. 1 h at 3 significant digits; the bounds are constants, so
        // construction cannot fail.
        let hist = || {
            Histogram::new_with_bounds(1, 3_600_000_000, 3).unwrap_or_else(|e| unreachable!("{e}"))
        };
        Self {
            deadline_us,
            mode,
            overall: Counts::default(),
            per_target: BTreeMap::new(),
            per_uav: BTreeMap::new(),
            kept_uavs: std::collections::BTreeSet::new(),
            other_targets: Counts::default(),
            other_uavs: Counts::default(),
            per_class: BTreeMap::new(),
            arrival: hist(),
            completion: hist(),
            at_edge: hist(),
            arrival_buckets: Buckets::default(),
            completion_buckets: Buckets::default(),
            bad_connections: 0,
            refusals: BTreeMap::new(),
            sequences: BTreeMap::new(),
            inference: Inference::default(),
        }
    }

    /// Origins that keep their own slice past [`MAX_SLICES`]: the fleet's
    /// UAVs, named before any task arrives.
    pub fn keep_uavs(&mut self, ids: impl IntoIterator<Item = u32>) {
        self.kept_uavs.extend(ids);
    }

    pub fn record(&mut self, o: &Outcome) {
        let at = match self.mode {
            DeadlineMode::Arrival => o.arrival_us,
            DeadlineMode::Completion => o.completion_us,
        };
        let ok = on_time(o.created_us, at, self.deadline_us);
        self.overall.add(ok, o);
        slice(
            &mut self.per_target,
            &mut self.other_targets,
            o.target_id,
            false,
        )
        .add(ok, o);
        let kept = self.kept_uavs.contains(&o.origin_uav);
        slice(&mut self.per_uav, &mut self.other_uavs, o.origin_uav, kept).add(ok, o);
        if self.per_uav.contains_key(&o.origin_uav) {
            let seq = self.sequences.entry(o.origin_uav).or_default();
            seq.highest_task_id = if seq.received == 0 {
                o.task_id
            } else {
                seq.highest_task_id.max(o.task_id)
            };
            seq.received += 1;
            seq.missing = (seq.highest_task_id + 1).saturating_sub(seq.received);
        }
        if let (Some(pred), Some(gt)) = (o.predicted, o.ground_truth) {
            let c = self.per_class.entry(gt).or_default();
            c.labelled += 1;
            c.correct += u64::from(pred == gt);
        }
        let arrival = o.arrival_us.saturating_sub(o.created_us);
        let completion = o.completion_us.saturating_sub(o.created_us);
        self.arrival.saturating_record(arrival.max(1));
        self.completion.saturating_record(completion.max(1));
        self.at_edge
            .saturating_record(o.completion_us.saturating_sub(o.arrival_us).max(1));
        self.arrival_buckets.observe(arrival);
        self.completion_buckets.observe(completion);
    }

    /// Creation → arrival and creation → end of inference, in fixed buckets.
    pub fn latency_buckets(&self) -> (&Buckets, &Buckets) {
        (&self.arrival_buckets, &self.completion_buckets)
    }

    pub fn bad_connection(&mut self) {
        self.bad_connections += 1;
    }

    /// One batch of `size` tasks went through the session in `run_us`.
    pub fn inference(&mut self, size: usize, run_us: u64) {
        self.inference.observe(size, run_us);
    }

    /// The batches so far (for `/metrics`).
    pub fn inference_stats(&self) -> &Inference {
        &self.inference
    }

    /// A QUIC handshake or stream, or a TLS connection, refused (see [`Refusal`]).
    pub fn refused(&mut self, why: Refusal) {
        self.bad_connections += 1;
        *self.refusals.entry(why).or_default() += 1;
    }

    /// Per target, per origin UAV, and the origins' task ids: what the
    /// dashboard samples once a second (without the report's percentiles).
    #[allow(clippy::type_complexity)]
    pub fn slices(
        &self,
    ) -> (
        &BTreeMap<u32, Counts>,
        &BTreeMap<u32, Counts>,
        &BTreeMap<u32, Sequence>,
    ) {
        (&self.per_target, &self.per_uav, &self.sequences)
    }

    pub fn report(&self) -> Report {
        Report {
            deadline_ms: self.deadline_us as f64 / 1000.0,
            deadline_mode: self.mode,
            accuracy: self.overall.accuracy(),
            overall: self.overall.clone(),
            per_target: self.per_target.clone(),
            per_uav: self.per_uav.clone(),
            other_targets: self.other_targets.clone(),
            other_uavs: self.other_uavs.clone(),
            per_class: self.per_class.clone(),
            arrival_latency: summarize(&self.arrival),
            completion_latency: summarize(&self.completion),
            edge_latency: summarize(&self.at_edge),
            bad_connections: self.bad_connections,
            refusals: self.refusals.clone(),
            sequences: self.sequences.clone(),
        }
    }
}

impl Report {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let pct = |c: &Counts| {
            if c.delivered == 0 {
                "-".to_string()
            } else {
                format!("{:.1}%", 100.0 * c.accomplished as f64 / c.delivered as f64)
            }
        };
        let acc = |c: &Counts| {
            c.accuracy()
                .map_or("-".into(), |a| format!("{:.1}%", 100.0 * a))
        };
        let _ = writeln!(
            s,
            "A²-UAV edge report (Δ = {} ms, deadline at {:?})",
            self.deadline_ms, self.deadline_mode
        );
        let _ = writeln!(
            s,
            "{:<12} {:>9} {:>12} {:>8} {:>8} {:>13} {:>11} {:>9}",
            "",
            "delivered",
            "accomplished",
            "share",
            "expired",
            "misclassified",
            "undecodable",
            "accuracy"
        );
        let mut row = |name: String, c: &Counts| {
            let _ = writeln!(
                s,
                "{:<12} {:>9} {:>12} {:>8} {:>8} {:>13} {:>11} {:>9}",
                name,
                c.delivered,
                c.accomplished,
                pct(c),
                c.expired,
                c.misclassified,
                c.undecodable,
                acc(c)
            );
        };
        for (t, c) in &self.per_target {
            row(format!("target {t}"), c);
        }
        if !self.other_targets.is_zero() {
            row("other targets".into(), &self.other_targets);
        }
        for (u, c) in &self.per_uav {
            row(format!("uav {u}"), c);
        }
        if !self.other_uavs.is_zero() {
            row("other uavs".into(), &self.other_uavs);
        }
        row("overall".into(), &self.overall);
        for (name, l) in [
            ("arrival", &self.arrival_latency),
            ("completion", &self.completion_latency),
            ("at edge", &self.edge_latency),
        ] {
            let _ = writeln!(
                s,
                "{name:<10} latency: p50 {:.1} ms  p90 {:.1} ms  p99 {:.1} ms  max {:.1} ms  (n = {})",
                l.p50_ms, l.p90_ms, l.p99_ms, l.max_ms, l.count
            );
        }
        if self.bad_connections > 0 {
            let _ = writeln!(s, "bad connections closed: {}", self.bad_connections);
        }
        if !self.refusals.is_empty() {
            let by: Vec<String> = self
                .refusals
                .iter()
                .map(|(why, n)| format!("{why} {n}"))
                .collect();
            let _ = writeln!(s, "refused (QUIC, TLS): {}", by.join(", "));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(uav: u32, created: u64, arrival: u64, pred: Option<u16>, gt: Option<u16>) -> Outcome {
        Outcome {
            origin_uav: uav,
            task_id: 0,
            target_id: uav * 10,
            created_us: created,
            arrival_us: arrival,
            completion_us: arrival + 50_000,
            predicted: pred,
            ground_truth: gt,
        }
    }

    #[test]
    fn definition_2_on_time_and_correct() {
        let mut a = Accounting::new(100_000, DeadlineMode::Arrival);
        a.record(&o(1, 0, 90_000, Some(3), Some(3))); // accomplished
        a.record(&o(1, 0, 90_000, Some(4), Some(3))); // misclassified
        a.record(&o(1, 0, 150_000, Some(3), Some(3))); // late, though correct
        a.record(&o(2, 0, 10_000, None, Some(3))); // undecodable
        a.record(&o(2, 0, 10_000, Some(1), None)); // unlabelled
        let r = a.report();
        assert_eq!(r.overall.delivered, 5);
        assert_eq!(r.overall.accomplished, 1);
        assert_eq!(r.overall.misclassified, 1);
        assert_eq!(r.overall.expired, 1);
        assert_eq!(r.overall.undecodable, 1);
        assert_eq!(r.overall.labelled, 3);
        assert_eq!(r.accuracy, Some(2.0 / 3.0));
        assert_eq!(r.per_uav[&1].accomplished, 1);
        assert_eq!(r.per_target[&20].delivered, 2);
        assert_eq!(
            r.per_class[&3],
            ClassCounts {
                labelled: 3,
                correct: 2
            }
        );
        assert!(r.table().contains("target 10"));
    }

    #[test]
    fn ids_past_the_bound_share_one_other_slice() {
        let mut a = Accounting::new(100_000, DeadlineMode::Arrival);
        // A peer writing a new origin and target on every frame.
        let n = u32::try_from(MAX_SLICES).unwrap() + 5;
        for i in 0..n {
            a.record(&o(i, 0, 1_000, Some(1), Some(1)));
        }
        // A known origin keeps its slice after the bound is reached.
        a.record(&o(0, 0, 1_000, Some(1), Some(1)));
        let r = a.report();
        assert_eq!(r.overall.delivered, u64::from(n) + 1);
        assert_eq!(r.per_uav.len(), MAX_SLICES);
        assert_eq!(r.per_target.len(), MAX_SLICES);
        assert_eq!(r.sequences.len(), MAX_SLICES);
        assert_eq!(r.per_uav[&0].delivered, 2);
        assert_eq!(r.other_uavs.delivered, 5);
        assert_eq!(r.other_targets.delivered, 5);
        assert!(!r.sequences.contains_key(&(n - 1)));
        let total: u64 = r.per_uav.values().map(|c| c.delivered).sum();
        assert_eq!(total + r.other_uavs.delivered, r.overall.delivered);
        let table = r.table();
        assert!(table.contains("other uavs") && table.contains("other targets"));
        // A fleet UAV named up front keeps its slice, even after a peer
        // has filled the bound with made-up origins.
        let mut a = Accounting::new(100_000, DeadlineMode::Arrival);
        a.keep_uavs([70_000]);
        for i in 0..n {
            a.record(&o(i, 0, 1_000, Some(1), Some(1)));
        }
        a.record(&o(70_000, 0, 1_000, Some(1), Some(1)));
        let r = a.report();
        assert_eq!(r.per_uav[&70_000].delivered, 1);
        assert_eq!(r.sequences[&70_000].received, 1);
        assert_eq!(r.other_uavs.delivered, 5);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["other_uavs"]["delivered"], 5);
        // Below the bound the report has no such field.
        let small = Accounting::new(100_000, DeadlineMode::Arrival).report();
        let json = serde_json::to_value(&small).unwrap();
        assert!(json.get("other_uavs").is_none() && json.get("other_targets").is_none());
    }

    #[test]
    fn sequence_gaps_count_tasks_that_never_arrived_per_origin() {
        let mut a = Accounting::new(100_000, DeadlineMode::Arrival);
        let with_id = |uav, id| Outcome {
            task_id: id,
            ..o(uav, 0, 1_000, Some(1), Some(1))
        };
        // Origin 3: ids 0, 1, 3, 6 (out of order too): 2, 4, 5 missing.
        for id in [0, 3, 1, 6] {
            a.record(&with_id(3, id));
        }
        // Origin 4: a first task with id 5 (0–4 dropped upstream).
        a.record(&with_id(4, 5));
        let r = a.report();
        assert_eq!(
            r.sequences[&3],
            Sequence {
                highest_task_id: 6,
                received: 4,
                missing: 3
            }
        );
        assert_eq!(r.sequences[&4].missing, 5);
        assert_eq!(r.per_uav[&3].delivered, 4);
    }

    #[test]
    fn completion_mode_counts_inference_time() {
        let mut a = Accounting::new(100_000, DeadlineMode::Completion);
        a.record(&o(1, 0, 90_000, Some(3), Some(3))); // completes at 140 ms
        assert_eq!(a.report().overall.accomplished, 0);
        assert_eq!(a.report().overall.expired, 1);
    }

    #[test]
    fn latency_percentiles() {
        let mut a = Accounting::new(1_000_000, DeadlineMode::Arrival);
        for ms in 1..=100u64 {
            a.record(&o(1, 0, ms * 1000, Some(0), Some(0)));
        }
        let l = a.report().arrival_latency;
        assert_eq!(l.count, 100);
        assert!((l.p50_ms - 50.0).abs() < 0.1, "{l:?}");
        assert!((l.p99_ms - 99.0).abs() < 0.1, "{l:?}");
        assert!((l.max_ms - 100.0).abs() < 0.1, "{l:?}");
        // `o` completes 50 ms after arrival, whatever the arrival.
        let e = a.report().edge_latency;
        assert_eq!(e.count, 100);
        assert!(
            (e.p50_ms - 50.0).abs() < 0.1 && (e.max_ms - 50.0).abs() < 0.1,
            "{e:?}"
        );
        assert!(a.report().table().contains("at edge"));
    }
}
