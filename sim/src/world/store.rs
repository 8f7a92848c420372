//! One store per drive type: its robots' columns, and the step over a run of them.

use super::{bytes, Memory, Robot};
use crate::drive::{self, DriveModel, Model, Slot, Stored};

use crate::odometry::Odometry;
use crate::se2;
use fleetsim_proto::columns::Row;
use fleetsim_proto::{
    Command, DriveKind, DriveSpec, ErrorCode, OdometrySpec, Pose, ProtoError, RobotState,
};
use nalgebra::Isometry2;

/// Flag bits: the robot is steady (its state changes only by rolling its wheels, and its
/// wheel angles are as of its roll mark); the last command was clamped; the inputs came
/// from a command that has since expired (or none came yet).
const STEADY: u8 = 1;
const SATURATED: u8 = 2;
const EXPIRED: u8 = 4;
/// A steady robot's cached displacement holds (for dt = `Clock::delta_dt`). It is set at
/// a robot's second steady step, so that a robot given new inputs before every step
/// never writes one: its step writes its pose and flags only.
const CACHED: u8 = 32;
/// A step would have made the robot's pose or twist non-finite: it was undone and the
/// robot stopped (reported once by [`AnyStore::take_non_finite`]).
const NON_FINITE: u8 = 8;
/// A guarded step moved the robot further than its contact budget allows: the world's
/// contact pass must check this step (see [`Guard`]).
const BREACH: u8 = 16;

/// A robot's contact guard, kept while the world checks contact: how much farther (m)
/// its reference point may travel before it could leave the disc it has claimed
/// (`crate::world::contact`), and since when its `before` pose holds (see
/// [`AnyStore::before`]). A budget below 0 makes every step a breach; 0 lets the robot
/// stand still unchecked. Read and written by every step, so kept small; the poses
/// apart, written only by the steps that need to.
#[derive(Debug, Clone, Copy)]
pub(super) struct Guard {
    pub(super) budget: f64,
    /// The footprint's reach, rounded up: how far its farthest point is from the
    /// reference point.
    lever: f32,
    /// The step (modulo 2³²) after which the robot stood at its `before` pose.
    from: u32,
    /// What a step of the cached displacement spends ([`Guard::cost`]; while cached).
    cached: f64,
}

/// The most cached steps a robot's `before` pose is behind: a cached step that would
/// leave it further behind writes it afresh.
const REPLAY: u32 = 8;

impl Guard {
    /// A guard that breaches at the next step, whatever the robot does.
    pub(super) fn breached() -> Guard {
        Guard {
            budget: -1.0,
            lever: 0.0,
            from: 0,
            cached: 0.0,
        }
    }

    /// What a step that moved the reference point by `chord` (m) and turned the robot
    /// by `turn` (|Δ(cos θ, sin θ)|) spends: no point of the footprint moved farther
    /// from where it was than `chord + turn·lever` (a chord of its own arc), nor strayed
    /// farther along the arc.
    #[inline]
    fn cost(&self, chord: f64, turn: f64) -> f64 {
        chord + turn * f64::from(self.lever)
    }

    /// [`Guard::cost`] of a step by displacement `d`, kept for the cached steps.
    #[inline]
    fn cache(&mut self, d: &Isometry2<f64>) {
        let identity = nalgebra::UnitComplex::identity();
        self.cached = self.cost(d.translation.vector.norm(), turn(&d.rotation, &identity));
    }

    /// Spend a step that cost `d` ([`Guard::cost`]): `true` if the budget did not
    /// suffice (a breach). The budget shrinks by a few ulps more, so rounding never lets
    /// a robot creep past it.
    #[inline]
    fn spend(&mut self, d: f64) -> bool {
        if self.budget < d {
            self.budget = -1.0;
            return true;
        }
        self.budget = (self.budget - d) * (1.0 - 4.0 * f64::EPSILON);
        false
    }
}

/// |Δ(cos θ, sin θ)| between two rotations.
#[inline]
fn turn(a: &nalgebra::UnitComplex<f64>, b: &nalgebra::UnitComplex<f64>) -> f64 {
    let (x, y) = (a.re - b.re, a.im - b.im);
    (x * x + y * y).sqrt()
}

/// The parameters and command timeout shared by robots of one store.
#[derive(Debug, Clone, Copy)]
pub(super) struct Class<M: DriveModel> {
    params: M,
    /// `params.prepare(prepared_dt)`: what a step needs of the parameters alone.
    prepared: M::Prepared,
    /// The step the class was prepared for (NaN: none yet).
    prepared_dt: f64,
    timeout: f64,
    /// The spec named `timeout` (rather than taking the world's default).
    timeout_given: bool,
    /// Robots of this class; 0: free for reuse.
    users: u32,
}

/// A model's state and inputs, without its parameters.
#[derive(Debug, Clone, Copy)]
struct Motion<M: DriveModel> {
    state: M::State,
    input: M::Input,
}

impl<M: DriveModel> Motion<M> {
    fn rest() -> Self {
        Motion {
            state: M::State::default(),
            input: M::Input::default(),
        }
    }
}

/// The world's step count and the dt of the cached displacements, which a store needs to
/// roll a steady robot's wheel angles.
#[derive(Debug, Clone, Copy)]
pub(super) struct Clock {
    pub(super) steps: u64,
    pub(super) delta_dt: f64,
}

impl Clock {
    /// The step count as kept in a store's roll marks: modulo 2³², and the world settles
    /// every steady robot each 2³¹ steps, so that a mark is never further behind.
    fn now(self) -> u32 {
        self.steps as u32
    }

    /// Seconds of steady motion since roll mark `rolled`.
    fn since(self, rolled: u32) -> f64 {
        f64::from(self.now().wrapping_sub(rolled)) * self.delta_dt
    }
}

/// Steps to take: `count` of `dt` each, the first of them with roll mark `first`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Steps {
    pub(super) dt: f64,
    pub(super) first: u32,
    pub(super) count: u32,
}

/// Everything a store keeps of a new robot.
pub(super) struct Entry {
    pub(super) model: Model,
    pub(super) pose: Pose,
    pub(super) timeout: f64,
    pub(super) timeout_given: bool,
    pub(super) stamp: f64,
    pub(super) odometry: Option<Odometry>,
}

/// The parts of a robot's spec a store keeps (the world adds the id and server).
pub(super) struct Parts {
    pub(super) drive: DriveSpec,
    pub(super) pose: Pose,
    pub(super) command_timeout: Option<f64>,
    pub(super) odometry: Option<OdometrySpec>,
}

