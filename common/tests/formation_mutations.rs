//! Each way a plan can break its mission, applied to one valid plan, yields
//! its own [`FormationError`]: the validator is shown to reject, not only
//! to accept. The base plan itself has no violation, so every assertion
//! below fails if the validator stops checking that one thing.

#![allow(clippy::unwrap_used)]

use a2uav_common::CompressionLevel;
use a2uav_common::planning::formation::{
    Formation, FormationError, OverloadPolicy, TargetOut, TargetPrediction, UavPlan,
};
use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::mission::{LinkModel, Mission, TargetSpec, UavSpec};
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::vocabulary::{NextHop, Role};

fn q() -> QTable {
    QTable::synthetic(&[("tolerant", 0.2), ("fragile", 0.8)])
}

/// σ at the origin, r_com 16 m, r_sens 1 m, 1 MB/s links, 10 fps.
/// Target 1 at (25, 0) needs a relay; target 2 at (0, 12) is one hop.
fn mission() -> Mission {
    let uav = |id| UavSpec {
        id,
        x: 0.0,
        y: 0.0,
        energy_j: 288_000.0,
        beta_j_per_m: 60.0,
        alpha_j_per_s: 200.0,
    };
    let target = |id, x, y, s: &str| TargetSpec {
        id,
        x,
        y,
        scenario: s.into(),
    };
    Mission {
        area: [100.0, 100.0],
        edge: Point::new(0.0, 0.0),
        r_com: 16.0,
        r_sens: 1.0,
        fps: 10.0,
        duration_s: 60.0,
        link: LinkModel::Constant { bytes_per_s: 1e6 },
        alpha: 0.5,
        uavs: (1..=4).map(uav).collect(),
        targets: vec![
            target(1, 25.0, 0.0, "tolerant"),
            target(2, 0.0, 12.0, "fragile"),
        ],
    }
}

fn lvl(l: u32) -> Option<CompressionLevel> {
    Some(CompressionLevel::new(l).unwrap())
}

/// UAV 1 relays at (12.5, 0); UAV 2 watches target 1 through it; UAV 3
/// watches target 2 straight to σ; UAV 4 is idle. Level 50: 425 kB/s each.
fn plan() -> Formation {
    let m = mission();
    let u = |id, x, y, role, target, next_hop, level| UavPlan {
        id,
        x,
        y,
        role,
        target,
        next_hop,
        level,
    };
    Formation {
        planner: "hand".into(),
        edge: m.edge,
        r_com: m.r_com,
        r_sens: m.r_sens,
        targets: m.targets.iter().map(TargetOut::from).collect(),
        uavs: vec![
            u(1, 12.5, 0.0, Role::Relay, None, Some(NextHop::Edge), None),
            u(
                2,
                25.0,
                0.0,
                Role::Watch,
                Some(1),
                Some(NextHop::Uav(1)),
                lvl(50),
            ),
            u(
                3,
                0.0,
                12.0,
                Role::Watch,
                Some(2),
                Some(NextHop::Edge),
                lvl(50),
            ),
            u(4, 0.0, 0.0, Role::Idle, None, None, None),
        ],
        predictions: vec![],
        expected_accomplished_per_s: 0.0,
        expected_accomplished_share: 0.0,
        plan_time_ms: 0.0,
        mip_gap: None,
    }
}

fn uav(f: &mut Formation, id: u32) -> &mut UavPlan {
    f.uavs.iter_mut().find(|u| u.id == id).unwrap()
}

/// The violations of a mutated plan under the strict policy.
fn violations(f: &Formation, m: &Mission) -> Vec<FormationError> {
    f.violations(m, &q(), OverloadPolicy::Strict)
}

fn has(v: &[FormationError], want: impl Fn(&FormationError) -> bool, what: &str) {
    assert!(v.iter().any(want), "expected {what}, got {v:?}");
}

#[test]
fn the_base_plan_is_valid() {
    let m = mission();
    assert_eq!(violations(&plan(), &m), vec![]);
    assert_eq!(plan().validate(&m, &q()), Ok(()));
}

#[test]
fn a_cycle_is_rejected() {
    let (m, mut f) = (mission(), plan());
    uav(&mut f, 1).next_hop = Some(NextHop::Uav(2));
    let v = violations(&f, &m);
    has(&v, |e| matches!(e, FormationError::Cycle(1 | 2)), "a cycle");
    assert!(matches!(
        f.validate(&m, &q()),
        Err(FormationError::Cycle(_))
    ));
}

