//! Triangular Steiner Tree relay placement (Senel & Younis, 2011), the
//! connectivity step of Greedy-A²-TPP.
//!
//! Given terminals (σ first, then the targets to connect) and the radio
//! range r, place as few relays as possible so that all terminals form one
//! tree with hops of at most r:
//! 1. **Steinerize triangles**: for each triple of terminals whose angles
//!    are all below 120°, compare the relays needed through its Fermat point
//!    (one relay there plus chains to the three corners) with the relays of
//!    its two shortest sides; take triangles that save relays, best saving
//!    first, each joining three different islands.
//! 2. **Federate islands**: an MST over the islands, the distance between
//!    two islands being the closest pair of their nodes (terminals or relays
//!    already placed), weighted by the relays a chain needs.
//! 3. **Steinerize edges**: each MST edge of length d gets ⌈d / r⌉ − 1
//!    equally spaced relays.

use a2uav_common::planning::geometry::{Point, chain, fermat_point, relays_for};

/// The result: every point (terminals first, in input order, then relays)
/// and the undirected tree edges between them.
#[derive(Clone, Debug, PartialEq)]
pub struct SteinerTree {
    pub points: Vec<Point>,
    pub terminals: usize,
    pub edges: Vec<(usize, usize)>,
}

impl SteinerTree {
    pub fn relays(&self) -> usize {
        self.points.len() - self.terminals
    }
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] != x {
            self.0[x] = self.0[self.0[x]];
            x = self.0[x];
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        self.0[ra] = rb;
        true
    }
    fn grow(&mut self) -> usize {
        self.0.push(self.0.len());
        self.0.len() - 1
    }
}

fn connect(
    points: &mut Vec<Point>,
    edges: &mut Vec<(usize, usize)>,
    uf: &mut UnionFind,
    a: usize,
    b: usize,
    r: f64,
) {
    let mut prev = a;
    for p in chain(
        points[a],
        points[b],
        relays_for(points[a].dist(points[b]), r),
    ) {
        points.push(p);
        let i = uf.grow();
        uf.union(i, a);
        edges.push((prev, i));
        prev = i;
    }
    edges.push((prev, b));
    uf.union(a, b);
}

/// Triangle candidates precomputed over a universe of terminals, so that
/// the TST of any subset (Greedy-A²-TPP asks for many) only filters them.
#[derive(Clone, Debug)]
pub struct Tst {
    universe: Vec<Point>,
    r: f64,
    /// (relays saved, i, j, k, Fermat point), best saving first.
    triangles: Vec<(usize, usize, usize, usize, Point)>,
}

