//! Robots in one store per drive type, addressed by generational handles, and the world step.
//!
//! The step is a pure function of each robot's own pose, model and inputs, so it runs in
//! parallel (feature `parallel`, rayon) with results bit-identical for any thread count.
//!
//! # Layout
//!
//! - A *store* holds the robots of one drive type, with or without odometry, as columns
//!   (structure of arrays): poses, the per-step displacement of every *steady* robot (one
//!   whose state changes only by rolling its wheels, see [`Model::steady_delta`]), flags,
//!   the model's state and inputs, the command stamp, the spawn pose, the id's place.
//!   Each drive type's columns are as wide as its own state, not as the widest model.
//! - The drive parameters and the command timeout are kept once per *class*, shared by
//!   the robots that have them alike (a fleet's).
//! - Ids live in one arena, found through a hash table of arena offsets; each arena entry
//!   also names the robot's slot, which gives its handle and its place in its store.
//!
//! Stepping a steady robot composes its cached displacement, exactly what its model's
//! step would compute, with no trigonometry and without touching the rest of the robot.
//! Its wheel angles are rolled forward when they are read.

mod claims;
mod contact;
mod ids;
mod sensing;
mod store;

pub use contact::NewContact;
pub use sensing::Scan;

use super::drive::Model;
use super::odometry::{robot_seed, Odometry};
use fleetsim_proto::columns::Row;
use fleetsim_proto::{
    Command, DriveKind, ErrorCode, OdomState, Pose, ProtoError, RobotSpec, RobotState,
};
use ids::Ids;
use nalgebra::Isometry2;
use std::collections::HashMap;
use store::{store_of, stores, AnyStore, Clock, Entry, Parts, Steps};

/// A robot's address in a [`World`]; stale once the robot is despawned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Handle {
    index: u32,
    generation: u32,
}

/// A robot as the world holds it, read out by value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    /// The drive model with its state (wheel angles current) and inputs.
    pub model: Model,
    /// The last command was clamped by inverse kinematics.
    pub saturated: bool,
    /// Whether the current inputs came from a command that has since expired.
    pub expired: bool,
    /// Seconds a command holds; 0 for ever.
    pub timeout: f64,
    /// When the last command arrived, on the clock the caller passes to
    /// [`World::stop_stale`].
    pub cmd_stamp: f64,
}

#[derive(Debug, Clone, Copy)]
struct SlotEntry {
    generation: u32,
    /// Store and dense index (see [`join`]), or `FREE`.
    at: u32,
}

const FREE: u32 = u32::MAX;
/// Every steady robot is settled each this many steps, so that its roll mark (the step
/// count modulo 2³²) is never further behind.
const ROLL_SPAN: u64 = 1 << 31;
/// Bits of a slot's `at` that hold the dense index; the store is above them.
const DENSE_BITS: u32 = 28;
const DENSE_MASK: u32 = (1 << DENSE_BITS) - 1;

fn join(store: usize, dense: usize) -> u32 {
    ((store as u32) << DENSE_BITS) | dense as u32
}

fn split(at: u32) -> (usize, usize) {
    ((at >> DENSE_BITS) as usize, (at & DENSE_MASK) as usize)
}

/// Bytes allocated by a [`World`] (capacities, not lengths), by part.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Memory {
    /// Poses, cached displacements and flags: what a steady step reads and writes.
    pub pose: usize,
    /// The models' state and inputs.
    pub motion: usize,
    /// Class index, command stamp, roll mark, spawn pose and id offset.
    pub robot: usize,
    /// Encoders and estimates.
    pub odometry: usize,
    /// Drive parameters and timeouts, shared by the robots of a class.
    pub classes: usize,
    /// The id arena and its hash table.
    pub ids: usize,
    /// Handle slots and their free list, and requested servers.
    pub slots: usize,
}

impl Memory {
    pub fn total(&self) -> usize {
        self.pose + self.motion + self.robot + self.odometry + self.classes + self.ids + self.slots
    }
}

/// How an error names spec `i` of a batch: `robot <k> (<id>)`, `k` its place in the
/// request (`places[i]`, or `i` where `places` has none).
fn spec_name(places: &[usize], i: usize, id: &str) -> String {
    let k = places.get(i).copied().unwrap_or(i);
    format!("robot {k} ({:?})", fleetsim_proto::limits::echo(id))
}

fn bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

/// A world of robots.
#[derive(Debug)]
pub struct World {
    /// One store per drive type, with and without odometry (see [`store_of`]).
    stores: Vec<Box<dyn AnyStore>>,
    slots: Vec<SlotEntry>,
    free: Vec<u32>,
    ids: Ids,
    /// The server a robot's spec asked for, by slot (rare).
    servers: HashMap<u32, Box<str>>,
    len: usize,
    time: f64,
    steps: u64,
    /// Sim time is `time_base + (steps − steps_base)·time_dt`, restarted where dt
    /// changes: a product, not a sum of dt step by step, which drifts (10⁶ steps of
    /// 0.01 s summed come to 10⁴ s + 1.7e-7).
    time_base: f64,
    steps_base: u64,
    time_dt: f64,
    /// Seeds every robot's odometry stream (with the robot's id).
    seed: u64,
    /// The dt of the cached displacements.
    delta_dt: f64,
    /// No robot's command expires before this (a lower bound on `stamp + timeout` over
    /// the robots whose command has not expired): [`World::stop_stale`] scans only once
    /// it has passed.
    expiry: f64,
    /// Obstacles, the contact setting, footprints and stalls.
    contact: contact::Contact,
    /// The robots' sensors and their latest scans.
    sensors: sensing::Sensors,
}

