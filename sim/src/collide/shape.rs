//! Convex shapes with a rounding radius, and the gap between two of them.
//!
//! One representation serves every footprint and obstacle: the convex hull of 1 to a few
//! points (a point, a segment or a convex polygon, counter-clockwise), grown by a radius.
//! A circle is a point with a radius, a wall a segment with none, a box four points.

use nalgebra::{Isometry2, Point2, Vector2};

/// A convex point set grown by `radius` (the Minkowski sum with a disc).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// 1 point, 2 (a segment) or ≥ 3 (a convex polygon, counter-clockwise).
    pub pts: Vec<Point2<f64>>,
    pub radius: f64,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Point2<f64>,
    pub max: Point2<f64>,
}

impl Aabb {
    pub fn grown(&self, by: f64) -> Aabb {
        let d = Vector2::new(by, by);
        Aabb {
            min: self.min - d,
            max: self.max + d,
        }
    }

    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.x <= o.max.x
            && o.min.x <= self.max.x
            && self.min.y <= o.max.y
            && o.min.y <= self.max.y
    }
}

impl Shape {
    pub fn circle(center: Point2<f64>, radius: f64) -> Shape {
        Shape {
            pts: vec![center],
            radius,
        }
    }

    pub fn segment(a: Point2<f64>, b: Point2<f64>) -> Shape {
        Shape {
            pts: vec![a, b],
            radius: 0.0,
        }
    }

    /// The convex hull of `pts` (any order; duplicates and collinear points dropped).
    pub fn hull(pts: &[Point2<f64>]) -> Shape {
        Shape {
            pts: convex_hull(pts),
            radius: 0.0,
        }
    }

    /// The shape moved by `iso` (`world_from_robot`).
    pub fn moved(&self, iso: &Isometry2<f64>) -> Shape {
        Shape {
            pts: self.pts.iter().map(|p| iso * p).collect(),
            radius: self.radius,
        }
    }

    /// The shape moved by `iso`, written into `out` (its points reused).
    pub fn moved_into(&self, iso: &Isometry2<f64>, out: &mut Shape) {
        out.pts.clear();
        out.pts.extend(self.pts.iter().map(|p| iso * p));
        out.radius = self.radius;
    }

    pub fn aabb(&self) -> Aabb {
        let mut min = self.pts[0];
        let mut max = self.pts[0];
        for p in &self.pts[1..] {
            min = Point2::new(min.x.min(p.x), min.y.min(p.y));
            max = Point2::new(max.x.max(p.x), max.y.max(p.y));
        }
        Aabb { min, max }.grown(self.radius)
    }

    /// The farthest any point of the shape is from the origin of its frame.
    pub fn reach(&self) -> f64 {
        self.pts.iter().map(|p| p.coords.norm()).fold(0.0, f64::max) + self.radius
    }

    /// The shape's smallest width (across, in the direction it is narrowest, the radius
    /// on both sides): how far it may move before it could pass through something thin.
    pub fn thickness(&self) -> f64 {
        let corners: Vec<[f64; 2]> = self.pts.iter().map(|p| [p.x, p.y]).collect();
        fleetsim_proto::geometry::width(&corners) + 2.0 * self.radius
    }

    /// The distance from `p` to the shape: negative inside it (its size is then no
    /// depth).
    pub fn distance(&self, p: &Point2<f64>) -> f64 {
        let d = match self.pts.len() {
            1 => (p - self.pts[0]).norm(),
            _ => {
                let d = self
                    .edges()
                    .map(|(a, b)| point_segment(p, &a, &b))
                    .fold(f64::INFINITY, f64::min);
                let inside = self.pts.len() > 2
                    && self.edges().all(|(a, b)| {
                        let (e, q) = (b - a, p - a);
                        e.x * q.y - e.y * q.x > 0.0
                    });
                if inside {
                    -d
                } else {
                    d
                }
            }
        };
        d - self.radius
    }

    fn edges(&self) -> impl Iterator<Item = (Point2<f64>, Point2<f64>)> + '_ {
        let n = self.pts.len();
        let count = match n {
            1 => 1,
            2 => 1,
            _ => n,
        };
        (0..count).map(move |i| (self.pts[i], self.pts[(i + 1) % n]))
    }
}

/// The gap between `a` and `b`: their distance, or a negative number where they
/// overlap (its size is then no depth).
pub fn gap(a: &Shape, b: &Shape) -> f64 {
    if cores_intersect(a, b) {
        return -(a.radius + b.radius) - 1.0;
    }
    let mut d = f64::INFINITY;
    for p in &a.pts {
        for (s, t) in b.edges() {
            d = d.min(point_segment(p, &s, &t));
        }
    }
    for p in &b.pts {
        for (s, t) in a.edges() {
            d = d.min(point_segment(p, &s, &t));
        }
    }
    d - a.radius - b.radius
}