impl Tst {
    pub fn new(universe: &[Point], r: f64) -> Self {
        let n = universe.len();
        let mut triangles = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    let (a, b, c) = (universe[i], universe[j], universe[k]);
                    // Cheap bound first: a star cannot beat two sides that need no relays.
                    let mut sides = [
                        relays_for(a.dist(b), r),
                        relays_for(b.dist(c), r),
                        relays_for(a.dist(c), r),
                    ];
                    sides.sort_unstable();
                    let two_sides = sides[0] + sides[1];
                    if two_sides < 2 {
                        continue;
                    }
                    let Some(f) = fermat_point(a, b, c) else {
                        continue;
                    };
                    let star = 1
                        + relays_for(a.dist(f), r)
                        + relays_for(b.dist(f), r)
                        + relays_for(c.dist(f), r);
                    if star < two_sides {
                        triangles.push((two_sides - star, i, j, k, f));
                    }
                }
            }
        }
        triangles.sort_by(|x, y| y.0.cmp(&x.0).then((x.1, x.2, x.3).cmp(&(y.1, y.2, y.3))));
        Self {
            universe: universe.to_vec(),
            r,
            triangles,
        }
    }

    /// The TST over `subset` (indices into the universe; the first one is
    /// the root, σ). Terminals come first in the result, in `subset` order.
    ///
    /// Islands are federated through their *anchors* (terminals and Fermat
    /// points), not through chain relays: it keeps the MST a single sort and
    /// rarely costs a relay.
    pub fn build(&self, subset: &[usize]) -> SteinerTree {
        let r = self.r;
        let n = subset.len();
        let mut local = vec![usize::MAX; self.universe.len()];
        for (li, &u) in subset.iter().enumerate() {
            local[u] = li;
        }
        let mut points: Vec<Point> = subset.iter().map(|&u| self.universe[u]).collect();
        let mut edges = Vec::new();
        let mut uf = UnionFind((0..n).collect());
        let mut anchors: Vec<usize> = (0..n).collect();
        for &(_, i, j, k, f) in &self.triangles {
            let (li, lj, lk) = (local[i], local[j], local[k]);
            if li == usize::MAX || lj == usize::MAX || lk == usize::MAX {
                continue;
            }
            let (ri, rj, rk) = (uf.find(li), uf.find(lj), uf.find(lk));
            if ri == rj || rj == rk || ri == rk {
                continue;
            }
            points.push(f);
            let fi = uf.grow();
            anchors.push(fi);
            for v in [li, lj, lk] {
                connect(&mut points, &mut edges, &mut uf, fi, v, r);
            }
        }
        let mut pairs = Vec::new();
        for (x, &a) in anchors.iter().enumerate() {
            for &b in &anchors[x + 1..] {
                let d = points[a].dist(points[b]);
                pairs.push((relays_for(d, r), d, a, b));
            }
        }
        pairs.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
        for (_, _, a, b) in pairs {
            if uf.find(a) != uf.find(b) {
                connect(&mut points, &mut edges, &mut uf, a, b, r);
            }
        }
        SteinerTree {
            points,
            terminals: n,
            edges,
        }
    }
}

/// Builds the TST over `terminals` with radio range `r`.
pub fn tst(terminals: &[Point], r: f64) -> SteinerTree {
    let all: Vec<usize> = (0..terminals.len()).collect();
    Tst::new(terminals, r).build(&all)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hops_ok(t: &SteinerTree, r: f64) -> bool {
        t.edges
            .iter()
            .all(|&(a, b)| t.points[a].dist(t.points[b]) <= r + 1e-6)
    }

    fn connected(t: &SteinerTree) -> bool {
        let mut uf = UnionFind((0..t.points.len()).collect());
        for &(a, b) in &t.edges {
            uf.union(a, b);
        }
        let r = uf.find(0);
        (0..t.points.len()).all(|i| uf.find(i) == r) && t.edges.len() == t.points.len() - 1
    }

    #[test]
    fn straight_line_needs_chain_relays() {
        let t = tst(&[Point::new(0.0, 0.0), Point::new(50.0, 0.0)], 16.0);
        assert_eq!(t.relays(), 3);
        assert!(hops_ok(&t, 16.0) && connected(&t));
    }

    #[test]
    fn equilateral_triangle_uses_its_fermat_point() {
        // Side 60 m: two sides need 3 + 3 relays, the star 1 + 3 × 2: no gain.
        let s = 60.0;
        let pts = [
            Point::new(0.0, 0.0),
            Point::new(s, 0.0),
            Point::new(s / 2.0, s * 3f64.sqrt() / 2.0),
        ];
        let t = tst(&pts, 16.0);
        assert!(hops_ok(&t, 16.0) && connected(&t));
        assert_eq!(t.relays(), 6, "{:?}", t.points);
        // Wider: side 100 m → two sides 6 + 6 = 12, star 1 + 3 × 3 = 10.
        let s = 100.0;
        let pts = [
            Point::new(0.0, 0.0),
            Point::new(s, 0.0),
            Point::new(s / 2.0, s * 3f64.sqrt() / 2.0),
        ];
        let t = tst(&pts, 16.0);
        assert_eq!(t.relays(), 10);
        assert!(hops_ok(&t, 16.0) && connected(&t));
    }

    #[test]
    fn terminals_in_range_need_nothing() {
        let t = tst(
            &[
                Point::new(0.0, 0.0),
                Point::new(10.0, 0.0),
                Point::new(0.0, 10.0),
            ],
            16.0,
        );
        assert_eq!(t.relays(), 0);
        assert!(connected(&t));
    }
}
