//! The discs robots claim between contact checks, in a uniform grid by centre.
//!
//! A robot's claim is a disc that holds its footprint wherever the robot may go until
//! its guard's budget is spent ([`super::store::Guard`]). Claims of robots with a budget
//! are disjoint from each other and from every obstacle, so that such a robot needs no
//! contact check at all: only a robot that breaches its budget, and the robots whose
//! claims its step reaches, are checked ([`super::contact`]).

use crate::collide::{shape::Aabb, CellHash};
use nalgebra::{Isometry2, Point2};
use std::collections::HashMap;

/// The grid's cell (m).
const CELL: f64 = 8.0;

/// Indices by the grid cell of a point: claims by their centre, or other servers'
/// robots by their position.
#[derive(Debug, Clone, Default)]
pub(super) struct CenterGrid {
    cells: HashMap<(i64, i64), Vec<u32>, CellHash>,
}

fn cell_of(p: &Point2<f64>) -> (i64, i64) {
    ((p.x / CELL).floor() as i64, (p.y / CELL).floor() as i64)
}

impl CenterGrid {
    pub fn clear(&mut self) {
        self.cells.clear();
    }

    pub fn insert(&mut self, k: u32, p: &Point2<f64>) {
        self.cells.entry(cell_of(p)).or_default().push(k);
    }

    /// Call `f` with every index whose point may lie in `b` (all that do, and some of
    /// the neighbouring cells').
    pub fn visit(&self, b: &Aabb, mut f: impl FnMut(u32)) {
        let (x0, y0) = cell_of(&b.min);
        let (x1, y1) = cell_of(&b.max);
        for x in x0..=x1 {
            for y in y0..=y1 {
                if let Some(v) = self.cells.get(&(x, y)) {
                    v.iter().for_each(|&k| f(k));
                }
            }
        }
    }
}

/// One robot's claim: its footprint where it claimed, grown by its budget.
#[derive(Debug, Clone, Copy)]
pub(super) struct Claim {
    /// `world_from_robot` where it claimed.
    pub pose: Isometry2<f64>,
    /// The footprint's reach (m from its reference point).
    pub reach: f64,
    /// How far (m) any point of the footprint may yet move: the claim's growth.
    pub budget: f64,
}

impl Claim {
    pub fn center(&self) -> Point2<f64> {
        Point2::from(self.pose.translation.vector)
    }
}

/// Cell, slot, pose and reach of a robot claiming in this step.
type FreshItem = ((i64, i64), u32, Isometry2<f64>, f64);

/// The robots claiming in one step, at their new poses, by grid cell: sorted, and
/// queried beside the grid (their old claims there no longer count).
#[derive(Debug, Default)]
pub(super) struct Fresh {
    items: Vec<FreshItem>,
    /// The largest reach among them.
    reach: f64,
}

impl Fresh {
    pub fn new(items: Vec<(u32, Isometry2<f64>, f64)>) -> Fresh {
        let reach = items.iter().map(|i| i.2).fold(0.0, f64::max);
        let mut items: Vec<FreshItem> = items
            .into_iter()
            .map(|(slot, pose, r)| {
                (
                    cell_of(&Point2::from(pose.translation.vector)),
                    slot,
                    pose,
                    r,
                )
            })
            .collect();
        items.sort_by_key(|i| (i.0, i.1));
        Fresh { items, reach }
    }

    /// Call `f` with (slot, pose, reach) of every robot that may stand within `by` of
    /// box `b`.
    pub fn near(&self, b: &Aabb, by: f64, mut f: impl FnMut(u32, &Isometry2<f64>, f64)) {
        let b = b.grown(by + self.reach);
        let (x0, y0) = cell_of(&b.min);
        let (x1, y1) = cell_of(&b.max);
        for x in x0..=x1 {
            let from = self.items.partition_point(|i| i.0 < (x, y0));
            for i in &self.items[from..] {
                if i.0 > (x, y1) {
                    break;
                }
                f(i.1, &i.2, i.3);
            }
        }
    }
}

/// A claim as a grid cell lists it: its pose, and its lengths rounded up (which only
/// ever makes a claim look larger), in 48 bytes.
#[derive(Debug, Clone, Copy)]
pub(super) struct Brief {
    pub slot: u32,
    pub reach: f32,
    pub budget: f32,
    pub pose: Isometry2<f64>,
}

impl Brief {
    pub fn center(&self) -> Point2<f64> {
        Point2::from(self.pose.translation.vector)
    }

