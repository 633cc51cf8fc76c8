//! The planners of A²-TPP (paper, Sections III-D and IV), sans-IO: a
//! [`Mission`] and a [`QTable`] in, a validated [`Formation`] out.
//!
//! - [`greedy`]: Greedy-A²-TPP (Alg. 1 as printed), built from [`tst`]
//!   (relay placement), [`compression`] (Alg. 2) and [`cost`] (Cost_α).
//! - [`greedy_archive`]: this project's earlier variant of it (one growing
//!   formation, best archived snapshot returned); differences in its doc.
//! - [`milp`]: Opt-A²-TPP, the MILP on HiGHS, warm-started from the better
//!   of the two Greedy formations.
//! - [`stba`]: the STBA baseline (fewest UAVs, fixed level H/M/L).
//! - [`repair`]: local repair or full re-plan after UAVs are lost.
//! - [`assignment`]: concrete UAVs to positions, under the energy constraint.
//! - [`layout`]: a formation before UAVs are assigned.

pub mod adopt;
pub mod assignment;
pub mod compression;
pub mod cost;
pub mod greedy;
pub mod greedy_archive;
pub mod layout;
pub mod milp;
pub mod repair;
pub mod stba;
pub mod tst;

use std::time::Instant;

use a2uav_common::CompressionLevel;
use a2uav_common::planning::formation::{Formation, TargetOut, TargetPrediction};
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;

/// Which planner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerKind {
    /// Greedy-A²-TPP, Algorithm 1 as printed.
    Greedy,
    /// The earlier variant of Greedy (best archived snapshot).
    #[value(name = "greedy-archive")]
    GreedyArchive,
    #[value(name = "stba-h")]
    StbaH,
    #[value(name = "stba-m")]
    StbaM,
    #[value(name = "stba-l")]
    StbaL,
    /// The MILP (small instances; time limit and gap in [`milp::MilpOptions`]).
    Opt,
}

impl PlannerKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Greedy => "greedy",
            Self::GreedyArchive => "greedy-archive",
            Self::StbaH => "stba-h",
            Self::StbaM => "stba-m",
            Self::StbaL => "stba-l",
            Self::Opt => "opt",
        }
    }

    /// Every planner but Opt (which only suits small instances).
    pub fn all() -> [Self; 5] {
        [
            Self::Greedy,
            Self::GreedyArchive,
            Self::StbaH,
            Self::StbaM,
            Self::StbaL,
        ]
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("scenario {0:?} of a target is not in the Q table")]
    ScenarioNotInQ(String),
    #[error("level {0} (needed by the STBA variant) is not in the Q table for scenario {1:?}")]
    LevelNotInQ(CompressionLevel, String),
    #[error("the formation needs {needed} UAVs, the fleet has {fleet}")]
    FleetTooSmall { needed: usize, fleet: usize },
    #[error("no UAV can reach its position within its energy budget (UAV {uav})")]
    Energy { uav: u32 },
    #[error("MILP solver: {0}")]
    Solver(String),
}

/// Plans `m` with `kind` and returns the formation with predictions.
pub fn plan(kind: PlannerKind, m: &Mission, q: &QTable) -> Result<Formation, PlanError> {
    plan_with(kind, m, q, &milp::MilpOptions::default())
}

/// [`plan`] with explicit MILP settings.
pub fn plan_with(
    kind: PlannerKind,
    m: &Mission,
    q: &QTable,
    milp_opts: &milp::MilpOptions,
) -> Result<Formation, PlanError> {
    for t in &m.targets {
        q.profile(&t.scenario)
            .map_err(|_| PlanError::ScenarioNotInQ(t.scenario.clone()))?;
    }
    let start = Instant::now();
    let mut mip_gap = None;
    let (layout, compressed) = match kind {
        PlannerKind::Greedy => {
            let c = greedy::greedy(m, q)?;
            (c.layout, c.compressed)
        }
        PlannerKind::GreedyArchive => {
            let c = greedy_archive::greedy_archive(m, q)?;
            (c.layout, c.compressed)
        }
        PlannerKind::Opt => {
            let (a, b) = (greedy::greedy(m, q)?, greedy_archive::greedy_archive(m, q)?);
            let warm = if b.expected > a.expected { b } else { a };
            let sol = milp::opt(m, q, &warm.layout, milp_opts)?;
            mip_gap = Some(sol.gap);
            let compressed = compression::compression(
                &sol.layout,
                m,
                q,
                compression::Levels::Given(&sol.levels),
            )?;
            (sol.layout, compressed)
        }
        PlannerKind::StbaH | PlannerKind::StbaM | PlannerKind::StbaL => {
            let level = match kind {
                PlannerKind::StbaH => 1,
                PlannerKind::StbaM => 50,
                _ => 100,
            };
            let layout = stba::stba(m);
            let level = CompressionLevel::new(level)
                .map_err(|_| PlanError::ScenarioNotInQ(String::new()))?;
            let compressed =
                compression::compression(&layout, m, q, compression::Levels::Fixed(level))?;
            (layout, compressed)
        }
    };
    let uavs = assignment::assign(&layout, &compressed, m)?;
    let plan_time_ms = start.elapsed().as_secs_f64() * 1000.0;
    let mut f = formation_of(kind.name(), m, uavs, &compressed);
    f.plan_time_ms = plan_time_ms;
    f.mip_gap = mip_gap;
    Ok(f)
}

/// The formation of `uavs` over `m`, with the predictions `compressed`
/// makes for each target (uncovered targets predicted at zero).
pub(crate) fn formation_of(
    planner: &str,
    m: &Mission,
    uavs: Vec<a2uav_common::planning::formation::UavPlan>,
    compressed: &[compression::Compressed],
) -> Formation {
    let predictions: Vec<TargetPrediction> = m
        .targets
        .iter()
        .map(|t| {
            compressed
                .iter()
                .find(|c| c.prediction.target == t.id)
                .map(|c| c.prediction.clone())
                .unwrap_or(TargetPrediction {
                    target: t.id,
                    covered: false,
                    bandwidth_bytes_per_s: 0.0,
                    level: None,
                    accuracy: 0.0,
                    load_bytes_per_s: 0.0,
                    expected_accomplished_per_s: 0.0,
                    overloaded: false,
                })
        })
        .collect();
    let expected: f64 = predictions
        .iter()
        .map(|p| p.expected_accomplished_per_s)
        .sum();
    let generated = m.fps * m.targets.len() as f64;
    Formation {
        planner: planner.into(),
        edge: m.edge,
        r_com: m.r_com,
        r_sens: m.r_sens,
        targets: m.targets.iter().map(TargetOut::from).collect(),
        uavs,
        predictions,
        expected_accomplished_per_s: expected,
        expected_accomplished_share: if generated > 0.0 {
            expected / generated
        } else {
            0.0
        },
        plan_time_ms: 0.0,
        mip_gap: None,
    }
}

#[cfg(test)]
pub(crate) mod tests;
