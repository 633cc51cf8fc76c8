//! Paired comparison of planners: each Greedy ([`GREEDIES`]: Algorithm 1
//! as printed and its water-filling variant) against the best STBA variant
//! on the *same* seeds (the same missions, the same task images), at every
//! point of a sweep.
//!
//! Per seed s the difference d_s = Greedy_s − STBA_s (accomplished %, so in
//! percentage points) removes what the seed itself contributes (how many
//! targets happen to be reachable), which is most of the spread between
//! seeds; the mean of d_s comes with a 95 % Student-t interval over the n
//! seeds both planners ran. A difference is called significant only when
//! the interval excludes 0 (and n ≥ 2).
//!
//! Both metrics are paired: `all` (the coverage-aware share of every
//! target's tasks) over the seeds both planners ran, and `covered` (the
//! paper's metric, of the covered targets' tasks) over the seeds on which
//! both covered at least one target (the metric has no value otherwise).
//!
//! "Best STBA" is the variant (H, M or L) with the highest mean on those
//! seeds, chosen after seeing them: that choice favours the baseline, so a
//! significant positive difference is conservative for Greedy.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::evaluation::evaluate::mean_ci95;
use crate::evaluation::sweeps::RunResult;

/// The planners paired against the best STBA, in the order of the rows.
pub const GREEDIES: [&str; 2] = ["greedy", "greedy-archive"];

/// Greedy − best STBA at one point of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedRow {
    /// The Greedy compared ([`GREEDIES`]).
    pub planner: String,
    pub sweep: String,
    pub x: f64,
    pub label: String,
    pub delta_s: f64,
    /// The STBA variant compared against.
    pub baseline: String,
    /// Seeds both planners ran.
    pub seeds: usize,
    /// Mean of Greedy − baseline over those seeds, percentage points.
    pub mean_diff_pts: f64,
    /// Half-width of the 95 % interval of that mean.
    pub ci95_pts: f64,
    pub significant: bool,
    /// `all` (every target's tasks) or `covered` (the paper's metric).
    pub metric: &'static str,
}

/// How a run gives a metric at a deadline.
type MetricAt = fn(&RunResult, f64) -> Option<f64>;

/// The metrics paired.
const METRICS: [(&str, MetricAt); 2] = [
    ("all", RunResult::pct_at),
    ("covered", RunResult::covered_pct_at),
];

/// Each Greedy against its best STBA variant at every (sweep, x, Δ) where
/// both ran on at least one common seed, in both metrics: `greedy`'s rows
/// first (`all`, then `covered`), then `greedy-archive`'s.
pub fn greedy_vs_best_stba(results: &[RunResult]) -> Vec<PairedRow> {
    GREEDIES
        .iter()
        .flat_map(|&g| {
            METRICS
                .iter()
                .flat_map(move |&(name, at)| paired_by(results, g, name, at))
        })
        .collect()
}

