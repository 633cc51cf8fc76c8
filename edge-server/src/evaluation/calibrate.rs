//! `evaluate --sweep chain`: what a simulated 802.11n relay chain carries,
//! the measurement behind the planners' link rate W (docs/evaluation.md,
//! "Calibrating").
//!
//! For each number of hops, a straight chain σ ← 1 ← 2 ← … ← n with relays
//! [`SPACING_M`] apart (just inside r_com = 16 m), the last UAV offering
//! one stream of [`TASK_BYTES`] tasks at [`FPS`] (6 MB/s) for
//! [`DURATION_S`], simulated with `deploy/ns3/a2uav-scenario` in three
//! variants: no RTS/CTS, RTS/CTS, RTS/CTS without A-MPDU. Goodput is the
//! bytes delivered at σ over the span from the first task's creation to the
//! last arrival, plus one frame interval (n tasks take n intervals to
//! offer, not n − 1). Nothing is dropped (a task may wait as long as it takes):
//! this is capacity, not deadline-bound delivery.

use std::path::Path;

use a2uav_common::CompressionLevel;
use a2uav_common::planning::formation::{Formation, TargetOut, UavPlan};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use serde::Serialize;

use crate::evaluation::evaluate::{NetParams, SimTask, scenario_text, simulate};

/// Relays this far apart, m.
pub const SPACING_M: f64 = 15.0;
/// One task's size, bytes.
pub const TASK_BYTES: u32 = 100_000;
/// Tasks per second offered (× 100 kB = 6 MB/s, more than one 802.11n
/// MCS 7 hop carries, so every row measures capacity, not the offer).
pub const FPS: f64 = 60.0;
/// Seconds of offered traffic.
pub const DURATION_S: f64 = 5.0;
/// The default hop counts (the table's rows).
pub const HOPS: [usize; 5] = [1, 2, 3, 4, 6];

/// A MAC variant of the chain.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Variant {
    /// The CSV's name.
    pub key: &'static str,
    /// The table's column.
    pub name: &'static str,
    pub rts_cts: bool,
    pub ampdu: bool,
}

/// The table's columns.
pub const VARIANTS: [Variant; 3] = [
    Variant {
        key: "no_rts_cts",
        name: "no RTS/CTS",
        rts_cts: false,
        ampdu: true,
    },
    Variant {
        key: "rts_cts",
        name: "RTS/CTS",
        rts_cts: true,
        ampdu: true,
    },
    Variant {
        key: "rts_cts_no_ampdu",
        name: "RTS/CTS, no A-MPDU",
        rts_cts: true,
        ampdu: false,
    },
];

/// One measured chain.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChainPoint {
    pub hops: usize,
    pub variant: &'static str,
    pub offered_bytes_per_s: f64,
    pub goodput_bytes_per_s: f64,
    pub delivered_tasks: usize,
    pub offered_tasks: usize,
}

/// σ at the origin and a straight chain of `hops` UAVs north of it; the
/// last one watches target 1.
pub fn chain_formation(hops: usize, r_com: f64) -> Formation {
    let edge = Point::new(0.0, 0.0);
    let uavs: Vec<UavPlan> = (1..=hops as u32)
        .map(|id| UavPlan {
            id,
            x: 0.0,
            y: SPACING_M * f64::from(id),
            role: if id as usize == hops {
                Role::Watch
            } else {
                Role::Relay
            },
            target: (id as usize == hops).then_some(1),
            next_hop: Some(if id == 1 {
                NextHop::Edge
            } else {
                NextHop::Uav(id - 1)
            }),
            level: (id as usize == hops).then_some(CompressionLevel::BEST),
        })
        .collect();
    Formation {
        planner: "chain".into(),
        edge,
        r_com,
        r_sens: 1.0,
        targets: vec![TargetOut {
            id: 1,
            x: 0.0,
            y: SPACING_M * hops as f64,
            scenario: "all".into(),
        }],
        uavs,
        predictions: Vec::new(),
        expected_accomplished_per_s: 0.0,
        expected_accomplished_share: 0.0,
        plan_time_ms: 0.0,
        mip_gap: None,
    }
}

/// The offered stream of the chain's last UAV.
pub fn chain_tasks(hops: usize) -> Vec<SimTask> {
    let n = (FPS * DURATION_S) as u64;
    (0..n)
        .map(|k| SimTask {
            src: hops as u32,
            seq: k,
            bytes: TASK_BYTES,
            created_s: 0.5 + k as f64 / FPS,
            correct: true,
            correct_best: true,
        })
        .collect()
}

/// Bytes delivered over the span from the first creation to the last
/// arrival plus one frame interval; 0 when nothing arrived.
pub fn goodput(tasks: &[SimTask], delivered: &std::collections::BTreeMap<(u32, u64), f64>) -> f64 {
    let first = tasks
        .iter()
        .map(|t| t.created_s)
        .fold(f64::INFINITY, f64::min);
    let (bytes, last) = tasks
        .iter()
        .filter_map(|t| delivered.get(&(t.src, t.seq)).map(|&at| (t.bytes, at)))
        .fold((0u64, f64::NEG_INFINITY), |(b, l), (bytes, at)| {
            (b + u64::from(bytes), l.max(at))
        });
    if bytes == 0 || last <= first {
        0.0
    } else {
        bytes as f64 / (last - first + 1.0 / FPS)
    }
}

