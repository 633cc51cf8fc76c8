//! Compression (paper, Alg. 2): the compression level of every watcher,
//! given the formation's links.
//!
//! **As printed** ([`Levels::Printed`], used by [`super::greedy`]): targets
//! are taken in ascending order of their best-quality load (bytes at level
//! 1 × fps). For each, B is the bottleneck residual bandwidth of its path
//! to σ: the smallest residual capacity over the links of the path. The
//! chosen level is the highest-quality one whose load fits min(B,
//! best-quality load); its load is then subtracted from every link of the
//! path, and L(t) = Q(s, 1) − Q(s, l) is its accuracy loss. A target
//! earlier in the order can take all of a shared link, leaving the later
//! ones to compress hard or overload.
//!
//! **Water-filling** ([`Levels::WaterFilling`], a deviation, used by the
//! variant [`super::greedy_archive`], the MILP's warm start and the level
//! controller's split): B is the *per-target* bottleneck, the smallest
//! residual divided by the number of targets still to be served through
//! that link. With the ascending order a light target takes less than its
//! share and leaves the rest to the heavier ones behind it. Why it exists:
//! on the sample Q table the printed rule let the first targets starve the
//! later ones, and the variant planner was built with this rule. It is
//! kept apart from the printed rule so that `greedy` is Alg. 2 as printed;
//! docs/planning.md compares the two on the same instances.
//!
//! Targets of equal best-quality load keep the order of their watchers'
//! nodes in the layout (a stable sort), and that order decides which of
//! them the printed rule serves first.
//!
//! **Overloaded** (our rule; Alg. 2 does not say what happens when not
//! even level 100 fits): the watcher sends level 100 anyway and the target
//! is marked overloaded: only the share B / load of its tasks is
//! expected to get through, and that share is what the prediction counts.
//! What is subtracted from its path is what it is expected to carry,
//! min(load, B): under the printed rule B is the path's whole residual, so
//! the link is left at 0, never below; under water-filling B is the
//! target's share, and the rest stays for the targets after it.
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
    /// Alg. 2 as printed: the best quality that fits the path's bottleneck
    /// residual.
    Printed,
    /// Alg. 2 with B shared among the targets still to use each link (see
    /// the module doc): the variant's rule.
    WaterFilling,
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
        // Water-filling shares B among the link's remaining targets; the
        // printed rule, fixed and given levels compare with the residual.
        let share_of = |i: usize| match levels_rule {
            Levels::WaterFilling => users[i].max(1) as f64,
            Levels::Printed | Levels::Fixed(_) | Levels::Given(_) => 1.0,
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
            Levels::Printed | Levels::WaterFilling => None,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::layout::Node;
    use a2uav_common::planning::geometry::Point;
    use a2uav_common::planning::mission::{LinkModel, TargetSpec};

    /// σ ← relay ← two watchers, 1 fps over 250 kB/s links: one `maritime`
    /// target at level 1 (160.8 kB) fits the shared relay → σ link, two do not.
    fn shared_link() -> (Layout, Mission) {
        let mut m = Mission::random(1, 3, 2, &["maritime".to_string()]);
        m.edge = Point::new(100.0, 0.0);
        m.fps = 1.0;
        m.link = LinkModel::Constant {
            bytes_per_s: 250_000.0,
        };
        m.targets = [(120.0, 0.0), (110.0, 10.0)]
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| TargetSpec {
                id: i as u32 + 1,
                x,
                y,
                scenario: "maritime".into(),
            })
            .collect();
        let node = |x, y, parent, watch| Node {
            pos: Point::new(x, y),
            parent,
            watch,
        };
        let layout = Layout {
            nodes: vec![
                node(110.0, 0.0, None, None),
                node(120.0, 0.0, Some(0), Some(0)),
                node(110.0, 10.0, Some(0), Some(1)),
            ],
        };
        (layout, m)
    }

    fn level(c: &Compressed) -> u8 {
        c.prediction.level.unwrap().get()
    }

    #[test]
    fn printed_gives_the_first_target_the_whole_bottleneck_and_water_filling_splits_it() {
        let q = crate::planner::tests::test_q();
        let (layout, m) = shared_link();
        // As printed: target 1 (first of two equal loads) sees the whole
        // 250 kB/s and keeps level 1; target 2 gets the 89.2 kB/s left.
        let p = compression(&layout, &m, &q, Levels::Printed).unwrap();
        assert_eq!((p[0].node, level(&p[0]), p[0].loss), (1, 1, 0.0), "{p:?}");
        assert!(p[0].prediction.bandwidth_bytes_per_s >= 249_999.0);
        assert!(
            (p[1].prediction.bandwidth_bytes_per_s - 89_184.0).abs() < 1.0,
            "{p:?}"
        );
        assert!(p[1].loss > 0.0 && p[1].prediction.load_bytes_per_s <= 89_184.0);
        // Water-filling: target 1's B is half the link, so both compress.
        let w = compression(&layout, &m, &q, Levels::WaterFilling).unwrap();
        assert!((w[0].prediction.bandwidth_bytes_per_s - 125_000.0).abs() < 1.0);
        assert!(level(&w[0]) > 1 && level(&w[1]) > 1, "{w:?}");
        assert!(
            level(&w[1]) <= level(&w[0]),
            "the later target gets the rest"
        );
        for c in [&p, &w] {
            let shared: f64 = c.iter().map(|x| x.prediction.load_bytes_per_s).sum();
            assert!(shared <= 250_000.0 + 1e-6, "{c:?}");
            assert!(c.iter().all(|x| !x.prediction.overloaded));
        }
    }

    #[test]
    fn a_target_left_less_than_level_100_is_overloaded_and_counts_only_what_gets_through() {
        let q = crate::planner::tests::test_q();
        let (layout, mut m) = shared_link();
        // 161 kB/s: level 1 of the first target (160.8 kB) fits, and about
        // 200 B/s are left for the second, less than its level 100.
        m.link = LinkModel::Constant {
            bytes_per_s: 161_000.0,
        };
        let p = compression(&layout, &m, &q, Levels::Printed).unwrap();
        assert_eq!(level(&p[0]), 1, "{p:?}");
        assert!(!p[0].prediction.overloaded);
        let o = &p[1].prediction;
        let b = 161_000.0 - p[0].prediction.load_bytes_per_s;
        assert!(o.overloaded, "{o:?}");
        assert_eq!(level(&p[1]), 100);
        assert!((o.bandwidth_bytes_per_s - b).abs() < 1e-6, "{o:?}");
        assert!(o.load_bytes_per_s > b, "{o:?}");
        // Only the carried share B / load of its tasks is counted.
        let want = m.fps * o.accuracy * b / o.load_bytes_per_s;
        assert!((o.expected_accomplished_per_s - want).abs() < 1e-9, "{o:?}");
        // Water-filling gives each half the link: neither is overloaded.
        let w = compression(&layout, &m, &q, Levels::WaterFilling).unwrap();
        assert!(w.iter().all(|x| !x.prediction.overloaded), "{w:?}");
        // A fixed level 1 for both (an STBA): the second finds ~200 B/s.
        let f = compression(
            &layout,
            &m,
            &q,
            Levels::Fixed(CompressionLevel::new(1).unwrap()),
        )
        .unwrap();
        assert!(!f[0].prediction.overloaded && f[1].prediction.overloaded);
    }

    #[test]
    fn an_overloaded_target_takes_only_what_it_carries_and_the_lighter_target_goes_first() {
        let mut q = crate::planner::tests::test_q();
        // `tools` at half `maritime`'s bytes: the lighter best-quality load.
        for e in &mut q.scenarios.get_mut("tools").unwrap().levels {
            e.mean_bytes /= 2.0;
        }
        let (mut layout, mut m) = shared_link();
        m.targets[1].scenario = "tools".into();
        m.targets.push(TargetSpec {
            id: 3,
            x: 110.0,
            y: -10.0,
            scenario: "maritime".into(),
        });
        layout.nodes.push(Node {
            pos: Point::new(110.0, -10.0),
            parent: Some(0),
            watch: Some(2),
        });
        // 200 kB/s shared: ascending order serves `tools` (node 2, 80.4 kB
        // at level 1) first, then the first `maritime` (node 1) with the
        // 119.6 kB/s left; descending order would give node 1 level 1.
        m.link = LinkModel::Constant {
            bytes_per_s: 200_000.0,
        };
        let p = compression(&layout, &m, &q, Levels::Printed).unwrap();
        let nodes: Vec<usize> = p.iter().map(|c| c.node).collect();
        assert_eq!(nodes, [2, 1, 3], "ascending load, ties in node order");
        assert_eq!(level(&p[0]), 1);
        assert!(level(&p[1]) > 1 && !p[1].prediction.overloaded, "{p:?}");
        // Node 3 gets what is left after node 1's load, less than level 100:
        // overloaded, and what it carries (all of B) leaves the link at 0.
        let left = 200_000.0 - p[0].prediction.load_bytes_per_s - p[1].prediction.load_bytes_per_s;
        assert!((p[2].prediction.bandwidth_bytes_per_s - left).abs() < 1e-6);
        assert!(p[2].prediction.overloaded, "{p:?}");
        // A fourth target behind it sees 0, not a negative residual (which
        // subtracting the whole level-100 load would leave).
        m.targets.push(TargetSpec {
            id: 4,
            x: 100.0,
            y: 10.0,
            scenario: "maritime".into(),
        });
        layout.nodes.push(Node {
            pos: Point::new(100.0, 10.0),
            parent: Some(0),
            watch: Some(3),
        });
        let p = compression(&layout, &m, &q, Levels::Printed).unwrap();
        let last = p.iter().find(|c| c.node == 4).unwrap();
        assert!(last.prediction.overloaded);
        assert!(
            last.prediction.bandwidth_bytes_per_s.abs() < 1e-6,
            "{:?}",
            last.prediction
        );
        assert_eq!(last.prediction.expected_accomplished_per_s, 0.0);
    }
}
