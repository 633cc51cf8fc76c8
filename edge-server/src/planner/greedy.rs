//! Greedy-A²-TPP as printed (paper, Alg. 1).
//!
//! State: the archive Ψ (trees already committed, all rooted at σ), the
//! partial tree τ_par being grown (also rooted at σ, disjoint from Ψ), its
//! cost c_par, and the uncovered targets T. Each round:
//!
//! 1. for every t ∈ T, τ_t = TST(σ, targets of τ_par, t), and c_t = Cost_α
//!    of τ_t against τ_par; candidates that do not fit the fleet next to Ψ
//!    cost ∞ (the fleet-size check);
//! 2. t_best = argmin c_t, c_best = c_{t_best};
//! 3. τ_los = the line-of-sight tree from σ to t_best (a straight chain of
//!    relays), c_los its Cost_α against an empty tree (every vertex of
//!    τ_los is new), deployed next to Ψ ∪ τ_par (the share's denominator
//!    counts both as placed, since τ_par is kept whichever way step 4 goes);
//! 4. if c_los < c_best − c_par, τ_par goes into Ψ and τ_los becomes the
//!    new partial tree (c_par = c_los); otherwise τ_par = τ_{t_best}
//!    (c_par = c_best);
//! 5. T = T ∖ {t_best};
//! 6. (lines 9–11) when T is empty or the fleet is used up, τ_par is merged
//!    into Ψ and the loop ends.
//!
//! Ψ is the formation; Alg. 2 as printed ([`Levels::Printed`]: B is the
//! bottleneck residual of the target's path) sets its levels, here and
//! inside every Cost_α.
//!
//! **Readings where the printed text leaves a choice** (each also in
//! docs/planning.md):
//! - The loop condition is printed `T ≠ ∅ or` UAVs remain. Read literally,
//!   the body's lines 9–11 end the loop as soon as either runs out, so the
//!   `or` is harmless and is kept: [`greedy`] loops until lines 9–11 break.
//! - Cost_α's loss term is the mean L(t) over the targets of the candidate
//!   tree, with L(t) from Alg. 2 run over the whole formation the candidate
//!   would make (Ψ ∪ τ_t, or Ψ ∪ τ_par ∪ τ_los): bandwidth is a property of
//!   the deployed formation, not of one tree.
//! - L(t) of an overloaded target (not even level 100 fits; see
//!   [`super::compression`]) is Q(s, 1) − Q(s, 100), as for any target at
//!   level 100: the paper's L(t) is an accuracy loss, and the share of
//!   its tasks the link cannot carry is not in it. So Cost_α does not
//!   charge for an overload, and on shared links the printed Greedy adds
//!   targets it then predicts to deliver little (docs/planning.md, the
//!   side-by-side table); the predicted accomplished tasks do count it.
//! - |V_i − V_{i−1}| is a set difference of positions (a rebuilt TST can
//!   move relays; a moved relay is a new vertex). σ belongs to every V, so
//!   the denominator |U| − |V_Ψ ∪ V_{i−1}| counts it ([`cost_alpha`]).
//! - c_t is Cost_α of τ_t *against τ_par* (|V_i − V_{i−1}| counts only
//!   what τ_t adds or moves), so it is already a marginal cost, and c_par
//!   is the cost τ_par was given in the round it was formed (against its
//!   own predecessor, with that round's denominator). The rule compares
//!   c_los with c_best − c_par as printed, with these two values.
//! - A share above 1 in Cost_α is kept as a number (a rebuilt τ_t replaces
//!   τ_par and may reuse its UAVs); only the fleet-size check
//!   (|Ψ| + |τ_t| ≤ |U|) makes a candidate infeasible (∞).
//! - When every candidate costs ∞ and so does t_best's line-of-sight tree,
//!   t_best cannot be covered with the UAVs left: it is removed from T and
//!   the round ends, which keeps step 5's guarantee that T shrinks.
//! - Before the first round τ_par is empty and c_par = 0, so the first
//!   comparison is c_los < c_best.
//! - Ties in step 2 go to the candidate with the most expected accomplished
//!   tasks, then to the lower target index, so the result is deterministic.
//!
//! The variant this project started with lives in [`super::greedy_archive`].
//!
//! **Speed, with the same result.** Compressing the formation a candidate
//! would make (Alg. 2 over Ψ ∪ τ_t) is most of a round's work. Its fleet
//! share term needs no compression, and a candidate's mean loss is never
//! below the mission's smallest possible L(t) (Q(s, 1) − max_l Q(s, l), at
//! most 0). So α · that + (1 − α) · share is a lower bound of c_t, and a
//! candidate whose bound is above the round's best so far (by more than
//! the tie tolerance) cannot become t_best: it is skipped uncompressed.
//! The skipped candidates are exactly those that would not have changed
//! the round's best, so the formation is the one the full evaluation
//! gives ([`greedy_full`] keeps that version; a property test compares the
//! two on random missions).

