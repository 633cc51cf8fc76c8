//! The formation a fleet is flying, rebuilt from its UAVs' assignments.
//!
//! A restarted edge downloads each UAV's mission (the MAVLink mission
//! protocol's download, `a2uav_common::mav::mission_download`) and decodes it
//! to an [`Assignment`]: position, role, target, level and next hop. This
//! module turns those back into a [`Formation`] over the mission (its
//! tree, and the predictions Alg. 2's accounting gives that tree at the
//! levels the UAVs hold, `compression::Levels::Given`), so the edge can
//! adopt the plan in force instead of computing a new one and moving the
//! fleet. The result is validated by the caller like any plan; one that
//! does not validate (a UAV missing, a loop, a target watched twice) is
//! refused here or there, and the edge plans afresh.

use std::collections::BTreeMap;

use a2uav_common::mav::mission_items::Assignment;
use a2uav_common::planning::formation::{Formation, UavPlan};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::vocabulary::{NextHop, Role};

use super::compression::{Levels, compression};
use super::layout::{Layout, Node};
use super::{PlanError, formation_of};

/// Why the assignments are not one formation of the mission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdoptError {
    #[error("UAV {0} is not in the mission")]
    UnknownUav(u32),
    #[error("UAV {uav} watches target {target}, which is not in the mission")]
    UnknownTarget { uav: u32, target: u32 },
    #[error("UAV {uav} watches without a target or a level")]
    IncompleteWatcher { uav: u32 },
    #[error("UAV {uav} sends to UAV {hop}, which holds no active place")]
    DanglingHop { uav: u32, hop: u32 },
    #[error("the next hops of UAVs {0:?} form a loop")]
    Loop(Vec<u32>),
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// The formation `assignments` (UAV id → its decoded mission; positions
/// relative to σ, as the missions carry them) make over `m`.
pub fn adopted(
    m: &Mission,
    q: &QTable,
    assignments: &BTreeMap<u32, Assignment>,
) -> Result<Formation, AdoptError> {
    let mut uavs = Vec::with_capacity(assignments.len());
    for (&id, a) in assignments {
        if m.uavs.iter().all(|u| u.id != id) {
            return Err(AdoptError::UnknownUav(id));
        }
        if let Some(t) = a.target {
            if m.targets.iter().all(|x| x.id != t) {
                return Err(AdoptError::UnknownTarget { uav: id, target: t });
            }
        }
        let idle = a.role == Role::Idle;
        if a.role == Role::Watch && (a.target.is_none() || a.level.is_none()) {
            return Err(AdoptError::IncompleteWatcher { uav: id });
        }
        uavs.push(UavPlan {
            id,
            x: m.edge.x + a.position.x,
            y: m.edge.y + a.position.y,
            role: a.role,
            target: a.target,
            next_hop: (!idle).then_some(a.next_hop),
            level: a.level,
        });
    }
    // The tree: one node per active UAV, parents by next hop.
    let active: Vec<&UavPlan> = uavs.iter().filter(|u| u.role != Role::Idle).collect();
    let node_of: BTreeMap<u32, usize> = active.iter().enumerate().map(|(i, u)| (u.id, i)).collect();
    let mut layout = Layout::default();
    let mut levels = BTreeMap::new();
    for u in &active {
        let parent = match u.next_hop {
            Some(NextHop::Uav(h)) => Some(
                *node_of
                    .get(&h)
                    .ok_or(AdoptError::DanglingHop { uav: u.id, hop: h })?,
            ),
            _ => None,
        };
        let watch = match (u.role, u.target) {
            (Role::Watch, Some(t)) => m.targets.iter().position(|x| x.id == t),
            _ => None,
        };
        if let (Some(t), Some(l)) = (watch, u.level) {
            levels.insert(t, l);
        }
        layout.nodes.push(Node {
            pos: u.pos(),
            parent,
            watch,
        });
    }
    for i in 0..active.len() {
        let path = layout.path_to_edge(i);
        if path.len() > layout.len() {
            let mut ids: Vec<u32> = path.iter().map(|&n| active[n].id).collect();
            ids.sort_unstable();
            ids.dedup();
            return Err(AdoptError::Loop(ids));
        }
    }
    let compressed = compression(&layout, m, q, Levels::Given(&levels))?;
    Ok(formation_of("adopted", m, uavs, &compressed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orchestrate::assignment_of;
    use crate::planner::repair::tests::mission;
    use crate::planner::tests::test_q;
    use crate::planner::{PlannerKind, plan};

    fn assignments_of(f: &Formation) -> BTreeMap<u32, Assignment> {
        f.uavs
            .iter()
            .map(|u| (u.id, assignment_of(f, u, 15.0)))
            .collect()
    }

    #[test]
    fn a_plan_read_back_from_its_assignments_is_the_same_formation() {
        let (m, q) = (mission(6), test_q());
        let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
        assert!(
            f.active_uavs().count() >= 2,
            "a formation with links: {f:?}"
        );
        let back = adopted(&m, &q, &assignments_of(&f)).unwrap();
        back.validate(&m, &q).unwrap();
        assert_eq!(back.planner, "adopted");
        for (a, b) in f.uavs.iter().zip(&back.uavs) {
            assert_eq!(
                (a.id, a.role, a.target, a.level),
                (b.id, b.role, b.target, b.level)
            );
            assert_eq!(a.next_hop, b.next_hop, "UAV {}", a.id);
            assert!(a.pos().dist(b.pos()) < 1e-9);
        }
        assert!(
            (f.expected_accomplished_per_s - back.expected_accomplished_per_s).abs() < 1e-9,
            "{} vs {}",
            f.expected_accomplished_per_s,
            back.expected_accomplished_per_s
        );
        assert_eq!(f.predictions, back.predictions);
    }

    #[test]
    fn assignments_that_are_not_one_formation_are_refused_with_the_reason() {
        let (m, q) = (mission(6), test_q());
        let f = plan(PlannerKind::Greedy, &m, &q).unwrap();
        let good = assignments_of(&f);
        let relay = f
            .uavs
            .iter()
            .find(|u| u.role == Role::Relay)
            .expect("the chain mission has a relay")
            .id;
        let watcher = f.uavs.iter().find(|u| u.role == Role::Watch).unwrap().id;
        let idle = f.uavs.iter().find(|u| u.role == Role::Idle).unwrap().id;

        let mut a = good.clone();
        a.insert(77, good[&relay].clone());
        assert_eq!(adopted(&m, &q, &a), Err(AdoptError::UnknownUav(77)));

        let mut a = good.clone();
        a.get_mut(&watcher).unwrap().target = Some(9);
        assert_eq!(
            adopted(&m, &q, &a),
            Err(AdoptError::UnknownTarget {
                uav: watcher,
                target: 9
            })
        );

        let mut a = good.clone();
        a.get_mut(&watcher).unwrap().level = None;
        assert_eq!(
            adopted(&m, &q, &a),
            Err(AdoptError::IncompleteWatcher { uav: watcher })
        );

        let mut a = good.clone();
        a.get_mut(&relay).unwrap().next_hop = NextHop::Uav(idle);
        assert_eq!(
            adopted(&m, &q, &a),
            Err(AdoptError::DanglingHop {
                uav: relay,
                hop: idle
            })
        );

        let mut a = good.clone();
        a.get_mut(&relay).unwrap().next_hop = NextHop::Uav(watcher);
        a.get_mut(&watcher).unwrap().next_hop = NextHop::Uav(relay);
        assert!(matches!(adopted(&m, &q, &a), Err(AdoptError::Loop(_))));
    }
}
