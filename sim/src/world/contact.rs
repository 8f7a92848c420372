//! A world's contact: its obstacles, its setting, each robot's footprint, override and
//! stall, and the step that stops robots at first contact ([`crate::collide`]).
//!
//! # Which robots a step checks
//! Each robot taking part claims a disc around itself ([`super::claims`]) that meets no
//! obstacle and no other robot's claim, and gets a budget: how far its reference point
//! may travel before its footprint could leave the disc (the disc's radius less the
//! footprint's reach). The step itself spends each robot's budget by the chord it moved
//! ([`super::store::Guard`]); a robot whose budget holds cannot have touched anything. The
//! contact pass then looks only at the robots that breached their budget and the robots
//! whose claims their swept boxes meet: [`collide::resolve`] stops those at first
//! contact, and each of them claims a fresh disc where it ended. A robot too near
//! something to claim room beyond its footprint (a stalled one, say) gets a budget of 0:
//! it may stand still unchecked, and any motion is checked.
//!
//! A change the claims cannot follow (obstacles, the setting, a reset) makes every robot
//! claim afresh at the next step; a spawned robot, or another server's robot seen
//! somewhere new, makes the robots whose claims it meets claim afresh.

use super::claims::{disc_meets, CenterGrid, Claim, Claims, Fresh};
use super::{store::Clock, World};
use crate::collide::{self, shape::Shape, Mover, Static, Touch};
use fleetsim_proto::geometry::{Collisions, Footprint, Obstacle};
use fleetsim_proto::{ProtoError, RobotSpec};
use nalgebra::{Isometry2, Point2};
use std::collections::HashMap;
use std::sync::Arc;

/// A claim's radius exceeds its robot's footprint reach by at most this (m).
const CLAIM_SLACK: f64 = 1.0;

/// Fewer robots than this are checked on the calling thread (a pool costs more).
#[cfg(feature = "parallel")]
const PARALLEL_FROM: usize = 128;

/// Kept off a claim's budget for the rounding of the distances it was made from (m).
const CLAIM_MARGIN: f64 = 1e-6;

/// One robot's contact data, by handle slot: kept only for a robot whose spec gave a
/// footprint or a setting, or while it is stalled (a robot costs nothing here
/// otherwise).
#[derive(Debug, Clone, Default)]
pub(super) struct RobotContact {
    /// The spec's footprint, if it gave one (its shape is in [`Contact::shapes`]).
    pub footprint: Option<Footprint>,
    pub collisions: Option<Collisions>,
    /// What it touches while stalled (names); empty when it is not.
    pub stalled: Vec<String>,
}

impl RobotContact {
    fn is_empty(&self) -> bool {
        self.footprint.is_none() && self.collisions.is_none() && self.stalled.is_empty()
    }
}

/// The world's contact state.
#[derive(Debug, Clone, Default)]
pub(super) struct Contact {
    pub statics: Option<Arc<Static>>,
    /// The world's setting; `None`: `stop` when the world has obstacles, else `off`.
    pub mode: Option<Collisions>,
    pub robots: HashMap<u32, RobotContact, collide::CellHash>,
    /// Robots whose spec says `collisions = "stop"`.
    pub stop_overrides: usize,
    /// Robots whose spec gives `collisions` at all.
    overrides: usize,
    /// Each robot's footprint by slot (shared: one per footprint or drive spec).
    pub shapes: Vec<Option<Arc<Shape>>>,
    /// Each footprint's reach, by slot.
    reaches: Vec<f64>,
    /// The default footprints made last, by drive spec (the last one used first; at
    /// most [`DEFAULTS_KEPT`]).
    defaults: Vec<(fleetsim_proto::DriveSpec, Arc<Shape>)>,
    /// Robots of other servers: id, pose and footprint; they block, and do not move
    /// within a step ([`World::set_foreign`]).
    pub foreign: Vec<(String, Isometry2<f64>, Arc<Shape>)>,
    /// New contacts since the last [`World::take_contacts`]: robot slot, what it newly
    /// touches and the sim time of the step that made the contact (at most
    /// [`NEWS_KEPT`]; the rest are counted in `news_dropped`).
    pub news: Vec<(u32, Vec<String>, f64)>,
    pub news_dropped: u64,
    /// The robots' claims, while the stores keep guards.
    claims: Claims,
    guards: bool,
    /// Every robot must claim afresh at the next step.
    dirty: bool,
    /// Discs (centre, radius) that a claim met must be claimed afresh at the next step.
    pending: Vec<(Point2<f64>, f64)>,
    /// The robots a step checks are marked with its number, by slot.
    mark: Vec<u32>,
    generation: u32,
    /// The other servers' robots by position, and their largest reach.
    foreign_grid: CenterGrid,
    foreign_reach: f64,
    /// Where each other server's robot stood before its latest frame moved it (by its
    /// place in `foreign`), for the next step only: that step takes the move as the
    /// robot's motion, so that a robot a frame carries past or into one of this world's
    /// is met on the way ([`FOREIGN_JUMP`] at most); and the longest such move.
    foreign_from: Vec<Option<Isometry2<f64>>>,
    foreign_jump: f64,
}

/// The longest move of another server's robot from one frame to its next that the next
/// step takes as its motion (m); a longer one (a reset, a respawn) is a jump.
pub const FOREIGN_JUMP: f64 = 10.0;

