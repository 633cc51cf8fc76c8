//! Repair time after a relay is lost, on paper-parameter instances.
//!
//! `cargo bench -p a2uav-edge --bench repair_time [-- Q.json]`
//!
//! For 50 UAVs × 10 and × 50 targets, seeds 1..=5: plan with Greedy, lose
//! the relay with the most descendants (the worst single loss), and time
//! (a) the local repair alone and (b) the whole repair decision, which
//! also re-plans the survivors to compare against. Median of the seeds.
//! Uses the measured Q table like `plan_time` (stops without it).

use std::time::Instant;

use a2uav_common::planning::formation::Formation;
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use a2uav_edge::planner::repair::{RepairOptions, local_repair, repair};
use a2uav_edge::planner::{PlannerKind, milp::MilpOptions, plan_with};

mod support;

/// The relay whose loss orphans the most UAVs.
fn worst_relay(f: &Formation) -> u32 {
    let below = |id: u32| {
        f.active_uavs()
            .filter(|u| {
                let mut hop = u.next_hop;
                let mut n = 0;
                while let Some(NextHop::Uav(p)) = hop {
                    if p == id {
                        return true;
                    }
                    hop = f.uavs.iter().find(|x| x.id == p).and_then(|x| x.next_hop);
                    n += 1;
                    if n > f.uavs.len() {
                        break;
                    }
                }
                false
            })
            .count()
    };
    f.active_uavs()
        .filter(|u| u.role == Role::Relay)
        .max_by_key(|u| (below(u.id), std::cmp::Reverse(u.id)))
        .map_or(0, |u| u.id)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let q = support::q_table("repair_time");
    let scenarios: Vec<String> = q
        .scenarios
        .keys()
        .filter(|k| *k != "all")
        .cloned()
        .collect();
    println!("Q table: {}; median over seeds 1..=5", q.model);
    println!(
        "| UAVs | targets | local repair (ms) | repair decision incl. re-plan (ms) | chosen | expected after (tasks/s) | before |"
    );
    println!("|---|---|---|---|---|---|---|");
    let opts = RepairOptions::default();
    for (uavs, targets) in [(50, 10), (50, 50)] {
        let (mut local_ms, mut full_ms, mut kinds) = (Vec::new(), Vec::new(), Vec::new());
        let (mut after, mut before) = (0.0, 0.0);
        for seed in 1..=5 {
            let m = Mission::random(seed, uavs, targets, &scenarios);
            let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).expect("plan");
            let lost = worst_relay(&f);
            let mut survivors = m.clone();
            survivors.uavs.retain(|u| u.id != lost);
            for u in &mut survivors.uavs {
                if let Some(p) = f.uavs.iter().find(|p| p.id == u.id) {
                    (u.x, u.y) = (p.x, p.y);
                }
            }
            let t = Instant::now();
            let l = local_repair(&f, &survivors, &[lost]);
            local_ms.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(l);
            let t = Instant::now();
            let r = repair(&f, &survivors, &q, &[lost], &opts).expect("repair");
            full_ms.push(t.elapsed().as_secs_f64() * 1e3);
            kinds.push(format!("{:?}", r.kind).to_lowercase());
            after += r.formation.expected_accomplished_per_s / 5.0;
            before += f.expected_accomplished_per_s / 5.0;
        }
        println!(
            "| {uavs} | {targets} | {:.3} | {:.1} | {} | {after:.1} | {before:.1} |",
            median(local_ms),
            median(full_ms),
            kinds.join(" ")
        );
    }
}