impl Default for World {
    fn default() -> Self {
        World {
            stores: stores(),
            slots: Vec::new(),
            free: Vec::new(),
            ids: Ids::default(),
            servers: HashMap::new(),
            len: 0,
            time: 0.0,
            steps: 0,
            time_base: 0.0,
            steps_base: 0,
            time_dt: 0.0,
            seed: 0,
            delta_dt: 0.0,
            expiry: f64::INFINITY,
            contact: contact::Contact::default(),
            sensors: sensing::Sensors::default(),
        }
    }
}

impl World {
    pub fn new() -> Self {
        World::default()
    }

    /// A world whose random draws (odometry errors) derive from `seed`.
    pub fn with_seed(seed: u64) -> Self {
        World {
            seed,
            ..World::default()
        }
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    fn clock(&self) -> Clock {
        Clock {
            steps: self.steps,
            delta_dt: self.delta_dt,
        }
    }

    pub fn handle(&self, id: &str) -> Option<Handle> {
        let index = self.ids.slot(self.ids.find(id)?);
        Some(Handle {
            index,
            generation: self.slots[index as usize].generation,
        })
    }

    pub fn contains(&self, id: &str) -> bool {
        self.ids.find(id).is_some()
    }

    /// Store and dense index of a live handle.
    fn locate(&self, h: Handle) -> Option<(usize, usize)> {
        let e = self.slots.get(h.index as usize)?;
        (e.generation == h.generation && e.at != FREE).then(|| split(e.at))
    }

    /// Store and dense index of robot `id`.
    fn find(&self, id: &str) -> Option<(usize, usize)> {
        let slot = self.ids.slot(self.ids.find(id)?);
        Some(split(self.slots[slot as usize].at))
    }

    fn find_or_unknown(&self, id: &str) -> Result<(usize, usize), ProtoError> {
        self.find(id).ok_or_else(|| unknown_robot(id))
    }

    /// Every robot as (store, dense index), in storage order: by store, then dense.
    fn each(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.stores
            .iter()
            .enumerate()
            .flat_map(|(s, st)| (0..st.len()).map(move |i| (s, i)))
    }

    fn id_of(&self, s: usize, i: usize) -> &str {
        self.ids.get(self.stores[s].id_at(i))
    }

    /// The robot's model (wheel angles current), flags, timeout and command stamp.
    pub fn robot(&self, h: Handle) -> Option<Robot> {
        let (s, i) = self.locate(h)?;
        Some(self.stores[s].robot(i, self.clock()))
    }

    /// The robot's `world_from_robot`.
    pub fn pose(&self, h: Handle) -> Option<&Isometry2<f64>> {
        let (s, i) = self.locate(h)?;
        Some(self.stores[s].pose(i))
    }

    /// The robot's spec, rebuilt from what the world keeps.
    pub fn spec(&self, h: Handle) -> Option<RobotSpec> {
        let (s, i) = self.locate(h)?;
        Some(self.spec_at(s, i))
    }

    fn spec_at(&self, s: usize, i: usize) -> RobotSpec {
        let at = self.stores[s].id_at(i);
        self.assemble(at, self.stores[s].parts(i))
    }

    fn assemble(&self, at: u32, p: Parts) -> RobotSpec {
        let touch = self.contact.robots.get(&self.ids.slot(at));
        RobotSpec {
            sensors: self.sensors.specs(self.ids.slot(at)),
            footprint: touch.and_then(|t| t.footprint.clone()),
            collisions: touch.and_then(|t| t.collisions),
            id: self.ids.get(at).to_string(),
            drive: p.drive,
            pose: p.pose,
            command_timeout: p.command_timeout,
            server: self
                .servers
                .get(&self.ids.slot(at))
                .map(|s| String::from(&**s)),
            odometry: p.odometry,
        }
    }

    /// The robot's id.
    pub fn id(&self, h: Handle) -> Option<&str> {
        let (s, i) = self.locate(h)?;
        Some(self.id_of(s, i))
    }

    /// Every id, in storage order.
    pub fn ids(&self) -> impl Iterator<Item = &str> {
        self.each().map(|(s, i)| self.id_of(s, i))
    }

    /// Bytes the world has allocated, by part (heap blocks' own overhead aside).
    pub fn memory(&self) -> Memory {
        let mut m = Memory::default();
        for st in &self.stores {
            st.memory(&mut m);
        }
        // hashbrown: a u32 and a control byte per bucket, 7/8 of them usable.
        let buckets = (self.ids.table.capacity() * 8 / 7).next_power_of_two();
        m.ids = self.ids.bytes.capacity() + buckets * (std::mem::size_of::<u32>() + 1);
        m.slots = bytes(&self.slots)
            + bytes(&self.free)
            + self.servers.capacity() * std::mem::size_of::<(u32, Box<str>)>();
        m
    }

    /// Every robot's drive type, in storage order.
    pub fn kinds(&self) -> impl Iterator<Item = DriveKind> + '_ {
        self.each().map(|(s, _)| self.stores[s].kind())
    }

