//! A plan: the connected coverage formation every planner outputs (paper,
//! Section III-B). Each UAV gets a position, a role, a next hop (a tree
//! rooted at σ) and, for a watcher, a compression level.
//!
//! [`Formation::validate`] is the one place that checks a plan against its
//! mission, whichever planner produced it.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::fleet::NextHop;
use crate::geometry::Point;
use crate::level::CompressionLevel;
use crate::mission::Mission;
use crate::qtable::QTable;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanRole {
    Watch,
    Relay,
    /// Not needed by this plan; stays at σ.
    Idle,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UavPlan {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub role: PlanRole,
    pub target: Option<u32>,
    /// `None` for an idle UAV.
    pub next_hop: Option<NextHop>,
    pub level: Option<CompressionLevel>,
}

impl UavPlan {
    pub fn pos(&self) -> Point {
        Point::new(self.x, self.y)
    }
}

/// What the planner expects for one target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetPrediction {
    pub target: u32,
    pub covered: bool,
    /// Bottleneck bandwidth on the watcher's path when it was compressed, B/s.
    pub bandwidth_bytes_per_s: f64,
    pub level: Option<CompressionLevel>,
    /// Q(s, l) accuracy at the chosen level.
    pub accuracy: f64,
    /// Load the watcher sends, bytes/s.
    pub load_bytes_per_s: f64,
    /// fps × accuracy × delivered share: accomplished tasks per second.
    pub expected_accomplished_per_s: f64,
    /// Even level 100 did not fit the path; the load exceeds a link.
    pub overloaded: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetOut {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub scenario: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Formation {
    pub planner: String,
    pub edge: Point,
    pub r_com: f64,
    pub r_sens: f64,
    pub targets: Vec<TargetOut>,
    pub uavs: Vec<UavPlan>,
    pub predictions: Vec<TargetPrediction>,
    /// Sum of expected accomplished tasks per second over targets.
    pub expected_accomplished_per_s: f64,
    /// Share of generated tasks expected to be accomplished, 0..1.
    pub expected_accomplished_share: f64,
    pub plan_time_ms: f64,
    /// Relative MIP gap reported by the solver (Opt only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mip_gap: Option<f64>,
}

/// Why a formation is not a valid plan for its mission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormationError {
    #[error("UAV {0} is planned but not in the mission's fleet")]
    UnknownUav(u32),
    #[error("UAV {0} appears twice")]
    DuplicateUav(u32),
    #[error("UAV {uav}: next hop {hop} is not an active UAV of the plan")]
    BadNextHop { uav: u32, hop: u32 },
    #[error("UAV {0}: next hops loop and never reach σ")]
    Cycle(u32),
    #[error("UAV {uav}: link of {dist:.2} m to its next hop exceeds r_com = {r_com} m")]
    LinkTooLong { uav: u32, dist: f64, r_com: f64 },
    #[error("UAV {uav} watches target {target} from {dist:.2} m, beyond r_sens = {r_sens} m")]
    OutOfSensing {
        uav: u32,
        target: u32,
        dist: f64,
        r_sens: f64,
    },
    #[error("target {0} is watched by more than one UAV")]
    TargetTwice(u32),
    #[error("UAV {0}: a watcher needs a target and a level")]
    IncompleteWatcher(u32),
    #[error("UAV {uav} watches unknown target {target}")]
    UnknownTarget { uav: u32, target: u32 },
    #[error("UAV {uav}: energy {need:.0} J needed exceeds its budget {have:.0} J")]
    Energy { uav: u32, need: f64, have: f64 },
    #[error("link from UAV {uav} carries {load:.0} B/s, above its capacity {capacity:.0} B/s")]
    Overload { uav: u32, load: f64, capacity: f64 },
    #[error("scenario {0:?} is not in the Q table")]
    NoQ(String),
}

/// δ_u + |p_σ − p̂_u|·β_u: energy to fly out, serve the mission, fly home.
pub fn energy_needed(m: &Mission, u: &crate::mission::UavSpec, to: Point) -> f64 {
    let start = Point::new(u.x, u.y);
    let delta = start.dist(to) * u.beta_j_per_m + u.alpha_j_per_s * m.duration_s;
    delta + m.edge.dist(to) * u.beta_j_per_m
}

impl Formation {
    /// Checks the plan against the mission: a tree rooted at σ, links within
    /// r_com, watchers within r_sens of distinct targets, fleet membership,
    /// energy, and per-link load within capacity (ignoring targets the
    /// planner itself marked overloaded).
    pub fn validate(&self, m: &Mission, q: &QTable) -> Result<(), FormationError> {
        let mut seen = BTreeSet::new();
        for u in &self.uavs {
            if !seen.insert(u.id) {
                return Err(FormationError::DuplicateUav(u.id));
            }
            if !m.uavs.iter().any(|s| s.id == u.id) {
                return Err(FormationError::UnknownUav(u.id));
            }
        }
        let active = |id: u32| {
            self.uavs
                .iter()
                .find(|u| u.id == id && u.role != PlanRole::Idle)
        };
        let mut watched = BTreeSet::new();
        for u in self.uavs.iter().filter(|u| u.role != PlanRole::Idle) {
            let hop_pos = match u.next_hop {
                Some(NextHop::Edge) | None => self.edge,
                Some(NextHop::Uav(p)) => active(p)
                    .ok_or(FormationError::BadNextHop { uav: u.id, hop: p })?
                    .pos(),
            };
            let d = u.pos().dist(hop_pos);
            if d > m.r_com + 1e-6 {
                return Err(FormationError::LinkTooLong {
                    uav: u.id,
                    dist: d,
                    r_com: m.r_com,
                });
            }
            // Walk to σ.
            let mut at = u;
            for steps in 0.. {
                match at.next_hop {
                    Some(NextHop::Edge) | None => break,
                    Some(NextHop::Uav(p)) => {
                        at = active(p).ok_or(FormationError::BadNextHop { uav: at.id, hop: p })?
                    }
                }
                if steps > self.uavs.len() {
                    return Err(FormationError::Cycle(u.id));
                }
            }
            let spec = m
                .uavs
                .iter()
                .find(|s| s.id == u.id)
                .ok_or(FormationError::UnknownUav(u.id))?;
            let need = energy_needed(m, spec, u.pos());
            if need > spec.energy_j + 1e-6 {
                return Err(FormationError::Energy {
                    uav: u.id,
                    need,
                    have: spec.energy_j,
                });
            }
            if u.role == PlanRole::Watch {
                let (Some(t), Some(_)) = (u.target, u.level) else {
                    return Err(FormationError::IncompleteWatcher(u.id));
                };
                let ti = m.targets.iter().position(|x| x.id == t).ok_or(
                    FormationError::UnknownTarget {
                        uav: u.id,
                        target: t,
                    },
                )?;
                let dist = u.pos().dist(m.target_pos(ti));
                if dist > m.r_sens + 1e-6 {
                    return Err(FormationError::OutOfSensing {
                        uav: u.id,
                        target: t,
                        dist,
                        r_sens: m.r_sens,
                    });
                }
                if !watched.insert(t) {
                    return Err(FormationError::TargetTwice(t));
                }
            }
        }
        // Per-link load: each watcher's load flows over every link to σ.
        let overloaded: BTreeSet<u32> = self
            .predictions
            .iter()
            .filter(|p| p.overloaded)
            .map(|p| p.target)
            .collect();
        let mut load: std::collections::BTreeMap<u32, f64> = Default::default();
        for u in self.uavs.iter().filter(|u| u.role == PlanRole::Watch) {
            let (Some(t), Some(l)) = (u.target, u.level) else {
                continue;
            };
            if overloaded.contains(&t) {
                continue;
            }
            let scen = &m
                .targets
                .iter()
                .find(|x| x.id == t)
                .map(|x| x.scenario.clone())
                .unwrap_or_default();
            let prof = q
                .profile(scen)
                .map_err(|_| FormationError::NoQ(scen.clone()))?;
            let bytes = prof
                .levels
                .iter()
                .find(|e| e.level == l)
                .map_or(0.0, |e| e.mean_bytes);
            let mut at = u;
            loop {
                *load.entry(at.id).or_default() += bytes * m.fps;
                match at.next_hop {
                    Some(NextHop::Uav(p)) => match active(p) {
                        Some(n) => at = n,
                        None => break,
                    },
                    _ => break,
                }
            }
        }
        for (id, l) in load {
            let Some(u) = active(id) else { continue };
            let hop_pos = match u.next_hop {
                Some(NextHop::Uav(p)) => active(p).map_or(self.edge, UavPlan::pos),
                _ => self.edge,
            };
            let cap = m.link.capacity(u.pos().dist(hop_pos), m.r_com);
            if l > cap * (1.0 + 1e-9) {
                return Err(FormationError::Overload {
                    uav: id,
                    load: l,
                    capacity: cap,
                });
            }
        }
        Ok(())
    }
}
