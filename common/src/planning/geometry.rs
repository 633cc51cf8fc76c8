//! Plane geometry for formations: points in metres, distances, and the
//! Fermat point of a triangle (the Steiner point of three terminals).

use serde::{Deserialize, Serialize};

/// A position in the mission's local frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

impl Point {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    pub fn dist(self, o: Self) -> f64 {
        (self.x - o.x).hypot(self.y - o.y)
    }

    /// The point a fraction `t` of the way from `self` to `o`.
    pub fn lerp(self, o: Self, t: f64) -> Self {
        Self::new(self.x + (o.x - self.x) * t, self.y + (o.y - self.y) * t)
    }
}

/// Relays needed to bridge distance `d` with hops of at most `r`:
/// `ceil(d / r) − 1` (0 when the ends are already in range).
pub fn relays_for(d: f64, r: f64) -> usize {
    if d <= r {
        0
    } else {
        // A hair of tolerance so exact multiples do not need an extra relay.
        ((d / r) - 1e-9).ceil() as usize - 1
    }
}

/// `n` equally spaced points strictly between `a` and `b`.
pub fn chain(a: Point, b: Point, n: usize) -> Vec<Point> {
    (1..=n)
        .map(|i| a.lerp(b, i as f64 / (n + 1) as f64))
        .collect()
}

/// Interior angle at `b` of the triangle a-b-c, radians.
fn angle(a: Point, b: Point, c: Point) -> f64 {
    let (ux, uy, vx, vy) = (a.x - b.x, a.y - b.y, c.x - b.x, c.y - b.y);
    let cos = (ux * vx + uy * vy) / (ux.hypot(uy) * vx.hypot(vy));
    cos.clamp(-1.0, 1.0).acos()
}

/// Whether every interior angle of abc is below 120° (and the triangle is
/// not degenerate): then its Fermat point lies inside it.
fn below_120(a: Point, b: Point, c: Point) -> bool {
    let limit = 2.0 * std::f64::consts::PI / 3.0;
    ![angle(b, a, c), angle(a, b, c), angle(a, c, b)]
        .iter()
        .any(|x| x.is_nan() || *x >= limit)
}

/// The Fermat point of triangle abc when every angle is below 120°
/// (otherwise the minimal Steiner tree uses the obtuse vertex itself and
/// `None` is returned).
///
/// Torricelli's construction, in closed form: the equilateral triangle
/// erected outwards on bc has its apex a′ on the far side of bc from a,
/// likewise b′ for ca; the Fermat point is where the lines aa′ and bb′
/// cross. A few dozen flops, against hundreds of `hypot`s for the
/// Weiszfeld iteration ([`fermat_point_weiszfeld`], which it replaced: the
/// planners build the triangles of every triple of targets, and that
/// iteration was most of Greedy's time at 50 targets). Its rays meet at
/// 120° and its distance sum is never above the iteration's (tested); the
/// iteration (at most 200 steps, or until a step is under 1e-9 m)
/// converges slowly near 120° and can end up to a metre short there.
pub fn fermat_point(a: Point, b: Point, c: Point) -> Option<Point> {
    if !below_120(a, b, c) {
        return None;
    }
    // The apex of the equilateral triangle on pq away from `from`.
    let apex = |p: Point, q: Point, from: Point| {
        let h = 3f64.sqrt() / 2.0;
        let (mx, my) = ((p.x + q.x) / 2.0, (p.y + q.y) / 2.0);
        let (dx, dy) = (q.x - p.x, q.y - p.y);
        let one = Point::new(mx - h * dy, my + h * dx);
        let other = Point::new(mx + h * dy, my - h * dx);
        let d2 = |u: Point| (u.x - from.x).powi(2) + (u.y - from.y).powi(2);
        if d2(one) > d2(other) { one } else { other }
    };
    let (a1, b1) = (apex(b, c, a), apex(c, a, b));
    let (ux, uy) = (a1.x - a.x, a1.y - a.y);
    let (vx, vy) = (b1.x - b.x, b1.y - b.y);
    let den = ux * vy - uy * vx;
    if den == 0.0 {
        return fermat_point_weiszfeld(a, b, c);
    }
    let t = ((b.x - a.x) * vy - (b.y - a.y) * vx) / den;
    Some(Point::new(a.x + t * ux, a.y + t * uy))
}