#[test]
fn a_link_longer_than_r_com_is_rejected() {
    let (mut m, mut f) = (mission(), plan());
    m.targets[1].y = 17.0;
    f.targets[1].y = 17.0;
    uav(&mut f, 3).y = 17.0;
    let v = violations(&f, &m);
    assert_eq!(v.len(), 1, "{v:?}");
    assert!(
        matches!(v[0], FormationError::LinkTooLong { uav: 3, dist, r_com } if (dist - 17.0).abs() < 1e-9 && r_com == 16.0),
        "{v:?}"
    );
}

#[test]
fn a_watcher_out_of_sensing_range_is_rejected() {
    let (m, mut f) = (mission(), plan());
    uav(&mut f, 2).x = 23.5;
    let v = violations(&f, &m);
    assert_eq!(v.len(), 1, "{v:?}");
    assert!(matches!(
        v[0],
        FormationError::OutOfSensing {
            uav: 2,
            target: 1,
            ..
        }
    ));
}

#[test]
fn a_target_watched_twice_is_rejected() {
    let (m, mut f) = (mission(), plan());
    *uav(&mut f, 4) = UavPlan {
        id: 4,
        x: 25.0,
        y: 0.5,
        role: Role::Watch,
        target: Some(1),
        next_hop: Some(NextHop::Uav(1)),
        level: lvl(50),
    };
    assert_eq!(violations(&f, &m), vec![FormationError::TargetTwice(1)]);
}

#[test]
fn a_next_hop_that_is_unknown_or_idle_is_rejected() {
    let (m, mut f) = (mission(), plan());
    uav(&mut f, 3).next_hop = Some(NextHop::Uav(9));
    assert_eq!(
        violations(&f, &m),
        vec![FormationError::BadNextHop { uav: 3, hop: 9 }]
    );
    uav(&mut f, 3).next_hop = Some(NextHop::Uav(4));
    assert_eq!(
        violations(&f, &m),
        vec![FormationError::BadNextHop { uav: 3, hop: 4 }]
    );
}

#[test]
fn an_over_capacity_link_is_rejected_and_declared_overload_is_explicit() {
    let (m, mut f) = (mission(), plan());
    // Level 1: 152 kB a frame × 10 fps = 1.52 MB/s over 1 MB/s links.
    uav(&mut f, 2).level = lvl(1);
    let v = violations(&f, &m);
    has(
        &v,
        |e| matches!(e, FormationError::Overload { uav: 1, load, capacity } if *load > 1.5e6 && *capacity == 1e6),
        "the relay's link overloaded",
    );
    has(
        &v,
        |e| matches!(e, FormationError::Overload { uav: 2, .. }),
        "the watcher's link overloaded",
    );
    assert!(f.validate(&m, &q()).is_err(), "undeclared overload passes");

    // The planner declares target 1 overloaded (a fixed-level baseline):
    // allowed under AllowDeclared, refused by name under Strict.
    f.predictions.push(TargetPrediction {
        target: 1,
        covered: true,
        bandwidth_bytes_per_s: 1e6,
        level: lvl(1),
        accuracy: 0.9,
        load_bytes_per_s: 1.52e6,
        expected_accomplished_per_s: 0.0,
        overloaded: true,
    });
    assert_eq!(f.validate(&m, &q()), Ok(()));
    let v = violations(&f, &m);
    assert_eq!(v.len(), 2, "{v:?}");
    assert!(
        v.iter()
            .all(|e| matches!(e, FormationError::DeclaredOverload { uav: 1 | 2, .. })),
        "{v:?}"
    );

    // A declared target does not hide another target's overload on a
    // shared link: UAV 3 now sends through UAV 1 at level 1 too.
    let mut m = m;
    (m.targets[1].x, m.targets[1].y) = (6.0, 10.5);
    (f.targets[1].x, f.targets[1].y) = (6.0, 10.5);
    let u3 = uav(&mut f, 3);
    (u3.x, u3.y) = (6.0, 10.5);
    (u3.level, u3.next_hop) = (lvl(1), Some(NextHop::Uav(1)));
    let v = f.violations(&m, &q(), OverloadPolicy::AllowDeclared);
    // The relay's overload is counted without target 1's declared load.
    has(
        &v,
        |e| matches!(e, FormationError::Overload { uav: 1, load, .. } if (*load - 1.52015e6).abs() < 1.0),
        "the relay overloaded by target 2 alone",
    );
    has(
        &v,
        |e| matches!(e, FormationError::Overload { uav: 3, .. }),
        "UAV 3's link overloaded",
    );
}

#[test]
fn energy_beyond_the_budget_is_rejected() {
    let (mut m, f) = (mission(), plan());
    m.uavs[1].energy_j = 100.0;
    let v = violations(&f, &m);
    assert_eq!(v.len(), 1, "{v:?}");
    assert!(
        matches!(v[0], FormationError::Energy { uav: 2, need, have } if need > have && have == 100.0)
    );
}