/// Simulates every (hops, variant); `work` is a scratch directory.
pub fn run_chains(
    ns3: &Path,
    work: &Path,
    hops: &[usize],
    r_com: f64,
    progress: &dyn Fn(usize, usize),
) -> Result<Vec<ChainPoint>, String> {
    std::fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
    let total = hops.len() * VARIANTS.len();
    let mut out = Vec::new();
    for &h in hops {
        if h == 0 {
            return Err("a chain needs at least 1 hop".into());
        }
        let f = chain_formation(h, r_com);
        let tasks = chain_tasks(h);
        for v in VARIANTS {
            let net = NetParams {
                rts_cts: v.rts_cts,
                ampdu_bytes: if v.ampdu { 65_535 } else { 0 },
                // Capacity, not deadlines: nothing is dropped.
                drop_after_s: 60.0,
                ..NetParams::default()
            };
            let input = work.join(format!("chain-{h}-{}.ns3.txt", out.len()));
            std::fs::write(&input, scenario_text(&f, &tasks, &net, r_com, 1))
                .map_err(|e| format!("{}: {e}", input.display()))?;
            let sim = simulate(ns3, &input)?;
            let _ = std::fs::remove_file(&input);
            out.push(ChainPoint {
                hops: h,
                variant: v.key,
                offered_bytes_per_s: f64::from(TASK_BYTES) * FPS,
                goodput_bytes_per_s: goodput(&tasks, &sim.delivered),
                delivered_tasks: sim.delivered.len(),
                offered_tasks: tasks.len(),
            });
            progress(out.len(), total);
        }
    }
    Ok(out)
}

/// `hops,variant,offered_bytes_per_s,goodput_bytes_per_s,delivered_tasks,offered_tasks`.
pub fn to_csv(points: &[ChainPoint]) -> String {
    let mut s = String::from(
        "hops,variant,offered_bytes_per_s,goodput_bytes_per_s,delivered_tasks,offered_tasks\n",
    );
    for p in points {
        s += &format!(
            "{},{},{:.0},{:.0},{},{}\n",
            p.hops,
            p.variant,
            p.offered_bytes_per_s,
            p.goodput_bytes_per_s,
            p.delivered_tasks,
            p.offered_tasks
        );
    }
    s
}

/// The docs' table: a row per hop count, a column per variant, MB/s.
pub fn to_markdown(points: &[ChainPoint]) -> String {
    let mut s = String::from("| hops |");
    for v in VARIANTS {
        s += &format!(" {} |", v.name);
    }
    s += "\n|---|";
    s += &"---|".repeat(VARIANTS.len());
    s.push('\n');
    let mut hops: Vec<usize> = points.iter().map(|p| p.hops).collect();
    hops.dedup();
    for h in hops {
        s += &format!("| {h} |");
        for v in VARIANTS {
            match points.iter().find(|p| p.hops == h && p.variant == v.key) {
                Some(p) => s += &format!(" {:.2} MB/s |", p.goodput_bytes_per_s / 1e6),
                None => s += " – |",
            }
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chain_is_a_valid_tree_with_hops_inside_the_range() {
        let f = chain_formation(4, 16.0);
        assert_eq!(f.uavs.len(), 4);
        assert_eq!(f.uavs[0].next_hop, Some(NextHop::Edge));
        assert_eq!(f.uavs[3].next_hop, Some(NextHop::Uav(3)));
        assert_eq!(f.uavs[3].role, Role::Watch);
        for u in &f.uavs {
            let parent = match u.next_hop {
                Some(NextHop::Uav(p)) => f.uavs[p as usize - 1].pos(),
                _ => f.edge,
            };
            assert!(u.pos().dist(parent) <= 16.0);
        }
        assert_eq!(chain_tasks(4).len(), 300);
    }

    #[test]
    fn goodput_is_bytes_over_the_delivery_span() {
        let tasks = chain_tasks(1);
        let mut d = std::collections::BTreeMap::new();
        // Ten tasks, the last arriving 1.5 s after the first was created.
        for k in 0..10u64 {
            d.insert((1, k), 0.5 + 0.15 * (k + 1) as f64);
        }
        let g = goodput(&tasks, &d);
        assert!(
            (g - 10.0 * 100_000.0 / (1.5 + 1.0 / FPS)).abs() < 1e-6,
            "{g}"
        );
        // Every task offered and delivered at once: exactly the offer.
        let all: std::collections::BTreeMap<_, _> = tasks
            .iter()
            .map(|t| ((t.src, t.seq), t.created_s))
            .collect();
        assert!((goodput(&tasks, &all) - f64::from(TASK_BYTES) * FPS).abs() < 1e-3);
        assert_eq!(goodput(&tasks, &Default::default()), 0.0);
        let md = to_markdown(&[ChainPoint {
            hops: 3,
            variant: "rts_cts",
            offered_bytes_per_s: 3e6,
            goodput_bytes_per_s: 2.02e6,
            delivered_tasks: 1,
            offered_tasks: 1,
        }]);
        assert!(md.contains("| 3 | – | 2.02 MB/s | – |"), "{md}");
    }
}