    /// The radius of a disc about the centre that holds the claim.
    pub fn radius(&self) -> f64 {
        f64::from(self.reach) + f64::from(self.budget)
    }
}

/// `v` (≥ 0) as an f32 no smaller than it.
pub(super) fn up(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) < v {
        // The next f32 up (f is finite and ≥ 0 here).
        f32::from_bits(f.to_bits() + 1)
    } else {
        f
    }
}

/// Slack (m) on a cell's edges for the rounding of `cell_of`: far more than an ulp of
/// any coordinate a world accepts.
const EDGE: f64 = 1e-6;

/// The claims listed under one grid cell, and a bound on their radii.
#[derive(Debug, Clone, Default)]
struct Cell {
    briefs: Vec<Brief>,
    /// No claim listed here since the cell was made has a larger radius.
    big: f64,
}

/// Every robot's claim, by handle slot, and each again in brief under the grid cell of
/// its centre.
#[derive(Debug, Clone, Default)]
pub(super) struct Claims {
    /// The cell each robot's claim is listed under.
    by_slot: Vec<Option<(i64, i64)>>,
    cells: HashMap<(i64, i64), Cell, CellHash>,
    /// No listed claim's radius exceeds this.
    pub big: f64,
}

impl Claims {
    pub fn clear(&mut self) {
        self.by_slot.clear();
        self.cells.clear();
        self.big = 0.0;
    }

    fn unlist(&mut self, slot: u32, c: (i64, i64)) {
        if let Some(cell) = self.cells.get_mut(&c) {
            let v = &mut cell.briefs;
            if let Some(at) = v.iter().position(|b| b.slot == slot) {
                v.swap_remove(at);
            }
            if v.is_empty() {
                self.cells.remove(&c);
            }
        }
    }

    /// Set robot `slot`'s claim.
    pub fn set(&mut self, slot: u32, claim: Claim) {
        let at = slot as usize;
        if self.by_slot.len() <= at {
            self.by_slot.resize(at + 1, None);
        }
        let cell = cell_of(&claim.center());
        let brief = Brief {
            slot,
            reach: up(claim.reach),
            budget: up(claim.budget),
            pose: claim.pose,
        };
        let radius = brief.radius();
        self.big = self.big.max(radius);
        let old = self.by_slot[at].replace(cell);
        if old == Some(cell) {
            if let Some(c) = self.cells.get_mut(&cell) {
                if let Some(e) = c.briefs.iter_mut().find(|b| b.slot == slot) {
                    *e = brief;
                    c.big = c.big.max(radius);
                    return;
                }
            }
        }
        if let Some(old) = old {
            self.unlist(slot, old);
        }
        let c = self.cells.entry(cell).or_default();
        c.briefs.push(brief);
        c.big = c.big.max(radius);
    }

    pub fn remove(&mut self, slot: u32) {
        if let Some(c) = self.by_slot.get_mut(slot as usize).and_then(Option::take) {
            self.unlist(slot, c);
        }
    }

    /// Call `f` with every claim that may come within `by` of box `b`: those of the
    /// cells within reach of the largest claim, except a cell whose own claims, by its
    /// bound on their radii, cannot reach (its claims' briefs are then not read).
    pub fn near(&self, b: &Aabb, by: f64, mut f: impl FnMut(&Brief)) {
        let b = b.grown(by);
        let wide = b.grown(self.big);
        let (x0, y0) = cell_of(&wide.min);
        let (x1, y1) = cell_of(&wide.max);
        for x in x0..=x1 {
            for y in y0..=y1 {
                let Some(c) = self.cells.get(&(x, y)) else {
                    continue;
                };
                let cell = Aabb {
                    min: Point2::new(x as f64 * CELL, y as f64 * CELL),
                    max: Point2::new((x + 1) as f64 * CELL, (y + 1) as f64 * CELL),
                };
                // (A centre rounds into its cell from up to an ulp outside it.)
                if cell.grown(c.big + EDGE).overlaps(&b) {
                    c.briefs.iter().for_each(&mut f);
                }
            }
        }
    }
}

/// Whether a disc meets a box.
pub(super) fn disc_meets(center: &Point2<f64>, radius: f64, b: &Aabb) -> bool {
    let dx = (b.min.x - center.x).max(center.x - b.max.x).max(0.0);
    let dy = (b.min.y - center.y).max(center.y - b.max.y).max(0.0);
    dx * dx + dy * dy <= radius * radius
}
