//! Compression (paper, Alg. 2): the compression level of every watcher,
//! given the formation's links.
//!
//! Targets are taken in ascending order of their best-quality load
//! (bytes at level 1 × fps). For each, B is its *per-target* bottleneck
//! bandwidth: over the links of its path to σ, the smallest residual
//! capacity divided by the number of targets still to be served through
//! that link. The chosen level is the highest-quality one whose load fits
//! min(B, best-quality load); its load is then subtracted from every link of
//! the path, and L(t) = Q(s, 1) − Q(s, l) is its accuracy loss. Together
//! with the ascending order this is water-filling: a light target takes less
//! than its share and leaves the rest to the heavier ones behind it. (Taking
//! B as the whole residual instead lets the first targets starve the later
//! ones; on the sample Q table that made Greedy lose to M-STBA.)
//! When not even level 100 fits, the watcher sends level 100 anyway and the
//! target is marked **overloaded**: only the share B / load of its tasks is
//! expected to get through, and that share is what the prediction counts.
//!
//! With [`Levels::Fixed`] (the STBA baselines) every watcher uses one level
//! and is overloaded whenever it does not fit what is left of its path;
//! [`Levels::Given`] takes the levels the MILP chose and only evaluates them.
//! Neither chooses, so both compare loads with the whole residual.

use a2uav_common::CompressionLevel;
use a2uav_common::planning::formation::TargetPrediction;
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::{QEntry, QTable};

use super::PlanError;
use super::layout::Layout;

/// The outcome for one watcher node.
#[derive(Clone, Debug, PartialEq)]
pub struct Compressed {
    pub node: usize,
    pub prediction: TargetPrediction,
    /// L(t): accuracy lost against level 1.
    pub loss: f64,
}

fn levels<'q>(q: &'q QTable, scenario: &str) -> Result<&'q [QEntry], PlanError> {
    let p = q
        .profile(scenario)
        .map_err(|_| PlanError::ScenarioNotInQ(scenario.to_owned()))?;
    if p.levels.is_empty() {
        return Err(PlanError::ScenarioNotInQ(scenario.to_owned()));
    }
    Ok(&p.levels)
}

/// How watchers' levels are chosen.
#[derive(Clone, Copy, Debug)]
pub enum Levels<'a> {
    /// Alg. 2: the best quality that fits the path.
    Adaptive,
    /// Every watcher at this level (the STBA variants).
    Fixed(CompressionLevel),
    /// A level per target index, decided elsewhere (the MILP).
    Given(&'a std::collections::BTreeMap<usize, CompressionLevel>),
}

/// Runs Alg. 2 over `layout`; one [`Compressed`] per watcher.
pub fn compression(
    layout: &Layout,
    m: &Mission,
    q: &QTable,
    levels_rule: Levels<'_>,
) -> Result<Vec<Compressed>, PlanError> {
    let mut residual: Vec<f64> = (0..layout.len())
        .map(|i| {
            m.link.capacity(
                layout.nodes[i].pos.dist(layout.parent_pos(i, m.edge)),
                m.r_com,
            )
        })
        .collect();
    let mut watchers: Vec<(usize, usize, &[QEntry])> = Vec::new();
    for (i, n) in layout.nodes.iter().enumerate() {
        if let Some(t) = n.watch {
            watchers.push((i, t, levels(q, &m.targets[t].scenario)?));
        }
    }
    watchers.sort_by(|a, b| (a.2[0].mean_bytes).total_cmp(&b.2[0].mean_bytes));
    // Targets still to be served through each link.
    let mut users = vec![0usize; layout.len()];
    for &(node, _, _) in &watchers {
        for i in layout.path_to_edge(node) {
            users[i] += 1;
        }
    }
    let mut out = Vec::with_capacity(watchers.len());
    for (node, t, qs) in watchers {
        let path = layout.path_to_edge(node);
        // Fair shares decide levels; given levels only need to fit.
        let share_of = |i: usize| match levels_rule {
            Levels::Adaptive => users[i].max(1) as f64,
            Levels::Fixed(_) | Levels::Given(_) => 1.0,
        };
        let b = path
            .iter()
            .map(|&i| residual[i] / share_of(i))
            .fold(f64::INFINITY, f64::min);
        for &i in &path {
            users[i] -= 1;
        }
        let best = &qs[0];
        let fits = |e: &&QEntry| e.mean_bytes * m.fps <= b.min(best.mean_bytes * m.fps) + 1e-9;
        let fixed = match levels_rule {
            Levels::Adaptive => None,
            Levels::Fixed(l) => Some(l),
            Levels::Given(map) => map.get(&t).copied(),
        };
        let (entry, overloaded) = match fixed {
            Some(l) => {
                let e = qs
                    .iter()
                    .find(|e| e.level == l)
                    .ok_or_else(|| PlanError::LevelNotInQ(l, m.targets[t].scenario.clone()))?;
                (e, e.mean_bytes * m.fps > b + 1e-9)
            }
            None => match qs.iter().find(fits) {
                Some(e) => (e, false),
                None => (qs.last().unwrap_or(best), true),
            },
        };
        let load = entry.mean_bytes * m.fps;
        let carried = load.min(b.max(0.0));
        for &i in &path {
            residual[i] -= carried;
        }
        let share = if load > 0.0 { carried / load } else { 1.0 };
        out.push(Compressed {
            node,
            loss: best.accuracy - entry.accuracy,
            prediction: TargetPrediction {
                target: m.targets[t].id,
                covered: true,
                bandwidth_bytes_per_s: b,
                level: Some(entry.level),
                accuracy: entry.accuracy,
                load_bytes_per_s: load,
                expected_accomplished_per_s: m.fps * entry.accuracy * share,
                overloaded,
            },
        });
    }
    Ok(out)
}
