//! A formation before UAVs are assigned: positions in a tree rooted at σ.
//!
//! Planners build a [`Layout`]; [`crate::planner::assignment`] then picks
//! which UAV flies to which node.

use a2uav_common::planning::geometry::{Point, chain, relays_for};

/// One position of the formation.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub pos: Point,
    /// Index of the parent node; `None` means the parent is σ.
    pub parent: Option<usize>,
    /// The target (index into `mission.targets`) this node watches.
    pub watch: Option<usize>,
}

/// Positions and parent links, σ implicit at the root.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    pub nodes: Vec<Node>,
}

impl Layout {
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Appends `other` (another tree rooted at σ) and returns the index
    /// its first node got: `other`'s node `j` becomes node `offset + j`.
    pub fn append(&mut self, other: &Layout) -> usize {
        let offset = self.nodes.len();
        self.nodes.extend(other.nodes.iter().map(|n| Node {
            parent: n.parent.map(|p| p + offset),
            ..n.clone()
        }));
        offset
    }

    /// Node indices from `i` up to (not including) σ.
    pub fn path_to_edge(&self, mut i: usize) -> Vec<usize> {
        let mut p = vec![i];
        while let Some(parent) = self.nodes[i].parent {
            p.push(parent);
            i = parent;
            if p.len() > self.nodes.len() {
                break;
            }
        }
        p
    }

    /// Position of node `i`'s parent (σ for a root child).
    pub fn parent_pos(&self, i: usize, edge: Point) -> Point {
        self.nodes[i].parent.map_or(edge, |p| self.nodes[p].pos)
    }

    /// Targets watched, as target indices.
    pub fn watched(&self) -> Vec<usize> {
        self.nodes.iter().filter_map(|n| n.watch).collect()
    }

    /// Adds a straight chain of relays from `from` (a node, or σ when
    /// `None`) to a new watcher of `target` at `pos`; returns the watcher.
    pub fn add_branch(
        &mut self,
        from: Option<usize>,
        from_pos: Point,
        pos: Point,
        target: usize,
        r_com: f64,
    ) -> usize {
        let mut parent = from;
        for p in chain(from_pos, pos, relays_for(from_pos.dist(pos), r_com)) {
            self.nodes.push(Node {
                pos: p,
                parent,
                watch: None,
            });
            parent = Some(self.nodes.len() - 1);
        }
        self.nodes.push(Node {
            pos,
            parent,
            watch: Some(target),
        });
        self.nodes.len() - 1
    }

    /// Builds a layout from an undirected tree over `points` whose point 0
    /// is σ; `watch[i]` marks terminals. Points unreachable from σ are left out.
    pub fn from_tree(points: &[Point], edges: &[(usize, usize)], watch: &[Option<usize>]) -> Self {
        let mut adj = vec![Vec::new(); points.len()];
        for &(a, b) in edges {
            adj[a].push(b);
            adj[b].push(a);
        }
        let mut index = vec![usize::MAX; points.len()];
        let mut seen = vec![false; points.len()];
        let mut layout = Layout::default();
        let mut queue = std::collections::VecDeque::from([0usize]);
        seen[0] = true;
        while let Some(v) = queue.pop_front() {
            for &w in &adj[v] {
                if seen[w] {
                    continue;
                }
                seen[w] = true;
                let parent = (v != 0).then(|| index[v]);
                layout.nodes.push(Node {
                    pos: points[w],
                    parent,
                    watch: watch[w],
                });
                index[w] = layout.nodes.len() - 1;
                queue.push_back(w);
            }
        }
        layout
    }
}