use a2uav_common::planning::geometry::Point;
use a2uav_common::planning::mission::Mission;
use a2uav_common::planning::qtable::QTable;

use super::PlanError;
use super::compression::{Compressed, Levels, compression};
use super::cost::cost_alpha;
use super::layout::Layout;
use super::tst::Tst;

/// A formation with its compression.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub layout: Layout,
    pub compressed: Vec<Compressed>,
    pub expected: f64,
}

/// Expected accomplished tasks per second of a compressed formation.
pub fn expected(c: &[Compressed]) -> f64 {
    c.iter()
        .map(|x| x.prediction.expected_accomplished_per_s)
        .sum()
}

/// A tree rooted at σ with the targets it watches (target indices).
#[derive(Clone, Debug, Default)]
struct Tree {
    layout: Layout,
    targets: Vec<usize>,
}

/// Positions within a micrometre are one vertex.
fn same(a: Point, b: Point) -> bool {
    a.dist(b) < 1e-6
}

/// |V_i − V_{i−1}|: vertices of `new` whose position is not one of `old`'s.
fn new_vertices(new: &Layout, old: &Layout) -> usize {
    new.nodes
        .iter()
        .filter(|n| !old.nodes.iter().any(|o| same(o.pos, n.pos)))
        .count()
}

/// Cost_α of `tree` replacing `prev`, deployed next to `rest` (the trees
/// that stay). Returns the cost and the compressed formation rest ∪ tree.
fn cost_of(
    tree: &Tree,
    prev: &Layout,
    rest: &Layout,
    m: &Mission,
    q: &QTable,
) -> Result<(f64, Candidate), PlanError> {
    let fleet = m.uavs.len();
    let mut all = rest.clone();
    let offset = all.append(&tree.layout);
    let infeasible = |all: Layout| Candidate {
        layout: all,
        compressed: Vec::new(),
        expected: 0.0,
    };
    if all.len() > fleet {
        return Ok((f64::INFINITY, infeasible(all)));
    }
    let compressed = compression(&all, m, q, Levels::Printed)?;
    let losses: Vec<f64> = compressed
        .iter()
        .filter(|c| c.node >= offset)
        .map(|c| c.loss)
        .collect();
    let mean_loss = losses.iter().sum::<f64>() / losses.len().max(1) as f64;
    // σ is a vertex of every tree: |V_Ψ ∪ V_{i−1}| = UAVs placed + 1.
    let used = rest.len() + prev.len() + 1;
    let cost = cost_alpha(
        m.alpha,
        mean_loss,
        new_vertices(&tree.layout, prev),
        used,
        fleet,
    );
    Ok((
        cost,
        Candidate {
            expected: expected(&compressed),
            layout: all,
            compressed,
        },
    ))
}

/// How a round evaluates its candidates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Evaluation {
    /// Compress and score every candidate.
    Full,
    /// Skip candidates whose cost bound cannot beat the round's best.
    Bounded,
}

