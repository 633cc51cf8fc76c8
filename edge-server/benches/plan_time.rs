//! Planner compute time and predicted accomplished-task rate on
//! paper-parameter instances, Greedy vs STBA (and Opt on small ones).
//!
//! `cargo bench -p a2uav-edge --bench plan_time [-- Q.json]`
//!
//! Uses the Q table given (default `out/q/lite0.json` from
//! `a2uav-edge analyze`); without it the bench stops and says how to make
//! one (`-- --synthetic` times the planners on a synthetic table instead,
//! and says so in its output). Median of 5 runs per cell.

use std::time::Instant;

use a2uav_common::planning::mission::Mission;
use a2uav_edge::planner::{PlannerKind, milp::MilpOptions, plan_with};

mod support;

fn main() {
    let q = support::q_table("plan_time");
    let scenarios: Vec<String> = q
        .scenarios
        .keys()
        .filter(|k| *k != "all")
        .cloned()
        .collect();
    println!(
        "Q table: {} ({} scenarios); median of 5 runs, seeds 1..=5",
        q.model,
        scenarios.len()
    );
    println!(
        "| UAVs | targets | planner | plan time (ms) | covered | expected accomplished (tasks/s) |"
    );
    println!("|---|---|---|---|---|---|");
    let opts = MilpOptions::default();
    for (uavs, targets) in [(10, 4), (20, 10), (50, 10), (50, 50)] {
        let mut greedy_ms = 0.0;
        for kind in [
            PlannerKind::Greedy,
            PlannerKind::GreedyArchive,
            PlannerKind::StbaH,
            PlannerKind::StbaM,
            PlannerKind::StbaL,
        ] {
            let mut times = Vec::new();
            let (mut cov, mut exp) = (0.0, 0.0);
            for seed in 1..=5 {
                let m = Mission::random(seed, uavs, targets, &scenarios);
                let t = Instant::now();
                let f = plan_with(kind, &m, &q, &opts).expect("plan");
                times.push(t.elapsed().as_secs_f64() * 1000.0);
                cov += f.predictions.iter().filter(|p| p.covered).count() as f64 / 5.0;
                exp += f.expected_accomplished_per_s / 5.0;
            }
            times.sort_by(f64::total_cmp);
            let med = times[2];
            if kind == PlannerKind::Greedy {
                greedy_ms = med;
            }
            let ratio = if kind == PlannerKind::Greedy {
                String::new()
            } else {
                format!(" (Greedy/STBA {:.2}×)", greedy_ms / med)
            };
            println!(
                "| {uavs} | {targets} | {} | {med:.2}{ratio} | {cov:.1} | {exp:.2} |",
                kind.name()
            );
        }
    }
    // Both greedy planners' bounded evaluation against compressing every
    // candidate (the same formations, tested in planner/tests.rs), at
    // 50 × 50: one core (the planners are single-threaded), seeds 1..=9,
    // best of 3 runs each.
    use a2uav_edge::planner::greedy::{Candidate, greedy, greedy_full};
    use a2uav_edge::planner::greedy_archive::{greedy_archive, greedy_archive_full};
    println!();
    println!(
        "| 50 UAVs × 50 targets, seed | greedy: every candidate compressed (ms) | greedy: bounded (ms) | greedy-archive: every candidate (ms) | greedy-archive: bounded (ms) |"
    );
    println!("|---|---|---|---|---|");
    type Planner = fn(
        &Mission,
        &a2uav_common::planning::qtable::QTable,
    ) -> Result<Candidate, a2uav_edge::planner::PlanError>;
    let planners: [Planner; 4] = [greedy_full, greedy, greedy_archive_full, greedy_archive];
    let mut all: [Vec<f64>; 4] = Default::default();
    for seed in 1..=9 {
        let m = Mission::random(seed, 50, 50, &scenarios);
        let row: Vec<f64> = planners
            .iter()
            .map(|p| {
                (0..3)
                    .map(|_| {
                        let t = Instant::now();
                        std::hint::black_box(p(&m, &q).expect("plan"));
                        t.elapsed().as_secs_f64() * 1000.0
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        println!(
            "| {seed} | {:.2} | {:.2} | {:.2} | {:.2} |",
            row[0], row[1], row[2], row[3]
        );
        for (a, v) in all.iter_mut().zip(row) {
            a.push(v);
        }
    }
    let med: Vec<f64> = all
        .iter_mut()
        .map(|v| {
            v.sort_by(f64::total_cmp);
            v[4]
        })
        .collect();
    println!(
        "| median | {:.2} | {:.2} ({:.1}× faster) | {:.2} | {:.2} ({:.1}× faster) |",
        med[0],
        med[1],
        med[0] / med[1],
        med[2],
        med[3],
        med[2] / med[3]
    );

    // Opt on small instances: targets near σ so that a small fleet matters.
    println!();
    println!(
        "| instance | planner | plan time (ms) | covered | expected accomplished (tasks/s) | MIP gap |"
    );
    println!("|---|---|---|---|---|---|");
    for seed in 1..=3u64 {
        let mut m = Mission::random(seed, 12, 4, &scenarios);
        m.area = [100.0, 100.0];
        m.edge = a2uav_common::planning::geometry::Point::new(50.0, 0.0);
        for (i, t) in m.targets.iter_mut().enumerate() {
            t.x = 20.0 + 20.0 * i as f64;
            t.y = 25.0 + 15.0 * ((seed as usize + i) % 3) as f64;
        }
        for u in &mut m.uavs {
            u.x = 50.0;
            u.y = 0.0;
        }
        for kind in [PlannerKind::Greedy, PlannerKind::StbaM, PlannerKind::Opt] {
            let t = Instant::now();
            let f = plan_with(kind, &m, &q, &opts).expect("plan");
            println!(
                "| seed {seed}, 12 UAVs, 4 targets in 100×100 m | {} | {:.1} | {} | {:.2} | {} |",
                kind.name(),
                t.elapsed().as_secs_f64() * 1000.0,
                f.predictions.iter().filter(|p| p.covered).count(),
                f.expected_accomplished_per_s,
                f.mip_gap
                    .map_or("-".into(), |g| format!("{:.2}%", 100.0 * g))
            );
        }
    }
}
