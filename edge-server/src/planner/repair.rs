//! Repairing a formation after UAVs are lost, sans-IO.
//!
//! Two candidates are computed for the survivors, whose start positions are
//! where they are now (so the assignment minimises moves from there):
//! - **local repair**: every lost UAV that held a place (relay or watcher)
//!   is replaced by the nearest idle survivor that can reach the place
//!   within its energy; the replacement takes the lost UAV's position,
//!   role, target, level and next hop, and the lost UAV's children re-route
//!   to it. No other UAV moves or changes. It exists only when there are
//!   enough idle survivors;
//! - **full re-plan**: the mission's planner over the survivors.
//!
//! **The rule**: the local repair is taken when its expected accomplished
//! rate is at least (1 − `margin`) of the full re-plan's (default margin
//! 10 %): it moves one UAV per hole and leaves every stream and level as it
//! was, while a full re-plan may move and re-level the whole fleet. Either
//! way only the UAVs whose assignment changed are pushed
//! ([`Repair::changed`]); everyone else keeps streaming on their route.

use a2uav_common::planning::formation::{Formation, UavPlan, energy_needed};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use serde::Serialize;

use super::{PlanError, PlannerKind, milp::MilpOptions, plan_with};
use crate::fleet_controller::UavStatus;

/// How a repair was made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RepairKind {
    /// Idle UAVs promoted into the holes.
    Local,
    /// The planner over the survivors.
    Full,
}

/// A repaired formation and what it changes.
#[derive(Clone, Debug)]
pub struct Repair {
    pub kind: RepairKind,
    pub formation: Formation,
    /// UAVs whose assignment differs from the current formation (the ones
    /// to push), ascending.
    pub changed: Vec<u32>,
    /// (lost, replacement) of the local repair, when it was possible.
    pub promoted: Vec<(u32, u32)>,
    /// Expected accomplished tasks/s of each candidate.
    pub local_expected: Option<f64>,
    pub full_expected: f64,
}

/// The repair settings.
#[derive(Clone, Debug)]
pub struct RepairOptions {
    pub planner: PlannerKind,
    pub milp: MilpOptions,
    /// Take the local repair when within this share of the full re-plan.
    pub margin: f64,
}

impl Default for RepairOptions {
    fn default() -> Self {
        Self {
            planner: PlannerKind::Greedy,
            milp: MilpOptions::default(),
            margin: 0.1,
        }
    }
}

