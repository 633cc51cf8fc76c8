//! What the `--http` listener costs the edge each second: the dashboard's
//! once-a-second sample of the tally and its state document (rendered for
//! each open page), and one Prometheus scrape of `/metrics`, on a large
//! mission (50 UAVs, 50 targets, every ImageNet class seen, 300 000 tasks
//! in the tally).
//!
//! `cargo bench -p a2uav-edge --bench dashboard_cost [-- SCRAPE_S]`
//! (default: a Prometheus scrape every 15 s). However many pages are open,
//! the state is rendered once a second and each event stream sends a copy.
//!
//! Events (plans, losses) also reach the dashboard, synchronously, but
//! they are rare; no per-task work is added by the listener, so its cost
//! does not grow with the task rate. `listener_cost` measures the same
//! listener on a loaded edge (96 tasks/s), with and without it.

use std::collections::BTreeMap;
use std::time::Instant;

use a2uav_common::planning::deadline::DeadlineMode;
use a2uav_common::planning::formation::{Formation, TargetOut, TargetPrediction, UavPlan};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::level::CompressionLevel;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use a2uav_edge::dashboard::{Tally, View};
use a2uav_edge::report::{Accounting, Outcome};

const UAVS: u32 = 50;
const TARGETS: u32 = 50;
const TASKS: u64 = 300_000;

/// 50 targets, each watched by one UAV that sends straight to σ.
fn formation() -> Formation {
    let level = CompressionLevel::new(40).unwrap_or(CompressionLevel::BEST);
    Formation {
        planner: "greedy".into(),
        edge: Point::new(500.0, 0.0),
        r_com: 100.0,
        r_sens: 10.0,
        targets: (0..TARGETS)
            .map(|i| TargetOut {
                id: i,
                x: f64::from(i) * 20.0,
                y: 400.0,
                scenario: "urban".into(),
            })
            .collect(),
        uavs: (0..UAVS)
            .map(|i| UavPlan {
                id: i + 1,
                x: f64::from(i) * 20.0,
                y: 395.0,
                role: Role::Watch,
                target: Some(i),
                next_hop: Some(if i == 0 {
                    NextHop::Edge
                } else {
                    NextHop::Uav(i)
                }),
                level: Some(level),
            })
            .collect(),
        predictions: (0..TARGETS)
            .map(|i| TargetPrediction {
                target: i,
                covered: true,
                bandwidth_bytes_per_s: 1e6,
                level: Some(level),
                accuracy: 0.8,
                load_bytes_per_s: 1e5,
                expected_accomplished_per_s: 6.0,
                overloaded: false,
            })
            .collect(),
        expected_accomplished_per_s: 300.0,
        expected_accomplished_share: 0.8,
        plan_time_ms: 50.0,
        mip_gap: None,
    }
}

fn accounting(tasks: u64) -> Accounting {
    let mut acc = Accounting::new(500_000, DeadlineMode::Arrival);
    for k in 0..tasks {
        let uav = (k % u64::from(UAVS)) as u32;
        acc.record(&Outcome {
            origin_uav: uav + 1,
            task_id: k / u64::from(UAVS),
            target_id: uav,
            created_us: k * 1000,
            arrival_us: k * 1000 + 20_000 + (k % 400) * 1000,
            completion_us: k * 1000 + 60_000,
            predicted: Some((k % 1000) as u16),
            ground_truth: Some(((k * 7) % 1000) as u16),
        });
    }
    acc
}

/// Mean seconds per call of `f` over `n` calls.
fn time(n: u32, mut f: impl FnMut()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() / f64::from(n)
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let scrape_s: f64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(15.0);
    let mut acc = accounting(TASKS);
    let mut view = View::new(500.0);
    let f = formation();
    view.event(
        0.0,
        "plan",
        &serde_json::json!({ "planner": "greedy", "reason": "initial", "active": UAVS, "plan_ms": 50.0, "fps": 7.5, "formation": f }),
    );
    for k in 0..100 {
        view.event(
            f64::from(k),
            "uav_lost",
            &serde_json::json!({ "uav": k % 50, "silent_s": 3.0, "planned": true }),
        );
    }
    // A full window: 61 samples a second apart, 96 tasks between each.
    let mut t = 0.0;
    for _ in 0..61 {
        for k in 0..96u64 {
            let n = TASKS + k;
            acc.record(&Outcome {
                origin_uav: (n % u64::from(UAVS)) as u32 + 1,
                task_id: n,
                target_id: (n % u64::from(TARGETS)) as u32,
                created_us: n * 1000,
                arrival_us: n * 1000 + 30_000,
                completion_us: n * 1000 + 60_000,
                predicted: Some(1),
                ground_truth: Some(1),
            });
        }
        view.sample(t, Tally::of(&acc));
        t += 1.0;
    }
    let fleet = BTreeMap::new();
    let sample = time(200, || {
        let tally = Tally::of(&acc);
        std::hint::black_box(&tally);
    });
    let render = time(200, || {
        let s = serde_json::to_string(&view.state(&fleet)).unwrap_or_default();
        std::hint::black_box(s.len());
    });
    let doc_kb = serde_json::to_string(&view.state(&fleet)).map_or(0, |s| s.len()) as f64 / 1024.0;
    let metrics = time(50, || {
        let page = a2uav_edge::metrics::render(&acc, a2uav_edge::metrics::Live::default());
        std::hint::black_box(page.len());
    });
    // Per second: one sample, one render shared by the open streams, a
    // share of a scrape.
    let per_s = sample + render + metrics / scrape_s;
    println!(
        "dashboard and metrics cost on a {UAVS}-UAV, {TARGETS}-target mission ({TASKS} tasks in the tally):"
    );
    println!(
        "  sample of the tally (once a second)   {:8.3} ms",
        sample * 1e3
    );
    println!(
        "  state document ({doc_kb:.1} kB)            {:8.3} ms",
        render * 1e3
    );
    println!(
        "  /metrics page                          {:8.3} ms",
        metrics * 1e3
    );
    println!(
        "  per second, a scrape every {scrape_s} s: {:.2} ms of CPU = {:.3} % of one core, {:.3} % of the 2-core edge at 96 tasks/s",
        per_s * 1e3,
        per_s * 100.0,
        per_s * 100.0 / 2.0
    );
}
