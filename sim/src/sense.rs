//! Range sensors: a planar lidar's scan. The obstacles' primitives and other robots'
//! footprints within range are gathered once per scan and met nearest first, each
//! exactly ([`shape::ray`]) along the beams whose angles it spans where it could come
//! nearer than what the beam has met. The spec's noise is drawn from a seeded stream.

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

thread_local! {
    /// Which static primitives this thread's scan has met: the scan's number by
    /// primitive ([`scan_with`]).
    static MET: std::cell::RefCell<(u32, Vec<u32>)> = const { std::cell::RefCell::new((0, Vec::new())) };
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
    // What the beams may meet: every primitive and footprint within range, with the
    // square of its box's distance, a hair under: rounding must never put a shape's box
    // beyond a hit on it.
    let mut shapes: Vec<(f64, &Shape)> = Vec::with_capacity(256);
    if let Some(st) = statics {
        // Each primitive once, though it lies under several cells: marked with this
        // scan's number in the thread's table.
        MET.with_borrow_mut(|(scan, met)| {
            *scan = scan.wrapping_add(1);
            if *scan == 0 || met.len() < st.prim_count() {
                met.clear();
                met.resize(st.prim_count(), 0);
                *scan = 1;
            }
            st.prims_within(&origin, spec.range_max, |d2, k, s| {
                let m = &mut met[k as usize];
                if *m != *scan {
                    *m = *scan;
                    shapes.push((d2 * (1.0 - 1e-9), s));
                }
            });
        });
    }
    if let Some((b, own)) = bodies {
        let mut near = Vec::new();
        b.near(&origin, spec.range_max, own, &mut near);
        shapes.extend(near.iter().map(|&k| {
            let s = b.prim(k);
            (box_distance2(s, &origin), s)
        }));
    }
    // Nearest first (by box), so that a beam skips a shape farther than what it has
    // met. Any order of equal distances gives the same ranges: a beam takes the least of
    // its shapes' exact hits and skips only shapes that cannot beat it. (The squares are
    // never negative, so their bits sort as they do.)
    shapes.sort_unstable_by_key(|p| p.0.to_bits());
    let (reach, shapes): (Vec<f64>, Vec<&Shape>) = shapes.into_iter().unzip();
    // A sensor inside something meets it at 0 along every beam: a footprint, a disc,
    // a solid polygon or box (whose edges alone are primitives).
    let inside = statics.is_some_and(|st| st.inside_solid(&origin))
        || shapes
            .iter()
            .zip(&reach)
            .any(|(s, r)| *r <= 0.0 && s.distance(&origin) <= 0.0);
    let dirs: Vec<Vector2<f64>> = beams.dirs.iter().map(|d| sensor.rotation * d).collect();
    // Each beam's nearest hit so far. Shape by shape, nearest first: each casts only
    // along the beams whose angles it spans, and only where it could come nearer than
    // what the beam has met (its box is nearer).
    let mut best = vec![if inside { 0.0 } else { f64::INFINITY }; n];
    if !inside {
        let windows = Windows::new(sensor.rotation.angle() + first, step, n, spec.fov >= TAU);
        for (j, shape) in shapes.iter().enumerate() {
            let r2 = reach[j];
            let mut seen = None;
            for (a, b) in windows.of(shape, &origin) {
                for k in a..=b {
                    let limit = best[k].min(spec.range_max);
                    if r2 > limit * limit {
                        continue;
                    }
                    let seen = seen.get_or_insert_with(|| Seen::new(shape, &origin));
                    if let Some(t) = seen.ray(&dirs[k]) {
                        if t <= spec.range_max {
                            best[k] = best[k].min(t);
                        }
                    }
                }
            }
        }
    }
    let mut noise = Noise { rng: Rng(seed) };
    best.iter()
        .zip(&dirs)
        .map(|(&hit, dir)| {
            let mut range = hit;
            if !inside {
                if let Some(t) = statics.and_then(|st| st.cast_map(&origin, dir, spec.range_max)) {
                    range = range.min(t);
                }
            }
            // Inside something every beam meets it at 0, exactly: no noise, no dropout.
            if inside {
                exact(spec, 0.0)
            } else {
                measure(spec, range, &mut noise)
            }
        })
        .collect()
}

