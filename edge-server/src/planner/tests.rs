//! Planner tests on hand-written Q tables and paper-parameter missions:
//! every planner's formation validates, Greedy covers what it should, STBA
//! uses its fixed level, and property tests over random missions.

use std::collections::BTreeMap;

use a2uav_common::CompressionLevel;
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::{QEntry, QTABLE_VERSION, QTable, ScenarioProfile};
use a2uav_common::planning::vocabulary::Role;
use proptest::prelude::*;

use super::*;

/// Maritime tolerates compression, Tools does not (the paper's Fig. 3a).
pub fn test_q() -> QTable {
    let profile = |tolerant: bool| ScenarioProfile {
        classes: vec![],
        levels: CompressionLevel::all()
            .map(|l| {
                let x = f64::from(l.get()) / 100.0;
                let accuracy = if tolerant {
                    0.9 - 0.3 * x * x
                } else {
                    0.85 - 0.8 * x.sqrt()
                };
                QEntry {
                    level: l,
                    accuracy: accuracy.max(0.0),
                    ci95: [0.0, 1.0],
                    mean_bytes: 160_000.0 * (1.0 - x).powi(2) + 4_000.0,
                    images: 5,
                    per_class: BTreeMap::new(),
                }
            })
            .collect(),
    };
    QTable {
        version: QTABLE_VERSION,
        model: "synthetic".into(),
        dataset: "none".into(),
        levels: CompressionLevel::all().collect(),
        scenarios: BTreeMap::from([
            ("maritime".into(), profile(true)),
            ("tools".into(), profile(false)),
        ]),
        images: vec![],
        skipped: vec![],
    }
}

fn scen() -> Vec<String> {
    vec!["maritime".into(), "tools".into()]
}

#[test]
fn every_planner_output_validates() {
    let q = test_q();
    for seed in 0..4 {
        let m = Mission::random(seed, 30, 5, &scen());
        for kind in PlannerKind::all() {
            let f = plan(kind, &m, &q).unwrap();
            f.validate(&m, &q)
                .unwrap_or_else(|e| panic!("seed {seed} {kind:?}: {e}"));
            assert_eq!(f.uavs.len(), 30);
        }
    }
}

#[test]
fn nearby_targets_are_all_covered_by_greedy() {
    let q = test_q();
    let mut m = Mission::random(1, 20, 3, &scen());
    // Three targets within 40 m of σ and fast links: covering all pays.
    m.link = a2uav_common::planning::mission::LinkModel::Constant { bytes_per_s: 50e6 };
    for (t, (x, y)) in m
        .targets
        .iter_mut()
        .zip([(230.0, 20.0), (270.0, 25.0), (250.0, 40.0)])
    {
        t.x = x;
        t.y = y;
    }
    let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
    f.validate(&m, &q).unwrap();
    assert!(
        f.predictions.iter().all(|p| p.covered),
        "{:?}",
        f.predictions
    );
    assert!(f.expected_accomplished_per_s > 0.0);
    let watchers = f.uavs.iter().filter(|u| u.role == Role::Watch).count();
    assert_eq!(watchers, 3);
}

#[test]
fn stba_uses_its_fixed_level() {
    let q = test_q();
    let m = Mission::random(2, 40, 4, &scen());
    for (kind, level) in [
        (PlannerKind::StbaH, 1),
        (PlannerKind::StbaM, 50),
        (PlannerKind::StbaL, 100),
    ] {
        let f = plan(kind, &m, &q).unwrap();
        for u in f.uavs.iter().filter(|u| u.role == Role::Watch) {
            assert_eq!(u.level.map(CompressionLevel::get), Some(level), "{kind:?}");
        }
    }
}

