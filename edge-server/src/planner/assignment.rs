//! Which UAV flies to which position: a minimum-travel assignment
//! (Kuhn–Munkres) under the energy constraint δ_u + |p_σ − p̂_u|·β_u ≤ φ_u
//! with δ_u = l_u·β_u + α_u·Λ (l_u: distance flown out, Λ: mission time).

use a2uav_common::planning::formation::{UavPlan, energy_needed};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::vocabulary::{NextHop, Role};
use pathfinding::prelude::{Matrix, kuhn_munkres};

use super::PlanError;
use super::compression::Compressed;
use super::layout::Layout;

/// Cost of a UAV that cannot reach a position within its energy.
const INFEASIBLE: i64 = 1 << 50;

/// Assigns UAVs to the layout's nodes; unassigned UAVs stay idle at their start.
pub fn assign(
    layout: &Layout,
    compressed: &[Compressed],
    m: &Mission,
) -> Result<Vec<UavPlan>, PlanError> {
    let nodes = layout.len();
    if nodes > m.uavs.len() {
        return Err(PlanError::FleetTooSmall {
            needed: nodes,
            fleet: m.uavs.len(),
        });
    }
    let mut slot_of_uav = vec![None; m.uavs.len()];
    if nodes > 0 {
        // Rows: nodes; columns: UAVs. kuhn_munkres maximises, so negate.
        let weights = Matrix::from_fn(nodes, m.uavs.len(), |(i, u)| {
            let spec = &m.uavs[u];
            let to = layout.nodes[i].pos;
            if energy_needed(m, spec, to) > spec.energy_j {
                -INFEASIBLE
            } else {
                -((a2uav_common::planning::geometry::Point::new(spec.x, spec.y).dist(to) * 1000.0)
                    as i64)
            }
        });
        let (_, cols) = kuhn_munkres(&weights);
        for (node, &u) in cols.iter().enumerate() {
            if weights[(node, u)] <= -INFEASIBLE {
                return Err(PlanError::Energy { uav: m.uavs[u].id });
            }
            slot_of_uav[u] = Some(node);
        }
    }
    let mut uav_of_node = vec![0u32; nodes];
    for (u, s) in slot_of_uav.iter().enumerate() {
        if let Some(n) = s {
            uav_of_node[*n] = m.uavs[u].id;
        }
    }
    Ok(m.uavs
        .iter()
        .enumerate()
        .map(|(u, spec)| match slot_of_uav[u] {
            None => UavPlan {
                id: spec.id,
                x: spec.x,
                y: spec.y,
                role: Role::Idle,
                target: None,
                next_hop: None,
                level: None,
            },
            Some(node) => {
                let n = &layout.nodes[node];
                let c = compressed.iter().find(|c| c.node == node);
                UavPlan {
                    id: spec.id,
                    x: n.pos.x,
                    y: n.pos.y,
                    role: if n.watch.is_some() {
                        Role::Watch
                    } else {
                        Role::Relay
                    },
                    target: n.watch.map(|t| m.targets[t].id),
                    next_hop: Some(
                        n.parent
                            .map_or(NextHop::Edge, |p| NextHop::Uav(uav_of_node[p])),
                    ),
                    level: c.and_then(|c| c.prediction.level),
                }
            }
        })
        .collect())
}