#[cfg(test)]
thread_local! {
    /// Candidates compressed and scored on this thread (tests count skips).
    pub(super) static SCORED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Counts one candidate compressed and scored (a no-op outside tests).
#[inline]
pub(super) fn scored() {
    #[cfg(test)]
    SCORED.with(|c| c.set(c.get() + 1));
}

/// A bound above the best by more than this skips a candidate: far above
/// the 1e-12 tie tolerance, so a skipped candidate is never a tie.
pub(super) const BOUND_MARGIN: f64 = 1e-9;

/// The smallest L(t) any target of `m` can get: Q(s, 1) − max_l Q(s, l)
/// over its scenarios (0 when accuracy never rises with compression).
pub(super) fn least_loss(m: &Mission, q: &QTable) -> Result<f64, PlanError> {
    let mut least = 0.0f64;
    for t in &m.targets {
        let p = q
            .profile(&t.scenario)
            .map_err(|_| PlanError::ScenarioNotInQ(t.scenario.clone()))?;
        if let Some(first) = p.levels.first() {
            let top = p.levels.iter().map(|e| e.accuracy).fold(f64::MIN, f64::max);
            least = least.min(first.accuracy - top);
        }
    }
    Ok(least)
}

/// A lower bound of [`cost_of`]'s cost, without compressing: the fleet
/// share as `cost_of` computes it, with the least possible loss.
fn cost_bound(tree: &Tree, prev: &Layout, rest: &Layout, m: &Mission, least_loss: f64) -> f64 {
    let fleet = m.uavs.len();
    if rest.len() + tree.layout.len() > fleet {
        return f64::INFINITY;
    }
    let used = rest.len() + prev.len() + 1;
    cost_alpha(
        m.alpha,
        least_loss,
        new_vertices(&tree.layout, prev),
        used,
        fleet,
    )
}

/// Runs Greedy-A²-TPP as printed; returns Ψ compressed by Alg. 2.
/// Candidates that cannot win a round are skipped (module doc).
pub fn greedy(m: &Mission, q: &QTable) -> Result<Candidate, PlanError> {
    run(m, q, Evaluation::Bounded)
}

/// [`greedy`] compressing every candidate of every round: the
/// straightforward evaluation, which gives the same formation, more slowly.
pub fn greedy_full(m: &Mission, q: &QTable) -> Result<Candidate, PlanError> {
    run(m, q, Evaluation::Full)
}

fn run(m: &Mission, q: &QTable, evaluation: Evaluation) -> Result<Candidate, PlanError> {
    let fleet = m.uavs.len();
    let least = least_loss(m, q)?;
    let universe: Vec<Point> = std::iter::once(m.edge)
        .chain((0..m.targets.len()).map(|i| m.target_pos(i)))
        .collect();
    let tst = Tst::new(&universe, m.r_com);
    let tree_over = |targets: &[usize]| -> Tree {
        let subset: Vec<usize> = std::iter::once(0)
            .chain(targets.iter().map(|&t| t + 1))
            .collect();
        let st = tst.build(&subset);
        let mut watch = vec![None; st.points.len()];
        for (li, &t) in targets.iter().enumerate() {
            watch[li + 1] = Some(t);
        }
        Tree {
            layout: Layout::from_tree(&st.points, &st.edges, &watch),
            targets: targets.to_vec(),
        }
    };
    let mut psi = Layout::default();
    let mut par = Tree::default();
    let mut c_par = 0.0;
    let mut uncovered: Vec<usize> = (0..m.targets.len()).collect();
    // `T ≠ ∅ or UAVs remain` (as printed); lines 9–11 end the loop.
    loop {
        if uncovered.is_empty() || psi.len() + par.layout.len() >= fleet {
            psi.append(&par.layout);
            break;
        }
        // Lines 3–4: grow τ_par towards each uncovered target.
        let mut best: Option<(f64, f64, usize, Tree)> = None;
        for &t in &uncovered {
            let mut targets = par.targets.clone();
            targets.push(t);
            let tree = tree_over(&targets);
            if let (Evaluation::Bounded, Some((bc, _, _, _))) = (evaluation, &best) {
                if cost_bound(&tree, &par.layout, &psi, m, least) > *bc + BOUND_MARGIN {
                    continue;
                }
            }
            scored();
            let (c, cand) = cost_of(&tree, &par.layout, &psi, m, q)?;
            let better = match &best {
                None => true,
                Some((bc, be, _, _)) => {
                    c < *bc - 1e-12 || ((c - *bc).abs() <= 1e-12 && cand.expected > *be)
                }
            };
            if better {
                best = Some((c, cand.expected, t, tree));
            }
        }
        let Some((c_best, _, t_best, tau_best)) = best else {
            unreachable!("T is not empty")
        };
        // Line 5: the line-of-sight tree from σ to t_best, next to Ψ ∪ τ_par.
        let mut los = Tree {
            layout: Layout::default(),
            targets: vec![t_best],
        };
        los.layout
            .add_branch(None, m.edge, m.target_pos(t_best), t_best, m.r_com);
        let mut kept = psi.clone();
        kept.append(&par.layout);
        let (c_los, _) = cost_of(&los, &Layout::default(), &kept, m, q)?;
        uncovered.retain(|&t| t != t_best);
        if c_best.is_infinite() && c_los.is_infinite() {
            continue;
        }
        // Lines 6–8: the paper's rule.
        if c_los < c_best - c_par {
            psi = kept;
            par = los;
            c_par = c_los;
        } else {
            par = tau_best;
            c_par = c_best;
        }
    }
    let compressed = compression(&psi, m, q, Levels::Printed)?;
    Ok(Candidate {
        expected: expected(&compressed),
        layout: psi,
        compressed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use a2uav_common::planning::geometry::Point;
    use a2uav_common::planning::mission::{LinkModel, Mission, TargetSpec};

    /// σ at (100, 0), UAVs starting there, `maritime` targets at offsets
    /// from σ, 1 fps, links of 250 kB/s: one target at level 1 (164 kB)
    /// fits a link, two do not.
    fn mission(targets: &[(f64, f64)], uavs: usize, alpha: f64) -> Mission {
        let mut m = Mission::random(1, uavs, targets.len(), &["maritime".to_string()]);
        m.edge = Point::new(100.0, 0.0);
        m.alpha = alpha;
        m.fps = 1.0;
        m.link = LinkModel::Constant {
            bytes_per_s: 250_000.0,
        };
        m.targets = targets
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| TargetSpec {
                id: i as u32 + 1,
                x: 100.0 + x,
                y,
                scenario: "maritime".into(),
            })
            .collect();
        for u in &mut m.uavs {
            (u.x, u.y) = (100.0, 0.0);
        }
        m
    }

    fn links_into_sigma(l: &Layout) -> usize {
        l.nodes.iter().filter(|n| n.parent.is_none()).count()
    }

    #[test]
    fn vertices_are_compared_by_position() {
        let mut a = Layout::default();
        a.add_branch(None, Point::new(0.0, 0.0), Point::new(40.0, 0.0), 0, 16.0);
        let mut b = a.clone();
        assert_eq!(new_vertices(&b, &a), 0);
        b.add_branch(None, Point::new(0.0, 0.0), Point::new(0.0, 20.0), 1, 16.0);
        assert_eq!(new_vertices(&b, &a), 2, "one relay and one watcher are new");
        assert_eq!(new_vertices(&a, &Layout::default()), a.len());
    }

    #[test]
    fn alpha_decides_between_sharing_a_tight_link_and_a_line_of_sight() {
        // Targets 40 m out, 10 m apart. τ_par after round 1: σ → 2 relays →
        // t0, lossless (c_par = 0 at α = 1). Round 2, t1 through τ_par's
        // links: both share 250 kB/s and must compress (c_best > 0); its
        // own line of sight (2 relays) is lossless (c_los = 0 < c_best − 0):
        // τ_par goes to Ψ and the line of sight is the new τ_par.
        let q = super::super::tests::test_q();
        let targets = [(40.0, 0.0), (40.0, 10.0)];
        let c = greedy(&mission(&targets, 10, 1.0), &q).unwrap();
        assert_eq!(c.layout.watched().len(), 2);
        assert_eq!(links_into_sigma(&c.layout), 2, "{:?}", c.layout);
        assert_eq!(c.layout.len(), 6);
        assert!(c.compressed.iter().all(|x| x.loss == 0.0));
        // At α = 0 only UAVs count: the grown tree adds the watcher alone
        // (|V_i − V_{i−1}| − 1 = 0), the line of sight two relays.
        let c = greedy(&mission(&targets, 10, 0.0), &q).unwrap();
        assert_eq!(links_into_sigma(&c.layout), 1, "{:?}", c.layout);
        assert_eq!(c.layout.len(), 4);
        assert!(c.compressed.iter().any(|x| x.loss > 0.0));
    }

    #[test]
    fn a_rebuilt_tree_that_moves_every_relay_is_still_kept_when_cheaper_than_its_marginal() {
        // σ and two targets on an equilateral triangle of side 100 m, α = 0.
        // τ_par: σ → 6 relays → t0, c_par = 6 / (30 − 1). The TST over
        // {σ, t0, t1} goes through the Fermat point: 10 relays, all moved,
        // so 11 new vertices: c_best = 10 / (30 − 8). The line of sight to
        // t1 adds 7: c_los = 6 / 22 = 0.273 > c_best − c_par = 0.248, so
        // the rule keeps the rebuilt tree (12 UAVs instead of 14).
        let q = super::super::tests::test_q();
        let h = 100.0 * 3f64.sqrt() / 2.0;
        let m = mission(&[(50.0, h), (-50.0, h)], 30, 0.0);
        let c = greedy(&m, &q).unwrap();
        assert_eq!(c.layout.watched().len(), 2);
        assert_eq!(c.layout.len(), 12, "{:?}", c.layout);
        assert_eq!(links_into_sigma(&c.layout), 1);
        // With 20 UAVs the free share is scarcer: c_par = 6 / 19, c_best =
        // 10 / 12, c_los = 6 / 12 < 0.518: the line of sight wins (14 UAVs,
        // two links into σ). Counting the change in node count instead of
        // the moved relays (5 − 1 = 4 new) would keep the rebuilt tree.
        let mut m = m;
        m.uavs.truncate(20);
        let c = greedy(&m, &q).unwrap();
        assert_eq!(c.layout.len(), 14, "{:?}", c.layout);
        assert_eq!(links_into_sigma(&c.layout), 2);
        // With 13 UAVs the rebuilt tree (12) fits but its share is above 1
        // (10 relays for 13 − 8 = 5 free): still a finite cost, and the
        // line of sight (7 + 7 = 14) does not fit: both targets, 12 UAVs.
        m.uavs.truncate(13);
        let c = greedy(&m, &q).unwrap();
        assert_eq!(c.layout.watched().len(), 2, "{:?}", c.layout);
        assert_eq!(c.layout.len(), 12);
    }

    #[test]
    fn fleet_limits_the_targets_covered() {
        // Each target 40 m out needs 3 UAVs: 5 UAVs cover one, not two.
        let q = super::super::tests::test_q();
        let targets = [(40.0, 0.0), (-40.0, 0.0)];
        let c = greedy(&mission(&targets, 5, 0.5), &q).unwrap();
        assert_eq!(c.layout.watched().len(), 1);
        assert_eq!(c.layout.len(), 3);
        let c = greedy(&mission(&targets, 6, 0.5), &q).unwrap();
        assert_eq!(c.layout.watched().len(), 2);
        // 2 UAVs reach no target: an empty formation, not an error.
        assert!(
            greedy(&mission(&targets, 2, 0.5), &q)
                .unwrap()
                .layout
                .is_empty()
        );
    }
}
