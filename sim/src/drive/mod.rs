//! The drive models of the lecture, one file each, tied together by [`DriveModel`].
//!
//! | drive          | file                 | lecture            | native inputs        |
//! |----------------|----------------------|--------------------|----------------------|
//! | differential   | [`differential`]     | 2.2.1 kinematics   | v_L, v_R             |
//! | diff_dynamics  | [`diff_dynamics`]    | 2.2.1 dynamics     | τ_L, τ_R             |
//! | synchronous    | [`synchronous`]      | 2.2.2              | v, ω                 |
//! | tricycle       | [`tricycle`]         | 2.2.3              | v_p, α               |
//! | ackermann      | [`ackermann`]        | 2.2.4              | v, α set-point or α̇ |
//! | omni3          | [`omni3`]            | 2.2.5 (Holland)    | v₁, v₂, v₃           |
//! | mecanum        | [`mecanum`]          | 2.2.5 (4 wheels)   | v_FL, v_FR, v_RL, v_RR |
//!
//! Each model is a newtype over its `fleetsim-proto` parameter struct
//! (`Differential(DifferentialParams)`, …) that dereferences to it: the parameters are
//! defined once, on the wire, and the equations here.

/// Declare a model: a newtype over its wire parameter struct that dereferences to it.
macro_rules! model_newtype {
    ($(#[$doc:meta])* $name:ident($params:ty)) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name(pub $params);

        impl std::ops::Deref for $name {
            type Target = $params;
            fn deref(&self) -> &$params {
                &self.0
            }
        }
    };
}

use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ErrorCode, ProtoError, Twist};
use nalgebra::Isometry2;

/// The result of inverse kinematics: native inputs within the robot's limits, the twist
/// they produce, and whether that differs from the one asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ik<I> {
    pub input: I,
    /// The body twist the inputs produce (once steering has settled, for steered drives).
    pub achieved: Twist,
    /// `achieved` differs from the request: a lateral speed a non-holonomic drive cannot
    /// produce, a turn tighter than the minimum turning radius, or a limit.
    pub saturated: bool,
}

impl<I> Ik<I> {
    pub(crate) fn new(input: I, wanted: Twist, achieved: Twist) -> Self {
        let d = (wanted.vx - achieved.vx)
            .abs()
            .max((wanted.vy - achieved.vy).abs())
            .max((wanted.omega - achieved.omega).abs());
        Ik {
            input,
            achieved,
            saturated: d > 1e-9,
        }
    }
}

/// One drive model: its equations over its parameter struct.
pub trait DriveModel: Copy {
    /// Native inputs, held until replaced.
    type Input: Copy + Default + PartialEq + std::fmt::Debug + Send + Sync;
    /// State besides the pose: steering angle, wheel rates and angles.
    type State: Copy + Default + PartialEq + std::fmt::Debug + Send + Sync;

    const KIND: DriveKind;

    /// Check the parameters: finite, positive geometry, consistent limits.
    fn validate(&self) -> Result<(), ProtoError>;

    /// Native inputs from a native command of this drive, checked against the limits.
    /// Any other command type is [`ErrorCode::WrongDrive`].
    fn native(&self, state: &Self::State, cmd: &Command) -> Result<Self::Input, ProtoError>;

    /// Inputs that bring the robot to rest (steering angles hold).
    fn stop(&self, _state: &Self::State, _input: &Self::Input) -> Self::Input {
        Self::Input::default()
    }

    /// The state of a robot stopped dead by a contact: whatever moves of it (wheel
    /// rates) at rest, angles kept. A kinematic drive's inputs are its motion: its state
    /// is kept.
    fn halted(&self, state: &Self::State) -> Self::State {
        *state
    }

    /// Forward kinematics: the body twist the inputs produce in this state.
    fn forward(&self, state: &Self::State, input: &Self::Input) -> Twist;

    /// Inverse kinematics: inputs for a wanted body twist, clamped to the limits.
    fn inverse(&self, state: &Self::State, twist: Twist) -> Ik<Self::Input>;

    /// Advance `world_from_robot` and the state by `dt` with the inputs held.
    fn step(
        &self,
        pose: &mut Isometry2<f64>,
        state: &mut Self::State,
        input: &Self::Input,
        dt: f64,
    );