#[test]
fn uavs_outside_the_fleet_or_listed_twice_are_rejected() {
    let (m, mut f) = (mission(), plan());
    let mut extra = f.uavs[3].clone();
    extra.id = 5;
    f.uavs.push(extra);
    assert_eq!(violations(&f, &m), vec![FormationError::UnknownUav(5)]);
    f.uavs.pop();
    let dup = f.uavs[3].clone();
    f.uavs.push(dup);
    assert_eq!(violations(&f, &m), vec![FormationError::DuplicateUav(4)]);
}

#[test]
fn incomplete_watchers_unknown_targets_and_missing_q_are_rejected() {
    let (mut m, mut f) = (mission(), plan());
    uav(&mut f, 3).level = None;
    assert_eq!(
        violations(&f, &m),
        vec![FormationError::IncompleteWatcher(3)]
    );
    uav(&mut f, 3).level = lvl(50);
    uav(&mut f, 3).target = Some(7);
    assert_eq!(
        violations(&f, &m),
        vec![FormationError::UnknownTarget { uav: 3, target: 7 }]
    );
    uav(&mut f, 3).target = Some(2);
    m.targets[1].scenario = "pets".into();
    f.targets[1].scenario = "pets".into();
    assert_eq!(violations(&f, &m), vec![FormationError::NoQ("pets".into())]);
}

#[test]
fn an_active_uav_without_a_next_hop_is_rejected() {
    // A relay or watcher with no next hop is not linked to anything; the
    // validator once took it as linked to σ.
    let (m, mut f) = (mission(), plan());
    uav(&mut f, 3).next_hop = None;
    assert_eq!(violations(&f, &m), vec![FormationError::MissingNextHop(3)]);
    // The relay: its watcher's route now ends nowhere, and only the relay
    // itself is reported (no link length or load is checked for a link
    // that does not exist).
    let mut f = plan();
    uav(&mut f, 1).next_hop = None;
    assert_eq!(violations(&f, &m), vec![FormationError::MissingNextHop(1)]);
    // (An idle UAV without a next hop is fine: the base plan's UAV 4.)
}

#[test]
fn a_watcher_level_the_q_table_does_not_hold_is_rejected() {
    // Level 50 removed from "fragile": UAV 3's load cannot be known, and it
    // must not count as zero.
    let (m, f) = (mission(), plan());
    let mut q = q();
    let prof = q.scenarios.get_mut("fragile").unwrap();
    prof.levels.retain(|e| e.level.get() != 50);
    assert_eq!(
        f.violations(&m, &q, OverloadPolicy::Strict),
        vec![FormationError::LevelNotInQ {
            uav: 3,
            target: 2,
            level: 50,
            scenario: "fragile".into(),
        }]
    );
    // With level 50 present again the same plan is valid.
    assert_eq!(f.violations(&m, &self::q(), OverloadPolicy::Strict), vec![]);
}

#[test]
fn every_violation_is_listed_not_only_the_first() {
    let (mut m, mut f) = (mission(), plan());
    m.uavs[1].energy_j = 100.0;
    uav(&mut f, 3).next_hop = Some(NextHop::Uav(9));
    let v = violations(&f, &m);
    assert_eq!(
        v,
        vec![
            FormationError::Energy {
                uav: 2,
                need: match &v[0] {
                    FormationError::Energy { need, .. } => *need,
                    _ => f64::NAN,
                },
                have: 100.0
            },
            FormationError::BadNextHop { uav: 3, hop: 9 },
        ]
    );
}

#[test]
fn a_plan_made_for_another_mission_is_rejected() {
    let m = mission();
    let mut f = plan();
    f.edge = Point::new(0.0, 3.0);
    let v = violations(&f, &m);
    assert!(
        matches!(
            &v[..],
            [FormationError::MissionMismatch {
                field: "edge σ",
                ..
            }]
        ),
        "{v:?}"
    );
    let mut f = plan();
    f.r_com = 30.0;
    f.targets[0].x = 26.0;
    let v = violations(&f, &m);
    assert!(
        matches!(
            &v[..],
            [
                FormationError::MissionMismatch { field: "r_com", .. },
                FormationError::MissionMismatch {
                    field: "targets",
                    ..
                }
            ]
        ),
        "{v:?}"
    );
    // Link checks use the mission's σ, not the plan's copy: UAV 3 at
    // (0, 12) is 12 m from the mission's σ, but σ claimed at (0, -10) would
    // put it 22 m away.
    let mut f = plan();
    f.edge = Point::new(0.0, -10.0);
    assert_eq!(violations(&f, &m).len(), 1, "{:?}", violations(&f, &m));
}