/// The beams of a scan a shape may meet, by the angles it spans: beam k looks at world
/// angle `zero + k·step`; `full`: the beams go round the circle.
struct Windows {
    zero: f64,
    step: f64,
    n: usize,
    full: bool,
    /// Beams added on each side: rounding, and the span's angle error.
    pad: i64,
}

impl Windows {
    fn new(zero: f64, step: f64, n: usize, full: bool) -> Windows {
        let pad = if step > 0.0 {
            1 + (ANGLE_ERR / step).ceil().min(n as f64) as i64
        } else {
            1
        };
        Windows {
            zero,
            step,
            n,
            full,
            pad,
        }
    }

    /// The runs of beams (first, last; at most two, within 0..n) that `shape` spans,
    /// seen from `origin`, each beam in at most one.
    fn of(&self, shape: &Shape, origin: &Point2<f64>) -> impl Iterator<Item = (usize, usize)> {
        let (n, step, pad) = (self.n as i64, self.step, self.pad);
        // The pad covers the rounding of a product in place of a quotient.
        let per_beam = 1.0 / step;
        let all = [Some((0, self.n - 1)), None];
        let (lo, width) = span(shape, origin);
        if n == 1 || step <= 0.0 || width >= TAU {
            return all.into_iter().flatten();
        }
        let rel = wrap_turn(lo - self.zero);
        let window = |rel: f64| {
            (
                floor_i64(rel * per_beam) - pad,
                floor_i64((rel + width) * per_beam) + pad,
            )
        };
        let (k0, k1) = window(rel);
        let runs = if self.full {
            if k1 - k0 + 1 >= n {
                return all.into_iter().flatten();
            }
            // Round the circle: the window as at most two runs of beams in 0..n.
            let k = k0.rem_euclid(n);
            let end = k + (k1 - k0);
            [Some((k, end.min(n - 1))), (end >= n).then(|| (0, end - n))]
        } else {
            let clip = |(a, b): (i64, i64)| {
                let (a, b) = (a.max(0), b.min(n - 1));
                (a <= b).then_some((a, b))
            };
            [clip((k0, k1)), clip(window(rel - TAU))]
        };
        runs.map(|r| r.map(|(a, b)| (a as usize, b as usize)))
            .into_iter()
            .flatten()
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

/// A shape as a scan's origin sees it, with what every beam shares worked out once:
/// walls, discs, and footprints (a convex polygon grown by a radius) as the segments and
/// discs [`shape::ray_outside`] would meet them.
enum Seen {
    Segment(shape::SegmentFrom),
    Circle(shape::CircleFrom),
    Parts(Box<[shape::SegmentFrom]>, Box<[shape::CircleFrom]>),
}

impl Seen {
    fn new(s: &Shape, origin: &Point2<f64>) -> Self {
        match (s.pts.as_slice(), s.radius > 0.0) {
            ([a, b], false) => Seen::Segment(shape::SegmentFrom::new(origin, a, b)),
            ([c], true) => Seen::Circle(shape::CircleFrom::new(origin, c, s.radius)),
            _ => {
                let (segments, discs) = shape::ray_parts(s, origin);
                Seen::Parts(segments.into(), discs.into())
            }
        }
    }

    /// The same as [`shape::ray_outside`] from the scan's origin.
    #[inline]
    fn ray(&self, dir: &Vector2<f64>) -> Option<f64> {
        match self {
            Seen::Segment(s) => s.ray(dir),
            Seen::Circle(c) => c.ray(dir),
            Seen::Parts(segments, discs) => shape::first_hit(segments, discs, dir),
        }
    }
}

/// `x.floor()` as an integer, saturating (as `as` does) far out; a cast and a compare
/// instead of a call where the target has no rounding instruction.
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// `x` in [0, 2π) (up to rounding), without a division's remainder: for window
/// placement, which the pad makes tolerant of an ulp.
fn wrap_turn(x: f64) -> f64 {
    let r = x - TAU * floor_i64(x * (1.0 / TAU)) as f64;
    if (0.0..TAU).contains(&r) {
        r
    } else {
        0.0
    }
}

/// The largest error of [`fast_atan2`] (rad); a test checks it against `f64::atan2`.
const ANGLE_ERR: f64 = 2e-3;

/// `y.atan2(x)` within [`ANGLE_ERR`], up to a whole turn: a cubic for the arctangent on
/// [0, 1] and the octant's symmetries. A beam window only needs the angle to about a
/// beam, and is widened by the error ([`Windows::new`]).
fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::FRAC_PI_2;
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 || !hi.is_finite() {
        return y.atan2(x);
    }
    let a = lo / hi;
    // atan a ≈ π/4·a − a(a − 1)(0.2447 + 0.0663a) on [0, 1].
    let mut r = std::f64::consts::FRAC_PI_4 * a - a * (a - 1.0) * (0.2447 + 0.0663 * a);
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// The angles under which `shape` is seen from `origin` (outside it), each within
/// [`ANGLE_ERR`]: the lowest and the width (≥ 2π: all round). A bare segment spans the
/// arc between its ends; anything else its bounding circle's.
fn span(shape: &Shape, origin: &Point2<f64>) -> (f64, f64) {
    let angle = |p: &Point2<f64>| fast_atan2(p.y - origin.y, p.x - origin.x);
    if shape.pts.len() == 2 && shape.radius == 0.0 {
        let (a, b) = (angle(&shape.pts[0]), angle(&shape.pts[1]));
        // The arc of less than π between the ends (the segment misses the origin).
        // a, b in [−π, π]: one turn added or taken brings b − a into (−π, π].
        let mut d = b - a;
        if d > PI {
            d -= TAU;
        } else if d <= -PI {
            d += TAU;
        }
        if d.abs() > PI - 4.0 * ANGLE_ERR {
            // Nearly through the origin: which arc is the short one is not sure.
            return (0.0, TAU);
        }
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

/// A scan's noise stream.
struct Noise {
    rng: Rng,
}

/// A true range as the lidar reports it: noise, dropout, then the limits.
/// `noise` draws each beam's error (a ziggurat normal) and then its dropout draw, whatever
/// the ranges, so that no beam's range shifts another's noise.
fn measure(spec: &LidarSpec, truth: f64, noise: &mut Noise) -> f32 {
    let mut r = truth;
    if let Some(n) = &spec.noise {
        let e = noise.rng.normal_zig();
        let u = noise.rng.uniform();
        if r.is_finite() {
            // A distance: never below 0.
            r = (r + n.std * e).max(0.0);
        }
        if u <= n.dropout {
            return f32::INFINITY;
        }
    }
    exact(spec, r)
}

/// A range as the lidar reports it, without noise: the limits.
fn exact(spec: &LidarSpec, r: f64) -> f32 {
    if r > spec.range_max {
        f32::INFINITY
    } else if r < spec.range_min {
        f32::NEG_INFINITY
    } else {
        r as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_arctangent_is_within_its_bound_all_round() {
        let mut worst: f64 = 0.0;
        let mut rng = Rng(7);
        for k in 0..200_000 {
            // Every direction, at scales from 1e-6 to 1e6 m, and the axes themselves.
            let a = TAU * rng.uniform() - PI;
            let r = 10f64.powf(12.0 * rng.uniform() - 6.0);
            let (y, x) = match k % 50 {
                0 => (0.0, r),
                1 => (r, 0.0),
                2 => (0.0, -r),
                3 => (-r, 0.0),
                _ => (r * a.sin(), r * a.cos()),
            };
            let exact = y.atan2(x);
            let err = (fast_atan2(y, x) - exact + PI).rem_euclid(TAU) - PI;
            worst = worst.max(err.abs());
        }
        eprintln!("fast_atan2: worst error {worst:e} rad (bound {ANGLE_ERR:e})");
        assert!(worst <= ANGLE_ERR, "worst error {worst:e} rad");
        assert!(worst > 0.0);
    }
}
