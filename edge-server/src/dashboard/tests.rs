use super::*;
use a2uav_common::planning::formation::{TargetOut, TargetPrediction, UavPlan};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::level::CompressionLevel;
use serde_json::json;

/// σ at (30, 0); target 1 at (30, 28) watched by UAV 2 through relay 1;
/// UAV 3 idle at σ; target 2 uncovered.
fn formation() -> Formation {
    let uav = |id, x, y, role, target, next_hop, level: Option<u32>| UavPlan {
        id,
        x,
        y,
        role,
        target,
        next_hop,
        level: level.map(|l| CompressionLevel::new(l).unwrap()),
    };
    Formation {
        planner: "greedy".into(),
        edge: Point::new(30.0, 0.0),
        r_com: 16.0,
        r_sens: 1.0,
        targets: vec![
            TargetOut {
                id: 1,
                x: 30.0,
                y: 28.0,
                scenario: "maritime".into(),
            },
            TargetOut {
                id: 2,
                x: 55.0,
                y: 55.0,
                scenario: "urban".into(),
            },
        ],
        uavs: vec![
            uav(1, 30.0, 14.0, Role::Relay, None, Some(NextHop::Edge), None),
            uav(
                2,
                30.0,
                27.0,
                Role::Watch,
                Some(1),
                Some(NextHop::Uav(1)),
                Some(40),
            ),
            uav(3, 30.0, 0.0, Role::Idle, None, None, None),
        ],
        predictions: vec![TargetPrediction {
            target: 1,
            covered: true,
            bandwidth_bytes_per_s: 2.5e6,
            level: Some(CompressionLevel::new(40).unwrap()),
            accuracy: 0.9,
            load_bytes_per_s: 80_000.0,
            expected_accomplished_per_s: 7.2,
            overloaded: false,
        }],
        expected_accomplished_per_s: 7.2,
        expected_accomplished_share: 0.9,
        plan_time_ms: 1.0,
        mip_gap: None,
    }
}

fn plan_event(f: &Formation) -> Value {
    json!({ "planner": "greedy", "reason": "initial", "active": 2, "plan_ms": 1.25, "fps": 8.0, "formation": f })
}

fn counts(delivered: u64, accomplished: u64) -> Counts {
    Counts {
        delivered,
        accomplished,
        ..Counts::default()
    }
}

/// Watcher 2 has `generated` tasks, `delivered` of them arrived,
/// `accomplished` on time and right, each arrival `ms` after creation.
fn tally(generated: u64, delivered: u64, accomplished: u64, ms: u64) -> Tally {
    let mut t = Tally::default();
    t.per_target.insert(1, counts(delivered, accomplished));
    t.per_uav.insert(2, counts(delivered, accomplished));
    t.sequences.insert(
        2,
        Sequence {
            highest_task_id: generated.saturating_sub(1),
            received: delivered,
            missing: generated - delivered,
        },
    );
    let i = LATENCY_BUCKETS_S
        .iter()
        .position(|&b| ms as f64 / 1000.0 <= b)
        .unwrap();
    t.arrival.counts[i] = delivered;
    t.arrival.count = delivered;
    t
}

#[test]
fn a_plan_event_draws_the_formation_and_enters_the_timeline() {
    let mut v = View::new(500.0);
    let f = formation();
    v.event(100.0, "plan", &plan_event(&f));
    let s = v.state(&BTreeMap::new());
    assert_eq!(s.planner.as_deref(), Some("greedy"));
    assert_eq!(s.sigma, Some([30.0, 0.0]));
    assert_eq!(
        s.uavs.iter().map(|u| (u.id, u.role)).collect::<Vec<_>>(),
        vec![(1, Role::Relay), (2, Role::Watch), (3, Role::Idle)]
    );
    assert_eq!(s.uavs[1].level, Some(40));
    assert_eq!(s.targets.len(), 2);
    assert!(s.targets[0].covered && !s.targets[1].covered);
    // 7.2 of 8 fps: 90 % expected.
    assert!((s.targets[0].expected_pct.unwrap() - 90.0).abs() < 1e-9);
    assert_eq!(s.targets[1].expected_pct, None);
    // Idle UAVs have no link.
    assert_eq!(
        s.links.iter().map(|l| (l.from, l.to)).collect::<Vec<_>>(),
        vec![(1, NextHop::Edge), (2, NextHop::Uav(1))]
    );
    assert_eq!(s.events.len(), 1);
    assert_eq!(s.events[0].name, "plan");
    assert_eq!(
        s.events[0].text,
        "plan (greedy, initial): 2 active UAVs, 1.2 ms"
    );
}