/// Where the ray `origin + t·dir` (`dir` a unit vector, t ≥ 0) first meets `shape`: the
/// smallest such t, 0 if `origin` is inside it, `None` if it never does. Exact for
/// points, segments and convex polygons grown by a radius (a ray meets such a shape first
/// on one of its edges moved out by the radius, or on a corner's disc).
pub fn ray(shape: &Shape, origin: &Point2<f64>, dir: &Vector2<f64>) -> Option<f64> {
    if shape.distance(origin) <= 0.0 {
        return Some(0.0);
    }
    ray_outside(shape, origin, dir)
}

/// [`ray`] from an `origin` known to lie outside `shape` (a scan checks that once for
/// all its beams).
pub fn ray_outside(shape: &Shape, origin: &Point2<f64>, dir: &Vector2<f64>) -> Option<f64> {
    let r = shape.radius;
    // The common primitives, met directly: a wall, a disc.
    match (shape.pts.as_slice(), r > 0.0) {
        ([a, b], false) => return ray_segment(origin, dir, a, b),
        ([c], true) => return ray_circle(origin, dir, c, r),
        _ => {}
    }
    let (segments, discs) = ray_parts(shape, origin);
    first_hit(&segments, &discs, dir)
}

/// The least hit along `dir` on these parts ([`ray_parts`]), if any.
#[inline]
pub fn first_hit(
    segments: &[SegmentFrom],
    discs: &[CircleFrom],
    dir: &Vector2<f64>,
) -> Option<f64> {
    let hits = segments
        .iter()
        .filter_map(|s| s.ray(dir))
        .chain(discs.iter().filter_map(|c| c.ray(dir)));
    hits.reduce(f64::min)
}

/// What a ray from `origin` outside `shape` can meet first: its edges moved out by the
/// radius (both sides, when it has one) and a disc at each corner. The first hit on the
/// shape is the least hit on these.
pub fn ray_parts(shape: &Shape, origin: &Point2<f64>) -> (Vec<SegmentFrom>, Vec<CircleFrom>) {
    let r = shape.radius;
    let mut segments = Vec::new();
    let mut discs = Vec::new();
    if r > 0.0 {
        discs.extend(shape.pts.iter().map(|p| CircleFrom::new(origin, p, r)));
    }
    if shape.pts.len() >= 2 {
        for (a, b) in shape.edges() {
            let e = b - a;
            let len = e.norm();
            if len == 0.0 {
                continue;
            }
            let n = Vector2::new(-e.y, e.x) / len * r;
            segments.push(SegmentFrom::new(origin, &(a + n), &(b + n)));
            if r > 0.0 {
                segments.push(SegmentFrom::new(origin, &(a - n), &(b - n)));
            }
        }
    }
    (segments, discs)
}

/// Where the ray meets the segment `a`–`b` (t ≥ 0), if it does.
pub fn ray_segment(
    o: &Point2<f64>,
    d: &Vector2<f64>,
    a: &Point2<f64>,
    b: &Point2<f64>,
) -> Option<f64> {
    SegmentFrom::new(o, a, b).ray(d)
}

/// Where the ray meets the circle of centre `c` and radius `r` from outside (t ≥ 0).
pub fn ray_circle(o: &Point2<f64>, d: &Vector2<f64>, c: &Point2<f64>, r: f64) -> Option<f64> {
    CircleFrom::new(o, c, r).ray(d)
}

fn cross(u: &Vector2<f64>, v: &Vector2<f64>) -> f64 {
    u.x * v.y - u.y * v.x
}

/// A segment `a`–`b` seen from a ray origin `o`: what every ray from `o` shares, worked
/// out once (a scan casts many).
#[derive(Debug, Clone, Copy)]
pub struct SegmentFrom {
    e: Vector2<f64>,
    ao: Vector2<f64>,
    bo: Vector2<f64>,
    ao_e: f64,
}