/// The local repair of `current` without `lost`, over `survivors`; `None`
/// when some hole has no idle survivor able to reach it. UAVs of `current`
/// that are not survivors (e.g. a dead idle UAV) are dropped too; a lost
/// UAV's place is kept as it was, so the repaired formation has the same
/// positions, levels and links as `current`, and its prediction is
/// `current`'s by construction.
pub fn local_repair(
    current: &Formation,
    survivors: &Mission,
    lost: &[u32],
) -> Option<(Formation, Vec<(u32, u32)>)> {
    let alive = |id: u32| survivors.uavs.iter().any(|s| s.id == id) && !lost.contains(&id);
    let mut f = current.clone();
    let holes: Vec<UavPlan> = f
        .uavs
        .iter()
        .filter(|u| !alive(u.id) && u.role != Role::Idle)
        .cloned()
        .collect();
    f.uavs.retain(|u| alive(u.id));
    let mut promoted: Vec<(u32, u32)> = Vec::new();
    for hole in holes {
        let (by, _) = f
            .uavs
            .iter()
            .filter(|u| u.role == Role::Idle)
            .filter_map(|u| {
                let spec = survivors.uavs.iter().find(|s| s.id == u.id)?;
                let from = a2uav_common::planning::geometry::Point::new(spec.x, spec.y);
                (energy_needed(survivors, spec, hole.pos()) <= spec.energy_j)
                    .then(|| (u.id, hole.pos().dist(from)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))?;
        if let Some(u) = f.uavs.iter_mut().find(|u| u.id == by) {
            *u = UavPlan {
                id: by,
                ..hole.clone()
            };
        }
        promoted.push((hole.id, by));
    }
    // Children of a hole follow its replacement; done after every hole is
    // filled, so a replacement whose parent was lost too is re-pointed.
    let replacement = |id: u32| promoted.iter().find(|p| p.0 == id).map(|p| p.1);
    for u in &mut f.uavs {
        if let Some(NextHop::Uav(p)) = u.next_hop {
            if let Some(r) = replacement(p) {
                u.next_hop = Some(NextHop::Uav(r));
            }
        }
    }
    Some((f, promoted))
}

/// UAVs of `new` whose assignment differs from theirs in `old` (or that
/// `old` did not have), ascending. An idle UAV that stays idle has not
/// changed, whatever position the plans give it.
pub fn changed(old: &Formation, new: &Formation) -> Vec<u32> {
    let mut out: Vec<u32> = new
        .uavs
        .iter()
        .filter(|n| {
            old.uavs.iter().find(|o| o.id == n.id).is_none_or(|o| {
                // An idle UAV stays idle wherever it is: no push for that.
                let both_idle = o.role == Role::Idle && n.role == Role::Idle;
                (o.role, o.target, o.level, o.next_hop) != (n.role, n.target, n.level, n.next_hop)
                    || (!both_idle && o.pos().dist(n.pos()) > 1e-6)
            })
        })
        .map(|u| u.id)
        .collect();
    out.sort_unstable();
    out
}

/// The mission as the fleet stands: `base` without `lost` and without the
/// UAVs the control plane does not call available (a dead idle UAV, whose
/// loss asks for no repair, or one still proving it is back, is no one's
/// replacement), each starting where its telemetry puts it. Budgets and
/// duration stay `base`'s; [`remaining`] gives what is left of them.
pub fn survivors(base: &Mission, fleet: &[UavStatus], lost: &[u32]) -> Mission {
    let mut out = base.clone();
    let status = |id: u32| fleet.iter().find(|s| u32::from(s.id) == id);
    out.uavs
        .retain(|u| !lost.contains(&u.id) && status(u.id).is_some_and(|s| s.available));
    for u in &mut out.uavs {
        if let Some(p) = status(u.id).and_then(|s| s.position) {
            (u.x, u.y) = (base.edge.x + p[0], base.edge.y + p[1]);
        }
    }
    out
}

/// What is left of `m` `elapsed_s` into it, the input a repair or re-plan
/// must fit: the rest of the duration, and each UAV's budget φ_u scaled by
/// the battery it reports (`BATTERY_STATUS.battery_remaining`, when known
/// and in 0..=100; else the full budget, as before any telemetry). So a
/// half-empty idle UAV is not promoted into a place it can no longer hold
/// and fly home from.
pub fn remaining(m: &Mission, fleet: &[UavStatus], elapsed_s: f64) -> Mission {
    let mut out = m.clone();
    out.duration_s = (m.duration_s - elapsed_s.max(0.0)).max(0.0);
    for u in &mut out.uavs {
        let battery = fleet
            .iter()
            .find(|s| u32::from(s.id) == u.id)
            .and_then(|s| s.battery_percent)
            .filter(|p| (0..=100).contains(p));
        if let Some(p) = battery {
            u.energy_j *= f64::from(p) / 100.0;
        }
    }
    out
}

/// Repairs `current` after `lost`; `survivors` is the mission without the
/// lost UAVs, each survivor starting where it is now (with what is left of
/// the mission and of each battery: [`remaining`]).
pub fn repair(
    current: &Formation,
    survivors: &Mission,
    q: &QTable,
    lost: &[u32],
    opts: &RepairOptions,
) -> Result<Repair, PlanError> {
    let full = plan_with(opts.planner, survivors, q, &opts.milp)?;
    let local =
        local_repair(current, survivors, lost).filter(|(f, _)| f.validate(survivors, q).is_ok());
    let local_expected = local.as_ref().map(|(f, _)| f.expected_accomplished_per_s);
    let full_expected = full.expected_accomplished_per_s;
    let (kind, formation, promoted) = match local {
        Some((f, p)) if f.expected_accomplished_per_s >= (1.0 - opts.margin) * full_expected => {
            (RepairKind::Local, f, p)
        }
        Some((_, p)) => (RepairKind::Full, full, p),
        None => (RepairKind::Full, full, Vec::new()),
    };
    Ok(Repair {
        kind,
        changed: changed(current, &formation),
        formation,
        promoted,
        local_expected,
        full_expected,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::planner::tests::test_q;
    use a2uav_common::planning::geometry::Point;
    use a2uav_common::planning::mission::{LinkModel, TargetSpec};

    /// σ at (100, 0); one target 40 m north: σ ← relay ← relay ← watcher,
    /// plus idle UAVs at σ (also the failure sweep's test mission).
    pub(crate) fn mission(uavs: usize) -> Mission {
        let mut m = Mission::random(3, uavs, 1, &["maritime".to_string()]);
        m.edge = Point::new(100.0, 0.0);
        m.fps = 1.0;
        m.link = LinkModel::Constant { bytes_per_s: 1e6 };
        m.targets = vec![TargetSpec {
            id: 1,
            x: 100.0,
            y: 40.0,
            scenario: "maritime".into(),
        }];
        for u in &mut m.uavs {
            (u.x, u.y) = (100.0, 0.0);
        }
        m
    }

    /// The watcher of `f` (40 m out) and the relay it sends through.
    pub(crate) fn watcher_and_relay(f: &Formation) -> (UavPlan, u32) {
        let watcher = f
            .active_uavs()
            .find(|u| u.role == Role::Watch)
            .unwrap()
            .clone();
        let Some(NextHop::Uav(relay)) = watcher.next_hop else {
            panic!("watcher 40 m out has a relay parent: {watcher:?}")
        };
        (watcher, relay)
    }

    fn at_stations(f: &Formation, m: &Mission) -> Mission {
        let mut m = m.clone();
        for u in &mut m.uavs {
            if let Some(p) = f.uavs.iter().find(|p| p.id == u.id) {
                (u.x, u.y) = (p.x, p.y);
            }
        }
        m
    }

    fn without(m: &Mission, lost: &[u32]) -> Mission {
        let mut m = m.clone();
        m.uavs.retain(|u| !lost.contains(&u.id));
        m
    }

    #[test]
    fn a_lost_relay_is_replaced_by_an_idle_uav_and_its_child_rerouted() {
        let q = test_q();
        let m = mission(5);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        assert_eq!(f.active_uavs().count(), 3);
        // The relay next to the watcher.
        let (watcher, relay) = watcher_and_relay(&f);
        let lost_plan = f.uavs.iter().find(|u| u.id == relay).unwrap().clone();
        let survivors = without(&at_stations(&f, &m), &[relay]);
        let r = repair(&f, &survivors, &q, &[relay], &RepairOptions::default()).unwrap();
        assert_eq!(r.kind, RepairKind::Local, "{r:?}");
        let (_, by) = r.promoted[0];
        let new = r.formation.uavs.iter().find(|u| u.id == by).unwrap();
        assert_eq!(
            (new.x, new.y, new.role, new.next_hop),
            (lost_plan.x, lost_plan.y, Role::Relay, lost_plan.next_hop)
        );
        let child = r
            .formation
            .uavs
            .iter()
            .find(|u| u.id == watcher.id)
            .unwrap();
        assert_eq!(child.next_hop, Some(NextHop::Uav(by)));
        // Only the replacement and the orphan change; the lost UAV is gone.
        let mut want = vec![by, watcher.id];
        want.sort_unstable();
        assert_eq!(r.changed, want);
        assert!(r.formation.uavs.iter().all(|u| u.id != relay));
        r.formation.validate(&survivors, &q).unwrap();
        // Same places, levels and links as before the loss.
        let places = |f: &Formation| {
            let mut v: Vec<String> = f
                .active_uavs()
                .map(|u| format!("{:.3},{:.3},{:?},{:?}", u.x, u.y, u.role, u.level))
                .collect();
            v.sort();
            v
        };
        assert_eq!(places(&r.formation), places(&f));
    }

    #[test]
    fn two_adjacent_lost_relays_are_both_replaced_and_linked_to_each_other() {
        // A target 60 m north: σ ← r1 ← r2 ← r3 ← watcher; lose r2 and r3.
        let q = test_q();
        let mut m = mission(7);
        m.targets[0].y = 60.0;
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let chain: Vec<&UavPlan> = f.active_uavs().collect();
        assert_eq!(chain.len(), 4, "{:?}", f.uavs);
        let watcher = chain.iter().find(|u| u.role == Role::Watch).unwrap();
        let Some(NextHop::Uav(a)) = watcher.next_hop else {
            panic!()
        };
        let pa = f.uavs.iter().find(|u| u.id == a).unwrap();
        let Some(NextHop::Uav(b)) = pa.next_hop else {
            panic!()
        };
        let lost = [a, b];
        let survivors = without(&at_stations(&f, &m), &lost);
        let (g, promoted) = local_repair(&f, &survivors, &lost).unwrap();
        assert_eq!(promoted.len(), 2);
        g.validate(&survivors, &q).unwrap();
        let by = |id: u32| promoted.iter().find(|p| p.0 == id).unwrap().1;
        let w = g.uavs.iter().find(|u| u.id == watcher.id).unwrap();
        assert_eq!(w.next_hop, Some(NextHop::Uav(by(a))));
        let ra = g.uavs.iter().find(|u| u.id == by(a)).unwrap();
        assert_eq!(ra.next_hop, Some(NextHop::Uav(by(b))), "not the lost {b}");
    }

    #[test]
    fn a_dead_idle_uav_is_neither_promoted_nor_kept() {
        let q = test_q();
        let m = mission(4);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let relay = f.active_uavs().find(|u| u.role == Role::Relay).unwrap().id;
        let idle = f.uavs.iter().find(|u| u.role == Role::Idle).unwrap().id;
        // The idle UAV is gone too (not among the survivors): no replacement.
        let survivors = without(&at_stations(&f, &m), &[relay, idle]);
        assert!(local_repair(&f, &survivors, &[relay]).is_none());
        let r = repair(&f, &survivors, &q, &[relay], &RepairOptions::default()).unwrap();
        assert_eq!(r.kind, RepairKind::Full);
        assert!(
            r.formation
                .uavs
                .iter()
                .all(|u| u.id != idle && u.id != relay)
        );
    }

    #[test]
    fn without_an_idle_uav_the_repair_is_a_full_replan() {
        let q = test_q();
        let m = mission(3);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let relay = f.active_uavs().find(|u| u.role == Role::Relay).unwrap().id;
        let survivors = without(&at_stations(&f, &m), &[relay]);
        assert!(local_repair(&f, &survivors, &[relay]).is_none());
        let r = repair(&f, &survivors, &q, &[relay], &RepairOptions::default()).unwrap();
        assert_eq!(r.kind, RepairKind::Full);
        // Two UAVs cannot reach a target 40 m out: nothing is covered.
        assert_eq!(r.formation.active_uavs().count(), 0);
        assert_eq!(r.full_expected, 0.0);
        r.formation.validate(&survivors, &q).unwrap();
    }

    #[test]
    fn the_margin_decides_between_local_and_full() {
        // Hand-made current formation: the watcher's level is worse than a
        // fresh plan would choose (level 100 instead of the best that fits).
        let q = test_q();
        let m = mission(5);
        let mut f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let worst = *q
            .profile("maritime")
            .unwrap()
            .levels
            .last()
            .map(|e| &e.level)
            .unwrap();
        for u in &mut f.uavs {
            if u.role == Role::Watch {
                u.level = Some(worst);
            }
        }
        let acc = |l| {
            q.profile("maritime")
                .unwrap()
                .levels
                .iter()
                .find(|e| e.level == l)
                .unwrap()
                .accuracy
        };
        f.expected_accomplished_per_s = m.fps * acc(worst);
        let relay = f.active_uavs().find(|u| u.role == Role::Relay).unwrap().id;
        let survivors = without(&at_stations(&f, &m), &[relay]);
        let strict = RepairOptions {
            margin: 0.0,
            ..RepairOptions::default()
        };
        let r = repair(&f, &survivors, &q, &[relay], &strict).unwrap();
        assert_eq!(
            r.kind,
            RepairKind::Full,
            "local {:?} < full {}",
            r.local_expected,
            r.full_expected
        );
        let lax = RepairOptions {
            margin: 0.9,
            ..RepairOptions::default()
        };
        let r = repair(&f, &survivors, &q, &[relay], &lax).unwrap();
        assert_eq!(r.kind, RepairKind::Local);
    }

    #[test]
    fn an_idle_uav_moved_by_a_new_plan_is_not_a_change() {
        let q = test_q();
        let m = mission(5);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let mut g = f.clone();
        let idle = g.uavs.iter_mut().find(|u| u.role == Role::Idle).unwrap();
        idle.x += 3.0;
        assert!(changed(&f, &g).is_empty());
        let relay = g.uavs.iter_mut().find(|u| u.role == Role::Relay).unwrap();
        relay.x += 3.0;
        let id = relay.id;
        assert_eq!(changed(&f, &g), vec![id]);
    }

    #[test]
    fn an_idle_uav_lost_changes_nothing() {
        let q = test_q();
        let m = mission(5);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let idle = f.uavs.iter().find(|u| u.role == Role::Idle).unwrap().id;
        let survivors = without(&at_stations(&f, &m), &[idle]);
        let r = repair(&f, &survivors, &q, &[idle], &RepairOptions::default()).unwrap();
        assert_eq!(r.kind, RepairKind::Local);
        assert!(r.changed.is_empty(), "{:?}", r.changed);
        assert!(r.promoted.is_empty());
    }
}

#[cfg(test)]
mod remaining_tests {
    use super::tests::mission;
    use super::*;
    use crate::planner::tests::test_q;

    fn status(
        id: u8,
        available: bool,
        position: Option<[f64; 2]>,
        battery: Option<i8>,
    ) -> UavStatus {
        UavStatus {
            id,
            alive: available,
            silent_s: 0.0,
            position,
            battery_percent: battery,
            on_station: true,
            clock_offset_ms: None,
            losses: 0,
            excluded: false,
            available,
            battery_s_left: None,
        }
    }

    #[test]
    fn survivors_are_the_available_uavs_where_they_are_and_remaining_what_is_left() {
        let m = mission(4);
        let fleet = [
            status(1, true, Some([0.0, 12.0]), Some(50)),
            status(2, true, None, None),
            status(3, false, Some([5.0, 5.0]), Some(90)),
            status(4, true, Some([1.0, 1.0]), Some(-1)),
        ];
        let s = survivors(&m, &fleet, &[2]);
        let ids: Vec<u32> = s.uavs.iter().map(|u| u.id).collect();
        assert_eq!(ids, [1, 4], "2 lost, 3 not available");
        assert_eq!((s.uavs[0].x, s.uavs[0].y), (100.0, 12.0), "relative to σ");
        assert_eq!(s.duration_s, m.duration_s, "budgets untouched");
        assert_eq!(s.uavs[0].energy_j, m.uavs[0].energy_j);
        let r = remaining(&s, &fleet, 100.0);
        assert_eq!(r.duration_s, m.duration_s - 100.0);
        assert_eq!(r.uavs[0].energy_j, m.uavs[0].energy_j * 0.5);
        assert_eq!(
            r.uavs[1].energy_j, m.uavs[3].energy_j,
            "-1: unknown, full budget"
        );
        assert_eq!(remaining(&s, &fleet, 1e9).duration_s, 0.0);
    }

    #[test]
    fn a_half_empty_idle_uav_is_not_promoted_into_a_place_it_cannot_hold() {
        let q = test_q();
        let mut m = mission(5);
        let f = plan_with(PlannerKind::Greedy, &m, &q, &MilpOptions::default()).unwrap();
        let (_, relay) = super::tests::watcher_and_relay(&f);
        let hole = f.uavs.iter().find(|u| u.id == relay).unwrap().pos();
        let idle: Vec<u32> = f
            .uavs
            .iter()
            .filter(|u| u.role == Role::Idle)
            .map(|u| u.id)
            .collect();
        assert_eq!(idle.len(), 2, "{f:?}");
        // Budgets: 1.5× what the hole needs, so any idle UAV at full charge
        // could take it, and one at 50 % could not.
        let need = energy_needed(&m, &m.uavs[0], hole);
        for u in &mut m.uavs {
            u.energy_j = 1.5 * need;
        }
        let fleet: Vec<UavStatus> = m
            .uavs
            .iter()
            .map(|u| {
                let id = u8::try_from(u.id).unwrap();
                let p = f.uavs.iter().find(|p| p.id == u.id).unwrap();
                let battery = if u.id == idle[0] { 50 } else { 100 };
                status(
                    id,
                    u.id != relay,
                    Some([p.x - m.edge.x, p.y - m.edge.y]),
                    Some(battery),
                )
            })
            .collect();
        let base = survivors(&m, &fleet, &[relay]);
        // Full budgets (as before): the first idle UAV (ties by id) goes.
        let r = repair(&f, &base, &q, &[relay], &RepairOptions::default()).unwrap();
        assert_eq!(r.promoted, [(relay, idle[0])]);
        // What the batteries say: the half-empty one stays, the other goes.
        let now = remaining(&base, &fleet, 0.0);
        let r = repair(&f, &now, &q, &[relay], &RepairOptions::default()).unwrap();
        assert_eq!(r.kind, RepairKind::Local, "{r:?}");
        assert_eq!(r.promoted, [(relay, idle[1])]);
        r.formation.validate(&now, &q).unwrap();
    }
}