    /// What a step of `dt` needs of the parameters alone (the torque-driven drive's
    /// exponentials of its time constants); `()` for the others. The world prepares it
    /// once per class of robots and step size.
    type Prepared: Copy + Default + Send + Sync + std::fmt::Debug;

    /// [`DriveModel::Prepared`] for steps of `dt`.
    fn prepare(&self, _dt: f64) -> Self::Prepared {
        Self::Prepared::default()
    }

    /// [`DriveModel::step`] with `prepared = self.prepare(dt)` computed once for many
    /// robots: the same result, bit for bit.
    #[inline]
    fn step_prepared(
        &self,
        _prepared: &Self::Prepared,
        pose: &mut Isometry2<f64>,
        state: &mut Self::State,
        input: &Self::Input,
        dt: f64,
    ) {
        self.step(pose, state, input, dt);
    }

    /// Whether a step with these inputs changes the state only by rolling the wheels at
    /// constant speeds: then it is exactly `se2::exp(forward(state, input), dt)` for the
    /// pose, and [`DriveModel::roll_steady`] for the state, step after step. False while
    /// the state itself changes (Ackermann steering on its way to its set-point,
    /// torque-driven wheels accelerating). The world then caches the per-step
    /// displacement and composes it, with no trigonometry per step.
    fn steady(&self, _state: &Self::State, _input: &Self::Input, _dt: f64) -> bool {
        true
    }

    /// A kinematic drive, whose inputs are its motion: [`DriveModel::steady`] (and
    /// [`DriveModel::steady_prepared`]) true whatever the state and inputs. The world
    /// then steps its newly commanded robots side by side ([`crate::se2::exp_lanes`]).
    const KINEMATIC: bool = false;

    /// [`DriveModel::step_prepared`] for a model [`DriveModel::steady_prepared`] has just
    /// found not steady with these inputs (its wheel angles may have rolled since, which
    /// no drive's answer depends on): the same result. A model whose step begins by
    /// asking that may skip the question.
    #[inline(always)]
    fn step_moving_prepared(
        &self,
        prepared: &Self::Prepared,
        pose: &mut Isometry2<f64>,
        state: &mut Self::State,
        input: &Self::Input,
        dt: f64,
    ) {
        self.step_prepared(prepared, pose, state, input, dt);
    }

    /// [`DriveModel::steady`] with `prepared = self.prepare(dt)`: the same answer.
    #[inline]
    fn steady_prepared(
        &self,
        _prepared: &Self::Prepared,
        state: &Self::State,
        input: &Self::Input,
        dt: f64,
    ) -> bool {
        self.steady(state, input, dt)
    }

    /// Whether the state and inputs are finite (so is the twist they produce): by
    /// default, whether [`DriveModel::forward`] is.
    #[inline]
    fn finite(&self, state: &Self::State, input: &Self::Input) -> bool {
        let t = self.forward(state, input);
        (t.vx + t.vy + t.omega).is_finite()
    }

    /// The state after `t` seconds of steady motion: wheel angles advanced at their
    /// constant rates (the part of [`DriveModel::step`] besides the pose).
    fn roll_steady(&self, state: &mut Self::State, input: &Self::Input, t: f64);

    /// The native command that sets these inputs (inverse of [`DriveModel::native`]).
    fn command(&self, state: &Self::State, input: &Self::Input) -> Command;

    /// The smallest turning radius of the reference point (0: turns in place).
    fn min_turning_radius(&self) -> f64 {
        0.0
    }

    /// The drive-specific part of the published state.
    fn report(&self, state: &Self::State, input: &Self::Input) -> DriveState;

    /// The parameters as a wire spec.
    fn spec(&self) -> DriveSpec;

    /// Whether every body twist is reachable (omnidirectional drives).
    const HOLONOMIC: bool = false;

    /// How the odometry senses the steering (lecture 2.2).
    const STEER_SENSOR: SteerSensor = SteerSensor::None;

    /// Radius of the wheels that carry the encoders.
    fn encoder_radius(&self) -> f64;

    /// Rim travel of each encoded wheel (in [`DriveKind::encoder_wheels`] order) for the
    /// body displacement `xi` (a twist over unit time): the drive's inverse kinematics,
    /// unclamped.
    fn encoder_travel(&self, xi: Twist) -> Encoded;