/// The disc (centre, radius) that holds a footprint of reach `reach` wherever it stands
/// on the segment from `a` to `b`.
fn path_disc(a: &Isometry2<f64>, b: &Isometry2<f64>, reach: f64) -> (Point2<f64>, f64) {
    let (p, q) = (a.translation.vector, b.translation.vector);
    (Point2::from((p + q) / 2.0), (q - p).norm() / 2.0 + reach)
}

/// What a [`Contact::room`] query knows of this step: the robots claiming in it, and
/// where any robot stands now with the budget it has left.
struct ThisStep<'a> {
    fresh: &'a Fresh,
    now: &'a (dyn Fn(u32) -> Option<(Isometry2<f64>, f64)> + Sync),
}

/// What a [`Contact::room`] query reuses from one robot to the next.
#[derive(Debug)]
struct Scratch {
    /// Bound, slot, pose, and budget (< 0: claiming now) of each claim that may limit.
    candidates: Vec<(f64, u32, Isometry2<f64>, f64)>,
    /// A footprint moved to its pose.
    shape: Shape,
}

impl Default for Scratch {
    fn default() -> Self {
        Scratch {
            candidates: Vec::new(),
            shape: Shape::circle(Point2::origin(), 0.0),
        }
    }
}

/// Default footprints kept for reuse (a world of many differing drive specs makes each
/// robot its own).
const DEFAULTS_KEPT: usize = 16;

/// A robot's new contact ([`World::take_contacts`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NewContact {
    /// The robot's id.
    pub robot: String,
    /// What it newly touches: robot and obstacle ids.
    pub touching: Vec<String>,
    /// The sim time of the step that stopped it there (its end).
    pub time: f64,
}

/// New contacts kept between two [`World::take_contacts`].
pub const NEWS_KEPT: usize = 4096;

impl Contact {
    /// The world's effective setting.
    pub fn mode(&self) -> Collisions {
        Collisions::of_world(
            self.mode,
            self.statics.as_ref().is_some_and(|s| !s.is_empty()),
        )
    }

    /// Whether a robot with this override takes part in contact.
    pub fn takes_part(&self, over: Option<Collisions>) -> bool {
        Collisions::takes_part(over, self.mode())
    }

    /// Whether any robot can touch anything (a step must be checked).
    pub fn active(&self) -> bool {
        self.mode() == Collisions::Stop || self.stop_overrides > 0
    }

    /// A robot's setting, by slot.
    pub fn over(&self, slot: u32) -> Option<Collisions> {
        if self.overrides == 0 {
            return None;
        }
        self.robots.get(&slot).and_then(|r| r.collisions)
    }

    /// Record a spawned robot's footprint and overrides.
    pub fn spawned(&mut self, slot: u32, spec: &RobotSpec, model: &crate::Model) {
        let shape = match &spec.footprint {
            Some(f) => Arc::new(collide::footprint(f)),
            None => match self.defaults.iter().position(|(d, _)| *d == spec.drive) {
                Some(k) => {
                    // A fleet's robots come together: keep the last one used first.
                    self.defaults.swap(0, k);
                    self.defaults[0].1.clone()
                }
                None => {
                    let shape = Arc::new(collide::default_footprint(model));
                    self.defaults.truncate(DEFAULTS_KEPT - 1);
                    self.defaults.push((spec.drive, shape.clone()));
                    let last = self.defaults.len() - 1;
                    self.defaults.swap(0, last);
                    shape
                }
            },
        };
        let at = slot as usize;
        if self.shapes.len() <= at {
            self.shapes.resize(at + 1, None);
            self.reaches.resize(at + 1, 0.0);
        }
        self.reaches[at] = shape.reach();
        // Robots whose claims it stands in must look again.
        if self.guards {
            let p = spec.pose.to_isometry().translation.vector;
            self.pending.push((Point2::from(p), shape.reach()));
        }
        self.shapes[at] = Some(shape);
        if spec.collisions == Some(Collisions::Stop) {
            self.stop_overrides += 1;
        }
        if spec.collisions.is_some() {
            self.overrides += 1;
        }
        let rc = RobotContact {
            footprint: spec.footprint.clone(),
            collisions: spec.collisions,
            stalled: Vec::new(),
        };
        if !rc.is_empty() {
            self.robots.insert(slot, rc);
        }
    }

    /// Forget a despawned robot.
    pub fn despawned(&mut self, slot: u32) {
        self.claims.remove(slot);
        if let Some(s) = self.shapes.get_mut(slot as usize) {
            *s = None;
        }
        if let Some(rc) = self.robots.remove(&slot) {
            if rc.collisions == Some(Collisions::Stop) {
                self.stop_overrides -= 1;
            }
            if rc.collisions.is_some() {
                self.overrides -= 1;
            }
        }
    }

    /// Set a robot's stall (empty: free), dropping entries that hold nothing.
    fn set_stalled(&mut self, slot: u32, names: Vec<String>) {
        let rc = self.robots.entry(slot).or_default();
        rc.stalled = names;
        if rc.is_empty() {
            self.robots.remove(&slot);
        }
    }

    fn stalled(&self, slot: u32) -> &[String] {
        self.robots.get(&slot).map_or(&[], |r| r.stalled.as_slice())
    }

    /// Every robot claims afresh at the next step (a change the claims cannot follow).
    pub fn invalidate(&mut self) {
        self.dirty = true;
    }

    /// Robot `slot`'s footprint reach (m from its reference point).
    fn reach(&self, slot: u32) -> f64 {
        self.reaches.get(slot as usize).copied().unwrap_or(0.0)
    }

