//! STBA, the baseline of Nguyen et al. (2019): a Steiner tree that connects
//! the targets to σ with the fewest UAVs, then a fixed compression level
//! for every watcher: H-STBA l = 1, M-STBA l = 50, L-STBA l = 100.
//!
//! Candidate positions are σ, the targets, and the Fermat points of target
//! triples (each target with its nearest neighbours, which is where a
//! Steiner point can save relays). Each candidate costs one UAV (σ none);
//! a link between two candidates costs the ⌈d / r⌉ − 1 relays of its chain.
//! Greedy node-weighted Steiner tree: from the tree, the cheapest path
//! (Dijkstra with node and edge weights) to an uncovered target is added
//! while the fleet allows; a path through another target covers it too.

use a2uav_common::planning::geometry::{Point, chain, fermat_point, relays_for};
use a2uav_common::planning::mission::Mission;

use super::layout::{Layout, Node};

/// Neighbours per target whose triples contribute Fermat candidates.
const NEIGHBOURS: usize = 6;

/// The STBA formation (levels are applied by the caller).
pub fn stba(m: &Mission) -> Layout {
    let r = m.r_com;
    let nt = m.targets.len();
    // Candidates: 0 = σ, 1..=nt targets, then Fermat points.
    let mut cand: Vec<Point> = std::iter::once(m.edge)
        .chain((0..nt).map(|i| m.target_pos(i)))
        .collect();
    let terminals = cand.len();
    let mut fermat_seen = std::collections::BTreeSet::new();
    for a in 0..terminals {
        let mut near: Vec<usize> = (0..terminals).filter(|&b| b != a).collect();
        near.sort_by(|&x, &y| cand[a].dist(cand[x]).total_cmp(&cand[a].dist(cand[y])));
        near.truncate(NEIGHBOURS);
        for (i, &b) in near.iter().enumerate() {
            for &c in &near[i + 1..] {
                let mut key = [a, b, c];
                key.sort_unstable();
                if !fermat_seen.insert(key) {
                    continue;
                }
                if let Some(f) = fermat_point(cand[a], cand[b], cand[c]) {
                    cand.push(f);
                }
            }
        }
    }
    let n = cand.len();
    let node_w = |v: usize| usize::from(v != 0);
    let fleet = m.uavs.len();
    let mut in_tree = vec![false; n];
    in_tree[0] = true;
    let mut tree_parent: Vec<Option<usize>> = vec![None; n];
    let mut used = 0usize;
    let mut covered = vec![false; terminals];
    covered[0] = true;
    let mut tree_edges: Vec<(usize, usize)> = Vec::new();
    loop {
        // Multi-source Dijkstra from the tree, O(n²) on the complete graph.
        let mut dist = vec![usize::MAX; n];
        let mut prev = vec![usize::MAX; n];
        let mut done = vec![false; n];
        for v in 0..n {
            if in_tree[v] {
                dist[v] = 0;
            }
        }
        for _ in 0..n {
            let Some(u) = (0..n)
                .filter(|&v| !done[v] && dist[v] != usize::MAX)
                .min_by_key(|&v| dist[v])
            else {
                break;
            };
            done[u] = true;
            for v in 0..n {
                if done[v] || in_tree[v] {
                    continue;
                }
                let w = relays_for(cand[u].dist(cand[v]), r) + node_w(v);
                if dist[u] + w < dist[v] {
                    dist[v] = dist[u] + w;
                    prev[v] = u;
                }
            }
        }
        let Some(t) = (1..terminals)
            .filter(|&t| !covered[t] && dist[t] != usize::MAX)
            .min_by_key(|&t| dist[t])
        else {
            break;
        };
        if used + dist[t] > fleet {
            break;
        }
        used += dist[t];
        let mut v = t;
        while !in_tree[v] {
            in_tree[v] = true;
            if v < terminals {
                covered[v] = true;
            }
            let p = prev[v];
            tree_parent[v] = Some(p);
            tree_edges.push((p, v));
            v = p;
        }
    }
    // Expand candidate links into relay chains, rooted at σ.
    let mut layout = Layout::default();
    let mut index = vec![usize::MAX; n];
    let mut order = vec![0usize];
    let mut children = vec![Vec::new(); n];
    for &(p, v) in &tree_edges {
        children[p].push(v);
    }
    let mut at = 0;
    while at < order.len() {
        let p = order[at];
        at += 1;
        for &v in &children[p] {
            let mut parent = (p != 0).then(|| index[p]);
            for pos in chain(cand[p], cand[v], relays_for(cand[p].dist(cand[v]), r)) {
                layout.nodes.push(Node {
                    pos,
                    parent,
                    watch: None,
                });
                parent = Some(layout.nodes.len() - 1);
            }
            layout.nodes.push(Node {
                pos: cand[v],
                parent,
                watch: (v < terminals).then(|| v - 1),
            });
            index[v] = layout.nodes.len() - 1;
            order.push(v);
        }
    }
    layout
}
