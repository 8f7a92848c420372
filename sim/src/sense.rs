//! Range sensors: a planar lidar's scan. The obstacles' primitives and other robots'
//! footprints within range are gathered once per scan and sorted into the beams whose
//! angles they span; each beam then meets only its own few, exactly ([`shape::ray`]).
//! The spec's noise is drawn from a seeded stream.

use crate::collide::shape::{self, Shape};
use crate::collide::{Bodies, Static};
use crate::rng::Rng;
use fleetsim_proto::sensor::LidarSpec;
use nalgebra::{Isometry2, Point2, Vector2};
use std::f64::consts::{PI, TAU};

/// One scan of `spec` mounted on a robot at `world_from_robot`, as LaserScan ranges
/// (REP 117): the distance along each beam to the first obstacle or footprint in
/// `bodies` (world frame; those owned by the given number, the robot's own, are not
/// seen), +∞ where nothing is within `range_max` or the return dropped out, −∞ where
/// the first thing is nearer than `range_min`. A beam's range is the same as casting it
/// alone ([`Static::cast`], [`shape::ray`] on each body). Noise (a normal error per
/// return, then dropout) comes from a stream seeded by `seed`: the same seed gives the
/// same scan, bit for bit.
pub fn scan(
    spec: &LidarSpec,
    world_from_robot: &Isometry2<f64>,
    statics: Option<&Static>,
    bodies: Option<(&Bodies, u32)>,
    seed: u64,
) -> Vec<f32> {
    scan_with(
        &Beams::new(spec),
        spec,
        world_from_robot,
        statics,
        bodies,
        seed,
    )
}

/// A lidar's beam directions in its own frame, worked out once per spec.
#[derive(Debug, Clone, PartialEq)]
pub struct Beams {
    dirs: Vec<Vector2<f64>>,
}

impl Beams {
    pub fn new(spec: &LidarSpec) -> Beams {
        let (first, step) = spec.angles();
        Beams {
            dirs: (0..spec.beams)
                .map(|k| {
                    let a = first + f64::from(k) * step;
                    Vector2::new(a.cos(), a.sin())
                })
                .collect(),
        }
    }
}

/// [`scan`] with the spec's [`Beams`] at hand.
pub fn scan_with(
    beams: &Beams,
    spec: &LidarSpec,
    world_from_robot: &Isometry2<f64>,
    statics: Option<&Static>,
    bodies: Option<(&Bodies, u32)>,
    seed: u64,
) -> Vec<f32> {
    let mount = Isometry2::new(Vector2::new(spec.pose[0], spec.pose[1]), spec.pose[2]);
    let sensor = world_from_robot * mount;
    let origin = Point2::from(sensor.translation.vector);
    let (first, step) = spec.angles();
    let n = spec.beams as usize;
    // What the beams may meet: every primitive and footprint within range.
    let mut near = Vec::new();
    let mut shapes: Vec<&Shape> = Vec::new();
    if let Some(st) = statics {
        st.prims_near(&origin, spec.range_max, &mut near);
        shapes.extend(near.iter().map(|&k| st.prim(k)));
    }
    if let Some((b, own)) = bodies {
        b.near(&origin, spec.range_max, own, &mut near);
        shapes.extend(near.iter().map(|&k| b.prim(k)));
    }
    // Nearest first (by box), so that each beam's list is too and a beam stops at the
    // first shape farther than what it has met.
    let mut shapes: Vec<(f64, &Shape)> = shapes
        .into_iter()
        .map(|s| (box_distance2(s, &origin), s))
        .collect();
    shapes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (reach, shapes): (Vec<f64>, Vec<&Shape>) = shapes.into_iter().unzip();
    let seen: Vec<Seen> = shapes.iter().map(|s| Seen::new(s, &origin)).collect();
    // A sensor inside something meets it at 0 along every beam.
    let inside = shapes
        .iter()
        .zip(&reach)
        .any(|(s, r)| *r <= 0.0 && s.distance(&origin) <= 0.0);
    let bins = if inside {
        Bins::default()
    } else {
        Bins::new(
            &shapes,
            &origin,
            sensor.rotation.angle() + first,
            step,
            n,
            spec.fov >= TAU,
        )
    };
    let mut noise = Noise {
        rng: Rng(seed),
        spare: None,
    };
    (0..n)
        .map(|k| {
            let dir = sensor.rotation * beams.dirs[k];
            let mut range = f64::INFINITY;
            if inside {
                range = 0.0;
            } else {
                for &j in bins.of(k) {
                    let limit = range.min(spec.range_max);
                    if reach[j as usize] > limit * limit {
                        break;
                    }
                    if let Some(t) = seen[j as usize].ray(&origin, &dir) {
                        if t <= spec.range_max {
                            range = range.min(t);
                        }
                    }
                }
                if let Some(t) = statics.and_then(|st| st.cast_map(&origin, &dir, spec.range_max)) {
                    range = range.min(t);
                }
            }
            measure(spec, range, &mut noise)
        })
        .collect()
}