    /// Robot `slot`'s footprint, body frame.
    fn shape(&self, slot: u32) -> Option<&Shape> {
        self.shapes.get(slot as usize).and_then(Option::as_deref)
    }

    /// The largest budget robot `slot` may claim with footprint `shape` (world frame) at
    /// `p`, its reach `reach`: at most [`CLAIM_SLACK`]; no more than the distance of its
    /// bounding disc from another server's robot's; against every other claim, no more
    /// than the gap between the footprints less that claim's budget; and against each
    /// robot claiming in this same step (`fresh`, at its new pose), half the gap.
    ///
    /// The candidates are taken nearest first (by the bound their bounding discs give),
    /// so that the first exact gaps leave the rest out.
    fn room(
        &self,
        slot: u32,
        p: &Point2<f64>,
        shape: &Shape,
        reach: f64,
        step: &ThisStep,
        scratch: &mut Scratch,
    ) -> f64 {
        let (fresh, now) = (step.fresh, step.now);
        let mut b = CLAIM_SLACK;
        let at = collide::shape::Aabb { min: *p, max: *p };
        self.foreign_grid
            .visit(&at.grown(reach + b + self.foreign_reach), |k| {
                let (_, pose, other) = &self.foreign[k as usize];
                let d = (pose.translation.vector - p.coords).norm();
                b = b.min(d - reach - other.reach());
            });
        let gen = self.generation;
        let cand = &mut scratch.candidates;
        cand.clear();
        self.claims.near(&at, reach + b, |c| {
            // The footprints are at least this far apart: only a nearer claim can limit.
            let apart = (c.center() - p).norm() - reach - f64::from(c.reach);
            let bound = apart - f64::from(c.budget);
            // A robot claiming now (marked) is in `fresh`.
            if bound < b && c.slot != slot && self.mark.get(c.slot as usize) != Some(&gen) {
                cand.push((bound, c.slot, c.pose, f64::from(c.budget)));
            }
        });
        fresh.near(&at, reach + b, |k, pose, r| {
            let apart = (pose.translation.vector - p.coords).norm() - reach - r;
            if 0.5 * apart < b && k != slot {
                // Half the gap: a budget of −1 marks it.
                cand.push((0.5 * apart, k, *pose, -1.0));
            }
        });
        cand.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
        for &(bound, k, pose, budget) in cand.iter() {
            if bound >= b {
                break;
            }
            let Some(other) = self.shape(k) else {
                continue;
            };
            // A claim shrinks as its robot spends its budget: its footprint now, grown by
            // what is left, lies inside it (no point of the footprint moved farther than
            // was spent).
            let (pose, budget) = match now(k) {
                Some((pose, left)) if budget >= 0.0 && (0.0..=budget).contains(&left) => {
                    (pose, left)
                }
                _ => (pose, budget),
            };
            other.moved_into(&pose, &mut scratch.shape);
            let gap = collide::shape::gap(shape, &scratch.shape);
            b = b.min(if budget < 0.0 {
                0.5 * gap
            } else {
                gap - budget
            });
        }
        b
    }

    /// Mark robot `slot` as checked this step; `false` if it already was.
    fn mark(&mut self, slot: u32) -> bool {
        let at = slot as usize;
        if self.mark.len() <= at {
            self.mark.resize(at + 1, 0);
        }
        let fresh = self.mark[at] != self.generation;
        self.mark[at] = self.generation;
        fresh
    }
}

impl World {
    /// Give the world its static obstacles (replacing any). Robots already standing in
    /// one are left where they are.
    pub fn set_obstacles(&mut self, obstacles: &[Obstacle]) -> Result<(), ProtoError> {
        self.set_geometry(obstacles, None)
    }

    /// Give the world its static obstacles and occupancy grid (replacing any).
    pub fn set_geometry(
        &mut self,
        obstacles: &[Obstacle],
        map: Option<&fleetsim_proto::geometry::Grid>,
    ) -> Result<(), ProtoError> {
        self.contact.statics = Some(Arc::new(Static::new(obstacles, map)?));
        self.contact.invalidate();
        Ok(())
    }

    /// The world's obstacles, as built.
    pub fn statics(&self) -> Option<&Static> {
        self.contact.statics.as_deref()
    }

    /// The world's contact setting; `None`: `stop` when it has obstacles, else `off`.
    pub fn set_collisions(&mut self, mode: Option<Collisions>) {
        self.contact.mode = mode;
        self.contact.invalidate();
    }

