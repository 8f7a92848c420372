//! Contact: robot footprints, a world's static obstacles in a uniform grid, and where each
//! robot's motion over a step first touches something.
//!
//! # Layout
//! - [`shape`]: convex shapes grown by a radius and the gap between two of them.
//! - this file: [`Static`] (the obstacles, built once), [`footprint`] and
//!   [`default_footprint`], and [`resolve`], the stop-at-first-contact pass of a step.
//!
//! # How a step's contacts are resolved ([`resolve`])
//! Every robot first takes its step freely (the world's ordinary step); the world hands
//! [`resolve`] only the robots its claims cannot clear (`world::contact`). Each one's motion over the
//! step is then the SE(2) geodesic from its start pose to its end pose, pose(s) =
//! start·exp(s·log(start⁻¹·end)) for s in [0, 1]: exactly the arc it drove when its inputs
//! were constant over the step (lecture 2.2.1's circular arc), and within the step's
//! second-order term otherwise. For each robot:
//! 1. against the static obstacles near its swept box: the path is sampled at spacings of
//!    half the footprint's thickness (nothing thinner is passed through), and the first
//!    overlapping sample is bisected down to [`TOLERANCE`] of travel, giving `s_static`;
//! 2. against every other robot whose swept box meets its own: the pair's common motion
//!    in time (at t in [0, 1] each robot at min(t, its fraction)) is checked the same way,
//!    so that two robots whose paths cross meet even where their ends are apart.
//!
//! Each robot advances to the smallest fraction any of its contacts allows. Stopping one
//! robot early can put it in another's way (a cascade), so pairs are checked again with the
//! robots' new fractions, round after round, each round computed from the last (never from a
//! half-updated one), until no pair meets. Fractions only ever shrink, and at fraction 0
//! every robot stands where it started, which overlapped nothing: the rounds end. The
//! result depends on no order and no thread count.

pub mod shape;

use crate::se2;
use fleetsim_proto::geometry::{Footprint, Obstacle};
use fleetsim_proto::{ErrorCode, ProtoError};
use nalgebra::{Isometry2, Point2, Vector2};
use shape::{overlap, Aabb, Shape};
use std::collections::HashMap;

/// A contact stops a robot within this much travel (m) of where it would touch.
pub const TOLERANCE: f64 = 5e-4;

/// Travel (m) below which a step did not move a robot ([`Mover::moves`]): far below
/// [`TOLERANCE`], far above the rounding of a pose.
pub const STILL: f64 = 1e-9;

/// Rounds of cascade resolution before every robot still overlapping is put back where
/// it started (never reached in the tests; a bound, not a setting).
const MAX_ROUNDS: usize = 64;

/// What a stopped robot touches.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Touch {
    /// Another robot, by its index among the movers.
    Robot(usize),
    /// An obstacle, by its index in [`Static::names`].
    Obstacle(u32),
}

/// A world's static obstacles: their primitives (walls as segments, discs, convex
/// boxes) in a uniform grid, built once.
#[derive(Debug, Clone)]
pub struct Static {
    /// The obstacles as given.
    obstacles: Vec<Obstacle>,
    prims: Vec<(Shape, u32)>,
    /// Each primitive's box.
    boxes: Vec<Aabb>,
    /// Solid outlines (polygons, boxes, discs): a robot may not be spawned inside one,
    /// and a lidar inside one reads 0.
    solids: Vec<(Vec<Point2<f64>>, f64, u32)>,
    /// Each solid's box.
    solid_boxes: Vec<Aabb>,
    /// The solids by their boxes' cells of [`COARSE`], those of at most
    /// [`SOLID_CELLS`] cells; the larger ones in `big_solids`.
    solid_cells: Cells,
    big_solids: Vec<u32>,
    names: Vec<String>,
    /// Indices into `names`, sorted by name.
    by_name: Vec<u32>,
    cell: f64,
    grid: Cells,
    /// The primitives again in cells of [`COARSE`]: a scan gathers those within its
    /// range from few cells.
    coarse: Cells,
    /// An occupancy grid, named `map` (the last name).
    map: Option<MapCells>,
}

/// The primitives by grid cell: a dense table over the primitives' box (cell (x, y) at
/// `(y − y0)·w + (x − x0)`, its primitives `items[start[i]..start[i + 1]]`), or, for a
/// box of more than [`DENSE_CELLS`] cells, a hash.
#[derive(Debug, Clone)]
enum Cells {
    Dense {
        x0: i64,
        y0: i64,
        w: i64,
        h: i64,
        start: Vec<u32>,
        items: Vec<u32>,
    },
    Hashed(HashMap<(i64, i64), Vec<u32>, CellHash>),
}

/// Most cells of a dense primitive table (16 M: 64 MiB of offsets).
const DENSE_CELLS: i64 = 1 << 24;