impl SegmentFrom {
    pub fn new(o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> Self {
        let (e, ao) = (b - a, a - o);
        SegmentFrom {
            e,
            ao,
            bo: b - o,
            ao_e: cross(&ao, &e),
        }
    }

    /// Where the ray along `d` meets it (t ≥ 0), if it does.
    #[inline]
    pub fn ray(&self, d: &Vector2<f64>) -> Option<f64> {
        let denom = cross(d, &self.e);
        if denom == 0.0 {
            // Parallel: it meets the segment only along it, first at its nearer end.
            if cross(&self.ao, d) != 0.0 {
                return None;
            }
            let (ta, tb) = (self.ao.dot(d), self.bo.dot(d));
            return match (ta >= 0.0, tb >= 0.0) {
                (true, true) => Some(ta.min(tb)),
                (false, false) => None,
                _ => Some(0.0),
            };
        }
        let t = self.ao_e / denom;
        let u = cross(&self.ao, d) / denom;
        (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
    }
}

/// A circle seen from a ray origin, as [`SegmentFrom`].
#[derive(Debug, Clone, Copy)]
pub struct CircleFrom {
    oc: Vector2<f64>,
    cc: f64,
}

impl CircleFrom {
    pub fn new(o: &Point2<f64>, c: &Point2<f64>, r: f64) -> Self {
        let oc = o - c;
        CircleFrom {
            cc: oc.norm_squared() - r * r,
            oc,
        }
    }

    /// Where the ray along `d` meets it from outside (t ≥ 0), if it does.
    #[inline]
    pub fn ray(&self, d: &Vector2<f64>) -> Option<f64> {
        let b = d.dot(&self.oc);
        let cc = self.cc;
        if cc <= 0.0 {
            return Some(0.0);
        }
        let disc = b * b - cc;
        if disc < 0.0 || b > 0.0 {
            return None;
        }
        // The nearer root, in the form that loses no digits: cc / (−b + √disc).
        Some(cc / (-b + disc.sqrt()))
    }
}

/// Whether `a` and `b` overlap (touching counts as free).
pub fn overlap(a: &Shape, b: &Shape) -> bool {
    gap(a, b) < 0.0
}

fn point_segment(p: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Separating axes: whether the convex hulls of the two point sets intersect.
fn cores_intersect(a: &Shape, b: &Shape) -> bool {
    if a.pts.len() == 1 && b.pts.len() == 1 {
        return a.pts[0] == b.pts[0];
    }
    let proj = |s: &Shape, n: &Vector2<f64>| {
        s.pts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let d = p.coords.dot(n);
                (lo.min(d), hi.max(d))
            })
    };
    let apart = |n: Vector2<f64>| {
        if n.norm_squared() == 0.0 {
            return false;
        }
        let (alo, ahi) = proj(a, &n);
        let (blo, bhi) = proj(b, &n);
        ahi <= blo || bhi <= alo
    };
    for s in [a, b] {
        if s.pts.len() < 2 {
            continue;
        }
        // Each edge's normal, and a segment's own direction.
        if s.edges()
            .any(|(p, q)| apart(Vector2::new(p.y - q.y, q.x - p.x)))
        {
            return false;
        }
        if s.pts.len() == 2 && apart(s.pts[1] - s.pts[0]) {
            return false;
        }
    }
    true
}

/// Andrew's monotone chain: the hull counter-clockwise, without repeated or collinear
/// points (1 or 2 points for degenerate input).
fn convex_hull(pts: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let flat: Vec<[f64; 2]> = pts.iter().map(|p| [p.x, p.y]).collect();
    fleetsim_proto::geometry::convex_hull(&flat)
        .into_iter()
        .map(|[x, y]| Point2::new(x, y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point2<f64> {
        Point2::new(x, y)
    }

    #[test]
    fn gaps_are_distances() {
        let c = Shape::circle(p(0.0, 0.0), 0.5);
        let wall = Shape::segment(p(2.0, -1.0), p(2.0, 1.0));
        assert!((gap(&c, &wall) - 1.5).abs() < 1e-12);
        let c2 = Shape::circle(p(3.0, 0.0), 1.0);
        assert!((gap(&c, &c2) - 1.5).abs() < 1e-12);
        let sq = Shape::hull(&[p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)]);
        assert_eq!(sq.pts.len(), 4);
        assert!((gap(&sq, &wall) - 1.0).abs() < 1e-12);
        assert!((gap(&sq, &Shape::circle(p(3.0, 3.0), 0.5)) - (8f64.sqrt() - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn overlaps_are_found() {
        let sq = Shape::hull(&[p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)]);
        assert!(
            overlap(&sq, &Shape::segment(p(0.0, -5.0), p(0.0, 5.0))),
            "a wall through it"
        );
        assert!(
            overlap(&sq, &Shape::circle(p(0.0, 0.0), 0.1)),
            "a circle inside"
        );
        assert!(overlap(&sq, &Shape::circle(p(1.5, 0.0), 0.6)));
        assert!(
            !overlap(&sq, &Shape::circle(p(1.5, 0.0), 0.5)),
            "touching is free"
        );
        let a = Shape::segment(p(0.0, 0.0), p(2.0, 0.0));
        assert!(overlap(
            &Shape {
                radius: 0.1,
                ..a.clone()
            },
            &Shape::segment(p(1.0, 0.05), p(1.0, 3.0))
        ));
        assert!(
            overlap(&a, &Shape::segment(p(1.0, -1.0), p(1.0, 1.0))),
            "crossing walls"
        );
        assert!(!overlap(&a, &Shape::segment(p(3.0, -1.0), p(3.0, 1.0))));
        // Zero-width and collinear: touching along a line, free.
        assert!(!overlap(&a, &Shape::segment(p(1.0, 0.0), p(3.0, 0.0))));
    }
}