    /// Robots of other servers as obstacles for the next steps (a server takes them
    /// from their frames): each blocks this world's robots where it stands, and the next
    /// step takes a robot's move since its last frame (up to [`FOREIGN_JUMP`]) as its
    /// motion over that step, so that a frame that carries it past or into one of this
    /// world's robots still makes them meet.
    pub fn set_foreign(&mut self, robots: Vec<(String, Isometry2<f64>, Arc<Shape>)>) {
        let c = &mut self.contact;
        // Where each stood before: a move no step has taken yet (two frames between
        // steps) starts where the first began.
        let before: HashMap<&str, Isometry2<f64>> = c
            .foreign
            .iter()
            .enumerate()
            .map(|(k, (id, p, _))| {
                let from = c.foreign_from.get(k).copied().flatten();
                (id.as_str(), from.unwrap_or(*p))
            })
            .collect();
        let from: Vec<Option<Isometry2<f64>>> = robots
            .iter()
            .map(|(id, pose, _)| {
                before.get(id.as_str()).copied().filter(|p| {
                    p != pose
                        && (p.translation.vector - pose.translation.vector).norm() <= FOREIGN_JUMP
                })
            })
            .collect();
        // A robot seen somewhere new (or first seen) may stand in a claim: anywhere on
        // its way there.
        for (k, (id, pose, shape)) in robots.iter().enumerate() {
            let same = c
                .foreign
                .get(k)
                .is_some_and(|(i, p, s)| i == id && p == pose && Arc::ptr_eq(s, shape));
            if !same && c.guards {
                c.pending.push(path_disc(
                    from[k].as_ref().unwrap_or(pose),
                    pose,
                    shape.reach(),
                ));
            }
        }
        c.foreign_jump = robots
            .iter()
            .zip(&from)
            .filter_map(|((_, pose, _), f)| {
                f.map(|f| (f.translation.vector - pose.translation.vector).norm())
            })
            .fold(0.0, f64::max);
        c.foreign_from = from;
        c.foreign_grid.clear();
        c.foreign_reach = 0.0;
        for (k, (_, pose, shape)) in robots.iter().enumerate() {
            c.foreign_grid
                .insert(k as u32, &Point2::from(pose.translation.vector));
            c.foreign_reach = c.foreign_reach.max(shape.reach());
        }
        c.foreign = robots;
    }

    /// Whether steps are checked for contact (the world's setting is `stop`, or some
    /// robot's is).
    pub fn contact_on(&self) -> bool {
        self.contact.active()
    }

    /// The effective contact setting.
    pub fn collisions(&self) -> Collisions {
        self.contact.mode()
    }

    /// The footprint a spec gets: its own, or its drive's default.
    pub fn shape_of(spec: &RobotSpec, model: &crate::Model) -> Shape {
        spec.footprint
            .as_ref()
            .map_or_else(|| collide::default_footprint(model), collide::footprint)
    }

    /// `occupied` if a batch's robot, at its pose, would overlap an obstacle, a robot of
    /// the world or an earlier robot of the batch (robots that take part in contact),
    /// named as [`World::check`] names a spec.
    pub(super) fn check_free(
        &self,
        specs: &[RobotSpec],
        models: &[crate::Model],
        places: &[usize],
    ) -> Result<(), ProtoError> {
        let c = &self.contact;
        // Contact off, and no new robot turns it on for itself.
        if !c.active() && !specs.iter().any(|s| c.takes_part(s.collisions)) {
            return Ok(());
        }
        // Everyone standing (other servers' robots too, where they were last seen), then
        // each new robot as it is placed.
        let mut placer = collide::Placer::new(c.statics.as_deref());
        for (id, pose, shape) in &c.foreign {
            placer.put(shape.moved(pose), format!("robot {id:?}"));
        }
        for (s, i) in self.each() {
            let slot = self.ids.slot(self.stores[s].id_at(i));
            if c.takes_part(c.over(slot)) {
                let shape = self.shape_at(s, i, slot).moved(self.stores[s].pose(i));
                placer.put(shape, format!("robot {:?}", self.id_of(s, i)));
            }
        }
        for (k, (spec, model)) in specs.iter().zip(models).enumerate() {
            if !c.takes_part(spec.collisions) {
                continue;
            }
            let shape = Self::shape_of(spec, model).moved(&spec.pose.to_isometry());
            if let Some(what) = placer.blocker(&shape) {
                return Err(collide::occupied(&what).at(super::spec_name(places, k, &spec.id)));
            }
            placer.put(shape, format!("robot {:?}", spec.id));
        }
        Ok(())
    }

    /// Robot (store, dense)'s footprint, body frame: its spec's, or its drive's default.
    fn shape_at(&self, s: usize, i: usize, slot: u32) -> Arc<Shape> {
        match self
            .contact
            .shapes
            .get(slot as usize)
            .and_then(Option::as_ref)
        {
            Some(shape) => shape.clone(),
            None => Arc::new(collide::default_footprint(
                &self.stores[s].robot(i, self.clock()).model,
            )),
        }
    }

    /// Ready the guards for a contact step: on (all breached) if they were off; every
    /// guard breached after a change the claims cannot follow; the guards of robots whose
    /// claims a new robot meets, breached.
    fn arm(&mut self) {
        let c = &mut self.contact;
        if !c.guards {
            self.stores.iter_mut().for_each(|st| st.set_guarded(true));
            c.guards = true;
            c.dirty = true;
        }
        if c.generation == u32::MAX {
            // Marks and claims of 2³² steps ago would pass for this step's.
            c.generation = 0;
            c.mark.fill(0);
            c.dirty = true;
        }
        if c.dirty {
            self.stores.iter_mut().for_each(|st| st.breach_all());
            c.claims.clear();
            c.pending.clear();
            c.dirty = false;
            return;
        }
        let mut hit: Vec<u32> = Vec::new();
        for (p, r) in std::mem::take(&mut c.pending) {
            let b = collide::shape::Aabb { min: p, max: p }.grown(r);
            c.claims.near(&b, 0.0, |claim| {
                if (claim.center() - p).norm() <= claim.radius() + r {
                    hit.push(claim.slot);
                }
            });
        }
        for k in hit {
            if let Some(e) = self.slots.get(k as usize).filter(|e| e.at != super::FREE) {
                let (s, i) = super::split(e.at);
                self.stores[s].set_budget(i, -1.0, 0.0);
            }
        }
    }

    /// Drop the guards (contact went off).
    pub(super) fn disarm(&mut self) {
        if self.contact.guards {
            self.stores.iter_mut().for_each(|st| st.set_guarded(false));
            self.contact.guards = false;
            self.contact.claims.clear();
        }
    }