#[test]
fn tight_links_force_compression() {
    let q = test_q();
    let mut m = Mission::random(3, 20, 1, &scen());
    m.targets[0].x = 250.0;
    m.targets[0].y = 30.0;
    // 24 fps × 164 kB does not fit 1 MB/s; Greedy must compress to fit.
    m.link = a2uav_common::planning::mission::LinkModel::Constant { bytes_per_s: 1.0e6 };
    let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
    f.validate(&m, &q).unwrap();
    let p = &f.predictions[0];
    assert!(p.covered && !p.overloaded, "{p:?}");
    assert!(p.level.unwrap().get() > 1 && p.load_bytes_per_s <= 1.0e6);
    // H-STBA keeps level 1 and is overloaded on the same link.
    let h = plan(PlannerKind::StbaH, &m, &q).unwrap();
    assert!(h.predictions[0].overloaded);
    assert!(f.expected_accomplished_per_s > h.expected_accomplished_per_s);
}

#[test]
fn unreachable_targets_are_uncovered_not_errors() {
    let q = test_q();
    let m = Mission::random(4, 3, 3, &scen());
    for kind in PlannerKind::all() {
        let f = plan(kind, &m, &q).unwrap();
        f.validate(&m, &q).unwrap();
        assert!(
            f.predictions.iter().any(|p| !p.covered),
            "{kind:?}: 3 UAVs cannot reach random targets"
        );
    }
}