    /// Every spec, in storage order (rebuilt).
    pub fn specs(&self) -> Vec<RobotSpec> {
        self.each().map(|(s, i)| self.spec_at(s, i)).collect()
    }

    /// The specs and states of the robots whose id and drive type `keep` accepts, in
    /// storage order (only theirs rebuilt).
    pub fn specs_where(
        &self,
        keep: impl Fn(&str, DriveKind) -> bool,
    ) -> Vec<(RobotSpec, RobotState)> {
        self.each()
            .filter(|&(s, i)| keep(self.id_of(s, i), self.stores[s].kind()))
            .map(|(s, i)| (self.spec_at(s, i), self.state_at(s, i)))
            .collect()
    }

    /// Check a batch of specs against the world and each other, without spawning.
    pub fn check_spawn(&self, specs: &[RobotSpec]) -> Result<(), ProtoError> {
        self.check(specs, &[]).map(|_| ())
    }

    /// [`World::check_spawn`], returning each spec's model and how many robots each store
    /// gets; an error names spec `i` as `robot <places[i]>` (its own index where `places`
    /// has none).
    fn check(
        &self,
        specs: &[RobotSpec],
        places: &[usize],
    ) -> Result<(Vec<Model>, Vec<usize>), ProtoError> {
        let mut seen = std::collections::HashSet::with_capacity(specs.len());
        let mut adding = vec![0usize; self.stores.len()];
        let mut models = Vec::with_capacity(specs.len());
        for (i, s) in specs.iter().enumerate() {
            let place = || spec_name(places, i, &s.id);
            s.validate().map_err(|e| e.clone().at(place()))?;
            let model = Model::new(&s.drive).map_err(|e| e.at(place()))?;
            if self.contains(&s.id) || !seen.insert(s.id.as_str()) {
                return Err(ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!("{}: a robot with id {:?} already exists", place(), s.id),
                ));
            }
            // Contacts name robots and obstacles alike.
            if self.statics().is_some_and(|st| st.is_named(&s.id)) {
                return Err(ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!("{}: an obstacle has the id {:?}", place(), s.id),
                ));
            }
            let st = store_of(model.kind(), s.odometry.is_some());
            adding[st] += 1;
            if self.stores[st].len() + adding[st] > DENSE_MASK as usize {
                return Err(ProtoError::new(
                    ErrorCode::OutOfRange,
                    format!(
                        "{}: a world holds at most {DENSE_MASK} {} robots",
                        place(),
                        model.kind()
                    ),
                ));
            }
            models.push(model);
        }
        self.check_free(specs, &models, places)?;
        if !self.ids.can_hold(specs) || self.slots.len() + specs.len() > FREE as usize {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                "this world cannot address more robots (its id arena or handle slots are full)",
            ));
        }
        Ok((models, adding))
    }

    /// Spawn a batch atomically: either every spec is valid and new, or nothing changes.
    /// `default_timeout` applies where a spec names none; `stamp` starts the command clock.
    pub fn spawn(
        &mut self,
        specs: Vec<RobotSpec>,
        default_timeout: f64,
        stamp: f64,
    ) -> Result<Vec<Handle>, ProtoError> {
        self.spawn_from(specs, &[], default_timeout, stamp)
    }

    /// [`World::spawn`] of specs taken from a larger request: an error names spec `i` by
    /// its place there, `robot <places[i]> (<id>)`.
    pub fn spawn_from(
        &mut self,
        specs: Vec<RobotSpec>,
        places: &[usize],
        default_timeout: f64,
        stamp: f64,
    ) -> Result<Vec<Handle>, ProtoError> {
        let (models, adding) = self.check(&specs, places)?;
        for (st, n) in self.stores.iter_mut().zip(adding) {
            st.reserve(n);
        }
        self.slots
            .reserve(specs.len().saturating_sub(self.free.len()));
        self.ids.reserve(&specs);
        let clock = self.clock();
        let mut out = Vec::with_capacity(specs.len());
        for (spec, model) in specs.into_iter().zip(models) {
            let s = store_of(model.kind(), spec.odometry.is_some());
            let odometry = spec.odometry.as_ref().map(|o| {
                let seed = robot_seed(self.seed, &spec.id);
                Odometry::new(o, &model, spec.pose.to_isometry(), seed)
            });
            let store = &mut self.stores[s];
            let dense = store.len();
            store.push(
                Entry {
                    model,
                    pose: spec.pose,
                    timeout: spec.command_timeout.unwrap_or(default_timeout),
                    timeout_given: spec.command_timeout.is_some(),
                    stamp,
                    odometry,
                },
                clock,
            )?;
            let at = join(s, dense);
            let handle = match self.free.pop() {
                Some(index) => {
                    let e = &mut self.slots[index as usize];
                    e.at = at;
                    Handle {
                        index,
                        generation: e.generation,
                    }
                }
                None => {
                    self.slots.push(SlotEntry { generation: 0, at });
                    Handle {
                        index: self.slots.len() as u32 - 1,
                        generation: 0,
                    }
                }
            };
            let id_at = self.ids.insert(&spec.id, handle.index);
            self.stores[s].id_ats_mut()[dense] = id_at;
            self.contact.spawned(handle.index, &spec, &model);
            let seed = robot_seed(self.seed, &spec.id);
            self.sensors
                .spawned(handle.index, &spec.sensors, seed, self.time);
            if let Some(server) = spec.server {
                self.servers.insert(handle.index, server.into_boxed_str());
            }
            self.len += 1;
            out.push(handle);
        }
        Ok(out)
    }

    /// Remove a robot; returns its spec.
    pub fn despawn(&mut self, id: &str) -> Option<RobotSpec> {
        let at = self.ids.find(id)?;
        let index = self.ids.slot(at);
        let (s, i) = split(self.slots[index as usize].at);
        let (parts, moved) = self.stores[s].swap_remove(i);
        let spec = self.assemble(at, parts);
        if let Some(m) = moved {
            self.slots[self.ids.slot(m) as usize].at = join(s, i);
        }
        self.ids.remove(id);
        self.servers.remove(&index);
        self.contact.despawned(index);
        self.sensors.despawned(index);
        let e = &mut self.slots[index as usize];
        e.at = FREE;
        e.generation = e.generation.wrapping_add(1);
        self.free.push(index);
        self.len -= 1;
        if self.ids.wasteful() {
            let World {
                ids, stores, slots, ..
            } = self;
            ids.compact(|slot, to| {
                let (s, i) = split(slots[slot as usize].at);
                stores[s].id_ats_mut()[i] = to;
            });
        }
        Some(spec)
    }

    /// Whether [`World::command`] would take this command now: the same error if not,
    /// and nothing changes either way (a command replaced before it was applied is
    /// still checked).
    pub fn check_command(&self, id: &str, cmd: &Command) -> Result<(), ProtoError> {
        let (s, i) = self.find_or_unknown(id)?;
        self.stores[s].check(i, cmd, self.clock())
    }

    /// Apply a command to a robot; `stamp` restarts its command timeout.
    pub fn command(&mut self, id: &str, cmd: &Command, stamp: f64) -> Result<(), ProtoError> {
        let (s, i) = self.find_or_unknown(id)?;
        let clock = self.clock();
        let timeout = self.stores[s].command(i, cmd, stamp, clock)?;
        if timeout > 0.0 {
            self.expiry = self.expiry.min(stamp + timeout);
        }
        Ok(())
    }

    /// Apply a batch of commands all or none: each is checked on a copy of its robot
    /// first (robots not in this world are skipped: another server's). Returns how many
    /// were applied.
    pub fn command_batch<'a>(
        &mut self,
        commands: impl Iterator<Item = (&'a String, &'a Command)>,
        stamp: f64,
    ) -> Result<usize, ProtoError> {
        let found: Vec<(Handle, &Command)> = commands
            .filter_map(|(id, cmd)| self.handle(id).map(|h| (h, cmd)))
            .collect();
        // Handles just found are live.
        self.command_handles(&found, |_| "", stamp)
    }

    /// [`World::command_batch`] for robots already found by [`World::handle`] (a loop
    /// that commands the same robots every step looks them up once): all or none. A
    /// handle whose robot is gone is refused as `unknown_robot`, naming `id_of` it; the
    /// first refusal in the order of `commands` is the one reported.
    ///
    /// Each command's inputs are worked out once, from its robot as it stands (a robot
    /// named twice gets its last command, worked out from that same state), per store
    /// and, in large batches, the stores in parallel; then all are applied.
    pub fn command_handles<'a>(
        &mut self,
        commands: &[(Handle, &Command)],
        id_of: impl Fn(usize) -> &'a str,
        stamp: f64,
    ) -> Result<usize, ProtoError> {
        // Each command under its robot's store, with its place in `commands`, up to the
        // first robot that is gone.
        // (Sized first, so that a large batch's lists never grow: each handle's store is
        // a lookup, the copies of growing lists were not.)
        let found: Vec<Option<(usize, usize)>> =
            commands.iter().map(|&(h, _)| self.locate(h)).collect();
        let mut counts = vec![0usize; self.stores.len()];
        for &(s, _) in found.iter().map_while(Option::as_ref) {
            counts[s] += 1;
        }
        let mut per: Vec<StoreBatch> = counts
            .iter()
            .map(|&c| StoreBatch {
                items: Vec::with_capacity(c),
                at: Vec::with_capacity(c),
            })
            .collect();
        let mut gone = None;
        for (k, (&(_, cmd), at)) in commands.iter().zip(&found).enumerate() {
            let Some((s, i)) = *at else {
                gone = Some(k);
                break;
            };
            per[s].items.push((i, cmd));
            per[s].at.push(k);
        }
        let clock = self.clock();
        let parallel = commands.len() > PARALLEL_COMMANDS;
        let refused = each_store(&mut self.stores, &per, parallel, |st, b| {
            if b.items.is_empty() {
                return None;
            }
            st.stage(&b.items, clock)
                .err()
                .map(|(j, e)| (b.at[j], b.items[j].0, e))
        });
        // The first refusal in request order: a command, or a robot that is gone.
        let first = refused
            .into_iter()
            .enumerate()
            .filter_map(|(s, r)| r.map(|(k, i, e)| (k, s, i, e)))
            .min_by_key(|r| r.0);
        if first.is_some() || gone.is_some() {
            self.stores.iter_mut().for_each(|st| st.discard());
            return Err(match first {
                Some((_, s, i, e)) => e.at(format!("commands.{}", self.id_of(s, i))),
                None => unknown_robot(id_of(gone.unwrap_or_default())),
            });
        }
        let least = each_store(&mut self.stores, &per, parallel, |st, b| {
            if b.items.is_empty() {
                f64::INFINITY
            } else {
                st.commit(stamp, clock)
            }
        })
        .into_iter()
        .fold(f64::INFINITY, f64::min);
        if least < f64::INFINITY {
            self.expiry = self.expiry.min(stamp + least);
        }
        Ok(commands.len())
    }

    /// Stop a robot now (its controller went away); false if it does not exist.
    pub fn stop(&mut self, id: &str) -> bool {
        let Some((s, i)) = self.find(id) else {
            return false;
        };
        let clock = self.clock();
        self.stores[s].stop(i, clock);
        true
    }

    /// Stop every robot whose last command is older than its timeout at `now` (same clock
    /// as the stamps). Returns the ids stopped by this call.
    pub fn stop_stale(&mut self, now: f64) -> Vec<String> {
        // Skip the scan while no command can have expired yet. `expiry` is a lower bound
        // on every live deadline `stamp + timeout`; the margin covers the rounding of
        // that sum against the scan's own test, `now − stamp > timeout`.
        let b = self.expiry;
        if b == f64::INFINITY || now < b - 1e-9 * b.abs().max(1.0) {
            return Vec::new();
        }
        let clock = self.clock();
        let mut stopped = Vec::new();
        let mut next = f64::INFINITY;
        for st in &mut self.stores {
            st.stop_stale(now, clock, &mut stopped, &mut next);
        }
        self.expiry = next;
        stopped
            .into_iter()
            .map(|at| self.ids.get(at).to_string())
            .collect()
    }

    /// Restart every robot's command clock at `stamp` (after a pause, or a mode change).
    pub fn restamp(&mut self, stamp: f64) {
        self.stores.iter_mut().for_each(|st| st.restamp(stamp));
        // The next `stop_stale` scans and finds the new earliest deadline.
        self.expiry = f64::NEG_INFINITY;
    }

    /// Advance every robot by `dt` seconds with its inputs held.
    pub fn step(&mut self, dt: f64) {
        self.step_many(dt, 1);
    }

    /// Advance every robot by `count` steps of `dt` with its inputs held: the same result,
    /// bit for bit, as `count` calls of [`World::step`], in one pass over the fleet. Each
    /// run of robots takes all its steps while it is in cache, and the threads meet once
    /// instead of once per step (lockstep requests of many steps).
    ///
    /// With contact on ([`World::set_collisions`], or obstacles), the steps are taken
    /// one at a time, each checked for contact ([`crate::collide`]).
    ///
    /// Sensors scan at the end of the first step at or after they are due (a batch
    /// stops there for them); see [`World::take_scans`].
    pub fn step_many(&mut self, dt: f64, count: u64) {
        let mut left = count;
        while left > 0 {
            let n = left.min(self.sensors.steps_until_due(self.time, dt));
            if self.contact.active() {
                for _ in 0..n {
                    self.step_with_contact(dt);
                }
            } else {
                self.disarm();
                self.step_plain(dt, n);
            }
            left -= n;
            self.sense(dt);
        }
    }

    /// Take the scans due now (a step of `dt` just ended): each beam meets the
    /// obstacles, the other robots' footprints and the other servers' robots.
    fn sense(&mut self, dt: f64) {
        if !self.sensors.due(self.time, dt) {
            return;
        }
        let World {
            sensors,
            stores,
            slots,
            contact,
            ids,
            time,
            ..
        } = self;
        let pose_of = |slot: u32| {
            let e = slots.get(slot as usize)?;
            if e.at == FREE {
                return None;
            }
            let (s, i) = split(e.at);
            Some(*stores[s].pose(i))
        };
        let bodies = || {
            let mut out = Vec::with_capacity(slots.len() + contact.foreign.len());
            for st in stores.iter() {
                for i in 0..st.len() {
                    let slot = ids.slot(st.id_at(i));
                    if let Some(Some(shape)) = contact.shapes.get(slot as usize) {
                        out.push((shape.moved(st.pose(i)), slot));
                    }
                }
            }
            // Other servers' robots: owners no slot has.
            for (k, (_, pose, shape)) in contact.foreign.iter().enumerate() {
                out.push((shape.moved(pose), u32::MAX - k as u32));
            }
            out
        };
        sensors.sense(*time, dt, pose_of, contact.statics.as_deref(), bodies);
    }

    /// Whether any robot carries a sensor.
    pub fn has_sensors(&self) -> bool {
        !self.sensors.is_empty()
    }

    /// Whether every robot's sensors can scan at a step rate of `step_hz` (each scans at
    /// most once a step, so none may be faster): else `out_of_range` naming the robot.
    pub fn check_sensor_rates(&self, step_hz: f64) -> Result<(), ProtoError> {
        self.sensors.check_rates(step_hz).map_err(|(slot, e)| {
            let id = self
                .locate_slot(slot)
                .map_or("?", |(s, i)| self.id_of(s, i));
            e.at(format!("robot {:?}", fleetsim_proto::limits::echo(id)))
        })
    }

    /// The scans taken since the last call, oldest first, with the robot's id and the
    /// sensor's spec (at most 4 per sensor wait; older ones are dropped and counted in
    /// [`World::scans_dropped`]).
    pub fn take_scans(
        &mut self,
    ) -> Vec<(
        String,
        std::sync::Arc<fleetsim_proto::sensor::LidarSpec>,
        std::sync::Arc<Scan>,
    )> {
        let fresh = self.sensors.take_fresh();
        fresh
            .into_iter()
            .filter_map(|(slot, spec, scan)| {
                let (s, i) = self.locate_slot(slot)?;
                Some((self.id_of(s, i).to_string(), spec, scan))
            })
            .collect()
    }

    /// Scans taken but dropped before [`World::take_scans`] took them.
    pub fn scans_dropped(&self) -> u64 {
        self.sensors.dropped
    }

    /// The latest scan of each sensor of robot `id` (`None`: no such robot).
    pub fn scans(
        &self,
        id: &str,
    ) -> Option<
        Vec<(
            std::sync::Arc<fleetsim_proto::sensor::LidarSpec>,
            std::sync::Arc<Scan>,
        )>,
    > {
        let at = self.ids.find(id)?;
        Some(self.sensors.latest(self.ids.slot(at)))
    }

    fn locate_slot(&self, slot: u32) -> Option<(usize, usize)> {
        let e = self.slots.get(slot as usize)?;
        (e.at != FREE).then(|| split(e.at))
    }

    /// `count` steps without contact.
    fn step_plain(&mut self, dt: f64, count: u64) {
        let mut left = count;
        while left > 0 {
            let clock = self.clock();
            if dt != self.delta_dt {
                // The cached displacements were made for another dt.
                self.stores
                    .iter_mut()
                    .for_each(|st| st.settle_all(clock, true));
                self.delta_dt = dt;
            } else if self.steps > 0 && self.steps % ROLL_SPAN == 0 {
                // Keep every roll mark within 2³¹ steps of now.
                self.stores
                    .iter_mut()
                    .for_each(|st| st.settle_all(clock, false));
            }
            // A batch ends at the next multiple of 2³¹ steps, to settle there.
            let n = left.min(ROLL_SPAN - self.steps % ROLL_SPAN);
            let steps = Steps {
                dt,
                first: (self.steps + 1) as u32,
                count: n as u32,
            };
            step_all(&mut self.stores, steps);
            if dt != self.time_dt {
                (self.time_base, self.steps_base, self.time_dt) = (self.time, self.steps, dt);
            }
            self.steps += n;
            // The same however the steps are grouped: it depends on the count alone.
            self.time = self.time_base + (self.steps - self.steps_base) as f64 * dt;
            left -= n;
        }
    }

    /// The ids of robots that a step stopped because their state would have become
    /// non-finite (NaN or ±inf), each once: the step was undone, the robot stopped, so
    /// that no state ever carries a non-finite number. Cheap while there are none.
    pub fn take_non_finite(&mut self) -> Vec<String> {
        let mut at = Vec::new();
        for st in self.stores.iter_mut() {
            st.take_non_finite(&mut at);
        }
        at.into_iter()
            .map(|a| self.ids.get(a).to_string())
            .collect()
    }

    /// Every robot back to its spawn pose and rest; time and steps to zero.
    pub fn reset(&mut self, stamp: f64) {
        let World {
            stores, ids, seed, ..
        } = self;
        let seed_of = |at: u32| robot_seed(*seed, ids.get(at));
        for st in stores.iter_mut() {
            st.reset(stamp, &seed_of);
        }
        // At rest, no command to expire.
        self.expiry = f64::INFINITY;
        self.time = 0.0;
        self.steps = 0;
        (self.time_base, self.steps_base, self.time_dt) = (0.0, 0, 0.0);
        self.sensors.reset();
        self.contact.invalidate();
        self.contact.robots.retain(|_, r| {
            r.stalled.clear();
            r.footprint.is_some() || r.collisions.is_some()
        });
    }

    fn state_at(&self, s: usize, i: usize) -> RobotState {
        let mut st = self.stores[s].state(i, self.id_of(s, i), self.time, self.clock());
        if let Some(touching) = self.stall_of(s, i) {
            st.stalled = true;
            st.contacts = touching.to_vec();
        }
        st
    }

    pub fn state(&self, id: &str) -> Option<RobotState> {
        let (s, i) = self.find(id)?;
        Some(self.state_at(s, i))
    }

    /// Every robot's state as a columnar frame carries it, in storage order: what
    /// [`World::states`] gives without an allocation per robot.
    pub fn rows(&self) -> Vec<Row<'_>> {
        let mut out = Vec::with_capacity(self.len);
        out.extend(self.each().map(|(s, i)| {
            let mut r = self.stores[s].row(i, self.id_of(s, i), self.clock());
            r.stalled = self.stall_of(s, i).is_some();
            r
        }));
        out
    }

    /// Every robot's state, in storage order.
    pub fn states(&self) -> Vec<RobotState> {
        let mut out = Vec::with_capacity(self.len);
        out.extend(self.each().map(|(s, i)| self.state_at(s, i)));
        out
    }

    /// The odometry of robot `id` (`None`: no such robot, or it has no odometry).
    pub fn odometry(&self, id: &str) -> Option<&Odometry> {
        let (s, i) = self.find(id)?;
        self.stores[s].odometry(i)
    }

    fn odom_at(&self, s: usize, i: usize) -> Option<OdomState> {
        let st = &self.stores[s];
        let o = st.odometry(i)?;
        Some(o.state(self.id_of(s, i), self.time, st.pose(i)))
    }

    /// The odometry message of robot `id`.
    pub fn odom_state(&self, id: &str) -> Option<OdomState> {
        let (s, i) = self.find(id)?;
        self.odom_at(s, i)
    }

    /// The odometry of every robot that has it, in storage order.
    pub fn odom_states(&self) -> Vec<OdomState> {
        self.each()
            .filter_map(|(s, i)| self.odom_at(s, i))
            .collect()
    }

    /// Set the odometry estimate of `ids` (empty: every robot with odometry) to `pose`,
    /// or to each robot's ground truth. All or nothing: an unknown id, or a robot without
    /// odometry, changes nothing. Returns the ids reset.
    pub fn reset_odometry(
        &mut self,
        ids: &[String],
        pose: Option<Pose>,
    ) -> Result<Vec<String>, ProtoError> {
        let targets: Vec<(usize, usize)> = if ids.is_empty() {
            self.each()
                .filter(|&(s, i)| self.stores[s].odometry(i).is_some())
                .collect()
        } else {
            ids.iter()
                .map(|id| {
                    let (s, i) = self.find_or_unknown(id)?;
                    match self.stores[s].odometry(i) {
                        Some(_) => Ok((s, i)),
                        None => Err(ProtoError::new(
                            ErrorCode::NoOdometry,
                            format!("robot {id:?} has no odometry (its spec has no `odometry`)"),
                        )),
                    }
                })
                .collect::<Result<_, _>>()?
        };
        let to = pose.map(Pose::to_isometry);
        for &(s, i) in &targets {
            self.stores[s].reset_odometry(i, to);
        }
        Ok(targets
            .iter()
            .map(|&(s, i)| self.id_of(s, i).to_string())
            .collect())
    }
}