/// One store, whatever its drive type: what the world asks of it. Robots are addressed
/// by their dense index `i` in the store.
pub(super) trait AnyStore: Send + Sync + std::fmt::Debug {
    fn len(&self) -> usize;
    fn kind(&self) -> DriveKind;
    fn reserve(&mut self, n: usize);
    /// Add a robot at index `len()`; `model` is of this store's drive type.
    fn push(&mut self, e: Entry, clock: Clock) -> Result<(), ProtoError>;
    /// Remove robot `i`, moving the last robot into its place; returns the removed
    /// robot's spec parts and the arena offset of the moved robot's id.
    fn swap_remove(&mut self, i: usize) -> (Parts, Option<u32>);
    fn parts(&self, i: usize) -> Parts;
    fn id_at(&self, i: usize) -> u32;
    fn id_ats_mut(&mut self) -> &mut [u32];
    fn pose(&self, i: usize) -> &Isometry2<f64>;
    fn robot(&self, i: usize, clock: Clock) -> Robot;
    fn state(&self, i: usize, id: &str, time: f64, clock: Clock) -> RobotState;
    /// Robot `i`'s state as a columnar frame carries it (`stalled` left false).
    fn row<'a>(&self, i: usize, id: &'a str, clock: Clock) -> Row<'a>;
    /// The first half of a batch of commands, all or none: each of `items` (robot index,
    /// command) checked and its inputs worked out, from the robot as it stands, and kept
    /// for [`AnyStore::commit`]; nothing applied. `Err` names the place in `items` of
    /// the first command refused (then nothing is kept).
    fn stage(
        &mut self,
        items: &[(usize, &Command)],
        clock: Clock,
    ) -> Result<(), (usize, ProtoError)>;
    /// Apply what [`AnyStore::stage`] kept, in order, stamped `stamp`; the least
    /// positive command timeout among those robots (`INFINITY`: none).
    fn commit(&mut self, stamp: f64, clock: Clock) -> f64;
    /// Drop what [`AnyStore::stage`] kept.
    fn discard(&mut self);
    /// Whether [`AnyStore::command`] would take this command now (nothing changes).
    fn check(&self, i: usize, cmd: &Command, clock: Clock) -> Result<(), ProtoError>;
    /// Apply a command; returns the robot's command timeout.
    fn command(
        &mut self,
        i: usize,
        cmd: &Command,
        stamp: f64,
        clock: Clock,
    ) -> Result<f64, ProtoError>;
    fn stop(&mut self, i: usize, clock: Clock);
    /// Stop robot `i` dead (a contact): its inputs stopped and its wheels at rest.
    fn halt(&mut self, i: usize, clock: Clock);
    /// Put robot `i` at `pose`, a contact's `fraction` of the way along its last step,
    /// keeping its inputs; its odometry takes that step back and counts the motion to
    /// `pose` instead, and its wheels turn only that fraction of the step: a steady
    /// robot's roll to the contact's time, and (with guards) a robot whose step was a
    /// moving one goes back to its motion before the step and rolls on at its rates then.
    fn place(&mut self, i: usize, pose: Isometry2<f64>, fraction: f64, clock: Clock);
    /// Stop the robots whose command is older than their timeout; push their id offsets,
    /// and lower `next` to the earliest time another robot's command could expire.
    fn stop_stale(&mut self, now: f64, clock: Clock, out: &mut Vec<u32>, next: &mut f64);
    fn restamp(&mut self, stamp: f64);
    /// Every robot back to its spawn pose and rest; `seed` gives the odometry stream of
    /// the robot whose id is at an arena offset.
    fn reset(&mut self, stamp: f64, seed: &dyn Fn(u32) -> u64);
    /// Roll every steady robot's wheel angles to now; `unsteady`: drop the caches too.
    fn settle_all(&mut self, clock: Clock, unsteady: bool);
    fn odometry(&self, i: usize) -> Option<&Odometry>;
    /// Add the bytes of each column's allocation to `out` (see [`World::memory`]).
    fn memory(&self, out: &mut Memory);
    fn reset_odometry(&mut self, i: usize, pose: Option<Isometry2<f64>>);
    /// Push the id offsets of the robots a step stopped for a non-finite state since
    /// the last call (see [`NON_FINITE`]).
    fn take_non_finite(&mut self, out: &mut Vec<u32>);
    /// Take these steps, every robot.
    fn step(&mut self, steps: Steps);
    /// The same, as tasks of at most [`CHUNK`] robots each, pushed to `out`.
    #[cfg(feature = "parallel")]
    fn step_tasks<'s>(&'s mut self, steps: Steps, out: &mut Vec<Task<'s>>);
    /// Keep a [`Guard`] per robot (every step then spends its budget, flags a breach,
    /// and keeps where the robot stood: [`AnyStore::before`]), or drop the guards.
    /// Turning them on breaches all.
    fn set_guarded(&mut self, on: bool);
    /// Every guard breached (at the next step).
    fn breach_all(&mut self);
    fn guard(&self, i: usize) -> Option<&Guard>;
    /// Where robot `i` stood before the last step (with guards): its `before` pose, with
    /// its cached displacement composed for each cached step since, as those steps
    /// composed it (at most [`REPLAY`]); the same bits as the pose before the step.
    fn before(&self, i: usize, clock: Clock) -> Option<Isometry2<f64>>;
    fn set_budget(&mut self, i: usize, budget: f64, lever: f64);
    /// Push the indices of the robots whose last step breached their guard, clearing
    /// the flag.
    fn take_breaches(&mut self, out: &mut Vec<usize>);
}