#[test]
fn unknown_scenario_is_an_error() {
    let q = test_q();
    let m = Mission::random(1, 5, 2, &["pets".to_string()]);
    assert_eq!(
        plan(PlannerKind::Greedy, &m, &q).unwrap_err(),
        PlanError::ScenarioNotInQ("pets".into())
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn random_missions_give_valid_trees(seed in 0u64..10_000, uavs in 1usize..40, targets in 1usize..6) {
        let q = test_q();
        let m = Mission::random(seed, uavs, targets, &scen());
        for kind in PlannerKind::all() {
            let f = plan(kind, &m, &q).unwrap();
            prop_assert!(f.validate(&m, &q).is_ok(), "{:?}: {:?}", kind, f.validate(&m, &q));
            let active = f.uavs.iter().filter(|u| u.role != Role::Idle).count();
            prop_assert!(active <= uavs);
        }
    }
}

/// [`test_q`] with a Q table whose accuracy rises and falls with the
/// level, as measured tables on a few images do: L(t) can be negative.
fn bumpy_q() -> QTable {
    let mut q = test_q();
    for p in q.scenarios.values_mut() {
        for e in &mut p.levels {
            let l = f64::from(e.level.get());
            e.accuracy = (e.accuracy + 0.04 * (l / 7.0).sin()).clamp(0.0, 1.0);
        }
    }
    q
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// Skipping candidates by their cost bound changes nothing: the same
    /// formation, levels and prediction as compressing every candidate.
    #[test]
    fn bounded_greedy_plans_what_the_full_evaluation_plans(
        seed in 0u64..100_000,
        uavs in 1usize..50,
        targets in 1usize..25,
        alpha in prop::sample::select(vec![0.0, 0.25, 0.5, 0.75, 1.0]),
        bumpy in any::<bool>(),
    ) {
        let q = if bumpy { bumpy_q() } else { test_q() };
        let mut m = Mission::random(seed, uavs, targets, &scen());
        m.alpha = alpha;
        let fast = greedy::greedy(&m, &q).unwrap();
        let full = greedy::greedy_full(&m, &q).unwrap();
        prop_assert_eq!(&fast.layout, &full.layout);
        prop_assert_eq!(&fast.compressed, &full.compressed);
        prop_assert_eq!(fast.expected, full.expected);
        let fast = greedy_archive::greedy_archive(&m, &q).unwrap();
        let full = greedy_archive::greedy_archive_full(&m, &q).unwrap();
        prop_assert_eq!(&fast.layout, &full.layout);
        prop_assert_eq!(&fast.compressed, &full.compressed);
        prop_assert_eq!(fast.expected, full.expected);
    }
}

#[test]
fn the_bound_skips_candidates_and_changes_nothing() {
    // A mission large enough for many rounds, α = 0.5: the bound must
    // skip some candidates (or the property test above proves nothing).
    let q = bumpy_q();
    let mut m = Mission::random(3, 50, 30, &scen());
    m.alpha = 0.5;
    let count = |f: &dyn Fn() -> greedy::Candidate| {
        greedy::SCORED.with(|c| c.set(0));
        let out = f();
        (out, greedy::SCORED.with(std::cell::Cell::get))
    };
    let (full, n_full) = count(&|| greedy::greedy_full(&m, &q).unwrap());
    let (fast, n_fast) = count(&|| greedy::greedy(&m, &q).unwrap());
    assert_eq!(full.layout, fast.layout);
    assert!(n_fast < n_full, "greedy: {n_fast} of {n_full} scored");
    let (full, n_full) = count(&|| greedy_archive::greedy_archive_full(&m, &q).unwrap());
    let (fast, n_fast) = count(&|| greedy_archive::greedy_archive(&m, &q).unwrap());
    assert_eq!(full.layout, fast.layout);
    assert!(
        n_fast < n_full,
        "greedy-archive: {n_fast} of {n_full} scored"
    );
}

#[test]
fn alpha_weighs_opts_accuracy_against_its_distance_cost() {
    // One target; β = 0, so covering it earns only α·fps·Q and costs
    // η·(distance of each occupied position from σ). α = 0 or a tiny α
    // must leave it uncovered, the mission's α must cover it: α is in
    // Opt's objective and decides the trade (`milp` module doc).
    let q = test_q();
    let mut m = small_mission(1, 6);
    m.targets.truncate(1);
    let opts = milp::MilpOptions {
        beta: 0.0,
        time_limit: std::time::Duration::from_secs(10),
        ..milp::MilpOptions::default()
    };
    let covered = |alpha: f64| {
        let mut m = m.clone();
        m.alpha = alpha;
        let o = plan_with(PlannerKind::Opt, &m, &q, &opts).unwrap();
        o.validate(&m, &q).unwrap();
        (
            o.predictions.iter().filter(|p| p.covered).count(),
            o.expected_accomplished_per_s,
        )
    };
    assert_eq!(covered(0.0).0, 0, "α = 0: accuracy is worth nothing");
    assert_eq!(covered(1e-9).0, 0, "α·fps·Q below η·distance");
    let (n, accomplished) = covered(a2uav_common::planning::mission::defaults::ALPHA);
    assert_eq!(n, 1, "the mission's α covers the target");
    let g = plan(PlannerKind::Greedy, &m, &q).unwrap();
    assert!(
        accomplished >= g.expected_accomplished_per_s - 1e-6,
        "α > 0 maximises accuracy: opt {accomplished} < greedy {}",
        g.expected_accomplished_per_s
    );
}

/// A small instance: σ and four targets inside 100 × 100 m.
fn small_mission(seed: u64, uavs: usize) -> Mission {
    let mut m = Mission::random(seed, uavs, 4, &scen());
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
    m
}

#[test]
fn opt_is_valid_and_at_least_as_good_as_greedy() {
    let q = test_q();
    for seed in 1..=2 {
        let m = small_mission(seed, 10);
        let g = plan(PlannerKind::Greedy, &m, &q).unwrap();
        let o = plan(PlannerKind::Opt, &m, &q).unwrap();
        o.validate(&m, &q)
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let gap = o.mip_gap.unwrap();
        assert!((0.0..=0.05).contains(&gap), "gap {gap}");
        assert!(
            o.expected_accomplished_per_s >= g.expected_accomplished_per_s * (1.0 - gap) - 1e-6,
            "seed {seed}: opt {} < greedy {}",
            o.expected_accomplished_per_s,
            g.expected_accomplished_per_s
        );
        assert!(o.predictions.iter().all(|p| !p.overloaded));
    }
}