pub fn unknown_robot(id: &str) -> ProtoError {
    ProtoError::new(
        ErrorCode::UnknownRobot,
        format!("no robot {id:?} in this world"),
    )
}

/// Batches of more commands than this work out their stores' inputs in parallel.
const PARALLEL_COMMANDS: usize = 32_768;

/// The commands of a batch for one store: (robot index, command), and each one's place
/// in the batch.
#[derive(Default)]
struct StoreBatch<'c> {
    items: Vec<(usize, &'c Command)>,
    at: Vec<usize>,
}

/// `f` on every store with its part of a batch, the stores in parallel when `parallel`
/// (and the feature is on); the results in store order.
fn each_store<T: Send>(
    stores: &mut [Box<dyn AnyStore>],
    per: &[StoreBatch],
    parallel: bool,
    f: impl Fn(&mut Box<dyn AnyStore>, &StoreBatch) -> T + Sync,
) -> Vec<T> {
    #[cfg(feature = "parallel")]
    if parallel {
        use rayon::prelude::*;
        return stores
            .par_iter_mut()
            .zip(per.par_iter())
            .map(|(st, b)| f(st, b))
            .collect();
    }
    let _ = parallel;
    stores.iter_mut().zip(per).map(|(st, b)| f(st, b)).collect()
}