#[test]
fn before_any_plan_the_state_is_empty_and_a_bad_formation_is_ignored() {
    let mut v = View::new(500.0);
    v.event(
        1.0,
        "plan",
        &json!({ "planner": "x", "formation": { "not": "a formation" } }),
    );
    let s = v.state(&BTreeMap::new());
    assert_eq!(s.sigma, None);
    assert!(s.uavs.is_empty() && s.targets.is_empty() && s.links.is_empty());
    // Still on the timeline: a plan was announced.
    assert_eq!(s.events.len(), 1);
}

#[test]
fn shares_and_link_loads_come_from_the_window() {
    let mut v = View::new(500.0);
    v.event(0.0, "plan", &plan_event(&formation()));
    v.sample(0.0, tally(10, 10, 9, 40));
    // 10 s later: 80 more generated, 60 of them arrived, 45 accomplished.
    v.sample(10.0, tally(90, 70, 54, 40));
    let s = v.state(&BTreeMap::new());
    let t = &s.targets[0];
    assert!((t.accomplished_pct.unwrap() - 100.0 * 45.0 / 80.0).abs() < 1e-9);
    assert!((t.accomplished_per_s - 4.5).abs() < 1e-9);
    assert_eq!(s.targets[1].accomplished_pct, None);
    assert!((s.delivered_per_s - 6.0).abs() < 1e-9);
    // The watcher's tasks cross its own link and the relay's.
    for l in &s.links {
        assert!((l.tasks_per_s - 6.0).abs() < 1e-9, "{l:?}");
        assert!((l.load - 1.0).abs() < 1e-9, "{l:?}");
    }
    assert!((s.uavs[1].delivered_per_s - 6.0).abs() < 1e-9);
    assert_eq!(s.uavs[0].delivered_per_s, 0.0);
}

#[test]
fn the_window_forgets_what_is_older_than_a_minute() {
    let mut v = View::new(500.0);
    v.event(0.0, "plan", &plan_event(&formation()));
    // A slow start, then a fast minute.
    v.sample(0.0, tally(0, 0, 0, 40));
    v.sample(30.0, tally(30, 30, 30, 40));
    for k in 1..=6 {
        let n = 30 + 80 * k;
        v.sample(30.0 + 10.0 * k as f64, tally(n, n, n, 40));
    }
    assert_eq!(v.samples.len(), 7, "one base sample before the window");
    let s = v.state(&BTreeMap::new());
    assert!((s.delivered_per_s - 8.0).abs() < 1e-9);
    assert_eq!(s.latency.count, 480);
}

#[test]
fn a_restarted_agent_numbering_from_zero_again_is_not_a_negative_count() {
    let mut v = View::new(500.0);
    v.event(0.0, "plan", &plan_event(&formation()));
    v.sample(0.0, tally(500, 500, 500, 40));
    // The agent restarted: its ids begin at 0; the edge's counts go on.
    let mut t = tally(520, 520, 520, 40);
    t.sequences.insert(
        2,
        Sequence {
            highest_task_id: 19,
            received: 20,
            missing: 0,
        },
    );
    v.sample(10.0, t);
    let s = v.state(&BTreeMap::new());
    // 20 new arrivals over 20 ids: every task accomplished, not a division by zero.
    assert!((s.targets[0].accomplished_pct.unwrap() - 100.0).abs() < 1e-9);
}

#[test]
fn latency_percentiles_are_bucket_bounds_and_empty_without_tasks() {
    let v = View::new(500.0);
    let s = v.state(&BTreeMap::new());
    assert_eq!(
        (s.latency.count, s.latency.p50_ms, s.latency.p99_ms),
        (0, None, None)
    );
    let mut b = Buckets::default();
    // 90 tasks ≤ 50 ms, 9 ≤ 150 ms, 1 past 10 s.
    b.counts[2] = 90;
    b.counts[5] = 9;
    b.counts[LATENCY_BUCKETS_S.len()] = 1;
    b.count = 100;
    let l = percentiles(&b, 500.0);
    assert_eq!(l.p50_ms, Some(50.0));
    assert_eq!(l.p90_ms, Some(50.0));
    assert_eq!(l.p99_ms, Some(150.0));
    b.counts[LATENCY_BUCKETS_S.len()] = 2;
    b.counts[5] = 8;
    assert_eq!(
        percentiles(&b, 500.0).p99_ms,
        None,
        "in the overflow bucket"
    );
}

