//! A plan: the connected coverage formation every planner outputs (paper,
//! Section III-B). Each UAV gets a position, a role, a next hop (a tree
//! rooted at σ) and, for a watcher, a compression level.
//!
//! [`Formation::validate`] is the one place that checks a plan against its
//! mission, whichever planner produced it.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::planning::geometry::Point;
use crate::planning::level::CompressionLevel;
use crate::planning::mission::Mission;
use crate::planning::qtable::QTable;
use crate::planning::vocabulary::{NextHop, Role};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UavPlan {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub role: Role,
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

impl From<&crate::planning::mission::TargetSpec> for TargetOut {
    fn from(t: &crate::planning::mission::TargetSpec) -> Self {
        Self {
            id: t.id,
            x: t.x,
            y: t.y,
            scenario: t.scenario.clone(),
        }
    }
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
    #[error("UAV {0} has a role but no next hop (a relay or watcher must send to a UAV or to σ)")]
    MissingNextHop(u32),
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
    #[error(
        "link from UAV {uav} carries {load:.0} B/s, above its capacity {capacity:.0} B/s, \
         because of targets the planner declared overloaded"
    )]
    DeclaredOverload { uav: u32, load: f64, capacity: f64 },
    #[error(
        "UAV {uav} sends target {target} at level {level}, which the Q table does not hold \
         for scenario {scenario:?}"
    )]
    LevelNotInQ {
        uav: u32,
        target: u32,
        level: u32,
        scenario: String,
    },
    #[error("scenario {0:?} is not in the Q table")]
    NoQ(String),
    #[error("the plan's {field} ({plan}) is not the mission's ({mission})")]
    MissionMismatch {
        field: &'static str,
        plan: String,
        mission: String,
    },
}

/// δ_u + |p_σ − p̂_u|·β_u: energy to fly out, serve the mission, fly home.
pub fn energy_needed(m: &Mission, u: &crate::planning::mission::UavSpec, to: Point) -> f64 {
    let start = Point::new(u.x, u.y);
    let delta = start.dist(to) * u.beta_j_per_m + u.alpha_j_per_s * m.duration_s;
    delta + m.edge.dist(to) * u.beta_j_per_m
}

/// What [`Formation::validate_with`] accepts of a link whose load exceeds
/// its capacity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverloadPolicy {
    /// Every byte counts: any link over capacity is an error.
    Strict,
    /// A link may be over capacity only because of targets the planner
    /// itself declared overloaded (`TargetPrediction::overloaded`: a
    /// fixed-level baseline whose level does not fit, or Greedy when even
    /// level 100 does not). The load of the other targets on that link must
    /// still fit. This is how the evaluation takes such plans: they are what
    /// they are, congested. A plan file can claim anything, so `plan check`
    /// uses [`OverloadPolicy::Strict`] unless told otherwise.
    AllowDeclared,
}

impl Formation {
    /// The UAVs with a role in the plan (watchers and relays).
    pub fn active_uavs(&self) -> impl Iterator<Item = &UavPlan> {
        self.uavs.iter().filter(|u| u.role != Role::Idle)
    }

    /// UAV `id` if the plan gives it a role.
    fn active_uav(&self, id: u32) -> Option<&UavPlan> {
        self.active_uavs().find(|u| u.id == id)
    }

    /// Checks the plan against the mission with [`OverloadPolicy::AllowDeclared`]
    /// and returns the first violation. See [`Formation::violations`].
    pub fn validate(&self, m: &Mission, q: &QTable) -> Result<(), FormationError> {
        self.validate_with(m, q, OverloadPolicy::AllowDeclared)
    }

