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

/// The Fermat point of triangle abc when every angle is below 120°
/// (otherwise the minimal Steiner tree uses the obtuse vertex itself and
/// `None` is returned). Found by Weiszfeld iteration, which converges
/// quickly from the centroid for such triangles.
pub fn fermat_point(a: Point, b: Point, c: Point) -> Option<Point> {
    let limit = 2.0 * std::f64::consts::PI / 3.0;
    if [angle(b, a, c), angle(a, b, c), angle(a, c, b)]
        .iter()
        .any(|x| x.is_nan() || *x >= limit)
    {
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