#[test]
fn the_timeline_keeps_the_newest_operator_events_only() {
    let mut v = View::new(500.0);
    v.event(1.0, "uav_seen", &json!({ "uav": 1, "losses": 0 }));
    v.event(2.0, "stats", &json!({ "delivered": 3 }));
    assert!(v.events.is_empty(), "sightings and statistics stay off");
    for k in 0..(MAX_EVENTS + 5) {
        v.event(
            k as f64,
            "uav_lost",
            &json!({ "uav": k, "silent_s": 3.5, "planned": true }),
        );
    }
    assert_eq!(v.events.len(), MAX_EVENTS);
    assert_eq!(v.events[0].text, "UAV 5 lost (silent 3.5 s)");
    v.event(1e6, "plan_pushed", &json!({ "accepted": 3, "failed": [] }));
    assert_eq!(
        v.events.back().unwrap().text,
        "plan pushed: 3 UAVs accepted, failed []"
    );
}

#[test]
fn telemetry_places_uavs_and_marks_the_lost() {
    let mut v = View::new(500.0);
    v.event(0.0, "plan", &plan_event(&formation()));
    let status = |id: u8, alive: bool, position: Option<[f64; 2]>| UavStatus {
        id,
        alive,
        silent_s: if alive { 0.2 } else { 4.0 },
        position,
        battery_percent: Some(80),
        on_station: true,
        clock_offset_ms: None,
        losses: u32::from(!alive),
        excluded: false,
        available: alive,
        battery_s_left: None,
    };
    let fleet = BTreeMap::from([
        (1, status(1, false, Some([0.0, 10.0]))),
        (2, status(2, true, Some([1.0, 27.0]))),
    ]);
    let s = v.state(&fleet);
    // Telemetry is metres from σ; the page draws mission metres.
    assert_eq!(s.uavs[0].live, Some([30.0, 10.0]));
    assert_eq!(s.uavs[0].alive, Some(false));
    assert_eq!(s.uavs[1].live, Some([31.0, 27.0]));
    assert_eq!(s.uavs[1].battery_percent, Some(80));
    assert_eq!((s.uavs[2].live, s.uavs[2].alive), (None, None));
}

#[test]
fn the_live_view_hears_emitted_events() {
    let live = Live::start(500.0);
    a2uav_common::events::emit("plan", plan_event(&formation()));
    let s = live.state(&BTreeMap::new());
    assert_eq!(s.sigma, Some([30.0, 0.0]));
    assert!(s.events.iter().any(|e| e.name == "plan"));
}

#[test]
fn a_re_plan_that_moves_a_level_is_on_the_timeline() {
    let mut v = View::new(500.0);
    let mut f = formation();
    v.event(0.0, "plan", &plan_event(&f));
    f.uavs[1].level = Some(CompressionLevel::new(70).unwrap());
    v.event(5.0, "plan", &plan_event(&f));
    let names: Vec<&str> = v.events.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, vec!["plan", "level_changed", "plan"]);
    assert_eq!(v.events[1].text, "UAV 2 level 40 → 70");
    // The same plan again changes nothing.
    v.event(6.0, "plan", &plan_event(&f));
    assert_eq!(v.events.len(), 4);
}

#[test]
fn a_covered_target_whose_tasks_stop_reads_zero_not_unknown() {
    let mut v = View::new(500.0);
    v.event(0.0, "plan", &plan_event(&formation()));
    // Nothing arrives for a window: its relay died.
    v.sample(0.0, tally(100, 100, 90, 40));
    v.sample(STARVING_AFTER_S - 1.0, tally(100, 100, 90, 40));
    assert_eq!(v.state(&BTreeMap::new()).targets[0].accomplished_pct, None);
    v.sample(STARVING_AFTER_S + 1.0, tally(100, 100, 90, 40));
    let s = v.state(&BTreeMap::new());
    assert_eq!(s.targets[0].accomplished_pct, Some(0.0));
    // The uncovered target stays unknown.
    assert_eq!(s.targets[1].accomplished_pct, None);
}
