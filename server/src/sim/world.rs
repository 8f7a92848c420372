//! Robots in contiguous storage addressed by generational handles, and the world step.
//!
//! The step is a pure function of each robot's own pose, model and inputs, so it runs in
//! parallel (feature `parallel`, rayon) with results bit-identical for any thread count.
//!
//! Poses live in their own array, beside the per-step displacement of every *steady*
//! robot (one whose state changes only by rolling its wheels, see
//! [`Model::steady_delta`]): stepping a steady robot composes that cached displacement,
//! exactly what its model's step would compute, with no trigonometry and without touching
//! the rest of the robot. Its wheel angles are rolled forward when they are read.

use super::drive::Model;
use super::odometry::{robot_seed, Odometry};
use fleetsim_proto::{Command, ErrorCode, OdomState, Pose, ProtoError, RobotSpec, RobotState};
use nalgebra::Isometry2;
use std::collections::HashMap;
use std::sync::Arc;

/// A robot's address in a [`World`]; stale once the robot is despawned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Handle {
    index: u32,
    generation: u32,
}

/// What the world stores per robot besides its pose, contiguously.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    /// The drive model; while the robot is steady its wheel angles are as of step
    /// `rolled` (read them through [`World::state`]).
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
    /// The world step up to which the model's wheel angles are current.
    rolled: u64,
    /// The spec named `timeout` (rather than taking the world's default).
    timeout_given: bool,
}