    /// One step with contact: every robot steps freely, then those whose step breached
    /// their guard, and those whose claims such a step reaches, are checked: where their
    /// motion touches something they go back to their first contact, stop and stall
    /// ([`collide::resolve`]), and each claims a fresh disc.
    pub(super) fn step_with_contact(&mut self, dt: f64) {
        self.arm();
        // Other servers' robots move over this step from where their last frames but
        // one showed them (this step only).
        let jumps = std::mem::take(&mut self.contact.foreign_from);
        let jump = std::mem::take(&mut self.contact.foreign_jump);
        let from_of = |f: usize| jumps.get(f).copied().flatten();
        self.step_plain(dt, 1);
        let clock: Clock = self.clock();
        self.contact.generation += 1;
        // The robots that breached, then those whose claims their swept boxes meet.
        let mut who: Vec<(usize, usize, u32)> = Vec::new();
        let mut at = Vec::new();
        for s in 0..self.stores.len() {
            at.clear();
            self.stores[s].take_breaches(&mut at);
            for &i in &at {
                let slot = self.ids.slot(self.stores[s].id_at(i));
                if self.contact.takes_part(self.contact.over(slot)) {
                    self.contact.mark(slot);
                    who.push((s, i, slot));
                } else {
                    // It touches nothing: it never needs a check.
                    self.stores[s].set_budget(i, f64::INFINITY, 0.0);
                }
            }
        }
        if who.is_empty() {
            return;
        }
        // Each breached robot's swept box: the claims and other servers' robots it meets
        // (in parallel: reads only).
        let this = &*self;
        let one =
            |near: &mut Vec<u32>, foreign: &mut Vec<u32>, &(s, i, slot): &(usize, usize, u32)| {
                let st = &this.stores[s];
                let end = st.pose(i);
                let start = st.before(i, clock).unwrap_or(*end);
                let reach = this
                    .contact
                    .reaches
                    .get(slot as usize)
                    .copied()
                    .unwrap_or(0.0);
                let b = collide::swept(&start, end, reach);
                let c = &this.contact;
                c.claims.near(&b, 0.0, |claim| {
                    if claim.slot != slot && disc_meets(&claim.center(), claim.radius(), &b) {
                        near.push(claim.slot);
                    }
                });
                if !c.foreign.is_empty() {
                    c.foreign_grid.visit(&b.grown(c.foreign_reach + jump), |f| {
                        let (_, pose, shape) = &c.foreign[f as usize];
                        let from = from_of(f as usize).unwrap_or(*pose);
                        let (at, r) = path_disc(&from, pose, shape.reach());
                        if disc_meets(&at, r, &b) {
                            foreign.push(f);
                        }
                    });
                }
            };
        let serial = || {
            let (mut near, mut foreign) = (Vec::new(), Vec::new());
            who.iter().for_each(|w| one(&mut near, &mut foreign, w));
            (near, foreign)
        };
        #[cfg(feature = "parallel")]
        let (near, mut foreign): (Vec<u32>, Vec<u32>) = if who.len() > PARALLEL_FROM {
            use rayon::prelude::*;
            // In order: each run's finds, the runs joined as they stand.
            who.par_iter()
                .fold(
                    || (Vec::new(), Vec::new()),
                    |(mut n, mut f), w| {
                        one(&mut n, &mut f, w);
                        (n, f)
                    },
                )
                .reduce(
                    || (Vec::new(), Vec::new()),
                    |(mut n, mut f), (n2, f2)| {
                        n.extend(n2);
                        f.extend(f2);
                        (n, f)
                    },
                )
        } else {
            serial()
        };
        #[cfg(not(feature = "parallel"))]
        let (near, mut foreign): (Vec<u32>, Vec<u32>) = serial();
        for j in near {
            if !self.contact.mark(j) {
                continue;
            }
            match self.slots.get(j as usize).filter(|e| e.at != super::FREE) {
                Some(e) => {
                    let (s2, i2) = super::split(e.at);
                    who.push((s2, i2, j));
                }
                None => self.contact.claims.remove(j),
            }
        }
        who.sort_unstable();
        foreign.sort_unstable();
        foreign.dedup();
        let shapes: Vec<Arc<Shape>> = who
            .iter()
            .map(|&(s, i, slot)| self.shape_at(s, i, slot))
            .collect();
        let movers: Vec<Mover> = who
            .iter()
            .zip(&shapes)
            .map(|(&(s, i, _), shape)| {
                let end = *self.stores[s].pose(i);
                Mover {
                    start: self.stores[s].before(i, clock).unwrap_or(end),
                    end,
                    shape,
                    given: false,
                }
            })
            .chain(foreign.iter().map(|&f| {
                let (_, pose, shape) = &self.contact.foreign[f as usize];
                Mover {
                    start: from_of(f as usize).unwrap_or(*pose),
                    end: *pose,
                    shape,
                    given: true,
                }
            }))
            .collect();
        let local = who.len();
        let stops = collide::resolve(&movers, self.contact.statics.as_deref());
        let moved: Vec<bool> = movers.iter().map(collide::Mover::moves).collect();
        let stops: Vec<collide::Stop> = stops.into_iter().filter(|s| s.index < local).collect();
        drop(movers);
        let mut stalled = vec![false; who.len()];
        for stop in stops {
            let (s, i, slot) = who[stop.index];
            let stayed = !moved[stop.index];
            stalled[stop.index] = true;
            self.stores[s].place(i, stop.pose, stop.fraction, clock);
            self.stores[s].halt(i, clock);
            let names: Vec<String> = stop
                .touching
                .iter()
                .map(|t| match *t {
                    Touch::Robot(k) if k >= local => {
                        self.contact.foreign[foreign[k - local] as usize].0.clone()
                    }
                    Touch::Robot(k) => {
                        let (s2, i2, _) = who[k];
                        self.id_of(s2, i2).to_string()
                    }
                    Touch::Obstacle(o) => self
                        .contact
                        .statics
                        .as_ref()
                        .map_or_else(String::new, |st| st.names()[o as usize].clone()),
                })
                .collect();
            // A robot that did not move still touches what it touched.
            let before = self.contact.stalled(slot).to_vec();
            let fresh: Vec<String> = names
                .iter()
                .filter(|n| !before.contains(n))
                .cloned()
                .collect();
            let mut all = if stayed { before } else { Vec::new() };
            all.extend(names);
            all.sort();
            all.dedup();
            self.contact.set_stalled(slot, all);
            if !fresh.is_empty() {
                if self.contact.news.len() < NEWS_KEPT {
                    self.contact.news.push((slot, fresh, self.time));
                } else {
                    self.contact.news_dropped += 1;
                }
            }
        }
        for (k, &(_, _, slot)) in who.iter().enumerate() {
            if !stalled[k] && moved[k] && !self.contact.stalled(slot).is_empty() {
                self.contact.set_stalled(slot, Vec::new());
            }
        }
        self.claim(&who);
    }