/// A store's columns.
#[derive(Debug)]
struct Store<M: Stored> {
    /// Whether these robots have odometry (then `odometry` runs beside the other columns).
    odometric: bool,
    /// `world_from_robot` of each robot.
    poses: Vec<Isometry2<f64>>,
    /// The per-step displacement of each steady robot (for dt = `Clock::delta_dt`).
    deltas: Vec<Isometry2<f64>>,
    flags: Vec<u8>,
    /// While a robot is steady its wheel angles are as of its roll mark.
    motion: Vec<Motion<M>>,
    /// Index into `classes`.
    class: Vec<u32>,
    /// When the last command arrived.
    stamps: Vec<f64>,
    /// The step (modulo 2³²) up to which the wheel angles are current.
    rolled: Vec<u32>,
    spawn: Vec<Pose>,
    /// Offset of the robot's id in the world's id arena.
    id_at: Vec<u32>,
    odometry: Vec<Odometry>,
    /// Empty, or one per robot while the world checks contact.
    guard: Vec<Guard>,
    /// Beside `guard`: where each robot stood after step `Guard::from`.
    befores: Vec<Isometry2<f64>>,
    /// Beside `guard`, where robots take moving steps (a drive that is not kinematic, or
    /// robots with encoders): each robot's motion before its last moving step (a
    /// contact puts it back, see [`AnyStore::place`]).
    wases: Vec<Motion<M>>,
    guarded: bool,
    /// What a batch of commands staged ([`AnyStore::stage`]): robot, its state rolled
    /// up to the batch's clock, inputs, saturated.
    staged: Vec<(usize, M::State, M::Input, bool)>,
    classes: Vec<Class<M>>,
    free_classes: Vec<u32>,
    /// The class given last (a fleet's robots arrive together).
    last_class: u32,
    /// Set by a step that stopped a robot for a non-finite state.
    alarm: std::sync::atomic::AtomicBool,
}

/// Call one `Vec` method on every column of a store (on `odometry` only where the store
/// has it), so that a column added to [`Store`] is listed once.
macro_rules! every_column {
    ($store:ident, $method:ident($($arg:expr),*)) => {{
        $store.poses.$method($($arg),*);
        $store.deltas.$method($($arg),*);
        $store.flags.$method($($arg),*);
        $store.motion.$method($($arg),*);
        $store.class.$method($($arg),*);
        $store.stamps.$method($($arg),*);
        $store.rolled.$method($($arg),*);
        $store.spawn.$method($($arg),*);
        $store.id_at.$method($($arg),*);
        if $store.odometric {
            $store.odometry.$method($($arg),*);
        }
        if $store.guarded {
            $store.guard.$method($($arg),*);
            $store.befores.$method($($arg),*);
            if $store.keeps_wases() {
                $store.wases.$method($($arg),*);
            }
        }
    }};
}

/// How many of the classes made last a new robot is compared with.
const RECENT_CLASSES: usize = 8;

impl<M: Stored> Store<M> {
    /// Whether these robots take moving steps, so that guards keep their motion before
    /// each ([`Store::wases`]): a drive that is not kinematic, or robots with encoders.
    fn keeps_wases(&self) -> bool {
        !M::KINEMATIC || self.odometric
    }

    fn new(odometric: bool) -> Self {
        Store {
            odometric,
            poses: Vec::new(),
            deltas: Vec::new(),
            flags: Vec::new(),
            motion: Vec::new(),
            class: Vec::new(),
            stamps: Vec::new(),
            rolled: Vec::new(),
            spawn: Vec::new(),
            id_at: Vec::new(),
            odometry: Vec::new(),
            guard: Vec::new(),
            befores: Vec::new(),
            wases: Vec::new(),
            guarded: false,
            staged: Vec::new(),
            classes: Vec::new(),
            free_classes: Vec::new(),
            last_class: 0,
            alarm: std::sync::atomic::AtomicBool::new(false),
        }
    }

    fn class_of(&self, i: usize) -> &Class<M> {
        &self.classes[self.class[i] as usize]
    }

    /// The class for these parameters: a live one that has them alike, or a new one.
    /// (Parameters compare as numbers: −0.0 and 0.0 share a class.)
    fn class_for(&mut self, params: M, timeout: f64, timeout_given: bool) -> u32 {
        let same = |c: &Class<M>| {
            c.users > 0
                && c.params == params
                && c.timeout.to_bits() == timeout.to_bits()
                && c.timeout_given == timeout_given
        };
        let n = self.classes.len();
        let found = std::iter::once(self.last_class as usize)
            .chain((n.saturating_sub(RECENT_CLASSES)..n).rev())
            .find(|&k| self.classes.get(k).is_some_and(same));
        let k = match found {
            Some(k) => {
                self.classes[k].users += 1;
                k as u32
            }
            None => {
                let c = Class {
                    params,
                    prepared: M::Prepared::default(),
                    prepared_dt: f64::NAN,
                    timeout,
                    timeout_given,
                    users: 1,
                };
                match self.free_classes.pop() {
                    Some(k) => {
                        self.classes[k as usize] = c;
                        k
                    }
                    None => {
                        self.classes.push(c);
                        n as u32
                    }
                }
            }
        };
        self.last_class = k;
        k
    }

    fn release(&mut self, k: u32) {
        let c = &mut self.classes[k as usize];
        c.users -= 1;
        if c.users == 0 {
            self.free_classes.push(k);
        }
    }

    fn slot(&self, i: usize, m: Motion<M>) -> Slot<M> {
        Slot {
            params: self.class_of(i).params,
            state: m.state,
            input: m.input,
        }
    }

    /// Robot `i`'s state and inputs with its wheel angles rolled up to now.
    fn current(&self, i: usize, clock: Clock) -> Motion<M> {
        let mut m = self.motion[i];
        if self.flags[i] & STEADY != 0 && self.rolled[i] != clock.now() {
            self.class_of(i).params.roll_steady(
                &mut m.state,
                &m.input,
                clock.since(self.rolled[i]),
            );
        }
        m
    }

    /// Roll a steady robot's wheel angles up to now.
    fn settle(&mut self, i: usize, clock: Clock) {
        self.motion[i] = self.current(i, clock);
        self.rolled[i] = clock.now();
    }

    /// Robot `i` (settled) takes new inputs from a command stamped `stamp`: no longer
    /// expired, unless they are the ones its watchdog would give it (a `stop`: nothing
    /// is left to expire, and no timeout is reported for it); saturated as the command's
    /// inverse kinematics said.
    fn take_input(&mut self, i: usize, input: M::Input, saturated: bool, stamp: f64) {
        let at_rest = self.class_of(i).params.stop(&self.motion[i].state, &input) == input;
        self.motion[i].input = input;
        let f = &mut self.flags[i];
        *f &= !(EXPIRED | SATURATED);
        if at_rest {
            *f |= EXPIRED;
        }
        if saturated {
            *f |= SATURATED;
        }
        self.stamps[i] = stamp;
    }

    /// Robot `i`'s state rolled up to now and the inputs `cmd` gives it there, with
    /// whether they are saturated: as [`AnyStore::command`] works them out.
    fn worked_out(
        &self,
        i: usize,
        cmd: &Command,
        clock: Clock,
    ) -> Result<(M::State, M::Input, bool), ProtoError> {
        let m = self.current(i, clock);
        let (input, saturated) =
            drive::command_input(&self.class_of(i).params, &m.state, &m.input, cmd)?;
        Ok((m.state, input, saturated))
    }