    /// The body displacement (a twist over unit time) of measured wheel travels `d` and
    /// a measured steering rotation `steer`: the drive's forward kinematics.
    fn reckon(&self, d: &Encoded, steer: f64) -> Twist;

    /// The steering angle an absolute sensor reads ([`SteerSensor::Absolute`]).
    fn steer_angle(&self, _state: &Self::State, _input: &Self::Input) -> f64 {
        0.0
    }

    /// A characteristic motion at time `t` (s), for demos.
    fn demo(&self, t: f64) -> Command;

    /// The outline and wheels in the body frame, in the published state `drive` (its
    /// steering angles), for viewers.
    fn body(&self, drive: &DriveState) -> Body;
}

/// The most encoded wheels of any drive (mecanum).
pub const MAX_ENCODERS: usize = 4;

/// Travels or speeds of the encoded wheels; entries past the drive's count are zero.
pub type Encoded = [f64; MAX_ENCODERS];

/// How a drive's steering is sensed by its odometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SteerSensor {
    None,
    /// An incremental encoder on the steering axis (synchronous drive).
    Incremental,
    /// An absolute steering-angle sensor (tricycle, Ackermann).
    Absolute,
}

/// The first `N` entries of `v` as [`Encoded`], zero after.
pub(crate) fn encoded<const N: usize>(v: [f64; N]) -> Encoded {
    let mut out = [0.0; MAX_ENCODERS];
    out[..N].copy_from_slice(&v);
    out
}

/// A drive model with its state and current inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot<M: DriveModel> {
    pub params: M,
    pub state: M::State,
    pub input: M::Input,
}

impl<M: DriveModel> Slot<M> {
    pub(crate) fn new(params: M) -> Result<Self, ProtoError> {
        params.validate()?;
        Ok(Slot {
            params,
            state: M::State::default(),
            input: M::Input::default(),
        })
    }

    pub(crate) fn command(&mut self, cmd: &Command) -> Result<bool, ProtoError> {
        let (input, saturated) = command_input(&self.params, &self.state, &self.input, cmd)?;
        self.input = input;
        Ok(saturated)
    }

    #[inline]
    fn step(&mut self, pose: &mut Isometry2<f64>, dt: f64) {
        self.params.step(pose, &mut self.state, &self.input, dt);
    }

    /// The per-step displacement while steady (see [`DriveModel::steady`]).
    fn steady_delta(&self, dt: f64) -> Option<Isometry2<f64>> {
        steady_delta(&self.params, &self.state, &self.input, dt)
    }
}

/// The inputs a command gives a model in `state` with `input` (validated against its
/// limits, inverse kinematics for a twist), and whether they were clamped.
#[inline]
pub(crate) fn command_input<M: DriveModel>(
    params: &M,
    state: &M::State,
    input: &M::Input,
    cmd: &Command,
) -> Result<(M::Input, bool), ProtoError> {
    match *cmd {
        Command::Stop {} => Ok((params.stop(state, input), false)),
        Command::Twist { vx, vy, omega } => {
            let twist = Twist { vx, vy, omega };
            twist.validate()?;
            let ik = params.inverse(state, twist);
            Ok((ik.input, ik.saturated))
        }
        _ => {
            cmd.validate()?;
            Ok((params.native(state, cmd)?, false))
        }
    }
}

/// The per-step displacement `se2::exp(forward, dt)` of a model while it is steady
/// (see [`DriveModel::steady`]); `None` while its state changes.
#[inline]
pub(crate) fn steady_delta<M: DriveModel>(
    params: &M,
    state: &M::State,
    input: &M::Input,
    dt: f64,
) -> Option<Isometry2<f64>> {
    params
        .steady(state, input, dt)
        .then(|| crate::se2::exp(params.forward(state, input), dt))
}

/// [`steady_delta`] with `prepared = params.prepare(dt)`.
#[inline]
pub(crate) fn steady_delta_prepared<M: DriveModel>(
    params: &M,
    prepared: &M::Prepared,
    state: &M::State,
    input: &M::Input,
    dt: f64,
) -> Option<Isometry2<f64>> {
    params
        .steady_prepared(prepared, state, input, dt)
        .then(|| crate::se2::exp(params.forward(state, input), dt))
}