/// The Fermat point by Weiszfeld iteration from the centroid (to 1e-9 m):
/// the reference [`fermat_point`] is tested against.
pub fn fermat_point_weiszfeld(a: Point, b: Point, c: Point) -> Option<Point> {
    if !below_120(a, b, c) {
        return None;
    }
    let mut p = Point::new((a.x + b.x + c.x) / 3.0, (a.y + b.y + c.y) / 3.0);
    for _ in 0..200 {
        let (mut nx, mut ny, mut w) = (0.0, 0.0, 0.0);
        for v in [a, b, c] {
            let d = p.dist(v).max(1e-12);
            nx += v.x / d;
            ny += v.y / d;
            w += 1.0 / d;
        }
        let q = Point::new(nx / w, ny / w);
        if q.dist(p) < 1e-9 {
            return Some(q);
        }
        p = q;
    }
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relays_and_chains() {
        assert_eq!(relays_for(10.0, 16.0), 0);
        assert_eq!(relays_for(16.0, 16.0), 0);
        assert_eq!(relays_for(16.1, 16.0), 1);
        assert_eq!(relays_for(32.0, 16.0), 1);
        assert_eq!(relays_for(100.0, 16.0), 6);
        let c = chain(Point::new(0.0, 0.0), Point::new(30.0, 0.0), 2);
        assert_eq!(c, vec![Point::new(10.0, 0.0), Point::new(20.0, 0.0)]);
    }

    #[test]
    fn fermat_point_of_equilateral_is_centroid() {
        let (a, b, c) = (
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.0),
            Point::new(1.0, 3f64.sqrt()),
        );
        let f = fermat_point(a, b, c).unwrap();
        assert!(f.dist(Point::new(1.0, 3f64.sqrt() / 3.0)) < 1e-6, "{f:?}");
        // Every pair of rays from the Fermat point meets at 120°.
        assert!((angle(a, f, b) - 2.0 * std::f64::consts::PI / 3.0).abs() < 1e-6);
    }

    #[test]
    fn the_closed_form_agrees_with_the_iteration() {
        // Deterministic pseudo-random triangles over a 500 m area.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 500.0
        };
        let (mut both, mut worst) = (0, 0.0f64);
        for _ in 0..20_000 {
            let (a, b, c) = (
                Point::new(next(), next()),
                Point::new(next(), next()),
                Point::new(next(), next()),
            );
            match (fermat_point(a, b, c), fermat_point_weiszfeld(a, b, c)) {
                (Some(f), Some(w)) => {
                    both += 1;
                    // Rays from the Fermat point meet at 120°.
                    let third = 2.0 * std::f64::consts::PI / 3.0;
                    assert!((angle(a, f, b) - third).abs() < 1e-6, "{a:?} {b:?} {c:?}");
                    // It is the point nearest all three: never farther
                    // than the iteration's.
                    let sum = |p: Point| p.dist(a) + p.dist(b) + p.dist(c);
                    assert!(sum(f) <= sum(w) + 1e-9, "{a:?} {b:?} {c:?}");
                    worst = worst.max(f.dist(w));
                }
                (None, None) => {}
                (f, w) => panic!("{a:?} {b:?} {c:?}: {f:?} against {w:?}"),
            }
        }
        assert!(both > 5_000, "only {both} triangles below 120°");
        // The iteration converges slowly on triangles with an angle near
        // 120° and ends (after 200 steps or a step under 1e-9 m) up to a
        // metre short of the point (measured: 1.03 m here); the closed
        // form is never worse.
        assert!(worst < 2.0, "the two differ by {worst} m");
    }

    #[test]
    fn obtuse_triangle_has_no_interior_fermat_point() {
        assert!(
            fermat_point(
                Point::new(0.0, 0.0),
                Point::new(10.0, 0.0),
                Point::new(5.0, 0.5)
            )
            .is_none()
        );
    }
}