    /// Settle robot `i` and drop its cached displacement (its inputs are about to change).
    fn unsteady(&mut self, i: usize, clock: Clock) {
        self.settle(i, clock);
        self.flags[i] &= !(STEADY | CACHED);
    }

    /// The columns a step of `dt` writes, and the classes it reads, each prepared for
    /// `dt` (once per class and step size).
    fn cols(&mut self, dt: f64) -> (Cols<'_, M>, &[Class<M>]) {
        for c in &mut self.classes {
            if c.users > 0 && c.prepared_dt.to_bits() != dt.to_bits() {
                c.prepared = c.params.prepare(dt);
                c.prepared_dt = dt;
            }
        }
        let Store {
            poses,
            deltas,
            flags,
            motion,
            class,
            rolled,
            odometry,
            guard,
            befores,
            wases,
            classes,
            alarm,
            ..
        } = self;
        let cols = Cols {
            poses,
            deltas,
            flags,
            motion,
            class,
            rolled,
            odometry,
            guard,
            befores,
            wases,
            alarm,
        };
        (cols, classes)
    }
}

impl<M: Stored> AnyStore for Store<M> {
    fn len(&self) -> usize {
        self.poses.len()
    }

    fn kind(&self) -> DriveKind {
        M::KIND
    }

    fn reserve(&mut self, n: usize) {
        every_column!(self, reserve(n));
    }

    fn push(&mut self, e: Entry, clock: Clock) -> Result<(), ProtoError> {
        let internal = || {
            ProtoError::new(
                ErrorCode::Internal,
                format!("a {} robot filed in the wrong store", e.model.kind()),
            )
        };
        let slot = M::unwrap(e.model).ok_or_else(internal)?;
        if e.odometry.is_some() != self.odometric {
            return Err(internal());
        }
        let k = self.class_for(slot.params, e.timeout, e.timeout_given);
        self.poses.push(e.pose.to_isometry());
        self.deltas.push(Isometry2::identity());
        self.flags.push(EXPIRED);
        self.motion.push(Motion {
            state: slot.state,
            input: slot.input,
        });
        self.class.push(k);
        self.stamps.push(e.stamp);
        self.rolled.push(clock.now());
        self.spawn.push(e.pose);
        self.id_at.push(u32::MAX);
        self.odometry.extend(e.odometry);
        if self.guarded {
            self.guard.push(Guard::breached());
            self.befores.push(e.pose.to_isometry());
            if self.keeps_wases() {
                self.wases.push(Motion {
                    state: slot.state,
                    input: slot.input,
                });
            }
        }
        Ok(())
    }

    fn swap_remove(&mut self, i: usize) -> (Parts, Option<u32>) {
        let parts = self.parts(i);
        let k = self.class[i];
        every_column!(self, swap_remove(i));
        self.release(k);
        (parts, self.id_at.get(i).copied())
    }

    fn parts(&self, i: usize) -> Parts {
        let c = self.class_of(i);
        Parts {
            drive: c.params.spec(),
            pose: self.spawn[i],
            command_timeout: c.timeout_given.then_some(c.timeout),
            odometry: self.odometry.get(i).map(|o| o.spec().clone()),
        }
    }

    fn id_at(&self, i: usize) -> u32 {
        self.id_at[i]
    }

    fn id_ats_mut(&mut self) -> &mut [u32] {
        &mut self.id_at
    }

    fn pose(&self, i: usize) -> &Isometry2<f64> {
        &self.poses[i]
    }

    fn robot(&self, i: usize, clock: Clock) -> Robot {
        let c = self.class_of(i);
        Robot {
            model: M::wrap(self.slot(i, self.current(i, clock))),
            saturated: self.flags[i] & SATURATED != 0,
            expired: self.flags[i] & EXPIRED != 0,
            timeout: c.timeout,
            cmd_stamp: self.stamps[i],
        }
    }

    fn state(&self, i: usize, id: &str, time: f64, clock: Clock) -> RobotState {
        let r = self.row(i, id, clock);
        RobotState {
            id: id.to_string(),
            time,
            pose: r.pose,
            twist: r.twist,
            saturated: r.saturated,
            stalled: false,
            contacts: Vec::new(),
            drive: r.drive,
        }
    }