    /// The checked robots claim fresh discs where they ended: first each stands in the
    /// grid with a disc of its reach, then each takes the room it has ([`Contact::room`],
    /// in parallel: every robot's answer depends on the others' poses only), then the
    /// claims and budgets are written.
    fn claim(&mut self, who: &[(usize, usize, u32)]) {
        let c = &self.contact;
        let stores = &self.stores;
        let reach = |slot: u32| c.reach(slot);
        let fresh = Fresh::new(
            who.iter()
                .map(|&(s, i, slot)| (slot, *stores[s].pose(i), reach(slot)))
                .collect(),
        );
        // The budget: room among the claims, and no more than the footprint's gap to the
        // nearest obstacle (every point of it moves at most the budget).
        let slots = &self.slots;
        // Where a robot stands now, and the budget it has left.
        let now = |k: u32| -> Option<(Isometry2<f64>, f64)> {
            let e = slots.get(k as usize).filter(|e| e.at != super::FREE)?;
            let (s, i) = super::split(e.at);
            let g = stores[s].guard(i)?;
            Some((*stores[s].pose(i), g.budget))
        };
        // Each robot's fresh claim (in parallel: every robot's answer depends on the
        // others' poses only).
        let one = |scratch: &mut Scratch, &(s, i, slot): &(usize, usize, u32)| -> Claim {
            let pose = *stores[s].pose(i);
            let room = match c.shape(slot) {
                None => 0.0,
                Some(body) => {
                    let p = Point2::from(pose.translation.vector);
                    let shape = body.moved(&pose);
                    let step = ThisStep {
                        fresh: &fresh,
                        now: &now,
                    };
                    let b = c.room(slot, &p, &shape, reach(slot), &step, scratch);
                    match &c.statics {
                        Some(st) if b > 0.0 => b.min(st.gap(&shape, &p, reach(slot), b)),
                        _ => b,
                    }
                }
            };
            let spare = room - CLAIM_MARGIN;
            // A stalled robot is checked as soon as it moves.
            let budget = if spare > 0.0 && c.stalled(slot).is_empty() {
                spare
            } else {
                0.0
            };
            Claim {
                pose,
                reach: reach(slot),
                budget,
            }
        };
        let serial = || {
            let mut scratch = Scratch::default();
            who.iter().map(|w| one(&mut scratch, w)).collect()
        };
        #[cfg(feature = "parallel")]
        let claims: Vec<Claim> = if who.len() > PARALLEL_FROM {
            use rayon::prelude::*;
            who.par_iter().map_init(Scratch::default, one).collect()
        } else {
            serial()
        };
        #[cfg(not(feature = "parallel"))]
        let claims: Vec<Claim> = serial();
        for (&(s, i, slot), claim) in who.iter().zip(claims) {
            self.contact.claims.set(slot, claim);
            self.stores[s].set_budget(i, claim.budget, claim.reach);
        }
    }

    /// The contacts made since the last call, in the order they happened (each robot's
    /// by id, with what it newly touches and when); and how many more were not kept.
    pub fn take_contacts(&mut self) -> (Vec<NewContact>, u64) {
        let news = std::mem::take(&mut self.contact.news);
        let dropped = std::mem::take(&mut self.contact.news_dropped);
        let out = news
            .into_iter()
            .filter_map(|(slot, touching, time)| {
                let e = self.slots.get(slot as usize)?;
                if e.at == super::FREE {
                    return None;
                }
                let (s, i) = super::split(e.at);
                Some(NewContact {
                    robot: self.id_of(s, i).to_string(),
                    touching,
                    time,
                })
            })
            .collect();
        (out, dropped)
    }