/// A drive model the world keeps in a store of its own, apart from its parameters: the
/// conversions between its [`Slot`] and [`Model`].
pub trait Stored: DriveModel + PartialEq + Send + Sync + std::fmt::Debug + 'static {
    fn wrap(slot: Slot<Self>) -> Model;
    fn unwrap(model: Model) -> Option<Slot<Self>>;
}

/// The model tables of the drive registry ([`fleetsim_proto::drives!`]): the modules,
/// [`Model`] and its [`Stored`] conversions.
macro_rules! model_tables {
    ([] $($variant:ident $module:ident $params:ident $state:ident [$($command:ident)+];)*) => {
        $(pub mod $module;)*
        $(pub use $module::$variant;)*

        /// Any drive model with its state and inputs: what the world stores per robot.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub enum Model {
            $($variant(Slot<$variant>),)*
        }

        $(
            impl Stored for $variant {
                fn wrap(slot: Slot<Self>) -> Model {
                    Model::$variant(slot)
                }
                fn unwrap(model: Model) -> Option<Slot<Self>> {
                    match model {
                        Model::$variant(slot) => Some(slot),
                        #[allow(unreachable_patterns)]
                        _ => None,
                    }
                }
            }
        )*

        impl Model {
            /// A validated model at rest.
            pub fn new(spec: &DriveSpec) -> Result<Self, ProtoError> {
                Ok(match *spec {
                    $(DriveSpec::$variant(p) => Model::$variant(Slot::new($variant(p))?),)*
                })
            }
        }

        // Each model is the one of its registry line.
        $(const _: () = assert!(matches!(<$variant as DriveModel>::KIND, DriveKind::$variant));)*
    };
}

fleetsim_proto::drives!(model_tables);

pub mod body;

pub use body::{Body, WheelAt};

/// The arms of [`each!`], one per registry line.
macro_rules! each_arm {
    ([($model:expr) $s:ident ($body:expr)] $($variant:ident $module:ident $params:ident $state:ident [$($command:ident)+];)*) => {
        match $model {
            $(Model::$variant($s) => $body,)*
        }
    };
}

/// Run `$body` with `$s` bound to the [`Slot`] inside any [`Model`] variant.
macro_rules! each {
    ($model:expr, $s:ident => $body:expr) => {
        fleetsim_proto::drives!(each_arm, ($model) $s ($body))
    };
}

impl Model {
    pub fn kind(&self) -> DriveKind {
        each!(self, s => kind_of(s))
    }

    pub fn spec(&self) -> DriveSpec {
        each!(self, s => s.params.spec())
    }

    /// Apply a command; returns whether it was clamped (see [`Ik::saturated`]).
    pub fn command(&mut self, cmd: &Command) -> Result<bool, ProtoError> {
        each!(self, s => s.command(cmd))
    }

    /// Advance by `dt` with the current inputs.
    #[inline]
    pub fn step(&mut self, pose: &mut Isometry2<f64>, dt: f64) {
        each!(self, s => s.step(pose, dt))
    }

    /// The constant per-step displacement `robot_t_from_robot_t+dt` while the model is
    /// steady (see [`DriveModel::steady`]); `None` while its state changes.
    #[inline]
    pub fn steady_delta(&self, dt: f64) -> Option<Isometry2<f64>> {
        each!(self, s => s.steady_delta(dt))
    }

    /// Advance the state (wheel angles) by `t` seconds of steady motion.
    pub fn roll_steady(&mut self, t: f64) {
        each!(self, s => s.params.roll_steady(&mut s.state, &s.input, t))
    }

    /// The body twist the current inputs produce now.
    pub fn twist(&self) -> Twist {
        each!(self, s => s.params.forward(&s.state, &s.input))
    }

    /// Inverse kinematics to a native command, as the server would apply a `twist`:
    /// the command, the twist it produces, and whether that differs from `twist`.
    pub fn inverse_command(&self, twist: Twist) -> (Command, Twist, bool) {
        each!(self, s => {
            let ik = s.params.inverse(&s.state, twist);
            (s.params.command(&s.state, &ik.input), ik.achieved, ik.saturated)
        })
    }

