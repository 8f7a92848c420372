//! A world's contact: its obstacles, its setting, each robot's footprint, override and
//! stall, and the step that stops robots at first contact ([`crate::collide`]).

use super::{store::Clock, World};
use crate::collide::{self, shape::Shape, Mover, Static, Touch};
use fleetsim_proto::geometry::{Collisions, Footprint, Obstacle};
use fleetsim_proto::{ProtoError, RobotSpec};
use nalgebra::Isometry2;
use std::collections::HashMap;
use std::sync::Arc;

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
    /// Each robot's footprint by slot (shared: one per footprint or drive spec).
    pub shapes: Vec<Option<Arc<Shape>>>,
    /// The default footprints made so far, by drive spec.
    defaults: HashMap<String, Arc<Shape>>,
    /// Robots of other servers: id, pose and footprint; they block, and do not move
    /// within a step ([`World::set_foreign`]).
    pub foreign: Vec<(String, Isometry2<f64>, Arc<Shape>)>,
    /// New contacts since the last [`World::take_contacts`]: robot slot and what it
    /// newly touches (at most [`NEWS_KEPT`]; the rest are counted in `news_dropped`).
    pub news: Vec<(u32, Vec<String>)>,
    pub news_dropped: u64,
}

/// New contacts kept between two [`World::take_contacts`].
pub const NEWS_KEPT: usize = 4096;

impl Contact {
    /// The world's effective setting.
    pub fn mode(&self) -> Collisions {
        self.mode.unwrap_or(match &self.statics {
            Some(s) if !s.is_empty() => Collisions::Stop,
            _ => Collisions::Off,
        })
    }

    /// Whether a robot with this override takes part in contact.
    pub fn takes_part(&self, over: Option<Collisions>) -> bool {
        over.unwrap_or(self.mode()) == Collisions::Stop
    }

    /// Whether any robot can touch anything (a step must be checked).
    pub fn active(&self) -> bool {
        self.mode() == Collisions::Stop || self.stop_overrides > 0
    }

    /// A robot's setting, by slot.
    pub fn over(&self, slot: u32) -> Option<Collisions> {
        self.robots.get(&slot).and_then(|r| r.collisions)
    }

    /// Record a spawned robot's footprint and overrides.
    pub fn spawned(&mut self, slot: u32, spec: &RobotSpec, model: &crate::Model) {
        let shape = match &spec.footprint {
            Some(f) => Arc::new(collide::footprint(f)),
            None => self
                .defaults
                .entry(format!("{:?}", spec.drive))
                .or_insert_with(|| Arc::new(collide::default_footprint(model)))
                .clone(),
        };
        let at = slot as usize;
        if self.shapes.len() <= at {
            self.shapes.resize(at + 1, None);
        }
        self.shapes[at] = Some(shape);
        if spec.collisions == Some(Collisions::Stop) {
            self.stop_overrides += 1;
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
        if let Some(s) = self.shapes.get_mut(slot as usize) {
            *s = None;
        }
        if let Some(rc) = self.robots.remove(&slot) {
            if rc.collisions == Some(Collisions::Stop) {
                self.stop_overrides -= 1;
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
        Ok(())
    }

    /// The world's obstacles, as built.
    pub fn statics(&self) -> Option<&Static> {
        self.contact.statics.as_deref()
    }

    /// The world's contact setting; `None`: `stop` when it has obstacles, else `off`.
    pub fn set_collisions(&mut self, mode: Option<Collisions>) {
        self.contact.mode = mode;
    }

    /// Robots of other servers as obstacles for the next steps (a server takes them
    /// from their frames): each blocks this world's robots where it stands.
    pub fn set_foreign(&mut self, robots: Vec<(String, Isometry2<f64>, Arc<Shape>)>) {
        self.contact.foreign = robots;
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
    /// the world or an earlier robot of the batch (robots that take part in contact).
    pub(super) fn check_free(
        &self,
        specs: &[RobotSpec],
        models: &[crate::Model],
    ) -> Result<(), ProtoError> {
        let c = &self.contact;
        if !c.active() {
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
        for (spec, model) in specs.iter().zip(models) {
            if !c.takes_part(spec.collisions) {
                continue;
            }
            let shape = Self::shape_of(spec, model).moved(&spec.pose.to_isometry());
            if let Some(what) = placer.blocker(&shape) {
                return Err(collide::occupied(&spec.id, &what));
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

    /// One step with contact: every robot steps freely, then those whose motion touches
    /// something go back to their first contact, stop and stall ([`collide::resolve`]).
    pub(super) fn step_with_contact(&mut self, dt: f64) {
        let who: Vec<(usize, usize, u32)> = self
            .each()
            .filter_map(|(s, i)| {
                let slot = self.ids.slot(self.stores[s].id_at(i));
                self.contact
                    .takes_part(self.contact.over(slot))
                    .then_some((s, i, slot))
            })
            .collect();
        let shapes: Vec<Arc<Shape>> = who
            .iter()
            .map(|&(s, i, slot)| self.shape_at(s, i, slot))
            .collect();
        let start: Vec<Isometry2<f64>> = who
            .iter()
            .map(|&(s, i, _)| *self.stores[s].pose(i))
            .collect();
        self.step_plain(dt, 1);
        let clock: Clock = self.clock();
        let movers: Vec<Mover> = who
            .iter()
            .zip(&start)
            .zip(&shapes)
            .map(|((&(s, i, _), start), shape)| Mover {
                start: *start,
                end: *self.stores[s].pose(i),
                shape,
            })
            .chain(self.contact.foreign.iter().map(|(_, pose, shape)| Mover {
                start: *pose,
                end: *pose,
                shape,
            }))
            .collect();
        let local = who.len();
        let stops = collide::resolve(&movers, self.contact.statics.as_deref());
        let moved: Vec<bool> = movers.iter().map(|m| m.start != m.end).collect();
        let stops: Vec<collide::Stop> = stops.into_iter().filter(|s| s.index < local).collect();
        drop(movers);
        let mut stalled = vec![false; who.len()];
        for stop in stops {
            let (s, i, slot) = who[stop.index];
            let stayed = !moved[stop.index];
            stalled[stop.index] = true;
            self.stores[s].place(i, stop.pose, clock);
            self.stores[s].stop(i, clock);
            let names: Vec<String> = stop
                .touching
                .iter()
                .map(|t| match *t {
                    Touch::Robot(k) if k >= local => self.contact.foreign[k - local].0.clone(),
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
                    self.contact.news.push((slot, fresh));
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
    }

    /// The contacts made since the last call: each robot (by id) with what it newly
    /// touches, in the order they happened; and how many more were not kept.
    pub fn take_contacts(&mut self) -> (Vec<(String, Vec<String>)>, u64) {
        let news = std::mem::take(&mut self.contact.news);
        let dropped = std::mem::take(&mut self.contact.news_dropped);
        let out = news
            .into_iter()
            .filter_map(|(slot, what)| {
                let e = self.slots.get(slot as usize)?;
                if e.at == super::FREE {
                    return None;
                }
                let (s, i) = super::split(e.at);
                Some((self.id_of(s, i).to_string(), what))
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