impl Robot {
    fn new(spec: &RobotSpec, timeout: f64, stamp: f64) -> Result<Robot, ProtoError> {
        Ok(Robot {
            rolled: 0,
            timeout_given: spec.command_timeout.is_some(),
            model: Model::new(&spec.drive)?,
            saturated: false,
            // Nothing to expire until a first command arrives.
            expired: true,
            timeout,
            cmd_stamp: stamp,
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct SlotEntry {
    generation: u32,
    /// Index into the dense arrays, or `FREE`.
    dense: u32,
}

const FREE: u32 = u32::MAX;

/// A world of robots.
#[derive(Debug, Default)]
pub struct World {
    /// `world_from_robot` of each robot.
    poses: Vec<Isometry2<f64>>,
    /// The per-step displacement of each steady robot (for dt = `delta_dt`).
    deltas: Vec<Isometry2<f64>>,
    /// Whether `deltas[i]` holds.
    steady: Vec<bool>,
    robots: Vec<Robot>,
    /// Encoders and estimate of each robot whose spec asks for odometry.
    odometry: Vec<Option<Box<Odometry>>>,
    /// Each robot's id (shared with `by_id`), spawn pose and, rarely, requested server:
    /// with the model's parameters and the odometry's spec they are the robot's spec,
    /// which is not stored whole.
    ids: Vec<Arc<str>>,
    spawn_poses: Vec<Pose>,
    servers: Vec<Option<Box<str>>>,
    handles: Vec<Handle>,
    slots: Vec<SlotEntry>,
    free: Vec<u32>,
    by_id: HashMap<Arc<str>, Handle>,
    time: f64,
    steps: u64,
    /// Seeds every robot's odometry stream (with the robot's id).
    seed: u64,
    /// The dt of the cached displacements.
    delta_dt: f64,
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
        self.robots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn handle(&self, id: &str) -> Option<Handle> {
        self.by_id.get(id).copied()
    }

    pub fn contains(&self, id: &str) -> bool {
        self.by_id.contains_key(id)
    }

    fn dense(&self, h: Handle) -> Option<usize> {
        let e = self.slots.get(h.index as usize)?;
        (e.generation == h.generation && e.dense != FREE).then_some(e.dense as usize)
    }

    /// The robot's model and flags (wheel angles of a steady robot may lag: read the
    /// state for current ones).
    pub fn robot(&self, h: Handle) -> Option<&Robot> {
        self.dense(h).map(|i| &self.robots[i])
    }

    /// The robot's `world_from_robot`.
    pub fn pose(&self, h: Handle) -> Option<&Isometry2<f64>> {
        self.dense(h).map(|i| &self.poses[i])
    }

    /// Every pose, in storage order.
    pub fn poses(&self) -> &[Isometry2<f64>] {
        &self.poses
    }

    /// The robot's spec, rebuilt from what the world keeps.
    pub fn spec(&self, h: Handle) -> Option<RobotSpec> {
        self.dense(h).map(|i| self.spec_at(i))
    }

    fn spec_at(&self, i: usize) -> RobotSpec {
        let r = &self.robots[i];
        RobotSpec {
            id: self.ids[i].to_string(),
            drive: r.model.spec(),
            pose: self.spawn_poses[i],
            command_timeout: r.timeout_given.then_some(r.timeout),
            server: self.servers[i].as_deref().map(String::from),
            odometry: self.odometry[i].as_ref().map(|o| o.spec().clone()),
        }
    }

    /// The robot's id.
    pub fn id(&self, h: Handle) -> Option<&str> {
        self.dense(h).map(|i| &*self.ids[i])
    }

    /// Every id, in storage order.
    pub fn ids(&self) -> impl Iterator<Item = &str> {
        self.ids.iter().map(|s| &**s)
    }

    /// Every robot, in storage order.
    pub fn robots(&self) -> &[Robot] {
        &self.robots
    }

    /// Every spec, in storage order (rebuilt).
    pub fn specs(&self) -> Vec<RobotSpec> {
        (0..self.robots.len()).map(|i| self.spec_at(i)).collect()
    }

    /// Check a batch of specs against the world and each other, without spawning.
    pub fn check_spawn(&self, specs: &[RobotSpec]) -> Result<(), ProtoError> {
        let mut seen = std::collections::HashSet::with_capacity(specs.len());
        for (i, s) in specs.iter().enumerate() {
            let place = format!("robot {i} ({:?})", s.id);
            s.validate().map_err(|e| e.clone().at(&place))?;
            Model::new(&s.drive).map_err(|e| e.at(&place))?;
            if self.by_id.contains_key(s.id.as_str()) || !seen.insert(s.id.as_str()) {
                return Err(ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!("{place}: a robot with id {:?} already exists", s.id),
                ));
            }
        }
        Ok(())
    }

    /// Spawn a batch atomically: either every spec is valid and new, or nothing changes.
    /// `default_timeout` applies where a spec names none; `stamp` starts the command clock.
    pub fn spawn(
        &mut self,
        specs: Vec<RobotSpec>,
        default_timeout: f64,
        stamp: f64,
    ) -> Result<Vec<Handle>, ProtoError> {
        self.check_spawn(&specs)?;
        self.robots.reserve(specs.len());
        self.poses.reserve(specs.len());
        self.deltas.reserve(specs.len());
        self.steady.reserve(specs.len());
        self.odometry.reserve(specs.len());
        self.ids.reserve(specs.len());
        self.spawn_poses.reserve(specs.len());
        self.servers.reserve(specs.len());
        self.handles.reserve(specs.len());
        let mut out = Vec::with_capacity(specs.len());
        for spec in specs {
            let timeout = spec.command_timeout.unwrap_or(default_timeout);
            let mut robot = Robot::new(&spec, timeout, stamp)?;
            robot.rolled = self.steps;
            let pose = spec.pose.to_isometry();
            let dense = self.robots.len() as u32;
            let handle = match self.free.pop() {
                Some(index) => {
                    let e = &mut self.slots[index as usize];
                    e.dense = dense;
                    Handle {
                        index,
                        generation: e.generation,
                    }
                }
                None => {
                    self.slots.push(SlotEntry {
                        generation: 0,
                        dense,
                    });
                    Handle {
                        index: self.slots.len() as u32 - 1,
                        generation: 0,
                    }
                }
            };
            let id: Arc<str> = Arc::from(spec.id.as_str());
            self.by_id.insert(id.clone(), handle);
            self.ids.push(id);
            self.odometry.push(self.odometry_for(&spec, &robot, pose));
            self.robots.push(robot);
            self.poses.push(pose);
            self.deltas.push(Isometry2::identity());
            self.steady.push(false);
            self.spawn_poses.push(spec.pose);
            self.servers.push(spec.server.map(String::into_boxed_str));
            self.handles.push(handle);
            out.push(handle);
        }
        Ok(out)
    }

    fn odometry_for(
        &self,
        spec: &RobotSpec,
        robot: &Robot,
        pose: Isometry2<f64>,
    ) -> Option<Box<Odometry>> {
        let o = spec.odometry.as_ref()?;
        let seed = robot_seed(self.seed, &spec.id);
        Some(Box::new(Odometry::new(o, &robot.model, pose, seed)))
    }

    /// Roll a steady robot's wheel angles up to the current step.
    fn settle(&mut self, i: usize) {
        let r = &mut self.robots[i];
        if self.steady[i] && r.rolled < self.steps {
            r.model
                .roll_steady((self.steps - r.rolled) as f64 * self.delta_dt);
        }
        r.rolled = self.steps;
    }

    /// Settle robot `i` and drop its cached displacement (its inputs are about to change).
    fn unsteady(&mut self, i: usize) {
        self.settle(i);
        self.steady[i] = false;
    }

    /// Remove a robot; returns its spec.
    pub fn despawn(&mut self, id: &str) -> Option<RobotSpec> {
        let h = self.by_id.remove(id)?;
        let i = self.dense(h)?;
        let spec = self.spec_at(i);
        self.robots.swap_remove(i);
        self.poses.swap_remove(i);
        self.deltas.swap_remove(i);
        self.steady.swap_remove(i);
        self.odometry.swap_remove(i);
        self.ids.swap_remove(i);
        self.spawn_poses.swap_remove(i);
        self.servers.swap_remove(i);
        self.handles.swap_remove(i);
        if let Some(moved) = self.handles.get(i) {
            self.slots[moved.index as usize].dense = i as u32;
        }
        let e = &mut self.slots[h.index as usize];
        e.dense = FREE;
        e.generation = e.generation.wrapping_add(1);
        self.free.push(h.index);
        Some(spec)
    }

    /// Apply a command to a robot; `stamp` restarts its command timeout.
    pub fn command(&mut self, id: &str, cmd: &Command, stamp: f64) -> Result<(), ProtoError> {
        let i = self
            .handle(id)
            .and_then(|h| self.dense(h))
            .ok_or_else(|| unknown_robot(id))?;
        // A refused command leaves the inputs as they were (and only the cache dropped).
        self.unsteady(i);
        let r = &mut self.robots[i];
        r.saturated = r.model.command(cmd)?;
        r.cmd_stamp = stamp;
        r.expired = false;
        Ok(())
    }

    /// Stop a robot now (its controller went away); false if it does not exist.
    pub fn stop(&mut self, id: &str) -> bool {
        let Some(i) = self.handle(id).and_then(|h| self.dense(h)) else {
            return false;
        };
        self.unsteady(i);
        let r = &mut self.robots[i];
        // `stop` is accepted by every model.
        let _ = r.model.command(&Command::Stop {});
        r.saturated = false;
        r.expired = true;
        true
    }

    /// Stop every robot whose last command is older than its timeout at `now` (same clock
    /// as the stamps). Returns the ids stopped by this call.
    pub fn stop_stale(&mut self, now: f64) -> Vec<String> {
        let mut stopped = Vec::new();
        for i in 0..self.robots.len() {
            let r = &self.robots[i];
            if r.timeout > 0.0 && !r.expired && now - r.cmd_stamp > r.timeout {
                self.unsteady(i);
                let r = &mut self.robots[i];
                let _ = r.model.command(&Command::Stop {});
                r.saturated = false;
                r.expired = true;
                stopped.push(self.ids[i].to_string());
            }
        }
        stopped
    }

    /// Restart every robot's command clock at `stamp` (after a pause, or a mode change).
    pub fn restamp(&mut self, stamp: f64) {
        self.robots.iter_mut().for_each(|r| r.cmd_stamp = stamp);
    }

    /// Advance every robot by `dt` seconds with its inputs held.
    pub fn step(&mut self, dt: f64) {
        if dt != self.delta_dt {
            // The cached displacements were made for another dt.
            for i in 0..self.robots.len() {
                self.unsteady(i);
            }
            self.delta_dt = dt;
        }
        let next = self.steps + 1;
        step_all(
            Parts {
                poses: &mut self.poses,
                deltas: &mut self.deltas,
                steady: &mut self.steady,
                robots: &mut self.robots,
                odometry: &mut self.odometry,
            },
            dt,
            next,
        );
        self.steps = next;
        self.time += dt;
    }

    /// Every robot back to its spawn pose and rest; time and steps to zero.
    pub fn reset(&mut self, stamp: f64) {
        for i in 0..self.robots.len() {
            let spec = self.spec_at(i);
            if let Ok(fresh) = Robot::new(&spec, self.robots[i].timeout, stamp) {
                let pose = spec.pose.to_isometry();
                self.odometry[i] = self.odometry_for(&spec, &fresh, pose);
                self.robots[i] = fresh;
                self.poses[i] = pose;
                self.steady[i] = false;
            }
        }
        self.time = 0.0;
        self.steps = 0;
    }

    /// The wire state of the robot at dense index `i`.
    fn state_at(&self, i: usize) -> RobotState {
        let r = &self.robots[i];
        let mut model = r.model;
        if self.steady[i] && r.rolled < self.steps {
            model.roll_steady((self.steps - r.rolled) as f64 * self.delta_dt);
        }
        RobotState {
            id: self.ids[i].to_string(),
            time: self.time,
            pose: Pose::from_isometry(&self.poses[i]),
            twist: model.twist(),
            saturated: r.saturated,
            drive: model.report(),
        }
    }

    pub fn state(&self, id: &str) -> Option<RobotState> {
        let i = self.handle(id).and_then(|h| self.dense(h))?;
        Some(self.state_at(i))
    }

    /// Every robot's state, in storage order.
    pub fn states(&self) -> Vec<RobotState> {
        (0..self.robots.len()).map(|i| self.state_at(i)).collect()
    }

    /// The odometry of robot `id` (`None`: no such robot, or it has no odometry).
    pub fn odometry(&self, id: &str) -> Option<&Odometry> {
        let i = self.handle(id).and_then(|h| self.dense(h))?;
        self.odometry[i].as_deref()
    }

    fn odom_at(&self, i: usize) -> Option<OdomState> {
        let o = self.odometry[i].as_ref()?;
        Some(o.state(&self.ids[i], self.time, &self.poses[i]))
    }

    /// The odometry message of robot `id`.
    pub fn odom_state(&self, id: &str) -> Option<OdomState> {
        self.odom_at(self.handle(id).and_then(|h| self.dense(h))?)
    }

    /// The odometry of every robot that has it, in storage order.
    pub fn odom_states(&self) -> Vec<OdomState> {
        (0..self.robots.len())
            .filter_map(|i| self.odom_at(i))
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
        let targets: Vec<usize> = if ids.is_empty() {
            (0..self.robots.len())
                .filter(|i| self.odometry[*i].is_some())
                .collect()
        } else {
            ids.iter()
                .map(|id| {
                    let i = self
                        .handle(id)
                        .and_then(|h| self.dense(h))
                        .ok_or_else(|| unknown_robot(id))?;
                    match self.odometry[i] {
                        Some(_) => Ok(i),
                        None => Err(ProtoError::new(
                            ErrorCode::NoOdometry,
                            format!("robot {id:?} has no odometry (its spec has no `odometry`)"),
                        )),
                    }
                })
                .collect::<Result<_, _>>()?
        };
        for &i in &targets {
            let to = pose.map_or(self.poses[i], Pose::to_isometry);
            if let Some(o) = &mut self.odometry[i] {
                o.reset(to);
            }
        }
        Ok(targets.iter().map(|&i| self.ids[i].to_string()).collect())
    }
}

pub(crate) fn unknown_robot(id: &str) -> ProtoError {
    ProtoError::new(
        ErrorCode::UnknownRobot,
        format!("no robot {id:?} in this world"),
    )
}

/// Robots per rayon task: large enough to amortise scheduling, small enough to balance.
#[cfg(feature = "parallel")]
const CHUNK: usize = 4096;

/// The per-robot arrays a step writes, split so that steady robots touch only the first
/// three.
struct Parts<'a> {
    poses: &'a mut [Isometry2<f64>],
    deltas: &'a mut [Isometry2<f64>],
    steady: &'a mut [bool],
    robots: &'a mut [Robot],
    odometry: &'a mut [Option<Box<Odometry>>],
}

impl Parts<'_> {
    /// Step every robot of these arrays; `next` is the world step being taken.
    #[inline]
    fn step(self, dt: f64, next: u64) {
        for k in 0..self.poses.len() {
            let pose = &mut self.poses[k];
            if self.steady[k] {
                super::se2::compose(pose, &self.deltas[k]);
                continue;
            }
            let r = &mut self.robots[k];
            match &mut self.odometry[k] {
                None => {
                    r.model.step(pose, dt);
                    // From the next step on, compose the displacement while steady.
                    if let Some(d) = r.model.steady_delta(dt) {
                        self.deltas[k] = d;
                        self.steady[k] = true;
                    }
                }
                // Encoders see every step (and lateral slip moves the truth).
                Some(o) => {
                    let before = *pose;
                    r.model.step(pose, dt);
                    o.observe(&r.model, &before, pose, dt);
                }
            }
            r.rolled = next;
        }
    }
}

#[cfg(feature = "parallel")]
fn step_all(p: Parts<'_>, dt: f64, next: u64) {
    use rayon::prelude::*;
    p.poses
        .par_chunks_mut(CHUNK)
        .zip(p.deltas.par_chunks_mut(CHUNK))
        .zip(p.steady.par_chunks_mut(CHUNK))
        .zip(p.robots.par_chunks_mut(CHUNK))
        .zip(p.odometry.par_chunks_mut(CHUNK))
        .for_each(|((((poses, deltas), steady), robots), odometry)| {
            Parts {
                poses,
                deltas,
                steady,
                robots,
                odometry,
            }
            .step(dt, next)
        });
}

#[cfg(not(feature = "parallel"))]
fn step_all(p: Parts<'_>, dt: f64, next: u64) {
    p.step(dt, next);
}