    /// The box of body twists a `twist` command can reach: the largest |v_x|, |v_y| and
    /// |ω|, each from the drive's own inverse kinematics ([`Model::inverse_command`]) of
    /// a twist along that axis alone, clamped to the drive's limits. A drive that cannot
    /// turn in place (tricycle, Ackermann) gets |ω| = |v_x| / its minimum turning radius,
    /// a bound its tightest turn at full speed does not exceed. Every axis at once may be
    /// beyond reach (the server clamps, and says `saturated`).
    pub fn twist_bounds(&self) -> Twist {
        const FAR: f64 = 1e6;
        let axis = |t: Twist| self.inverse_command(t).1;
        let vx = axis(Twist::new(FAR, 0.0, 0.0)).vx.abs();
        let vy = axis(Twist::new(0.0, FAR, 0.0)).vy.abs();
        let mut omega = axis(Twist::new(0.0, 0.0, FAR)).omega.abs();
        let r = self.min_turning_radius();
        if r > 0.0 {
            omega = omega.max(vx / r);
        }
        Twist::new(vx, vy, omega)
    }

    /// The smallest turning radius (0 for drives that turn in place).
    pub fn min_turning_radius(&self) -> f64 {
        each!(self, s => s.params.min_turning_radius())
    }

    pub fn report(&self) -> DriveState {
        each!(self, s => s.params.report(&s.state, &s.input))
    }

    /// See [`DriveModel::HOLONOMIC`].
    pub fn holonomic(&self) -> bool {
        each!(self, s => holonomic(s))
    }

    /// How many wheels carry an encoder.
    pub fn encoder_count(&self) -> usize {
        self.kind().encoder_wheels().len()
    }

    /// See [`DriveModel::STEER_SENSOR`].
    pub fn steer_sensor(&self) -> SteerSensor {
        each!(self, s => steer_sensor(s))
    }

    /// See [`DriveModel::encoder_radius`].
    pub fn encoder_radius(&self) -> f64 {
        each!(self, s => s.params.encoder_radius())
    }

    /// See [`DriveModel::encoder_travel`].
    pub fn encoder_travel(&self, xi: Twist) -> Encoded {
        each!(self, s => s.params.encoder_travel(xi))
    }

    /// See [`DriveModel::reckon`].
    pub fn reckon(&self, d: &Encoded, steer: f64) -> Twist {
        each!(self, s => s.params.reckon(d, steer))
    }

    /// The steering angle an absolute sensor reads now.
    pub fn steer_angle(&self) -> f64 {
        each!(self, s => s.params.steer_angle(&s.state, &s.input))
    }

    /// See [`DriveModel::demo`].
    pub fn demo(&self, t: f64) -> Command {
        each!(self, s => s.params.demo(t))
    }

    /// See [`DriveModel::body`].
    pub fn body(&self, drive: &DriveState) -> Body {
        each!(self, s => s.params.body(drive))
    }
}

fn kind_of<M: DriveModel>(_: &Slot<M>) -> DriveKind {
    M::KIND
}

fn holonomic<M: DriveModel>(_: &Slot<M>) -> bool {
    M::HOLONOMIC
}

fn steer_sensor<M: DriveModel>(_: &Slot<M>) -> SteerSensor {
    M::STEER_SENSOR
}

/// The error for a native command sent to a robot of another drive type.
pub(crate) fn wrong_drive(kind: DriveKind, cmd: &Command) -> ProtoError {
    ProtoError::new(
        ErrorCode::WrongDrive,
        format!(
            "a `{}` command cannot drive a {kind} robot (send its native command, `twist` or `stop`)",
            cmd.type_name()
        ),
    )
}

/// Scale `v` so that max |v_i| ≤ `limit`, keeping the ratios (and so the path).
pub(crate) fn scale_to_limit<const N: usize>(mut v: [f64; N], limit: f64) -> [f64; N] {
    let m = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if m > limit {
        let k = limit / m;
        v.iter_mut().for_each(|x| *x *= k);
    }
    v
}

/// Wheels rolling at rim speeds `speeds` for `dt`: their angles advance by v·dt/r.
#[inline]
pub(crate) fn roll<const N: usize>(angles: &mut [f64; N], speeds: &[f64; N], dt: f64, radius: f64) {
    for (a, v) in angles.iter_mut().zip(speeds) {
        *a += v * dt / radius;
    }
}

/// Check a drive parameter is finite and within its documented range
/// ([`fleetsim_proto::limits`]), so that no accepted spec can overflow a step.
pub(crate) fn bounded(field: &str, value: f64, range: (f64, f64)) -> Result<(), ProtoError> {
    fleetsim_proto::limits::between(field, value, range)
}