/// Step every store: the runs of all stores split across the pool, by halves (rayon's
/// adaptive splitting, so that a thread steals large shares rather than run by run). A
/// world of one run's worth of robots steps on the calling thread: splitting it would
/// cost more than it saves.
#[cfg(feature = "parallel")]
fn step_all(stores: &mut [Box<dyn AnyStore>], steps: Steps) {
    use rayon::prelude::*;
    let robots: usize = stores.iter().map(|st| st.len()).sum();
    if robots <= store::CHUNK {
        return stores.iter_mut().for_each(|st| st.step(steps));
    }
    let mut tasks = Vec::new();
    for st in stores.iter_mut() {
        st.step_tasks(steps, &mut tasks);
    }
    // Down to single runs: a run of torque-driven or steering robots costs several
    // times one of kinematic robots, and halves of the task list could be far apart.
    tasks.into_par_iter().with_max_len(1).for_each(|t| t());
}

#[cfg(not(feature = "parallel"))]
fn step_all(stores: &mut [Box<dyn AnyStore>], steps: Steps) {
    stores.iter_mut().for_each(|st| st.step(steps));
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::store::Class;
    use super::*;
    use crate::drive::Differential;
    use fleetsim_proto::spec::DifferentialParams;
    use fleetsim_proto::DriveSpec;

    fn diff(id: String, radius: f64, timeout: Option<f64>) -> RobotSpec {
        RobotSpec {
            sensors: Vec::new(),
            footprint: None,
            collisions: None,
            id,
            drive: DriveSpec::Differential(DifferentialParams {
                wheel_separation: 0.4,
                wheel_radius: radius,
                max_wheel_speed: 1.0,
            }),
            pose: Pose::new(radius, 0.0, 0.0),
            command_timeout: timeout,
            server: None,
            odometry: None,
        }
    }

    #[test]
    fn ids_and_handles_survive_the_compaction_of_the_id_arena() {
        let mut w = World::new();
        let id = |i: usize| format!("{i:0>60}");
        let specs: Vec<RobotSpec> = (0..20_000).map(|i| diff(id(i), 0.05, None)).collect();
        let handles = w.spawn(specs.clone(), 0.0, 0.0).unwrap();
        let full = w.ids.bytes.len();
        // Despawn three in four: the dead entries then outweigh the live ones.
        for i in (0..20_000).filter(|i| i % 4 != 0) {
            assert_eq!(w.despawn(&id(i)).as_ref(), Some(&specs[i]));
        }
        assert!(
            w.ids.bytes.len() < full / 2,
            "the arena was not compacted: {} of {full} bytes",
            w.ids.bytes.len()
        );
        assert_eq!(w.len(), 5_000);
        for (i, h) in handles.iter().enumerate() {
            if i % 4 == 0 {
                assert_eq!(w.handle(&id(i)), Some(*h));
                assert_eq!(w.id(*h), Some(id(i).as_str()));
                assert_eq!(w.spec(*h).as_ref(), Some(&specs[i]));
                assert_eq!(w.state(&id(i)).map(|s| s.id), Some(id(i)));
            } else {
                assert!(!w.contains(&id(i)) && w.spec(*h).is_none());
            }
        }
        assert_eq!(w.ids().count(), 5_000);
        // The despawned ids can be spawned again, and are found.
        w.spawn(vec![diff(id(1), 0.05, None)], 0.0, 0.0).unwrap();
        assert!(w.contains(&id(1)) && w.len() == 5_001);
    }

    #[test]
    fn robots_with_the_same_parameters_share_a_class_and_keep_their_own_spec() {
        let mut w = World::new();
        // Two fleets interleaved, and a timeout that only some specs name.
        let specs: Vec<RobotSpec> = (0..1000)
            .map(|i| {
                let timeout = (i % 3 == 0).then_some(0.25);
                diff(format!("r{i}"), [0.05, 0.07][i % 2], timeout)
            })
            .collect();
        w.spawn(specs.clone(), 0.5, 0.0).unwrap();
        let class_bytes = std::mem::size_of::<Class<Differential>>();
        assert!(
            w.memory().classes <= 8 * class_bytes,
            "{} bytes of classes for 4 distinct ones",
            w.memory().classes
        );
        for s in &specs {
            let h = w.handle(&s.id).unwrap();
            assert_eq!(w.spec(h).as_ref(), Some(s));
            let timeout = s.command_timeout.unwrap_or(0.5);
            assert_eq!(w.robot(h).unwrap().timeout, timeout);
        }
        // Free one fleet's classes, then give new parameters: the other fleet keeps its own.
        for s in specs.iter().filter(|s| s.drive != specs[1].drive) {
            w.despawn(&s.id);
        }
        let fresh: Vec<RobotSpec> = (0..10).map(|i| diff(format!("n{i}"), 0.09, None)).collect();
        w.spawn(fresh.clone(), 0.5, 0.0).unwrap();
        for s in fresh
            .iter()
            .chain(specs.iter().filter(|s| s.drive == specs[1].drive))
        {
            let h = w.handle(&s.id).unwrap();
            assert_eq!(w.spec(h).as_ref(), Some(s));
        }
    }

    #[test]
    fn stale_commands_stop_exactly_when_a_full_scan_would_stop_them() {
        let timeouts = [0.0, 0.2, 0.5, 1.0];
        let mut w = World::new();
        let specs: Vec<RobotSpec> = (0..40)
            .map(|i| diff(format!("r{i}"), 0.05, Some(timeouts[i % 4])))
            .collect();
        w.spawn(specs, 0.0, 0.0).unwrap();
        // The reference: each robot's stamp and whether its command has expired.
        let mut stamp = [0.0f64; 40];
        let mut live = [false; 40];
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut draw = |n: u64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng % n
        };
        let cmd = Command::Wheels {
            left: 0.1,
            right: 0.2,
        };
        let mut now = 0.0;
        for _ in 0..3000 {
            now += draw(50) as f64 * 1e-3;
            match draw(10) {
                0..=5 => {
                    let i = draw(40) as usize;
                    w.command(&format!("r{i}"), &cmd, now).unwrap();
                    (stamp[i], live[i]) = (now, true);
                }
                6 => {
                    w.restamp(now);
                    stamp = [now; 40];
                }
                _ => {}
            }
            let mut want: Vec<String> = (0..40)
                .filter(|&i| live[i] && timeouts[i % 4] > 0.0 && now - stamp[i] > timeouts[i % 4])
                .map(|i| format!("r{i}"))
                .collect();
            want.iter()
                .for_each(|id| live[id[1..].parse::<usize>().unwrap()] = false);
            let mut got = w.stop_stale(now);
            got.sort();
            want.sort();
            assert_eq!(got, want, "at {now}");
        }
    }

    /// A robot told to stop (or given inputs at rest) has nothing left to expire: its
    /// watchdog reports no timeout for it. One driving is reported once.
    #[test]
    fn a_stopped_robots_command_does_not_expire() {
        let mut w = World::new();
        w.spawn(
            vec![
                diff("a".into(), 0.05, Some(0.5)),
                diff("b".into(), 0.05, Some(0.5)),
            ],
            0.0,
            0.0,
        )
        .unwrap();
        let drive = Command::Wheels {
            left: 0.1,
            right: 0.2,
        };
        w.command("a", &drive, 0.0).unwrap();
        w.command("b", &drive, 0.0).unwrap();
        w.command("b", &Command::Stop {}, 0.1).unwrap();
        assert_eq!(w.stop_stale(1.0), ["a"]);
        w.command(
            "a",
            &Command::Wheels {
                left: 0.0,
                right: 0.0,
            },
            1.1,
        )
        .unwrap();
        assert!(w.stop_stale(2.0).is_empty());
    }
}