    /// As [`Formation::validate`], with an explicit overload policy.
    pub fn validate_with(
        &self,
        m: &Mission,
        q: &QTable,
        policy: OverloadPolicy,
    ) -> Result<(), FormationError> {
        match self.violations(m, q, policy).into_iter().next() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Every way the plan breaks its mission, in a stable order: fleet
    /// membership and duplicates; per active UAV its next hop (present and
    /// an active UAV or σ), link length
    /// (r_com), route to σ (cycles), energy, and for watchers the target,
    /// r_sens and distinctness; then per-link load against capacity, where
    /// each watcher's load (fps × Q's mean bytes at its level) flows over
    /// every link to σ (a level the Q table does not hold is
    /// [`FormationError::LevelNotInQ`], never zero load), including the load of declared-overloaded targets
    /// (reported as [`FormationError::DeclaredOverload`] when nothing else
    /// overloads the link).
    pub fn violations(
        &self,
        m: &Mission,
        q: &QTable,
        policy: OverloadPolicy,
    ) -> Vec<FormationError> {
        let mut out = self.mission_mismatches(m);
        let mut seen = BTreeSet::new();
        for u in &self.uavs {
            if !seen.insert(u.id) {
                out.push(FormationError::DuplicateUav(u.id));
            }
            if !m.uavs.iter().any(|s| s.id == u.id) {
                out.push(FormationError::UnknownUav(u.id));
            }
        }
        let active = |id: u32| self.active_uav(id);
        let mut watched = BTreeSet::new();
        for u in self.active_uavs() {
            match u.next_hop {
                None => out.push(FormationError::MissingNextHop(u.id)),
                Some(NextHop::Uav(p)) if active(p).is_none() => {
                    out.push(FormationError::BadNextHop { uav: u.id, hop: p });
                }
                Some(hop) => {
                    let hop_pos = match hop {
                        NextHop::Uav(p) => active(p).map_or(m.edge, UavPlan::pos),
                        NextHop::Edge => m.edge,
                    };
                    let d = u.pos().dist(hop_pos);
                    if d > m.r_com + 1e-6 {
                        out.push(FormationError::LinkTooLong {
                            uav: u.id,
                            dist: d,
                            r_com: m.r_com,
                        });
                    }
                }
            }
            // Walk to σ; a missing hop on the way is reported at its own UAV.
            let mut at = u;
            for steps in 0.. {
                match at.next_hop {
                    Some(NextHop::Uav(p)) => match active(p) {
                        Some(n) => at = n,
                        None => break,
                    },
                    _ => break,
                }
                if steps > self.uavs.len() {
                    out.push(FormationError::Cycle(u.id));
                    break;
                }
            }
            if let Some(spec) = m.uavs.iter().find(|s| s.id == u.id) {
                let need = energy_needed(m, spec, u.pos());
                if need > spec.energy_j + 1e-6 {
                    out.push(FormationError::Energy {
                        uav: u.id,
                        need,
                        have: spec.energy_j,
                    });
                }
            }
            if u.role == Role::Watch {
                let (Some(t), Some(_)) = (u.target, u.level) else {
                    out.push(FormationError::IncompleteWatcher(u.id));
                    continue;
                };
                let Some(ti) = m.targets.iter().position(|x| x.id == t) else {
                    out.push(FormationError::UnknownTarget {
                        uav: u.id,
                        target: t,
                    });
                    continue;
                };
                let dist = u.pos().dist(m.target_pos(ti));
                if dist > m.r_sens + 1e-6 {
                    out.push(FormationError::OutOfSensing {
                        uav: u.id,
                        target: t,
                        dist,
                        r_sens: m.r_sens,
                    });
                }
                if !watched.insert(t) {
                    out.push(FormationError::TargetTwice(t));
                }
            }
        }
        self.load_violations(m, q, policy, &mut out);
        out
    }

    /// Where the plan's copy of the mission (σ, ranges, targets) differs
    /// from the mission: the checks here use the mission's, but a plan made
    /// for another mission is wrong however its links look.
    fn mission_mismatches(&self, m: &Mission) -> Vec<FormationError> {
        let mut out = Vec::new();
        let mut differs = |field, plan: String, mission: String| {
            out.push(FormationError::MissionMismatch {
                field,
                plan,
                mission,
            });
        };
        if self.edge.dist(m.edge) > 1e-6 {
            differs(
                "edge σ",
                format!("{:.2}, {:.2}", self.edge.x, self.edge.y),
                format!("{:.2}, {:.2}", m.edge.x, m.edge.y),
            );
        }
        for (field, a, b) in [
            ("r_com", self.r_com, m.r_com),
            ("r_sens", self.r_sens, m.r_sens),
        ] {
            if (a - b).abs() > 1e-9 {
                differs(field, a.to_string(), b.to_string());
            }
        }
        let same = self.targets.len() == m.targets.len()
            && self.targets.iter().zip(&m.targets).all(|(p, t)| {
                p.id == t.id
                    && Point::new(p.x, p.y).dist(Point::new(t.x, t.y)) <= 1e-6
                    && p.scenario == t.scenario
            });
        if !same {
            let show = |v: Vec<(u32, f64, f64, &str)>| format!("{v:?}");
            differs(
                "targets",
                show(
                    self.targets
                        .iter()
                        .map(|t| (t.id, t.x, t.y, t.scenario.as_str()))
                        .collect(),
                ),
                show(
                    m.targets
                        .iter()
                        .map(|t| (t.id, t.x, t.y, t.scenario.as_str()))
                        .collect(),
                ),
            );
        }
        out
    }

    /// The targets the planner declared overloaded (their level's load
    /// exceeds a link on their path).
    pub fn declared_overloaded(&self) -> BTreeSet<u32> {
        self.predictions
            .iter()
            .filter(|p| p.overloaded)
            .map(|p| p.target)
            .collect()
    }

    /// Per-link load against capacity (part of [`Formation::violations`]).
    fn load_violations(
        &self,
        m: &Mission,
        q: &QTable,
        policy: OverloadPolicy,
        out: &mut Vec<FormationError>,
    ) {
        let active = |id: u32| self.active_uav(id);
        let declared = self.declared_overloaded();
        // (all load, load of targets not declared overloaded) per sending UAV.
        let mut load: std::collections::BTreeMap<u32, (f64, f64)> = Default::default();
        let mut missing_q = BTreeSet::new();
        for u in self.uavs.iter().filter(|u| u.role == Role::Watch) {
            let (Some(t), Some(l)) = (u.target, u.level) else {
                continue;
            };
            let Some(scen) = m.targets.iter().find(|x| x.id == t).map(|x| &x.scenario) else {
                continue;
            };
            let Ok(prof) = q.profile(scen) else {
                if missing_q.insert(scen.clone()) {
                    out.push(FormationError::NoQ(scen.clone()));
                }
                continue;
            };
            let Some(entry) = prof.levels.iter().find(|e| e.level == l) else {
                out.push(FormationError::LevelNotInQ {
                    uav: u.id,
                    target: t,
                    level: u32::from(l.get()),
                    scenario: scen.clone(),
                });
                continue;
            };
            let bytes = entry.mean_bytes * m.fps;
            let undeclared = if declared.contains(&t) { 0.0 } else { bytes };
            let mut at = u;
            for _ in 0..=self.uavs.len() {
                let e = load.entry(at.id).or_default();
                e.0 += bytes;
                e.1 += undeclared;
                match at.next_hop {
                    Some(NextHop::Uav(p)) => match active(p) {
                        Some(n) => at = n,
                        None => break,
                    },
                    _ => break,
                }
            }
        }
        for (id, (all, undeclared)) in load {
            let Some(u) = active(id) else { continue };
            let hop_pos = match u.next_hop {
                Some(NextHop::Uav(p)) => active(p).map_or(m.edge, UavPlan::pos),
                Some(NextHop::Edge) => m.edge,
                None => continue, // no link at all: reported as `MissingNextHop`
            };
            let d = u.pos().dist(hop_pos);
            if d > m.r_com + 1e-6 {
                continue; // no link at all: reported as `LinkTooLong`
            }
            let cap = m.link.capacity(d, m.r_com);
            let over = |l: f64| l > cap * (1.0 + 1e-9);
            if over(undeclared) {
                out.push(FormationError::Overload {
                    uav: id,
                    load: undeclared,
                    capacity: cap,
                });
            } else if over(all) && policy == OverloadPolicy::Strict {
                out.push(FormationError::DeclaredOverload {
                    uav: id,
                    load: all,
                    capacity: cap,
                });
            }
        }
    }
}