/// The shapes each beam may meet, by beam (`items[start[k]..start[k + 1]]`).
#[derive(Debug, Default)]
struct Bins {
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Bins {
    /// Sort `shapes` into the `n` beams whose angles they span, seen from `origin`: beam
    /// k looks at world angle `zero + k·step`; `full`: the beams go round the circle.
    fn new(
        shapes: &[&Shape],
        origin: &Point2<f64>,
        zero: f64,
        step: f64,
        n: usize,
        full: bool,
    ) -> Bins {
        // Each shape's beams as index windows (at most two: a window past 2π comes round).
        let mut windows: Vec<(u32, i64, i64)> = Vec::with_capacity(shapes.len());
        for (j, s) in shapes.iter().enumerate() {
            let (lo, width) = span(s, origin);
            if n == 1 || step <= 0.0 || width >= TAU {
                windows.push((j as u32, 0, n as i64 - 1));
                continue;
            }
            let rel = (lo - zero).rem_euclid(TAU);
            // One beam more on each side: rounding never loses a beam that grazes it.
            let window = |rel: f64| {
                (
                    (rel / step).floor() as i64 - 1,
                    ((rel + width) / step).floor() as i64 + 1,
                )
            };
            let (k0, k1) = window(rel);
            if full {
                if k1 - k0 + 1 >= n as i64 {
                    windows.push((j as u32, 0, n as i64 - 1));
                } else {
                    windows.push((j as u32, k0, k1));
                }
            } else {
                for (a, b) in [(k0, k1), window(rel - TAU)] {
                    let (a, b) = (a.max(0), b.min(n as i64 - 1));
                    if a <= b {
                        windows.push((j as u32, a, b));
                    }
                }
            }
        }
        let beam = |k: i64| k.rem_euclid(n as i64) as usize;
        let mut start = vec![0u32; n + 1];
        for &(_, a, b) in &windows {
            for k in a..=b {
                start[beam(k) + 1] += 1;
            }
        }
        for k in 0..n {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; start[n] as usize];
        for &(j, a, b) in &windows {
            for k in a..=b {
                let at = &mut fill[beam(k)];
                items[*at as usize] = j;
                *at += 1;
            }
        }
        Bins { start, items }
    }

    fn of(&self, k: usize) -> &[u32] {
        match (self.start.get(k), self.start.get(k + 1)) {
            (Some(&a), Some(&b)) => &self.items[a as usize..b as usize],
            _ => &[],
        }
    }
}

/// The square of how far `origin` is from `shape`'s box: no point of the shape is nearer.
fn box_distance2(shape: &Shape, origin: &Point2<f64>) -> f64 {
    let b = shape.aabb();
    let dx = (b.min.x - origin.x).max(origin.x - b.max.x).max(0.0);
    let dy = (b.min.y - origin.y).max(origin.y - b.max.y).max(0.0);
    // A hair under: rounding must never put a shape's box beyond a hit on it.
    (dx * dx + dy * dy) * (1.0 - 1e-9)
}

/// A shape as a scan's origin sees it: walls and discs with what every beam shares
/// worked out once ([`shape::ray_outside`] for anything else).
enum Seen<'a> {
    Segment(shape::SegmentFrom),
    Circle(shape::CircleFrom),
    Other(&'a Shape),
}

impl<'a> Seen<'a> {
    fn new(s: &'a Shape, origin: &Point2<f64>) -> Self {
        match (s.pts.as_slice(), s.radius > 0.0) {
            ([a, b], false) => Seen::Segment(shape::SegmentFrom::new(origin, a, b)),
            ([c], true) => Seen::Circle(shape::CircleFrom::new(origin, c, s.radius)),
            _ => Seen::Other(s),
        }
    }

    /// The same as [`shape::ray_outside`] from the scan's origin.
    #[inline]
    fn ray(&self, origin: &Point2<f64>, dir: &Vector2<f64>) -> Option<f64> {
        match self {
            Seen::Segment(s) => s.ray(dir),
            Seen::Circle(c) => c.ray(dir),
            Seen::Other(s) => shape::ray_outside(s, origin, dir),
        }
    }
}

/// The angles under which `shape` is seen from `origin` (outside it): the lowest and the
/// width (≥ 2π: all round). A bare segment spans the arc between its ends; anything
/// else its bounding circle's.
fn span(shape: &Shape, origin: &Point2<f64>) -> (f64, f64) {
    let angle = |p: &Point2<f64>| (p.y - origin.y).atan2(p.x - origin.x);
    if shape.pts.len() == 2 && shape.radius == 0.0 {
        let (a, b) = (angle(&shape.pts[0]), angle(&shape.pts[1]));
        // The arc of less than π between the ends (the segment misses the origin).
        let d = (b - a + PI).rem_euclid(TAU) - PI;
        return if d >= 0.0 { (a, d) } else { (b, -d) };
    }
    let bx = shape.aabb();
    let c = nalgebra::center(&bx.min, &bx.max);
    let r = 0.5 * (bx.max - bx.min).norm();
    let d = (c - origin).norm();
    if d <= r {
        return (0.0, TAU);
    }
    let half = (r / d).asin();
    (angle(&c) - half, 2.0 * half)
}

/// A scan's noise stream, and the second normal of the last pair.
struct Noise {
    rng: Rng,
    spare: Option<f64>,
}

/// A true range as the lidar reports it: noise, dropout, then the limits.
/// `noise` draws the beams' errors: beams 2k and 2k + 1 take the two normals of one
/// Box–Muller pair, and every beam its own dropout draw, so that no beam's result shifts
/// another's.
fn measure(spec: &LidarSpec, truth: f64, noise: &mut Noise) -> f32 {
    let mut r = truth;
    if let Some(n) = &spec.noise {
        let e = match noise.spare.take() {
            Some(e) => e,
            None => {
                let (a, b) = noise.rng.normal_pair();
                noise.spare = Some(b);
                a
            }
        };
        let u = noise.rng.uniform();
        if r.is_finite() {
            r += n.std * e;
        }
        if u <= n.dropout {
            return f32::INFINITY;
        }
    }
    if r > spec.range_max {
        f32::INFINITY
    } else if r < spec.range_min {
        f32::NEG_INFINITY
    } else {
        r as f32
    }
}