/// [`greedy_vs_best_stba`] for one Greedy in one metric.
fn paired_by(
    results: &[RunResult],
    planner: &str,
    metric: &'static str,
    at: MetricAt,
) -> Vec<PairedRow> {
    // (sweep, x) → (label, x, Δ → planner → seed → accomplished %).
    type Seeds = BTreeMap<u64, f64>;
    type ByDelta = BTreeMap<i64, BTreeMap<String, Seeds>>;
    let mut points: BTreeMap<(String, i64), (String, f64, ByDelta)> = BTreeMap::new();
    for r in results {
        let key = (r.instance.sweep.clone(), (r.instance.x * 1e6) as i64);
        let entry = points
            .entry(key)
            .or_insert_with(|| (r.instance.label.clone(), r.instance.x, BTreeMap::new()));
        for &d in &r.deltas_s {
            if let Some(p) = at(r, d) {
                entry
                    .2
                    .entry((d * 1e6).round() as i64)
                    .or_default()
                    .entry(r.planner.clone())
                    .or_default()
                    .insert(r.seed, p);
            }
        }
    }
    let mut rows = Vec::new();
    for ((sweep, _), (label, x, by_delta)) in points {
        for (d, planners) in by_delta {
            let Some(greedy) = planners.get(planner) else {
                continue;
            };
            // The best STBA variant over the seeds it shares with Greedy.
            let best = planners
                .iter()
                .filter(|(name, _)| name.starts_with("stba"))
                .filter_map(|(name, seeds)| {
                    // (Greedy, this variant) on each seed both ran.
                    let pairs: Vec<(f64, f64)> = greedy
                        .iter()
                        .filter_map(|(s, g)| seeds.get(s).map(|b| (*g, *b)))
                        .collect();
                    (!pairs.is_empty()).then(|| {
                        let mean = pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64;
                        let diffs = pairs.iter().map(|(g, b)| g - b).collect::<Vec<_>>();
                        (name.clone(), mean, diffs)
                    })
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let Some((baseline, _, diffs)) = best else {
                continue;
            };
            let (mean, ci) = mean_ci95(&diffs);
            rows.push(PairedRow {
                planner: planner.to_string(),
                sweep: sweep.clone(),
                x,
                label: label.clone(),
                delta_s: d as f64 / 1e6,
                baseline,
                seeds: diffs.len(),
                mean_diff_pts: mean,
                ci95_pts: ci,
                significant: diffs.len() >= 2 && mean.abs() > ci,
                metric,
            });
        }
    }
    rows
}

/// The rows as CSV.
pub fn to_csv(rows: &[PairedRow]) -> String {
    let mut s = String::from(
        "sweep,x,label,delta_s,baseline,seeds,greedy_minus_baseline_pts,ci95_pts,significant,metric,planner\n",
    );
    for r in rows {
        s += &format!(
            "{},{},\"{}\",{},{},{},{:.3},{:.3},{},{},{}\n",
            r.sweep,
            r.x,
            r.label,
            r.delta_s,
            r.baseline,
            r.seeds,
            r.mean_diff_pts,
            r.ci95_pts,
            r.significant,
            r.metric,
            r.planner
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::sweeps::Instance;

    fn run(planner: &str, seed: u64, pct: f64) -> RunResult {
        RunResult {
            instance: Instance {
                sweep: "d".into(),
                x: 0.05,
                label: "ψ = 0.05".into(),
                uavs: 20,
                targets: 4,
                scenarios: vec!["urban".into()],
                psi: 0.05,
            },
            seed,
            planner: planner.into(),
            deltas_s: vec![0.1],
            accomplished_pct: vec![pct],
            // The paper's metric, over fewer tasks: twice the share here,
            // so a row that read the wrong field would show it.
            covered_pct: vec![2.0 * pct],
            upper_bound_pct: 90.0,
            plan_ms: 1.0,
            covered: 1,
            tasks: 10,
            delivered: 10,
            sim_wall_ms: 1,
            geometry: None,
        }
    }

    #[test]
    fn pairs_by_seed_against_the_best_stba() {
        // Seeds differ a lot (10 vs 40 %), Greedy is 2–3 points above M-STBA
        // on each: unpaired intervals would overlap, the paired one does not.
        let rs = vec![
            run("greedy", 1, 12.0),
            run("greedy", 2, 43.0),
            run("greedy", 3, 27.5),
            run("stba-m", 1, 10.0),
            run("stba-m", 2, 40.0),
            run("stba-m", 3, 25.0),
            run("stba-l", 1, 5.0),
            run("stba-l", 2, 35.0),
            run("stba-l", 3, 20.0),
            // A seed only one planner ran is left out of the pairs.
            run("greedy", 4, 90.0),
        ];
        let rows = greedy_vs_best_stba(&rs);
        assert_eq!(
            rows.iter().map(|r| r.metric).collect::<Vec<_>>(),
            ["all", "covered"]
        );
        let r = &rows[0];
        assert_eq!(r.baseline, "stba-m");
        assert_eq!(r.seeds, 3);
        assert!((r.mean_diff_pts - 2.5).abs() < 1e-9, "{r:?}");
        // d = 2, 3, 2.5: s = 0.5, t(2) = 4.303 → 4.303 · 0.5 / √3.
        assert!(
            (r.ci95_pts - 4.303 * 0.5 / 3f64.sqrt()).abs() < 1e-9,
            "{r:?}"
        );
        assert!(r.significant);
        let c = &rows[1];
        assert_eq!((c.baseline.as_str(), c.seeds), ("stba-m", 3));
        assert!((c.mean_diff_pts - 5.0).abs() < 1e-9, "{c:?}");
        let csv = to_csv(&rows);
        assert!(
            csv.lines()
                .next()
                .unwrap()
                .ends_with(",significant,metric,planner")
        );
        assert!(csv.lines().nth(1).unwrap().starts_with("d,0.05,"));
        assert!(
            csv.lines()
                .nth(2)
                .unwrap()
                .ends_with(",true,covered,greedy")
        );
    }

    #[test]
    fn the_water_filling_greedy_is_paired_too_against_its_own_best_stba() {
        // greedy-archive beats L-STBA by 1 point and M-STBA by 20 on seeds
        // 1–2; printed Greedy only ran seed 1. Each is paired on its own
        // seeds, after its rows.
        let rs = vec![
            run("greedy", 1, 12.0),
            run("greedy-archive", 1, 31.0),
            run("greedy-archive", 2, 41.0),
            run("stba-m", 1, 10.0),
            run("stba-m", 2, 22.0),
            run("stba-l", 1, 30.0),
            run("stba-l", 2, 40.0),
        ];
        let rows = greedy_vs_best_stba(&rs);
        let who: Vec<(&str, &str)> = rows
            .iter()
            .map(|r| (r.planner.as_str(), r.metric))
            .collect();
        assert_eq!(
            who,
            [
                ("greedy", "all"),
                ("greedy", "covered"),
                ("greedy-archive", "all"),
                ("greedy-archive", "covered")
            ]
        );
        let (g, a) = (&rows[0], &rows[2]);
        assert_eq!((g.baseline.as_str(), g.seeds), ("stba-l", 1));
        assert!((g.mean_diff_pts + 18.0).abs() < 1e-9, "{g:?}");
        assert_eq!((a.baseline.as_str(), a.seeds), ("stba-l", 2));
        assert!((a.mean_diff_pts - 1.0).abs() < 1e-9, "{a:?}");
        // Equal differences on both seeds: a zero-width interval.
        assert!(a.significant, "{a:?}");
        assert!(
            to_csv(&rows)
                .lines()
                .nth(3)
                .unwrap()
                .ends_with(",all,greedy-archive")
        );
    }

    #[test]
    fn the_papers_metric_pairs_only_seeds_where_both_planners_covered_a_target() {
        let mut rs = vec![
            run("greedy", 1, 12.0),
            run("greedy", 2, 43.0),
            run("greedy", 3, 30.0),
            run("stba-m", 1, 10.0),
            run("stba-m", 2, 40.0),
            run("stba-m", 3, 0.0),
        ];
        // Seed 3: M-STBA covered nothing. Its 0 % of every task counts in
        // `all`; in the paper's metric the seed has no value and is left out.
        rs[5].tasks = 0;
        rs[2].covered_pct = vec![60.0];
        let rows = greedy_vs_best_stba(&rs);
        let (all, covered) = (&rows[0], &rows[1]);
        assert_eq!((all.metric, all.seeds), ("all", 3));
        assert!((all.mean_diff_pts - (2.0 + 3.0 + 30.0) / 3.0).abs() < 1e-9);
        assert_eq!((covered.metric, covered.seeds), ("covered", 2));
        // Seeds 1 and 2 in the covered shares (24 − 20, 86 − 80).
        assert!((covered.mean_diff_pts - 5.0).abs() < 1e-9, "{covered:?}");
    }

    #[test]
    fn a_difference_whose_interval_holds_zero_is_not_significant() {
        let rs = vec![
            run("greedy", 1, 12.0),
            run("greedy", 2, 30.0),
            run("stba-h", 1, 15.0),
            run("stba-h", 2, 28.0),
        ];
        let r = &greedy_vs_best_stba(&rs)[0];
        assert!((r.mean_diff_pts + 0.5).abs() < 1e-9);
        assert!(!r.significant, "{r:?}");
        // One seed: no interval, never significant.
        let r =
            &greedy_vs_best_stba(&rs[..1].iter().chain(&rs[2..3]).cloned().collect::<Vec<_>>())[0];
        assert_eq!(r.seeds, 1);
        assert!(!r.significant);
    }
}
