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

pub mod ackermann;
pub mod diff_dynamics;
pub mod differential;
pub mod mecanum;
pub mod omni3;
pub mod synchronous;
pub mod tricycle;

pub use ackermann::Ackermann;
pub use diff_dynamics::DiffDynamics;
pub use differential::Differential;
use fleetsim_proto::{Command, DriveKind, DriveSpec, DriveState, ErrorCode, ProtoError, Twist};
pub use mecanum::Mecanum;
use nalgebra::Isometry2;
pub use omni3::Omni3;
pub use synchronous::Synchronous;
pub use tricycle::Tricycle;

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

    /// Whether a step with these inputs changes the state only by rolling the wheels at
    /// constant speeds: then it is exactly `se2::exp(forward(state, input), dt)` for the
    /// pose, and [`DriveModel::roll_steady`] for the state, step after step. False while
    /// the state itself changes (Ackermann steering on its way to its set-point,
    /// torque-driven wheels accelerating). The world then caches the per-step
    /// displacement and composes it, with no trigonometry per step.
    fn steady(&self, _state: &Self::State, _input: &Self::Input, _dt: f64) -> bool {
        true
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
        match *cmd {
            Command::Stop {} => {
                self.input = self.params.stop(&self.state, &self.input);
                Ok(false)
            }
            Command::Twist { vx, vy, omega } => {
                let twist = Twist { vx, vy, omega };
                twist.validate()?;
                let ik = self.params.inverse(&self.state, twist);
                self.input = ik.input;
                Ok(ik.saturated)
            }
            _ => {
                cmd.validate()?;
                self.input = self.params.native(&self.state, cmd)?;
                Ok(false)
            }
        }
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

/// A drive model the world keeps in a store of its own, apart from its parameters: the
/// conversions between its [`Slot`] and [`Model`].
pub trait Stored: DriveModel + PartialEq + Send + Sync + std::fmt::Debug + 'static {
    fn wrap(slot: Slot<Self>) -> Model;
    fn unwrap(model: Model) -> Option<Slot<Self>>;
}

macro_rules! stored {
    ($($drive:ident),*) => {$(
        impl Stored for $drive {
            fn wrap(slot: Slot<Self>) -> Model {
                Model::$drive(slot)
            }
            fn unwrap(model: Model) -> Option<Slot<Self>> {
                match model {
                    Model::$drive(slot) => Some(slot),
                    _ => None,
                }
            }
        }
    )*};
}

stored!(
    Differential,
    DiffDynamics,
    Synchronous,
    Tricycle,
    Ackermann,
    Omni3,
    Mecanum
);

/// Any drive model with its state and inputs: what the world stores per robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Model {
    Differential(Slot<Differential>),
    DiffDynamics(Slot<DiffDynamics>),
    Synchronous(Slot<Synchronous>),
    Tricycle(Slot<Tricycle>),
    Ackermann(Slot<Ackermann>),
    Omni3(Slot<Omni3>),
    Mecanum(Slot<Mecanum>),
}

/// Run `$body` with `$s` bound to the [`Slot`] inside any [`Model`] variant.
macro_rules! each {
    ($model:expr, $s:ident => $body:expr) => {
        match $model {
            Model::Differential($s) => $body,
            Model::DiffDynamics($s) => $body,
            Model::Synchronous($s) => $body,
            Model::Tricycle($s) => $body,
            Model::Ackermann($s) => $body,
            Model::Omni3($s) => $body,
            Model::Mecanum($s) => $body,
        }
    };
}

impl Model {
    /// A validated model at rest.
    pub fn new(spec: &DriveSpec) -> Result<Self, ProtoError> {
        Ok(match *spec {
            DriveSpec::Differential(p) => Model::Differential(Slot::new(Differential(p))?),
            DriveSpec::DiffDynamics(p) => Model::DiffDynamics(Slot::new(DiffDynamics(p))?),
            DriveSpec::Synchronous(p) => Model::Synchronous(Slot::new(Synchronous(p))?),
            DriveSpec::Tricycle(p) => Model::Tricycle(Slot::new(Tricycle(p))?),
            DriveSpec::Ackermann(p) => Model::Ackermann(Slot::new(Ackermann(p))?),
            DriveSpec::Omni3(p) => Model::Omni3(Slot::new(Omni3(p))?),
            DriveSpec::Mecanum(p) => Model::Mecanum(Slot::new(Mecanum(p))?),
        })
    }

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

    /// The smallest turning radius (0 for drives that turn in place).
    pub fn min_turning_radius(&self) -> f64 {
        each!(self, s => s.params.min_turning_radius())
    }

    pub fn report(&self) -> DriveState {
        each!(self, s => s.params.report(&s.state, &s.input))
    }
}

fn kind_of<M: DriveModel>(_: &Slot<M>) -> DriveKind {
    M::KIND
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