    /// Whether robot (store, dense) is stalled, and what it touches.
    pub(super) fn stall_of(&self, s: usize, i: usize) -> Option<&[String]> {
        let slot = self.ids.slot(self.stores[s].id_at(i));
        Some(self.contact.stalled(slot)).filter(|v| !v.is_empty())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use fleetsim_proto::spec::{
        AckermannParams, DiffDynamicsParams, DifferentialParams, MecanumParams,
    };
    use fleetsim_proto::{Command, DriveSpec, Pose, Twist};
    use rand::{Rng, SeedableRng};

    fn drives() -> [DriveSpec; 4] {
        [
            DriveSpec::Differential(DifferentialParams {
                wheel_separation: 0.4,
                wheel_radius: 0.05,
                max_wheel_speed: 1.0,
            }),
            DriveSpec::DiffDynamics(DiffDynamicsParams {
                wheel_separation: 0.5,
                wheel_radius: 0.1,
                mass: 10.0,
                com_offset: 0.05,
                inertia: 0.5,
                wheel_inertia: 0.01,
                friction: 0.2,
                max_torque: 2.0,
            }),
            DriveSpec::Ackermann(AckermannParams {
                wheelbase: 0.5,
                track: 0.3,
                wheel_radius: 0.08,
                max_speed: 1.5,
                max_steer_angle: 0.6,
                max_steer_rate: 1.0,
            }),
            DriveSpec::Mecanum(MecanumParams {
                wheel_radius: 0.05,
                half_length: 0.2,
                half_width: 0.15,
                max_wheel_speed: 2.0,
            }),
        ]
    }

    fn spec(id: String, drive: DriveSpec, x: f64, y: f64, theta: f64) -> RobotSpec {
        RobotSpec {
            sensors: Vec::new(),
            id,
            drive,
            pose: Pose { x, y, theta },
            footprint: None,
            collisions: None,
            command_timeout: None,
            server: None,
            odometry: None,
        }
    }

    /// Robots at random free places in a pen with random walls.
    fn robots(world: &World, rng: &mut impl Rng, n: usize, tag: &str) -> Vec<RobotSpec> {
        let mut out: Vec<RobotSpec> = Vec::new();
        let drives = drives();
        for _ in 0..100 * n {
            if out.len() == n {
                break;
            }
            let s = spec(
                format!("{tag}{}", out.len()),
                drives[rng.gen_range(0..drives.len())],
                rng.gen_range(1.0..29.0),
                rng.gen_range(1.0..29.0),
                rng.gen_range(0.0..std::f64::consts::TAU),
            );
            let mut batch = out.clone();
            batch.push(s.clone());
            if world.check_spawn(&batch).is_ok() {
                out.push(s);
            }
        }
        assert_eq!(out.len(), n, "no room for {n} robots");
        out
    }

    fn twist(rng: &mut impl Rng) -> Command {
        Command::twist(Twist::new(
            rng.gen_range(-0.6..1.0),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-1.0..1.0),
        ))
    }