    fn row<'a>(&self, i: usize, id: &'a str, clock: Clock) -> Row<'a> {
        let m = self.current(i, clock);
        let p = &self.class_of(i).params;
        Row {
            id,
            pose: Pose::from_isometry(&self.poses[i]),
            twist: p.forward(&m.state, &m.input),
            saturated: self.flags[i] & SATURATED != 0,
            stalled: false,
            drive: p.report(&m.state, &m.input),
        }
    }

    fn command(
        &mut self,
        i: usize,
        cmd: &Command,
        stamp: f64,
        clock: Clock,
    ) -> Result<f64, ProtoError> {
        // A refused command leaves the inputs as they were (and only the cache dropped).
        self.unsteady(i, clock);
        let mut s = self.slot(i, self.motion[i]);
        let saturated = s.command(cmd)?;
        self.take_input(i, s.input, saturated, stamp);
        Ok(self.class_of(i).timeout)
    }

    fn check(&self, i: usize, cmd: &Command, clock: Clock) -> Result<(), ProtoError> {
        self.worked_out(i, cmd, clock).map(|_| ())
    }

    fn stage(
        &mut self,
        items: &[(usize, &Command)],
        clock: Clock,
    ) -> Result<(), (usize, ProtoError)> {
        self.staged.clear();
        self.staged.reserve(items.len());
        for (k, &(i, cmd)) in items.iter().enumerate() {
            match self.worked_out(i, cmd, clock) {
                Ok((state, input, saturated)) => self.staged.push((i, state, input, saturated)),
                Err(e) => {
                    self.staged.clear();
                    return Err((k, e));
                }
            }
        }
        Ok(())
    }

    fn commit(&mut self, stamp: f64, clock: Clock) -> f64 {
        let mut least = f64::INFINITY;
        let staged = std::mem::take(&mut self.staged);
        for &(i, state, input, saturated) in &staged {
            // `unsteady`, with the state `stage` rolled up to the same clock (a robot
            // commanded twice in a batch rolls once: the second finds it settled).
            self.motion[i].state = state;
            self.rolled[i] = clock.now();
            self.flags[i] &= !(STEADY | CACHED);
            self.take_input(i, input, saturated, stamp);
            let t = self.class_of(i).timeout;
            if t > 0.0 {
                least = least.min(t);
            }
        }
        // Keep the allocation for the next batch.
        self.staged = staged;
        self.staged.clear();
        least
    }

    fn discard(&mut self) {
        self.staged.clear();
    }

    fn place(&mut self, i: usize, pose: Isometry2<f64>, fraction: f64, clock: Clock) {
        self.poses[i] = pose;
        // The encoders count the step up to the contact only (a robot with encoders
        // takes moving steps: its state is the step's).
        if self.odometric {
            let model = M::wrap(self.slot(i, self.motion[i]));
            if let Some(o) = self.odometry.get_mut(i) {
                o.retake(&model, &pose);
            }
        }
        // The part of the step not taken (s).
        let short = (1.0 - fraction.clamp(0.0, 1.0)) * clock.delta_dt;
        let p = self.class_of(i).params;
        if self.rolled[i] == clock.now() {
            // Its last step was a moving one, which wrote its state.
            if let Some(was) = self.wases.get(i).copied() {
                let mut m = was;
                p.roll_steady(&mut m.state, &m.input, clock.delta_dt - short);
                self.motion[i].state = m.state;
            }
        } else if self.flags[i] & STEADY != 0 {
            // Steady through the step: its wheels roll up to the contact, not to now.
            let t = clock.since(self.rolled[i]) - short;
            let m = &mut self.motion[i];
            p.roll_steady(&mut m.state, &m.input, t.max(0.0));
        }
        self.rolled[i] = clock.now();
        self.flags[i] &= !(STEADY | CACHED);
    }

    fn stop(&mut self, i: usize, clock: Clock) {
        self.unsteady(i, clock);
        let p = self.class_of(i).params;
        let m = &mut self.motion[i];
        m.input = p.stop(&m.state, &m.input);
        self.flags[i] = (self.flags[i] & !SATURATED) | EXPIRED;
    }

    fn halt(&mut self, i: usize, clock: Clock) {
        self.stop(i, clock);
        let p = self.class_of(i).params;
        let m = &mut self.motion[i];
        m.state = p.halted(&m.state);
    }

    fn stop_stale(&mut self, now: f64, clock: Clock, out: &mut Vec<u32>, next: &mut f64) {
        for i in 0..self.len() {
            if self.flags[i] & EXPIRED != 0 {
                continue;
            }
            let timeout = self.class_of(i).timeout;
            if timeout <= 0.0 {
                continue;
            }
            if now - self.stamps[i] > timeout {
                self.stop(i, clock);
                out.push(self.id_at[i]);
            } else {
                *next = next.min(self.stamps[i] + timeout);
            }
        }
    }

    fn restamp(&mut self, stamp: f64) {
        self.stamps.fill(stamp);
    }

    fn reset(&mut self, stamp: f64, seed: &dyn Fn(u32) -> u64) {
        for i in 0..self.len() {
            let pose = self.spawn[i].to_isometry();
            self.motion[i] = Motion::rest();
            self.poses[i] = pose;
            self.flags[i] = EXPIRED;
            self.stamps[i] = stamp;
            self.rolled[i] = 0;
            if self.odometric {
                let model = M::wrap(self.slot(i, Motion::rest()));
                let spec = self.odometry[i].spec().clone();
                self.odometry[i] = Odometry::new(&spec, &model, pose, seed(self.id_at[i]));
            }
        }
    }

    fn settle_all(&mut self, clock: Clock, unsteady: bool) {
        for i in 0..self.len() {
            self.settle(i, clock);
            if unsteady {
                self.flags[i] &= !(STEADY | CACHED);
            }
        }
    }

    fn odometry(&self, i: usize) -> Option<&Odometry> {
        self.odometry.get(i)
    }

    fn memory(&self, out: &mut Memory) {
        out.pose += bytes(&self.poses) + bytes(&self.deltas) + bytes(&self.flags);
        out.motion += bytes(&self.motion);
        out.robot += bytes(&self.class)
            + bytes(&self.stamps)
            + bytes(&self.rolled)
            + bytes(&self.spawn)
            + bytes(&self.id_at);
        out.odometry += bytes(&self.odometry);
        out.pose += bytes(&self.guard) + bytes(&self.befores) + bytes(&self.wases);
        out.classes += bytes(&self.classes) + bytes(&self.free_classes);
    }

    fn reset_odometry(&mut self, i: usize, pose: Option<Isometry2<f64>>) {
        let to = pose.unwrap_or(self.poses[i]);
        if let Some(o) = self.odometry.get_mut(i) {
            o.reset(to);
        }
    }

    fn take_non_finite(&mut self, out: &mut Vec<u32>) {
        if !self.alarm.swap(false, std::sync::atomic::Ordering::Relaxed) {
            return;
        }
        let id_at = &self.id_at;
        take_flag(&mut self.flags, NON_FINITE, |i| out.push(id_at[i]));
    }

    fn step(&mut self, steps: Steps) {
        let (cols, classes) = self.cols(steps.dt);
        cols.step(classes, steps);
    }

    #[cfg(feature = "parallel")]
    fn step_tasks<'s>(&'s mut self, steps: Steps, out: &mut Vec<Task<'s>>) {
        let (mut rest, classes) = self.cols(steps.dt);
        while !rest.poses.is_empty() {
            let at = CHUNK.min(rest.poses.len());
            let (chunk, tail) = rest.split(at);
            out.push(Box::new(move || chunk.step(classes, steps)));
            rest = tail;
        }
    }

    fn set_guarded(&mut self, on: bool) {
        self.guarded = on;
        (self.guard, self.befores) = if on {
            (
                vec![Guard::breached(); self.poses.len()],
                self.poses.clone(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        self.wases = if on && self.keeps_wases() {
            self.motion.clone()
        } else {
            Vec::new()
        };
        for f in &mut self.flags {
            *f &= !BREACH;
        }
    }

    fn breach_all(&mut self) {
        for g in &mut self.guard {
            g.budget = -1.0;
        }
    }

    fn guard(&self, i: usize) -> Option<&Guard> {
        self.guard.get(i)
    }

    fn before(&self, i: usize, clock: Clock) -> Option<Isometry2<f64>> {
        let g = self.guard.get(i)?;
        let mut p = *self.befores.get(i)?;
        // Only cached steps since `from` (any other writes `before`), each composing
        // the displacement cached now.
        let behind = clock.now().wrapping_sub(1).wrapping_sub(g.from).min(REPLAY);
        for _ in 0..behind {
            se2::compose(&mut p, &self.deltas[i]);
        }
        Some(p)
    }

    fn set_budget(&mut self, i: usize, budget: f64, lever: f64) {
        if let Some(g) = self.guard.get_mut(i) {
            g.budget = budget;
            g.lever = super::claims::up(lever);
            g.cache(&self.deltas[i]);
        }
    }

    fn take_breaches(&mut self, out: &mut Vec<usize>) {
        take_flag(&mut self.flags, BREACH, |i| out.push(i));
    }
}

/// Clear flag `bit` wherever it is set, calling `hit` with each such index in order:
/// eight flags to a word, so that a scan that finds few costs little.
fn take_flag(flags: &mut [u8], bit: u8, mut hit: impl FnMut(usize)) {
    let mask = u64::from_ne_bytes([bit; 8]);
    let tail = flags.len() - flags.len() % 8;
    let mut take = |at: usize, run: &mut [u8]| {
        for (j, f) in run.iter_mut().enumerate() {
            if *f & bit != 0 {
                *f &= !bit;
                hit(at + j);
            }
        }
    };
    let (words, rest) = flags.split_at_mut(tail);
    for (c, word) in words.chunks_exact_mut(8).enumerate() {
        let w = <[u8; 8]>::try_from(&*word).map_or(mask, u64::from_ne_bytes);
        if w & mask != 0 {
            take(8 * c, word);
        }
    }
    take(tail, rest);
}

/// Robots of a kinematic drive stepped side by side ([`Cols::lanes`]).
const LANES: usize = 4;

/// Robots per rayon task: large enough to amortise scheduling, small enough to balance.
#[cfg(feature = "parallel")]
pub(super) const CHUNK: usize = 4096;

/// One run of robots to step.
#[cfg(feature = "parallel")]
pub(super) type Task<'s> = Box<dyn FnOnce() + Send + 's>;

/// The columns a step writes (and reads), for a run of robots of one store.
struct Cols<'a, M: Stored> {
    poses: &'a mut [Isometry2<f64>],
    deltas: &'a mut [Isometry2<f64>],
    flags: &'a mut [u8],
    motion: &'a mut [Motion<M>],
    class: &'a [u32],
    rolled: &'a mut [u32],
    /// Empty, or one per robot.
    odometry: &'a mut [Odometry],
    /// Empty, or one per robot (both).
    guard: &'a mut [Guard],
    befores: &'a mut [Isometry2<f64>],
    /// Empty, or one per robot ([`Store::wases`]).
    wases: &'a mut [Motion<M>],
    alarm: &'a std::sync::atomic::AtomicBool,
}

impl<'a, M: Stored> Cols<'a, M> {
    /// The first `at` robots and the rest.
    #[cfg(feature = "parallel")]
    fn split(self, at: usize) -> (Cols<'a, M>, Cols<'a, M>) {
        let (p0, p1) = self.poses.split_at_mut(at);
        let (d0, d1) = self.deltas.split_at_mut(at);
        let (f0, f1) = self.flags.split_at_mut(at);
        let (m0, m1) = self.motion.split_at_mut(at);
        let (c0, c1) = self.class.split_at(at);
        let (r0, r1) = self.rolled.split_at_mut(at);
        let (o0, o1) = if self.odometry.is_empty() {
            (Default::default(), Default::default())
        } else {
            self.odometry.split_at_mut(at)
        };
        let (g0, g1) = if self.guard.is_empty() {
            (Default::default(), Default::default())
        } else {
            self.guard.split_at_mut(at)
        };
        let (b0, b1) = if self.befores.is_empty() {
            (Default::default(), Default::default())
        } else {
            self.befores.split_at_mut(at)
        };
        let (w0, w1) = if self.wases.is_empty() {
            (Default::default(), Default::default())
        } else {
            self.wases.split_at_mut(at)
        };
        (
            Cols {
                poses: p0,
                deltas: d0,
                flags: f0,
                motion: m0,
                class: c0,
                rolled: r0,
                odometry: o0,
                guard: g0,
                befores: b0,
                wases: w0,
                alarm: self.alarm,
            },
            Cols {
                poses: p1,
                deltas: d1,
                flags: f1,
                motion: m1,
                class: c1,
                rolled: r1,
                odometry: o1,
                guard: g1,
                befores: b1,
                wases: w1,
                alarm: self.alarm,
            },
        )
    }

    /// Take these steps: the whole run one step, then the next. The run stays in cache
    /// from one step to the next, and its robots are independent, so the steps of
    /// neighbouring robots overlap in the CPU. (Robot by robot, each compose would wait
    /// for the one before.) The result is the same, bit for bit, as taking each step
    /// across the whole fleet.
    ///
    /// With guards (contact on), each robot's guard spends the step's chord, the
    /// straight distance its reference point moved, flagging a breach (along the step's
    /// arc the point stays within one chord of where it began), and keeps where it stood
    /// ([`AnyStore::before`]).
    #[inline]
    fn step(self, classes: &[Class<M>], steps: Steps) {
        if self.guard.is_empty() {
            self.run::<false>(classes, steps);
        } else {
            self.run::<true>(classes, steps);
        }
    }

    #[inline]
    fn run<const GUARD: bool>(mut self, classes: &[Class<M>], steps: Steps) {
        let dt = steps.dt;
        let n = self.poses.len();
        for j in 0..steps.count {
            let mark = steps.first.wrapping_add(j);
            let mut k = 0;
            while k < n {
                // A kinematic drive's newly commanded robots, LANES at a time.
                if M::KINEMATIC
                    && self.flags[k] & CACHED == 0
                    && self.odometry.is_empty()
                    && k + LANES <= n
                    && self.flags[k..k + LANES].iter().fold(0, |a, f| a | f) & CACHED == 0
                {
                    self.lanes::<GUARD>(classes, k, dt, mark);
                    k += LANES;
                } else {
                    self.one::<GUARD>(classes, k, dt, mark);
                    k += 1;
                }
            }
        }
    }

    /// One step of robot `k`, roll mark `mark`.
    #[inline(always)]
    fn one<const GUARD: bool>(&mut self, classes: &[Class<M>], k: usize, dt: f64, mark: u32) {
        let pose = &mut self.poses[k];
        if self.flags[k] & CACHED != 0 {
            if GUARD {
                // A breach needs where the robot stood (the contact pass reads it), and
                // so does a `before` pose that would fall too far behind; else it
                // holds, as of `from`, with this step's displacement cached.
                let g = &mut self.guard[k];
                let breach = g.spend(g.cached);
                let prior = mark.wrapping_sub(1);
                if breach || prior.wrapping_sub(g.from) >= REPLAY {
                    g.from = prior;
                    self.befores[k] = *pose;
                }
                if breach {
                    self.flags[k] |= BREACH;
                }
            }
            crate::se2::compose(pose, &self.deltas[k]);
            return;
        }
        let class = &classes[self.class[k] as usize];
        let (p, prep) = (&class.params, &class.prepared);
        let m = &mut self.motion[k];
        let before = *pose;
        // Steady already (a kinematic drive's every step, new command or not)
        // and without encoders: the step is exactly this displacement and a roll
        // of the wheels (see `DriveModel::steady`). A robot not yet steady has
        // its wheel angles current as of the step before this one (its roll
        // mark): it becomes steady, its wheels rolling from that mark on, and
        // nothing of its state is written. At its next step, if its inputs
        // still hold, it caches the displacement. (A non-finite displacement
        // makes the composed pose non-finite: that check covers both.)
        let steady = if self.odometry.is_empty() {
            drive::steady_delta_prepared(p, prep, &m.state, &m.input, dt)
        } else {
            None
        };
        match (self.odometry.get_mut(k), steady) {
            (_, Some(d)) => {
                crate::se2::compose(pose, &d);
                self.steady_stepped::<GUARD>(classes, k, &d, &before, (mark, dt));
                return;
            }
            (None, None) => {
                // (A robot still flagged steady, whose model no longer is,
                // has its wheels rolled up to the step before first.)
                leave_steady(p, m, &mut self.flags[k], self.rolled[k], mark, dt);
                let was = *m;
                if GUARD {
                    keep_was(self.wases, k, was);
                }
                p.step_moving_prepared(prep, pose, &mut m.state, &m.input, dt);
                if !finite_motion(p, pose, m) {
                    // The last guard: no accepted spec and command should get
                    // here (their ranges are bounded); undo the step and stop.
                    undo(p, pose, m, (before, was), &mut self.flags[k], self.alarm);
                } else if p.steady_prepared(prep, &m.state, &m.input, dt) {
                    // Steady from the next step on. That step caches the displacement
                    // if the inputs still hold, as a kinematic robot's second steady
                    // step does: a robot given new inputs before every step (an
                    // Ackermann robot whose steering reached its set-point within this
                    // one) never works out a displacement it would not use. (With
                    // guards it must wait anyway: a cached step's `before` pose is
                    // composed from the step before it, which must then have moved by
                    // the same displacement.)
                    self.flags[k] |= STEADY;
                }
            }
            // Encoders see every step (and lateral slip moves the truth).
            (Some(o), None) => {
                let was = *m;
                if GUARD {
                    keep_was(self.wases, k, was);
                }
                p.step_prepared(prep, pose, &mut m.state, &m.input, dt);
                if !finite_motion(p, pose, m) {
                    undo(p, pose, m, (before, was), &mut self.flags[k], self.alarm);
                } else {
                    let model = M::wrap(Slot {
                        params: *p,
                        state: m.state,
                        input: m.input,
                    });
                    o.observe(&model, &before, pose, dt);
                }
            }
        }
        if GUARD {
            guard_step(
                (&mut self.guard[k], &mut self.befores[k]),
                &mut self.flags[k],
                mark,
                &before,
                pose,
            );
        }
        self.rolled[k] = mark;
    }

    /// One step of the `LANES` robots from `k` of a kinematic drive
    /// ([`DriveModel::KINEMATIC`]), none with a cached displacement, without odometry:
    /// [`Cols::one`]'s steady arm for each, its displacement and compose evaluated over
    /// the lanes ([`se2::exp_lanes`], [`se2::compose_lanes`]): the same bits.
    #[inline(always)]
    fn lanes<const GUARD: bool>(&mut self, classes: &[Class<M>], k: usize, dt: f64, mark: u32) {
        let Some((poses, _)) = self.poses[k..].split_first_chunk_mut::<LANES>() else {
            return;
        };
        let mut twist = [[0.0; LANES]; 3];
        for l in 0..LANES {
            let m = &self.motion[k + l];
            let t = classes[self.class[k + l] as usize]
                .params
                .forward(&m.state, &m.input);
            (twist[0][l], twist[1][l], twist[2][l]) = (t.vx, t.vy, t.omega);
        }
        let d = se2::exp_lanes(twist, dt);
        let before = *poses;
        se2::compose_lanes(poses, &d);
        for (l, before) in before.iter().enumerate() {
            self.steady_stepped::<GUARD>(classes, k + l, &se2::lane(&d, l), before, (mark, dt));
        }
    }

    /// The rest of a steady step of robot `i` by `d` from `before`, its pose composed:
    /// undone and stopped if the pose is not finite; else steady, with the displacement
    /// cached from its second steady step on; with guards, the step spent.
    #[inline(always)]
    fn steady_stepped<const GUARD: bool>(
        &mut self,
        classes: &[Class<M>],
        i: usize,
        d: &Isometry2<f64>,
        before: &Isometry2<f64>,
        (mark, dt): (u32, f64),
    ) {
        let (pose, f) = (&mut self.poses[i], &mut self.flags[i]);
        if !finite_pose(pose) {
            let p = &classes[self.class[i] as usize].params;
            let m = &mut self.motion[i];
            leave_steady(p, m, f, self.rolled[i], mark, dt);
            let was = *m;
            undo(p, pose, m, (*before, was), f, self.alarm);
            self.rolled[i] = mark;
        } else if *f & STEADY != 0 {
            self.deltas[i] = *d;
            *f |= CACHED;
            if GUARD {
                self.guard[i].cache(d);
            }
        } else {
            *f |= STEADY;
        }
        if GUARD {
            guard_step(
                (&mut self.guard[i], &mut self.befores[i]),
                f,
                mark,
                before,
                pose,
            );
        }
    }
}

/// A robot that is steady but without a cached displacement leaves its steady state:
/// its wheels rolled up to the step before `mark` (from its roll mark `rolled`).
#[inline]
fn leave_steady<M: DriveModel>(
    p: &M,
    m: &mut Motion<M>,
    flags: &mut u8,
    rolled: u32,
    mark: u32,
    dt: f64,
) {
    if *flags & STEADY != 0 {
        let steps = mark.wrapping_sub(1).wrapping_sub(rolled);
        p.roll_steady(&mut m.state, &m.input, f64::from(steps) * dt);
        *flags &= !(STEADY | CACHED);
    }
}

/// Keep robot `k`'s motion before a moving step, where its store keeps them: a contact
/// may put it back ([`AnyStore::place`]).
#[inline]
fn keep_was<M: Stored>(wases: &mut [Motion<M>], k: usize, was: Motion<M>) {
    if let Some(w) = wases.get_mut(k) {
        *w = was;
    }
}

/// Record step `mark`, from `before` to `pose`, in a robot's guard: where it stood (its
/// `before` pose, as of the step before `mark`), and its budget spent by the step's
/// chord and turn, flagging a breach.
#[inline]
fn guard_step(
    (g, at): (&mut Guard, &mut Isometry2<f64>),
    flags: &mut u8,
    mark: u32,
    before: &Isometry2<f64>,
    pose: &Isometry2<f64>,
) {
    *at = *before;
    g.from = mark.wrapping_sub(1);
    let chord = (pose.translation.vector - before.translation.vector).norm();
    if g.spend(g.cost(chord, turn(&pose.rotation, &before.rotation))) {
        *flags |= BREACH;
    }
}

/// Undo a step that went non-finite and stop the robot, flagged for the world to report.
#[inline(never)]
#[cold]
fn undo<M: DriveModel>(
    p: &M,
    pose: &mut Isometry2<f64>,
    m: &mut Motion<M>,
    (before, was): (Isometry2<f64>, Motion<M>),
    flags: &mut u8,
    alarm: &std::sync::atomic::AtomicBool,
) {
    *pose = before;
    *m = was;
    m.input = p.stop(&m.state, &m.input);
    *flags |= EXPIRED | NON_FINITE;
    alarm.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Whether a pose is finite.
#[inline]
fn finite_pose(pose: &Isometry2<f64>) -> bool {
    let (t, r) = (&pose.translation.vector, &pose.rotation);
    (t.x + t.y + r.re + r.im).is_finite()
}

/// Whether a robot's pose, state and inputs after a step are finite.
#[inline]
fn finite_motion<M: DriveModel>(p: &M, pose: &Isometry2<f64>, m: &Motion<M>) -> bool {
    finite_pose(pose) && p.finite(&m.state, &m.input)
}

/// The store of robots of `kind`, with or without odometry.
pub(super) fn store_of(kind: DriveKind, odometric: bool) -> usize {
    2 * kind as usize + usize::from(odometric)
}

/// The stores in [`store_of`] order: for each registry line, without and with odometry.
macro_rules! store_table {
    ([] $($variant:ident $module:ident $params:ident $state:ident [$($command:ident)+];)*) => {
        pub(super) fn stores() -> Vec<Box<dyn AnyStore>> {
            let mut out: Vec<Box<dyn AnyStore>> = Vec::with_capacity(2 * DriveKind::ALL.len());
            $(
                for odometric in [false, true] {
                    out.push(Box::new(Store::<crate::drive::$variant>::new(odometric)));
                    debug_assert_eq!(out.len() - 1, store_of(DriveKind::$variant, odometric));
                }
            )*
            out
        }
    };
}

fleetsim_proto::drives!(store_table);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::Differential;

    #[test]
    fn taking_a_flag_finds_and_clears_it_alone_everywhere() {
        // Lengths around the word size; the flag set at the ends, in the tail and in runs.
        for n in [0usize, 1, 7, 8, 9, 16, 23, 64, 67] {
            let mut flags: Vec<u8> = (0..n)
                .map(|i| {
                    let on = i == 0 || i + 1 == n || i % 5 == 3 || (16..20).contains(&i);
                    (i as u8 % 4) | if on { BREACH } else { 0 } | STEADY
                })
                .collect();
            let want: Vec<usize> = (0..n).filter(|&i| flags[i] & BREACH != 0).collect();
            let kept: Vec<u8> = flags.iter().map(|f| f & !BREACH).collect();
            let mut got = Vec::new();
            take_flag(&mut flags, BREACH, |i| got.push(i));
            assert_eq!(got, want, "n = {n}");
            assert_eq!(flags, kept, "n = {n}");
        }
    }

    /// Parameters no spec can have (validation bounds them), to reach the last guard.
    fn unvalidated(separation: f64) -> Entry {
        let params = Differential(fleetsim_proto::spec::DifferentialParams {
            wheel_separation: separation,
            wheel_radius: 0.05,
            max_wheel_speed: 1e308,
        });
        Entry {
            model: Model::Differential(Slot {
                params,
                state: Default::default(),
                input: Default::default(),
            }),
            pose: Pose::new(1.0, 2.0, 0.5),
            timeout: 0.0,
            timeout_given: false,
            stamp: 0.0,
            odometry: None,
        }
    }

    #[test]
    fn a_step_that_would_make_a_state_non_finite_is_undone_and_reported_once() {
        let clock = Clock {
            steps: 0,
            delta_dt: 0.01,
        };
        let mut st = Store::<Differential>::new(false);
        st.push(unvalidated(5e-324), clock).expect("stored");
        st.push(unvalidated(0.4), clock).expect("stored");
        st.id_at[0] = 7;
        st.id_at[1] = 8;
        let wild = Command::Wheels {
            left: 1e300,
            right: -1e300,
        };
        st.command(0, &wild, 0.0, clock).expect("within 1e308");
        let calm = Command::Wheels {
            left: 0.1,
            right: 0.1,
        };
        st.command(1, &calm, 0.0, clock).expect("within limits");
        let before = *st.pose(0);
        for k in 0..3 {
            st.step(Steps {
                dt: 0.01,
                first: k + 1,
                count: 1,
            });
        }
        let mut out = Vec::new();
        st.take_non_finite(&mut out);
        assert_eq!(out, vec![7], "reported, the other robot not");
        assert_eq!(*st.pose(0), before, "the step was undone");
        let s = st.state(0, "wild", 0.03, clock);
        assert!(s.pose.x.is_finite() && s.twist.omega.is_finite(), "{s:?}");
        assert_eq!(s.twist.vx, 0.0, "stopped");
        assert!(st.pose(1).translation.x > 1.0, "the other robot moved on");
        out.clear();
        st.take_non_finite(&mut out);
        assert!(out.is_empty(), "reported once");
    }

    #[test]
    fn roll_marks_count_across_the_wrap_of_the_step_counter() {
        let clock = Clock {
            steps: (1 << 32) + 5,
            delta_dt: 0.5,
        };
        assert_eq!(clock.now(), 5);
        assert_eq!(clock.since(u32::MAX - 2), 8.0 * 0.5);
        assert_eq!(clock.since(5), 0.0);
    }
}