impl Cells {
    fn build(per: Vec<((i64, i64), u32)>) -> Cells {
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &((x, y), _) in &per {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        if per.is_empty() {
            return Cells::Hashed(HashMap::default());
        }
        let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
        if w.saturating_mul(h) > DENSE_CELLS {
            let mut map: HashMap<(i64, i64), Vec<u32>, CellHash> = HashMap::default();
            for (c, k) in per {
                map.entry(c).or_default().push(k);
            }
            return Cells::Hashed(map);
        }
        let index = |(x, y): (i64, i64)| ((y - y0) * w + (x - x0)) as usize;
        let mut count = vec![0u32; (w * h) as usize + 1];
        for &(c, _) in &per {
            count[index(c) + 1] += 1;
        }
        for i in 1..count.len() {
            count[i] += count[i - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; per.len()];
        for (c, k) in per {
            let i = index(c);
            items[fill[i] as usize] = k;
            fill[i] += 1;
        }
        Cells::Dense {
            x0,
            y0,
            w,
            h,
            start: count,
            items,
        }
    }

    /// Append the primitives of cell (x, y).
    fn of(&self, x: i64, y: i64, out: &mut Vec<u32>) {
        self.visit(x, y, |k| out.push(k));
    }

    /// Call `f` with each primitive of cell (x, y).
    #[inline]
    fn visit(&self, x: i64, y: i64, mut f: impl FnMut(u32)) {
        match self {
            Cells::Dense {
                x0,
                y0,
                w,
                h,
                start,
                items,
            } => {
                let (i, j) = (x - x0, y - y0);
                if i < 0 || j < 0 || i >= *w || j >= *h {
                    return;
                }
                let c = (j * w + i) as usize;
                items[start[c] as usize..start[c + 1] as usize]
                    .iter()
                    .for_each(|&k| f(k));
            }
            Cells::Hashed(map) => {
                if let Some(v) = map.get(&(x, y)) {
                    v.iter().for_each(|&k| f(k));
                }
            }
        }
    }
}

/// An occupancy grid's cells in its own frame.
#[derive(Debug, Clone)]
struct MapCells {
    /// `world_from_map`: the lower-left corner of cell (0, 0), x along the rows.
    origin: Isometry2<f64>,
    resolution: f64,
    width: i64,
    height: i64,
    occupied: Vec<bool>,
    /// Each cell's chamfer distance (weights 8 and 11 per cell step and diagonal) from
    /// the centre of the nearest occupied cell, saturating.
    dist: Vec<u16>,
    owner: u32,
    grid: fleetsim_proto::geometry::Grid,
}

/// The chamfer metric of [`MapCells::dist`] overstates a Euclidean distance by at most
/// √(1 + 0.375²) = 1.068.
const CHAMFER_OVER: f64 = 1.07;

/// Two-pass chamfer distance transform (weights 8 across, 11 diagonal) of a `w`×`h` grid.
fn chamfer(occupied: &[bool], w: usize, h: usize) -> Vec<u16> {
    let mut d: Vec<u16> = occupied
        .iter()
        .map(|&o| if o { 0 } else { u16::MAX })
        .collect();
    let at = |x: usize, y: usize| y * w + x;
    for y in 0..h {
        for x in 0..w {
            let mut v = d[at(x, y)];
            let mut take = |n: u16, add: u16| v = v.min(n.saturating_add(add));
            if x > 0 {
                take(d[at(x - 1, y)], 8);
            }
            if y > 0 {
                take(d[at(x, y - 1)], 8);
                if x > 0 {
                    take(d[at(x - 1, y - 1)], 11);
                }
                if x + 1 < w {
                    take(d[at(x + 1, y - 1)], 11);
                }
            }
            d[at(x, y)] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let mut v = d[at(x, y)];
            let mut take = |n: u16, add: u16| v = v.min(n.saturating_add(add));
            if x + 1 < w {
                take(d[at(x + 1, y)], 8);
            }
            if y + 1 < h {
                take(d[at(x, y + 1)], 8);
                if x + 1 < w {
                    take(d[at(x + 1, y + 1)], 11);
                }
                if x > 0 {
                    take(d[at(x - 1, y + 1)], 11);
                }
            }
            d[at(x, y)] = v;
        }
    }
    d
}

impl MapCells {
    /// A lower bound on the distance from `p` (world frame) to an occupied cell, at most
    /// `cap`.
    fn clearance(&self, p: &Point2<f64>, cap: f64) -> f64 {
        let q = self.origin.inverse_transform_point(p);
        let r = self.resolution;
        let (w, h) = (self.width as f64 * r, self.height as f64 * r);
        let outside = (-q.x)
            .max(q.x - w)
            .max(0.0)
            .hypot((-q.y).max(q.y - h).max(0.0));
        if outside > 0.0 {
            // Beyond the grid: as far as its edge, where a cell may be occupied.
            return outside.min(cap);
        }
        let i = ((q.x / r).floor() as i64).clamp(0, self.width - 1);
        let j = ((q.y / r).floor() as i64).clamp(0, self.height - 1);
        let d = self.dist[(j * self.width + i) as usize];
        if d == u16::MAX {
            return cap;
        }
        // From centre to centre, less half a diagonal at each end.
        (f64::from(d) / 8.0 * r / CHAMFER_OVER - std::f64::consts::SQRT_2 * r).min(cap)
    }

    /// Whether `shape` (world frame) overlaps an occupied cell.
    fn blocks(&self, shape: &Shape) -> bool {
        let local = shape.moved(&self.origin.inverse());
        let b = local.aabb();
        let r = self.resolution;
        let i0 = ((b.min.x / r).floor() as i64).max(0);
        let j0 = ((b.min.y / r).floor() as i64).max(0);
        let i1 = ((b.max.x / r).floor() as i64).min(self.width - 1);
        let j1 = ((b.max.y / r).floor() as i64).min(self.height - 1);
        for j in j0..=j1 {
            for i in i0..=i1 {
                if !self.occupied[(j * self.width + i) as usize] {
                    continue;
                }
                let (x, y) = (i as f64 * r, j as f64 * r);
                let cell = Shape::hull(&[
                    Point2::new(x, y),
                    Point2::new(x + r, y),
                    Point2::new(x + r, y + r),
                    Point2::new(x, y + r),
                ]);
                if overlap(&local, &cell) {
                    return true;
                }
            }
        }
        false
    }

    /// Where a ray (world frame) first enters an occupied cell within `max`. A ray that
    /// runs along a grid line meets the cells on both sides of it, as it meets a box's
    /// edge: touching counts.
    fn cast(&self, origin: &Point2<f64>, dir: &Vector2<f64>, max: f64) -> Option<f64> {
        let o = self.origin.inverse_transform_point(origin);
        let d = self.origin.inverse_transform_vector(dir);
        let r = self.resolution;
        // On a line to within rounding (a resolution such as 0.05 m is not exact).
        let on_line = |p: f64| ((p / r) - (p / r).round()).abs() < 1e-9;
        // Along a line, the walk would take the cells of one side only: both sides, each
        // from a start moved just across the line (by far less than a cell; the ray's
        // distances do not change, it is parallel to the line).
        let nudge = r * 1e-6;
        let sides = if d.y == 0.0 && on_line(o.y) {
            let y = (o.y / r).round() * r;
            Some([Point2::new(o.x, y - nudge), Point2::new(o.x, y + nudge)])
        } else if d.x == 0.0 && on_line(o.x) {
            let x = (o.x / r).round() * r;
            Some([Point2::new(x - nudge, o.y), Point2::new(x + nudge, o.y)])
        } else {
            None
        };
        match sides {
            None => self.cast_local(o, d, max),
            Some(starts) => starts
                .into_iter()
                .filter_map(|p| self.cast_local(p, d, max))
                .reduce(f64::min),
        }
    }

    /// [`MapCells::cast`] in the grid's frame, walking from the cell the ray's start lies in.
    fn cast_local(&self, o: Point2<f64>, d: Vector2<f64>, max: f64) -> Option<f64> {
        let r = self.resolution;
        let (w, h) = (self.width as f64 * r, self.height as f64 * r);
        // Where the ray is within the grid's box (slabs).
        let (mut t0, mut t1) = (0.0f64, max);
        for (p, v, hi) in [(o.x, d.x, w), (o.y, d.y, h)] {
            if v == 0.0 {
                if p < 0.0 || p >= hi {
                    return None;
                }
            } else {
                let (a, b) = ((0.0 - p) / v, (hi - p) / v);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 > t1 {
            return None;
        }
        // Walk from where it enters, a hair inside.
        let start = o + d * t0;
        let mut walk = Walk::new(&start, &d, r);
        let mut enter = t0;
        loop {
            let (i, j) = (walk.x, walk.y);
            if i >= 0 && j >= 0 && i < self.width && j < self.height {
                if self.occupied[(j * self.width + i) as usize] {
                    return Some(enter);
                }
            } else if enter > t0 {
                return None;
            }
            let exit = t0 + walk.exit();
            if exit > t1 {
                return None;
            }
            enter = exit;
            walk.advance();
        }
    }

    /// The grid's box in the world frame.
    fn aabb(&self) -> Aabb {
        let (w, h) = (
            self.width as f64 * self.resolution,
            self.height as f64 * self.resolution,
        );
        Shape::hull(&[
            self.origin * Point2::new(0.0, 0.0),
            self.origin * Point2::new(w, 0.0),
            self.origin * Point2::new(w, h),
            self.origin * Point2::new(0.0, h),
        ])
        .aabb()
    }
}

/// A ray's walk through square cells of side `cell` (Amanatides and Woo): the cell it is
/// in, and the distances along it (in units of its direction's length) at which it
/// crosses the next vertical and horizontal lines.
struct Walk {
    x: i64,
    y: i64,
    sx: i64,
    sy: i64,
    tx: f64,
    ty: f64,
    dtx: f64,
    dty: f64,
}

impl Walk {
    fn new(origin: &Point2<f64>, dir: &Vector2<f64>, cell: f64) -> Walk {
        let (x, y) = cell_of(*origin, cell);
        let axis = |p: f64, v: f64, c: i64| -> (i64, f64, f64) {
            if v > 0.0 {
                (1, ((c + 1) as f64 * cell - p) / v, cell / v)
            } else if v < 0.0 {
                (-1, (c as f64 * cell - p) / v, -cell / v)
            } else {
                (0, f64::INFINITY, f64::INFINITY)
            }
        };
        let (sx, tx, dtx) = axis(origin.x, dir.x, x);
        let (sy, ty, dty) = axis(origin.y, dir.y, y);
        Walk {
            x,
            y,
            sx,
            sy,
            tx,
            ty,
            dtx,
            dty,
        }
    }

    /// How far along the ray it leaves the current cell.
    fn exit(&self) -> f64 {
        self.tx.min(self.ty)
    }

    fn advance(&mut self) {
        if self.tx < self.ty {
            self.x += self.sx;
            self.tx += self.dtx;
        } else {
            self.y += self.sy;
            self.ty += self.dty;
        }
    }
}

/// Where the ray from `origin` along the unit vector `dir` first meets one of `prims`
/// (in `grid`, cells of side `cell`) no farther than `max`: the distance and the owner. The walk stops at the first cell that holds a hit
/// nearer than the cell's far side.
fn walk_cast(
    grid: &Cells,
    prims: &[(Shape, u32)],
    cell: f64,
    origin: &Point2<f64>,
    dir: &Vector2<f64>,
    max: f64,
) -> Option<(f64, u32)> {
    let mut best: Option<(f64, u32)> = None;
    let mut walk = Walk::new(origin, dir, cell);
    loop {
        grid.visit(walk.x, walk.y, |k| {
            let (prim, owner) = &prims[k as usize];
            if let Some(t) = shape::ray(prim, origin, dir) {
                if t <= max && best.is_none_or(|(b, _)| t < b) {
                    best = Some((t, *owner));
                }
            }
        });
        let exit = walk.exit();
        if best.is_some_and(|(b, _)| b <= exit) || exit > max {
            return best;
        }
        walk.advance();
    }
}

/// Shapes for casting rays at, each with an owner and a bounding circle, their centres
/// in a coarse grid: the robots' footprints as a lidar sees them, rebuilt for each round
/// of scans. A scan gathers the few within its range once ([`Bodies::near`]).
#[derive(Debug, Clone)]
pub struct Bodies {
    prims: Vec<(Shape, u32)>,
    /// Each shape's bounding circle: centre and radius.
    bounds: Vec<(Point2<f64>, f64)>,
    /// The largest bounding radius.
    widest: f64,
    grid: Cells,
}

impl Bodies {
    /// Side of the grid's cells (m).
    const CELL: f64 = 8.0;

    /// `prims` (world frame) by owner.
    pub fn new(prims: Vec<(Shape, u32)>) -> Bodies {
        let bounds: Vec<(Point2<f64>, f64)> = prims
            .iter()
            .map(|(s, _)| {
                let b = s.aabb();
                (
                    nalgebra::center(&b.min, &b.max),
                    0.5 * (b.max - b.min).norm(),
                )
            })
            .collect();
        let per = bounds
            .iter()
            .enumerate()
            .map(|(k, (c, _))| (cell_of(*c, Bodies::CELL), k as u32))
            .collect();
        Bodies {
            widest: bounds.iter().map(|b| b.1).fold(0.0, f64::max),
            grid: Cells::build(per),
            bounds,
            prims,
        }
    }

    /// The shapes that may lie within `radius` of `origin`, but those owned by `skip`
    /// (the sensor's own robot), into `out` (cleared first).
    pub fn near(&self, origin: &Point2<f64>, radius: f64, skip: u32, out: &mut Vec<u32>) {
        out.clear();
        if self.prims.is_empty() {
            return;
        }
        let r = radius + self.widest;
        let (x0, y0) = cell_of(Point2::new(origin.x - r, origin.y - r), Bodies::CELL);
        let (x1, y1) = cell_of(Point2::new(origin.x + r, origin.y + r), Bodies::CELL);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.grid.visit(x, y, |k| {
                    let (c, b) = self.bounds[k as usize];
                    if self.prims[k as usize].1 != skip && (c - origin).norm() <= radius + b {
                        out.push(k);
                    }
                });
            }
        }
        // The same order whatever the cells: the first of equal hits wins the same way.
        out.sort_unstable();
    }

    /// Shape `k` (an index [`Bodies::near`] gave).
    pub fn prim(&self, k: u32) -> &Shape {
        &self.prims[k as usize].0
    }
}

/// Side of the coarse cells a scan gathers primitives from (m).
const COARSE: f64 = 8.0;

/// Most [`COARSE`] cells a solid is listed under (256 m × 256 m); a larger one is
/// tested by its box at every lookup.
const SOLID_CELLS: i64 = 1024;

/// A fast hash for grid cells (Fx-style multiply-rotate; the keys are not adversarial:
/// they come from the world's own geometry).
#[derive(Debug, Clone, Copy, Default)]
pub struct CellHash;

impl std::hash::BuildHasher for CellHash {
    type Hasher = CellHasher;
    fn build_hasher(&self) -> CellHasher {
        CellHasher(0)
    }
}

#[derive(Debug, Clone, Copy)]
pub struct CellHasher(u64);

impl std::hash::Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(u64::from(v));
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

impl Static {
    /// The obstacles of a config, each checked ([`Obstacle::validate`]); an obstacle
    /// without an id is named `obstacle-<n>` (its place, from 0).
    pub fn new(
        obstacles: &[Obstacle],
        map: Option<&fleetsim_proto::geometry::Grid>,
    ) -> Result<Static, ProtoError> {
        fleetsim_proto::limits::count(
            "obstacles",
            obstacles.len(),
            fleetsim_proto::geometry::OBSTACLES,
        )?;
        let mut prims = Vec::new();
        let mut solids = Vec::new();
        let pt = |p: &[f64; 2]| Point2::new(p[0], p[1]);
        for (n, o) in obstacles.iter().enumerate() {
            o.validate().map_err(|e| e.at(format!("obstacle {n}")))?;
        }
        let names = fleetsim_proto::geometry::obstacle_names(obstacles, map.is_some())
            .map_err(|(n, e)| e.at(format!("obstacle {n}")))?;
        let mut by_name: Vec<u32> = (0..names.len() as u32).collect();
        by_name.sort_unstable_by(|&a, &b| names[a as usize].cmp(&names[b as usize]));
        for (n, o) in obstacles.iter().enumerate() {
            let owner = n as u32;
            match o {
                Obstacle::Segment { a, b, .. } => prims.push((Shape::segment(pt(a), pt(b)), owner)),
                Obstacle::Polyline { points, .. } => {
                    for w in points.windows(2) {
                        prims.push((Shape::segment(pt(&w[0]), pt(&w[1])), owner));
                    }
                }
                Obstacle::Polygon { points, .. } => {
                    let ring: Vec<Point2<f64>> = points.iter().map(pt).collect();
                    for i in 0..ring.len() {
                        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                        if a != b {
                            prims.push((Shape::segment(a, b), owner));
                        }
                    }
                    solids.push((ring, 0.0, owner));
                }
                Obstacle::Circle { center, radius, .. } => {
                    prims.push((Shape::circle(pt(center), *radius), owner));
                    solids.push((vec![pt(center)], *radius, owner));
                }
                Obstacle::Box {
                    center,
                    size,
                    heading,
                    ..
                } => {
                    let iso = Isometry2::new(Vector2::new(center[0], center[1]), *heading);
                    let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
                    let corners: Vec<Point2<f64>> = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                        .iter()
                        .map(|&(x, y)| iso * Point2::new(x, y))
                        .collect();
                    // A box's edges go in the grid (a long box stays cheap); its inside
                    // is a solid's (spawning, a lidar inside it).
                    for i in 0..4 {
                        prims.push((Shape::segment(corners[i], corners[(i + 1) % 4]), owner));
                    }
                    solids.push((corners, 0.0, owner));
                }
            }
        }
        let cell = 2.0;
        let per: Vec<((i64, i64), u32)> = prims
            .iter()
            .enumerate()
            .flat_map(|(k, (shape, _))| cells(shape, cell).into_iter().map(move |c| (c, k as u32)))
            .collect();
        let grid = Cells::build(per);
        let coarse = Cells::build(
            prims
                .iter()
                .enumerate()
                .flat_map(|(k, (shape, _))| {
                    cells(shape, COARSE).into_iter().map(move |c| (c, k as u32))
                })
                .collect(),
        );
        let solid_boxes: Vec<Aabb> = solids
            .iter()
            .map(|(ring, radius, _)| {
                let (lo, hi) = ring.iter().fold(
                    (
                        Point2::new(f64::INFINITY, f64::INFINITY),
                        Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
                    ),
                    |(lo, hi), p| (lo.inf(p), hi.sup(p)),
                );
                Aabb { min: lo, max: hi }.grown(*radius)
            })
            .collect();
        // A solid of many cells (a 1 km box has 15,625) is tested by its box alone.
        let (mut per, mut big_solids) = (Vec::new(), Vec::new());
        for (k, b) in solid_boxes.iter().enumerate() {
            let (x0, y0) = cell_of(b.min, COARSE);
            let (x1, y1) = cell_of(b.max, COARSE);
            if (x1 - x0 + 1).saturating_mul(y1 - y0 + 1) > SOLID_CELLS {
                big_solids.push(k as u32);
            } else {
                per.extend((x0..=x1).flat_map(|x| (y0..=y1).map(move |y| ((x, y), k as u32))));
            }
        }
        let solid_cells = Cells::build(per);
        let map = match map {
            Some(g) => {
                g.validate()?;
                Some(MapCells {
                    origin: Isometry2::new(Vector2::new(g.origin[0], g.origin[1]), g.origin[2]),
                    resolution: g.resolution,
                    width: i64::from(g.width),
                    height: i64::from(g.height),
                    dist: {
                        let occupied = g.cells();
                        chamfer(&occupied, g.width as usize, g.height as usize)
                    },
                    occupied: g.cells(),
                    owner: (names.len() - 1) as u32,
                    grid: g.clone(),
                })
            }
            None => None,
        };
        Ok(Static {
            map,
            obstacles: obstacles.to_vec(),
            boxes: prims.iter().map(|(p, _)| p.aabb()).collect(),
            prims,
            solids,
            solid_boxes,
            solid_cells,
            big_solids,
            names,
            by_name,
            cell,
            grid,
            coarse,
        })
    }

    /// Whether an obstacle (or the occupancy grid) goes by `name`.
    pub fn is_named(&self, name: &str) -> bool {
        self.by_name
            .binary_search_by(|&k| self.names[k as usize].as_str().cmp(name))
            .is_ok()
    }

    /// The obstacles as given, each named (`obstacle-<n>` where it had no id).
    pub fn obstacles(&self) -> Vec<Obstacle> {
        self.obstacles
            .iter()
            .zip(&self.names)
            .map(|(o, name)| {
                let mut o = o.clone();
                match &mut o {
                    Obstacle::Segment { id, .. }
                    | Obstacle::Polyline { id, .. }
                    | Obstacle::Polygon { id, .. }
                    | Obstacle::Circle { id, .. }
                    | Obstacle::Box { id, .. } => *id = Some(name.clone()),
                }
                o
            })
            .collect()
    }

    /// The obstacles' names, by owner index.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn is_empty(&self) -> bool {
        self.prims.is_empty() && self.map.is_none()
    }

    /// The occupancy grid, as given.
    pub fn map(&self) -> Option<&fleetsim_proto::geometry::Grid> {
        self.map.as_ref().map(|m| &m.grid)
    }

    /// The primitives whose cells meet `b`, each once, in index order.
    fn near(&self, b: &Aabb, out: &mut Vec<u32>) {
        out.clear();
        let b = b.grown(1e-9 * self.cell);
        let (x0, y0) = cell_of(b.min, self.cell);
        let (x1, y1) = cell_of(b.max, self.cell);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.grid.of(x, y, out);
            }
        }
        if out.len() > 1 {
            out.sort_unstable();
            out.dedup();
        }
    }

    /// The gap between `shape` (world frame; its reference point `at`, its reach
    /// `reach`) and the nearest obstacle, or `cap` if none is nearer. Near the occupancy
    /// grid it is a lower bound: the grid's clearance of `at` less the reach.
    pub fn gap(&self, shape: &Shape, at: &Point2<f64>, reach: f64, cap: f64) -> f64 {
        let mut d = cap;
        let sb = shape.aabb();
        let b = sb.grown(cap);
        let (x0, y0) = cell_of(b.min, self.cell);
        let (x1, y1) = cell_of(b.max, self.cell);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.grid.visit(x, y, |k| {
                    // Only a primitive whose box comes nearer than the best so far.
                    if self.boxes[k as usize].overlaps(&sb.grown(d)) {
                        d = d.min(shape::gap(shape, &self.prims[k as usize].0));
                    }
                });
            }
        }
        if let Some(m) = &self.map {
            d = d.min(m.clearance(at, d + reach) - reach);
        }
        d
    }

    /// Where the ray from `origin` along the unit vector `dir` first meets an obstacle no
    /// farther than `max`: the distance and the obstacle's index in [`Static::names`].
    /// The ray walks the grid cell by cell (Amanatides and Woo) and stops at the first
    /// cell that holds a hit nearer than the cell's far side; the occupancy grid is walked
    /// cell by cell the same way. A ray that starts inside an obstacle meets it at 0.
    pub fn cast(&self, origin: &Point2<f64>, dir: &Vector2<f64>, max: f64) -> Option<(f64, u32)> {
        // Inside a solid polygon or box, whose edges alone are primitives.
        let mut within: Option<u32> = None;
        self.solids_at(origin, |o| within = Some(within.map_or(o, |w| w.min(o))));
        if let Some(owner) = within {
            return Some((0.0, owner));
        }
        let mut best = walk_cast(&self.grid, &self.prims, self.cell, origin, dir, max);
        if let Some(m) = &self.map {
            if let Some(t) = m.cast(origin, dir, max) {
                if best.is_none_or(|(b, _)| t < b) {
                    best = Some((t, m.owner));
                }
            }
        }
        best
    }

    /// Call `f` with each primitive (walls, edges, discs; not the occupancy grid) whose
    /// box comes within `radius` of `origin`: the square of that box's distance, the
    /// primitive's index (below [`Static::prim_count`]) and shape. A primitive under
    /// several cells may come more than once.
    pub fn prims_within<'s>(
        &'s self,
        origin: &Point2<f64>,
        radius: f64,
        mut f: impl FnMut(f64, u32, &'s Shape),
    ) {
        let (x0, y0) = cell_of(Point2::new(origin.x - radius, origin.y - radius), COARSE);
        let (x1, y1) = cell_of(Point2::new(origin.x + radius, origin.y + radius), COARSE);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.coarse.visit(x, y, |k| {
                    let bk = &self.boxes[k as usize];
                    let dx = (bk.min.x - origin.x).max(origin.x - bk.max.x).max(0.0);
                    let dy = (bk.min.y - origin.y).max(origin.y - bk.max.y).max(0.0);
                    let d2 = dx * dx + dy * dy;
                    if d2 <= radius * radius {
                        f(d2, k, &self.prims[k as usize].0);
                    }
                });
            }
        }
    }

    /// Call `f` with the owner of each solid (polygon, box, disc) that `p` stands inside.
    fn solids_at(&self, p: &Point2<f64>, mut f: impl FnMut(u32)) {
        let mut test = |k: u32| {
            let b = &self.solid_boxes[k as usize];
            if p.x < b.min.x || p.x > b.max.x || p.y < b.min.y || p.y > b.max.y {
                return;
            }
            let (ring, radius, owner) = &self.solids[k as usize];
            let within = if ring.len() == 1 {
                (p - ring[0]).norm() < *radius
            } else {
                inside(p, ring)
            };
            if within {
                f(*owner);
            }
        };
        let (x, y) = cell_of(*p, COARSE);
        self.solid_cells.visit(x, y, &mut test);
        for &k in &self.big_solids {
            test(k);
        }
    }

    /// Whether `p` stands inside a solid obstacle (a polygon, a box or a disc).
    pub fn inside_solid(&self, p: &Point2<f64>) -> bool {
        let mut found = false;
        self.solids_at(p, |_| found = true);
        found
    }

    /// How many primitives there are.
    pub fn prim_count(&self) -> usize {
        self.prims.len()
    }

    /// Primitive `k`.
    pub fn prim(&self, k: u32) -> &Shape {
        &self.prims[k as usize].0
    }

    /// The occupancy grid's cast alone ([`Static::cast`] without the primitives).
    pub fn cast_map(&self, origin: &Point2<f64>, dir: &Vector2<f64>, max: f64) -> Option<f64> {
        self.map.as_ref().and_then(|m| m.cast(origin, dir, max))
    }

    /// The obstacles `shape` (in the world frame) overlaps or stands inside, by owner.
    pub fn touching(&self, shape: &Shape) -> Vec<u32> {
        let mut near = Vec::new();
        self.near(&shape.aabb(), &mut near);
        let mut out: Vec<u32> = near
            .iter()
            .filter(|&&k| overlap(shape, &self.prims[k as usize].0))
            .map(|&k| self.prims[k as usize].1)
            .collect();
        if let Some(m) = &self.map {
            if m.blocks(shape) {
                out.push(m.owner);
            }
        }
        let c = centroid(&shape.pts);
        self.solids_at(&c, |owner| out.push(owner));
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// One u64 per grid cell (both coordinates' low 32 bits).
fn cell_key(x: i64, y: i64) -> u64 {
    ((x as u32 as u64) << 32) | (y as u32 as u64)
}

fn cell_of(p: Point2<f64>, cell: f64) -> (i64, i64) {
    ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
}

/// The grid cells a primitive may touch: a segment's cells along it (a walk at a quarter
/// cell, each sample's cell and its 8 neighbours, so no clipped corner is missed), a
/// disc's by its box.
fn cells(shape: &Shape, cell: f64) -> Vec<(i64, i64)> {
    let mut out = Vec::new();
    if shape.pts.len() == 2 {
        // The cells the segment passes through (Amanatides and Woo's walk), and at each
        // crossing both cells beside it, so that a crossing exactly at a corner misses none.
        let (a, b) = (shape.pts[0], shape.pts[1]);
        let mut walk = Walk::new(&a, &(b - a), cell);
        let end = cell_of(b, cell);
        let limit = (end.0 - walk.x).abs() + (end.1 - walk.y).abs() + 2;
        for _ in 0..=limit {
            out.push((walk.x, walk.y));
            if (walk.x, walk.y) == end {
                break;
            }
            walk.advance();
            out.push((walk.x - walk.sx, walk.y));
            out.push((walk.x, walk.y - walk.sy));
        }
    } else {
        let b = shape.aabb();
        let (x0, y0) = cell_of(b.min, cell);
        let (x1, y1) = cell_of(b.max, cell);
        for x in x0..=x1 {
            for y in y0..=y1 {
                out.push((x, y));
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

fn centroid(pts: &[Point2<f64>]) -> Point2<f64> {
    let sum = pts.iter().fold(Vector2::zeros(), |s, p| s + p.coords);
    Point2::from(sum / pts.len() as f64)
}

/// Even-odd rule: whether `p` is inside the closed ring `ring`.
fn inside(p: &Point2<f64>, ring: &[Point2<f64>]) -> bool {
    let mut inside = false;
    let n = ring.len();
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

/// A footprint of a spec as a shape in the body frame.
pub fn footprint(f: &Footprint) -> Shape {
    let pt = |p: &[f64; 2]| Point2::new(p[0], p[1]);
    match f {
        Footprint::Circle { radius, offset } => Shape::circle(pt(offset), *radius),
        Footprint::Box {
            length,
            width,
            offset,
        } => {
            let (hx, hy) = (length / 2.0, width / 2.0);
            Shape::hull(
                &[(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                    .map(|(x, y)| Point2::new(offset[0] + x, offset[1] + y)),
            )
        }
        Footprint::Polygon { points } => Shape::hull(&points.iter().map(pt).collect::<Vec<_>>()),
    }
}

/// A drive's default footprint: its drawn body outline ([`crate::drive::DriveModel::body`])
/// as a convex polygon, or a disc where the outline is a round body (synchronous, omni3).
pub fn default_footprint(model: &crate::Model) -> Shape {
    let outline = model.body(&model.report()).outline;
    let pts: Vec<Point2<f64>> = outline.iter().map(|&(x, y)| Point2::new(x, y)).collect();
    if pts.len() > 8 {
        let r = pts.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        Shape::circle(Point2::origin(), r)
    } else {
        Shape::hull(&pts)
    }
}

/// One robot's step as [`resolve`] sees it.
#[derive(Debug, Clone)]
pub struct Mover<'a> {
    pub start: Isometry2<f64>,
    pub end: Isometry2<f64>,
    /// Its footprint, body frame.
    pub shape: &'a Shape,
    /// Its motion is given (another server's robot, as its frames show it): two given
    /// movers are not checked against each other.
    pub given: bool,
}

impl Mover<'_> {
    /// The step's motion as a body twist over unit time.
    fn twist(&self) -> fleetsim_proto::Twist {
        se2::log(&(self.start.inverse() * self.end))
    }

    fn at(&self, twist: fleetsim_proto::Twist, s: f64) -> Isometry2<f64> {
        if s >= 1.0 {
            self.end
        } else if s <= 0.0 {
            self.start
        } else {
            self.start * se2::exp(twist, s)
        }
    }

    /// Whether the step moved the robot at all: a point of its footprint travelled more
    /// than [`STILL`]. (A pose rounded again by a step that did not move it, an ulp or
    /// so, did not move it.)
    pub fn moves(&self) -> bool {
        self.start != self.end && self.travel(self.twist()) > STILL
    }

    /// How far any point of the footprint travels over the whole step (a bound).
    fn travel(&self, twist: fleetsim_proto::Twist) -> f64 {
        twist.vx.hypot(twist.vy) + twist.omega.abs() * self.shape.reach()
    }
}

/// Where one robot's step ended up: the fraction of the step it kept and what it touches.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    pub index: usize,
    /// In [0, 1): the fraction of its step's motion the robot keeps.
    pub fraction: f64,
    pub pose: Isometry2<f64>,
    pub touching: Vec<Touch>,
}

/// The box a footprint of `reach` sweeps moving from `start` to `end`, from the two
/// positions alone (no shape is moved for a robot that meets nothing): the reach around
/// both, and half the chord for the arc's bulge (|Δθ| < π over a step).
pub fn swept(start: &Isometry2<f64>, end: &Isometry2<f64>, reach: f64) -> Aabb {
    let (a, b) = (start.translation.vector, end.translation.vector);
    let chord = (b - a).norm();
    Aabb {
        min: Point2::new(a.x.min(b.x), a.y.min(b.y)),
        max: Point2::new(a.x.max(b.x), a.y.max(b.y)),
    }
    .grown(reach + 0.5 * chord)
}

/// The stop-at-first-contact pass (see the module documentation): the robots that must
/// stop short of their step's end, in index order. Robots that do not move still block.
pub fn resolve(movers: &[Mover], statics: Option<&Static>) -> Vec<Stop> {
    let n = movers.len();
    let swept: Vec<Aabb> = movers
        .iter()
        .map(|m| swept(&m.start, &m.end, m.shape.reach()))
        .collect();
    let mut frac = vec![1.0f64; n];
    // What each robot touches, each with the fraction at which the robot stands when it
    // does: only those at its final fraction are kept (one it would have touched later
    // in its step, had something else not stopped it first, is not touched).
    let mut touch: Vec<Vec<(Touch, f64)>> = vec![Vec::new(); n];
    // Each footprint's smallest width, once (the samples' spacing).
    let thick: Vec<f64> = movers.iter().map(|m| m.shape.thickness()).collect();
    // 1. Static obstacles, robot by robot (in parallel with feature `parallel`: each
    // robot's answer is its own, so the result is the same on any thread count).
    if let Some(st) = statics.filter(|s| !s.is_empty()) {
        let one = |k: usize, near: &mut Vec<u32>| -> Option<(f64, Vec<u32>)> {
            st.near(&swept[k], near);
            near.retain(|&p| st.boxes[p as usize].overlaps(&swept[k]));
            let map = st.map.as_ref().filter(|m| m.aabb().overlaps(&swept[k]));
            if near.is_empty() && map.is_none() {
                return None;
            }
            let m = &movers[k];
            let twist = m.twist();
            let near = &*near;
            let blocked = |s: f64| -> Vec<u32> {
                let shape = m.shape.moved(&m.at(twist, s));
                let mut v: Vec<u32> = near
                    .iter()
                    .filter(|&&p| overlap(&shape, &st.prims[p as usize].0))
                    .map(|&p| st.prims[p as usize].1)
                    .collect();
                if let Some(g) = map {
                    if g.blocks(&shape) {
                        v.push(g.owner);
                    }
                }
                v
            };
            // A robot that already overlaps something where it starts (an obstacle set
            // under it, another server's robot that drove into it) is not held by it.
            if !blocked(0.0).is_empty() {
                return None;
            }
            first_contact(m.travel(twist), thick[k], blocked)
        };
        let serial = || {
            let mut near = Vec::new();
            (0..n).map(|k| one(k, &mut near)).collect()
        };
        #[cfg(feature = "parallel")]
        let found: Vec<Option<(f64, Vec<u32>)>> = if n > 64 {
            use rayon::prelude::*;
            (0..n)
                .into_par_iter()
                .map_init(Vec::new, |near, k| one(k, near))
                .collect()
        } else {
            serial()
        };
        #[cfg(not(feature = "parallel"))]
        let found: Vec<Option<(f64, Vec<u32>)>> = serial();
        for (k, f) in found.into_iter().enumerate() {
            if let Some((s, owners)) = f {
                frac[k] = s;
                touch[k].extend(owners.into_iter().map(|o| (Touch::Obstacle(o), s)));
            }
        }
    }
    // 2. Pairs whose swept boxes meet: each box under the cells it covers, sorted by cell.
    let cell = swept
        .iter()
        .map(|b| (b.max.x - b.min.x).max(b.max.y - b.min.y))
        .fold(1.0f64, f64::max);
    let mut keyed: Vec<(u64, u32)> = Vec::with_capacity(n + n / 2);
    for (k, b) in swept.iter().enumerate() {
        let (x0, y0) = cell_of(b.min, cell);
        let (x1, y1) = cell_of(b.max, cell);
        for x in x0..=x1 {
            for y in y0..=y1 {
                keyed.push((cell_key(x, y), k as u32));
            }
        }
    }
    #[cfg(feature = "parallel")]
    if keyed.len() > 1 << 14 {
        rayon::slice::ParallelSliceMut::par_sort_unstable(&mut keyed[..]);
    } else {
        keyed.sort_unstable();
    }
    #[cfg(not(feature = "parallel"))]
    keyed.sort_unstable();
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    let mut a = 0;
    while a < keyed.len() {
        let mut b = a + 1;
        while b < keyed.len() && keyed[b].0 == keyed[a].0 {
            b += 1;
        }
        for i in a..b {
            for j in i + 1..b {
                let (k, l) = (keyed[i].1, keyed[j].1);
                let given = movers[k as usize].given && movers[l as usize].given;
                if !given && swept[k as usize].overlaps(&swept[l as usize]) {
                    pairs.push((k.min(l), k.max(l)));
                }
            }
        }
        a = b;
    }
    pairs.sort_unstable();
    pairs.dedup();
    // The steps' twists, for the robots of some pair (the others need none).
    let mut twists = vec![fleetsim_proto::Twist::new(0.0, 0.0, 0.0); n];
    for &(k, l) in &pairs {
        for i in [k as usize, l as usize] {
            twists[i] = movers[i].twist();
        }
    }
    // 3. Rounds: each from the fractions of the last, until no pair meets. A pair is
    // checked along its common motion in time: at t in [0, 1] each robot stands at
    // min(t, its fraction), so two robots that would pass through each other meet even
    // where their ends are apart. A pair found free at some fractions is not checked
    // again until one of them changes.
    let mut clear: Vec<Option<(f64, f64)>> = vec![None; pairs.len()];
    for round in 0.. {
        if pairs.is_empty() {
            break;
        }
        let mut next = frac.clone();
        let mut changed = false;
        for (p, &(k, l)) in pairs.iter().enumerate() {
            let (k, l) = (k as usize, l as usize);
            let (fk, fl) = (frac[k], frac[l]);
            if clear[p] == Some((fk, fl)) {
                continue;
            }
            let (mk, ml) = (&movers[k], &movers[l]);
            // Overlapping where both started (another server's robot, seen a step late,
            // came too near): a motion that takes them apart goes on, one that brings
            // them closer is held where it started.
            if overlap(&mk.shape.moved(&mk.start), &ml.shape.moved(&ml.start)) {
                let (pk, pl) = (mk.at(twists[k], fk), ml.at(twists[l], fl));
                let apart = |a: &Isometry2<f64>, b: &Isometry2<f64>| {
                    (a.translation.vector - b.translation.vector).norm()
                };
                if apart(&pk, &pl) < apart(&mk.start, &ml.start) {
                    changed |= next[k] > 0.0 || next[l] > 0.0;
                    next[k] = 0.0;
                    next[l] = 0.0;
                    touch[k].push((Touch::Robot(l), 0.0));
                    touch[l].push((Touch::Robot(k), 0.0));
                } else {
                    clear[p] = Some((fk, fl));
                }
                continue;
            }
            // Their motion up to the later one's fraction, t = u·f_max for u in [0, 1],
            // sampled at half the thinner footprint as against an obstacle: over u, each
            // robot moves at most its whole step's travel times f_max.
            let fmax = fk.max(fl);
            let travel = (mk.travel(twists[k]) + ml.travel(twists[l])) * fmax;
            let thin = thick[k].min(thick[l]);
            let hit = |u: f64| -> Vec<u32> {
                let t = u * fmax;
                let a = mk.shape.moved(&mk.at(twists[k], t.min(fk)));
                let b = ml.shape.moved(&ml.at(twists[l], t.min(fl)));
                if overlap(&a, &b) {
                    vec![0]
                } else {
                    Vec::new()
                }
            };
            let Some((u, _)) = first_contact(travel, thin, hit) else {
                clear[p] = Some((fk, fl));
                continue;
            };
            let c = u * fmax;
            changed = true;
            if round >= MAX_ROUNDS {
                touch[k].push((Touch::Robot(l), 0.0));
                touch[l].push((Touch::Robot(k), 0.0));
                next[k] = 0.0;
                next[l] = 0.0;
                continue;
            }
            touch[k].push((Touch::Robot(l), c.min(fk)));
            touch[l].push((Touch::Robot(k), c.min(fl)));
            // Both stop where they meet (one that stopped before then stays put).
            next[k] = next[k].min(c.min(fk));
            next[l] = next[l].min(c.min(fl));
        }
        frac = next;
        if !changed {
            break;
        }
    }
    (0..n)
        .filter(|&k| frac[k] < 1.0)
        .map(|k| {
            let mut t: Vec<Touch> = std::mem::take(&mut touch[k])
                .into_iter()
                .filter(|&(_, at)| at <= frac[k])
                .map(|(t, _)| t)
                .collect();
            t.sort();
            t.dedup();
            Stop {
                index: k,
                fraction: frac[k],
                pose: movers[k].at(movers[k].twist(), frac[k]),
                touching: t,
            }
        })
        .collect()
}

/// The first fraction at which `blocked` reports something over a motion of `travel`
/// (m, a bound) by a shape `thickness` across: samples every half thickness, then
/// bisection to [`TOLERANCE`]. Returns the last free fraction and what blocks just past
/// it, or `None` if the whole motion is free.
fn first_contact(
    travel: f64,
    thickness: f64,
    blocked: impl Fn(f64) -> Vec<u32>,
) -> Option<(f64, Vec<u32>)> {
    let samples = ((travel / (0.5 * thickness.max(TOLERANCE))).ceil() as usize).clamp(1, 1 << 16);
    let mut lo = 0.0;
    let mut hit = None;
    for j in 1..=samples {
        let s = j as f64 / samples as f64;
        let b = blocked(s);
        if !b.is_empty() {
            hit = Some((s, b));
            break;
        }
        lo = s;
    }
    let (mut hi, mut what) = hit?;
    while (hi - lo) * travel > TOLERANCE {
        let mid = 0.5 * (lo + hi);
        let b = blocked(mid);
        if b.is_empty() {
            lo = mid;
        } else {
            hi = mid;
            what = b;
        }
    }
    Some((lo, what))
}

/// Robots placed one after another, each checked against the obstacles and the robots
/// placed before it (a hash of their boxes): how spawns and layouts find free space.
#[derive(Debug)]
pub struct Placer<'a> {
    statics: Option<&'a Static>,
    placed: Vec<(Shape, String)>,
    hash: HashMap<(i64, i64), Vec<usize>, CellHash>,
    /// Placed shapes too large for the hash (more than [`PLACER_SPAN`] cells), checked
    /// against every new shape.
    big: Vec<usize>,
}

/// Most cells of [`Placer`]'s hash one shape is listed under; a larger one is kept apart
/// (a footprint may be up to 1 km across: a million cells).
const PLACER_SPAN: i64 = 256;

/// The cells of the hash a box covers, or `None` past [`PLACER_SPAN`].
fn placer_cells(b: &Aabb) -> Option<((i64, i64), (i64, i64))> {
    let (x0, y0) = cell_of(b.min, PLACER_CELL);
    let (x1, y1) = cell_of(b.max, PLACER_CELL);
    let n = (x1 - x0 + 1).saturating_mul(y1 - y0 + 1);
    (n <= PLACER_SPAN).then_some(((x0, y0), (x1, y1)))
}

/// The cell of [`Placer`]'s hash (m): about a robot's size, so that a dense fleet puts few
/// robots in a cell (each new robot is checked against those of the cells it covers).
const PLACER_CELL: f64 = 1.0;

impl<'a> Placer<'a> {
    pub fn new(statics: Option<&'a Static>) -> Placer<'a> {
        Placer {
            statics,
            placed: Vec::new(),
            hash: HashMap::default(),
            big: Vec::new(),
        }
    }

    /// What `shape` (world frame) would stand on: `obstacle "<id>"` or the name a placed
    /// robot was given; `None` when it is free.
    pub fn blocker(&self, shape: &Shape) -> Option<String> {
        if let Some(st) = self.statics {
            if let Some(&o) = st.touching(shape).first() {
                return Some(format!("obstacle {:?}", st.names()[o as usize]));
            }
        }
        let b = shape.aabb();
        let mut near: Vec<usize> = self.big.clone();
        match placer_cells(&b) {
            Some(((x0, y0), (x1, y1))) => {
                for x in x0..=x1 {
                    for y in y0..=y1 {
                        if let Some(v) = self.hash.get(&(x, y)) {
                            near.extend_from_slice(v);
                        }
                    }
                }
            }
            // A shape larger than the hash is worth: every placed one (rare).
            None => near.extend(0..self.placed.len()),
        }
        near.sort_unstable();
        near.dedup();
        near.iter()
            .find(|&&k| overlap(shape, &self.placed[k].0))
            .map(|&k| self.placed[k].1.clone())
    }

    /// Place `shape` (world frame) under `name`.
    pub fn put(&mut self, shape: Shape, name: String) {
        match placer_cells(&shape.aabb()) {
            Some(((x0, y0), (x1, y1))) => {
                for x in x0..=x1 {
                    for y in y0..=y1 {
                        self.hash.entry((x, y)).or_default().push(self.placed.len());
                    }
                }
            }
            None => self.big.push(self.placed.len()),
        }
        self.placed.push((shape, name));
    }
}

/// `occupied`: a robot would stand, at its pose, on `what` (the caller names the robot).
pub fn occupied(what: &str) -> ProtoError {
    ProtoError::new(ErrorCode::Occupied, format!("would stand on {what}"))
}