    /// Every wheel angle the state reports (any drive's `wheel_angles`).
    fn wheel_angles(w: &World, id: &str) -> Vec<f64> {
        let s = w.states().into_iter().find(|s| s.id == id).unwrap();
        let v = serde_json::to_value(s.drive).unwrap();
        v["wheel_angles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_f64().unwrap())
            .collect()
    }

    /// A robot stopped at a wall turns its wheels only up to the contact, and while it
    /// stands stalled, driven on into the wall again and again, they stand still: for
    /// steady (kinematic) drives, for moving (torque-driven, steering) ones, and for
    /// robots with encoders.
    #[test]
    fn a_stalled_robots_wheels_stand_still() {
        let dt = 0.01;
        for (k, drive) in drives().into_iter().enumerate() {
            for odometry in [false, true] {
                let mut w = World::new();
                let wall = Obstacle::Segment {
                    id: Some("east".into()),
                    a: [1.5, -2.0],
                    b: [1.5, 2.0],
                };
                w.set_obstacles(&[wall]).unwrap();
                let mut s = spec(format!("r{k}"), drive, 0.0, 0.0, 0.0);
                if odometry {
                    s.odometry = Some(Default::default());
                }
                let id = s.id.clone();
                w.spawn(vec![s], 0.0, 0.0).unwrap();
                let go = Command::twist(Twist::new(0.4, 0.0, 0.0));
                let start = wheel_angles(&w, &id);
                let mut steps = 0;
                while !w.states()[0].stalled {
                    w.command(&id, &go, 0.0).unwrap();
                    w.step(dt);
                    steps += 1;
                    assert!(steps < 2000, "{id} never reached the wall");
                }
                let at = wheel_angles(&w, &id);
                if k == 0 {
                    // Differential, wheel radius 0.05: the rims rolled as far as the
                    // robot went (not the whole last step, 4 mm).
                    let x = w.states()[0].pose.x;
                    for (a, b) in at.iter().zip(&start) {
                        assert!(((a - b) * 0.05 - x).abs() < 1e-9, "{id}: {at:?} at x = {x}");
                    }
                }
                // Driven on: a step that ends where it began turns no wheel. (A drive
                // that accelerates from rest may first creep up to its tolerance.)
                let (mut at, mut pose) = (at, w.states()[0].pose);
                let mut held = 0;
                for _ in 0..8 {
                    w.command(&id, &go, 0.0).unwrap();
                    w.step(dt);
                    let (now, p) = (wheel_angles(&w, &id), w.states()[0].pose);
                    if p == pose {
                        assert!(w.states()[0].stalled, "{id}");
                        assert_eq!(now, at, "{id} (odometry {odometry})");
                        held += 1;
                    } else {
                        assert!(p.x - pose.x < 1e-3, "{id} drove on: {p:?}");
                    }
                    (at, pose) = (now, p);
                }
                assert!(
                    held >= 2,
                    "{id} (odometry {odometry}) held {held} of 8 steps"
                );
            }
        }
    }

    /// Contacts name robots and obstacles alike, so a robot may not take an obstacle's
    /// name (nor the grid's, `map`), and a spawn onto one names the spec by its place.
    #[test]
    fn robots_and_obstacles_do_not_share_names() {
        let mut w = World::new();
        let wall = Obstacle::Segment {
            id: Some("east".into()),
            a: [2.0, -1.0],
            b: [2.0, 1.0],
        };
        w.set_obstacles(std::slice::from_ref(&wall)).unwrap();
        let d = drives()[0];
        let e = w
            .spawn(vec![spec("east".into(), d, 0.0, 0.0, 0.0)], 0.0, 0.0)
            .unwrap_err();
        assert_eq!(e.code, fleetsim_proto::ErrorCode::DuplicateId, "{e}");
        assert!(e.message.starts_with("robot 0 (\"east\")"), "{e}");
        let e = w
            .spawn(
                vec![
                    spec("a".into(), d, 0.0, 0.0, 0.0),
                    spec("b".into(), d, 2.0, 0.0, 0.0),
                ],
                0.0,
                0.0,
            )
            .unwrap_err();
        assert_eq!(e.code, fleetsim_proto::ErrorCode::Occupied, "{e}");
        assert_eq!(
            e.message,
            "robot 1 (\"b\"): would stand on obstacle \"east\""
        );
        let twice = [wall.clone(), wall];
        let e = World::new().set_obstacles(&twice).unwrap_err();
        assert_eq!(e.code, fleetsim_proto::ErrorCode::DuplicateId, "{e}");
    }

    /// The claims change which robots a step looks at, never where any robot ends: a
    /// world that checks every robot at every step (its claims dropped before each) goes
    /// through the same states, bit for bit, while robots collide, are commanded anew,
    /// spawned, despawned, and other servers' robots move.
    #[test]
    fn claims_change_nothing_but_the_work() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut walls: Vec<Obstacle> = vec![Obstacle::Polyline {
            id: Some("pen".into()),
            points: vec![
                [0.0, 0.0],
                [30.0, 0.0],
                [30.0, 30.0],
                [0.0, 30.0],
                [0.0, 0.0],
            ],
        }];
        for i in 0..40 {
            let (x, y, a) = (
                rng.gen_range(2.0..28.0),
                rng.gen_range(2.0..28.0),
                rng.gen_range(0.0..std::f64::consts::PI),
            );
            walls.push(Obstacle::Segment {
                id: Some(format!("w{i}")),
                a: [x, y],
                b: [x + 2.0 * a.cos(), y + 2.0 * a.sin()],
            });
        }
        let mut lazy = World::new();
        lazy.set_obstacles(&walls).unwrap();
        let first = robots(&lazy, &mut rng, 160, "r");
        lazy.spawn(first, 0.0, 0.0).unwrap();
        let mut full = World::new();
        full.set_obstacles(&walls).unwrap();
        full.spawn(lazy.specs(), 0.0, 0.0).unwrap();
        let ids: Vec<String> = lazy.ids().map(String::from).collect();
        let mut checked = 0;
        let mut stalls = 0;
        for step in 0..400 {
            if step % 60 == 0 {
                for id in &ids {
                    if rng.gen_bool(0.5) {
                        let cmd = twist(&mut rng);
                        let _ = lazy.command(id, &cmd, 0.0);
                        let _ = full.command(id, &cmd, 0.0);
                    }
                }
            }
            if step == 200 {
                let more = robots(&lazy, &mut rng, 20, "late");
                lazy.spawn(more.clone(), 0.0, 0.0).unwrap();
                full.spawn(more, 0.0, 0.0).unwrap();
                for id in ["late0", "late1", "r3", "r4"] {
                    lazy.despawn(id);
                    full.despawn(id);
                }
            }
            if step % 25 == 0 {
                // Two robots of another server, somewhere new each time.
                let shape = Arc::new(Shape::circle(Point2::origin(), 0.3));
                let foreign: Vec<(String, Isometry2<f64>, Arc<Shape>)> = (0..2)
                    .map(|k| {
                        let p = nalgebra::Vector2::new(
                            rng.gen_range(1.0..29.0),
                            rng.gen_range(1.0..29.0),
                        );
                        (format!("b/{k}"), Isometry2::new(p, 0.0), shape.clone())
                    })
                    .collect();
                lazy.set_foreign(foreign.clone());
                full.set_foreign(foreign);
            }
            full.contact.invalidate();
            lazy.step(0.05);
            full.step(0.05);
            let (a, b) = (lazy.states(), full.states());
            for (a, b) in a.iter().zip(&b) {
                assert_eq!(a.id, b.id);
                assert_eq!(a.pose.x.to_bits(), b.pose.x.to_bits(), "{} at {step}", a.id);
                assert_eq!(a.pose.y.to_bits(), b.pose.y.to_bits(), "{} at {step}", a.id);
                assert_eq!(a.pose.theta.to_bits(), b.pose.theta.to_bits(), "{}", a.id);
                assert_eq!(a.contacts, b.contacts, "{} at {step}", a.id);
            }
            stalls += a.iter().filter(|s| s.stalled).count();
            checked += a.len();
        }
        assert!(
            stalls * 20 > checked,
            "only {stalls} of {checked} robot-steps stalled: the test tests little"
        );
        assert_eq!(lazy.take_contacts(), full.take_contacts());
    }
}