/// Check every value of a native command against a symmetric limit.
pub(crate) fn check_limit(field: &str, values: &[f64], limit: f64) -> Result<(), ProtoError> {
    values
        .iter()
        .try_for_each(|v| fleetsim_proto::error::within(field, *v, limit))
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleetsim_proto::spec::*;
    use std::f64::consts::FRAC_PI_2;

    /// A valid spec of every drive type; the match is exhaustive, so a new registry line
    /// does not compile until it has one.
    fn sample(kind: DriveKind) -> DriveSpec {
        match kind {
            DriveKind::Differential => DriveSpec::Differential(DifferentialParams {
                wheel_separation: 0.4,
                wheel_radius: 0.05,
                max_wheel_speed: 1.0,
            }),
            DriveKind::DiffDynamics => DriveSpec::DiffDynamics(DiffDynamicsParams {
                wheel_separation: 0.4,
                wheel_radius: 0.05,
                mass: 10.0,
                com_offset: 0.05,
                inertia: 0.2,
                wheel_inertia: 0.002,
                friction: 0.05,
                max_torque: 0.5,
            }),
            DriveKind::Synchronous => DriveSpec::Synchronous(SynchronousParams {
                wheel_radius: 0.05,
                max_speed: 1.0,
                max_steer_rate: 2.0,
            }),
            DriveKind::Tricycle => DriveSpec::Tricycle(TricycleParams {
                wheelbase: 0.5,
                wheel_radius: 0.08,
                max_speed: 1.0,
                max_steer_angle: FRAC_PI_2,
                rear_track: Some(0.4),
            }),
            DriveKind::Ackermann => DriveSpec::Ackermann(AckermannParams {
                wheelbase: 0.5,
                track: 0.4,
                wheel_radius: 0.08,
                max_speed: 1.0,
                max_steer_angle: 0.6,
                max_steer_rate: 1.0,
            }),
            DriveKind::Omni3 => DriveSpec::Omni3(Omni3Params {
                wheel_radius: 0.04,
                base_radius: 0.2,
                max_wheel_speed: 1.0,
            }),
            DriveKind::Mecanum => DriveSpec::Mecanum(MecanumParams {
                wheel_radius: 0.05,
                half_length: 0.2,
                half_width: 0.15,
                max_wheel_speed: 1.0,
            }),
        }
    }

    /// Every registry line yields a model whose tables agree: kind, spec, state and its
    /// binary layout, encoder count and kinematics, demo motion, body.
    #[test]
    fn every_registered_drive_is_consistent_across_its_tables() {
        for &kind in DriveKind::ALL {
            let spec = sample(kind);
            assert_eq!(spec.kind(), kind);
            let mut model = Model::new(&spec).expect("the sample is valid");
            assert_eq!(model.kind(), kind);
            assert_eq!(model.spec(), spec);
            let state = model.report();
            assert_eq!(state.kind(), kind);
            let values = state.values();
            assert_eq!(values.len(), DriveState::value_count(kind), "{kind}");
            assert_eq!(DriveState::from_values(kind, &values), state, "{kind}");
            // Encoders: forward kinematics undoes inverse kinematics, no travel past the
            // drive's encoder count.
            let n = model.encoder_count();
            assert!((1..=MAX_ENCODERS).contains(&n), "{kind}");
            let xi = Twist::new(0.3, if model.holonomic() { 0.1 } else { 0.0 }, 0.2);
            let d = model.encoder_travel(xi);
            assert!(d[n..].iter().all(|v| *v == 0.0), "{kind}: {d:?}");
            let back = model.reckon(&d, xi.omega);
            for (a, b) in [(back.vx, xi.vx), (back.vy, xi.vy), (back.omega, xi.omega)] {
                assert!((a - b).abs() < 1e-12, "{kind}: {back:?} for {xi:?}");
            }
            assert_eq!(
                model.steer_sensor() != SteerSensor::None,
                kind.has_steer_encoder(),
                "{kind}"
            );
            // The demo motion is a command the model takes; the body has wheels.
            let demo = model.demo(1.0);
            model.command(&demo).expect("the demo command is accepted");
            let body = model.body(&state);
            assert!(body.outline.len() >= 4 && !body.wheels.is_empty() && body.length > 0.0);
        }
    }
}
