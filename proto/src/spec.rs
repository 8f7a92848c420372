//! Robot specifications: id, drive type with parameters and limits, initial pose.

use crate::error::{ErrorCode, ProtoError};
use nalgebra::{Isometry2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// A planar pose in the world frame: x right, y up, θ counter-clockwise from x (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub theta: f64,
}

impl Pose {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose { x, y, theta }
    }

    /// The transform `world_from_robot`.
    pub fn to_isometry(self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.theta)
    }

    /// From a transform `world_from_robot`; θ in (−π, π].
    pub fn from_isometry(iso: &Isometry2<f64>) -> Self {
        Pose {
            x: iso.translation.vector.x,
            y: iso.translation.vector.y,
            theta: iso.rotation.angle(),
        }
    }

    /// Finite, |x|, |y| ≤ [`crate::limits::COORDINATE`], |θ| ≤ [`crate::limits::HEADING`].
    pub fn validate(&self) -> Result<(), ProtoError> {
        use crate::error::within;
        use crate::limits::{COORDINATE, HEADING};
        within("pose.x", self.x, COORDINATE)?;
        within("pose.y", self.y, COORDINATE)?;
        within("pose.theta", self.theta, HEADING)
    }
}

/// What a robot is: the payload of a spawn request (one spec, or an array of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Unique in the world; a key chunk: `[A-Za-z0-9_.-]`, 1 to 64 characters.
    pub id: String,
    pub drive: DriveSpec,
    /// Initial pose (default: the origin).
    #[serde(default)]
    pub pose: Pose,
    /// Seconds without a new command after which the robot stops; 0 disables; absent:
    /// the world's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_timeout: Option<f64>,
    /// The server that should host the robot; absent: the world's default server.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server: Option<String>,
    /// Simulated wheel encoders and a dead-reckoning estimate; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry: Option<crate::OdometrySpec>,
}

impl RobotSpec {
    /// Checks the id and the pose. The drive's own parameters are checked by its model
    /// in the server's simulation core (`DriveModel::validate`).
    pub fn validate(&self) -> Result<(), ProtoError> {
        validate_id(&self.id)?;
        self.pose.validate()?;
        if let Some(t) = self.command_timeout {
            crate::limits::between("command_timeout", t, (0.0, crate::limits::COMMAND_TIMEOUT))?;
        }
        if let Some(s) = &self.server {
            validate_id(s).map_err(|e| e.at("server"))?;
        }
        if let Some(o) = &self.odometry {
            o.validate(self.drive.kind())?;
        }
        Ok(())
    }
}

/// Ids of robots, servers and worlds are single Zenoh key chunks, so they are kept to a
/// safe alphabet.
pub fn validate_id(id: &str) -> Result<(), ProtoError> {
    let ok = !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if ok {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::InvalidId,
            format!(
                "id {:?} must be 1 to 64 characters of [A-Za-z0-9_.-]",
                crate::limits::echo(id)
            ),
        ))
    }
}

/// The drive types fleetsim simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveKind {
    Differential,
    DiffDynamics,
    Synchronous,
    Tricycle,
    Ackermann,
    Omni3,
    Mecanum,
}

impl DriveKind {
    pub const ALL: [DriveKind; 7] = [
        DriveKind::Differential,
        DriveKind::DiffDynamics,
        DriveKind::Synchronous,
        DriveKind::Tricycle,
        DriveKind::Ackermann,
        DriveKind::Omni3,
        DriveKind::Mecanum,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            DriveKind::Differential => "differential",
            DriveKind::DiffDynamics => "diff_dynamics",
            DriveKind::Synchronous => "synchronous",
            DriveKind::Tricycle => "tricycle",
            DriveKind::Ackermann => "ackermann",
            DriveKind::Omni3 => "omni3",
            DriveKind::Mecanum => "mecanum",
        }
    }

    pub fn parse(s: &str) -> Option<DriveKind> {
        DriveKind::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

impl std::fmt::Display for DriveKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A drive type and its parameters, tagged by `type`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum DriveSpec {
    Differential(DifferentialParams),
    DiffDynamics(DiffDynamicsParams),
    Synchronous(SynchronousParams),
    Tricycle(TricycleParams),
    Ackermann(AckermannParams),
    Omni3(Omni3Params),
    Mecanum(MecanumParams),
}

impl DriveSpec {
    pub fn kind(&self) -> DriveKind {
        match self {
            DriveSpec::Differential(_) => DriveKind::Differential,
            DriveSpec::DiffDynamics(_) => DriveKind::DiffDynamics,
            DriveSpec::Synchronous(_) => DriveKind::Synchronous,
            DriveSpec::Tricycle(_) => DriveKind::Tricycle,
            DriveSpec::Ackermann(_) => DriveKind::Ackermann,
            DriveSpec::Omni3(_) => DriveKind::Omni3,
            DriveSpec::Mecanum(_) => DriveKind::Mecanum,
        }
    }
}

fn one() -> f64 {
    1.0
}
fn two() -> f64 {
    2.0
}
fn half_pi() -> f64 {
    FRAC_PI_2
}
fn default_steer_angle() -> f64 {
    0.6
}

/// Differential drive (lecture 2.2.1): two driven wheels on one axle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DifferentialParams {
    /// D, distance between the wheels (m).
    pub wheel_separation: f64,
    /// r, wheel radius (m).
    pub wheel_radius: f64,
    /// Largest |v_L|, |v_R| (wheel rim speed, m/s). Default 1.
    #[serde(default = "one")]
    pub max_wheel_speed: f64,
}

/// Differential drive with wheel-torque dynamics (lecture 2.2.1, Lagrange model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffDynamicsParams {
    /// D, distance between the wheels (m).
    pub wheel_separation: f64,
    /// r, wheel radius (m).
    pub wheel_radius: f64,
    /// m, robot mass (kg).
    pub mass: f64,
    /// d, distance from the axle midpoint A to the centre of mass C (m). Default 0.
    #[serde(default)]
    pub com_offset: f64,
    /// I_C, yaw moment of inertia about the centre of mass (kg·m²).
    pub inertia: f64,
    /// I₀, moment of inertia of one wheel with its rotor (kg·m²).
    pub wheel_inertia: f64,
    /// K_tr, viscous friction coefficient (N·m·s/rad).
    pub friction: f64,
    /// Largest |τ| per wheel (N·m). Default 2.
    #[serde(default = "two")]
    pub max_torque: f64,
}

/// Synchronous drive (lecture 2.2.2): all wheels roll at v and steer at ω together.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynchronousParams {
    /// Wheel radius (m), for the wheel angle and the odometry d = 2πN·R_e/C_e.
    pub wheel_radius: f64,
    /// Largest |v| (m/s). Default 1.
    #[serde(default = "one")]
    pub max_speed: f64,
    /// Largest |ω| steering rate (rad/s). Default 2.
    #[serde(default = "two")]
    pub max_steer_rate: f64,
}

/// Tricycle drive (lecture 2.2.3): one steered, driven front wheel; passive rear axle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TricycleParams {
    /// d, distance from the front wheel to the rear axle (m).
    pub wheelbase: f64,
    /// Front wheel radius (m).
    pub wheel_radius: f64,
    /// Largest |v_p| front wheel speed (m/s). Default 1.
    #[serde(default = "one")]
    pub max_speed: f64,
    /// Largest |α| (rad), at most π/2; π/2 (the default) lets the robot turn in place.
    #[serde(default = "half_pi")]
    pub max_steer_angle: f64,
    /// Distance between the passive rear wheels (m), which carry the odometry's
    /// encoders (their radius is `wheel_radius`); absent: equal to `wheelbase`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rear_track: Option<f64>,
}

/// Ackermann, car-like drive (lecture 2.2.4): state (x, y, θ, α).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AckermannParams {
    /// d, distance between the front and rear axles (m).
    pub wheelbase: f64,
    /// D, distance between the front wheels (m).
    pub track: f64,
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// Largest |v| front-wheel speed (m/s). Default 1.
    #[serde(default = "one")]
    pub max_speed: f64,
    /// α_max, largest |α| of the virtual central wheel (rad), below π/2. Default 0.6.
    #[serde(default = "default_steer_angle")]
    pub max_steer_angle: f64,
    /// Largest |α̇| (rad/s). Default 1.
    #[serde(default = "one")]
    pub max_steer_rate: f64,
}

/// Three-wheel omnidirectional drive (lecture 2.2.5, Holland 1983).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Omni3Params {
    /// r, effective wheel radius (m).
    pub wheel_radius: f64,
    /// R, effective distance of each wheel from the pivot axis C (m).
    pub base_radius: f64,
    /// Largest |v_i| wheel rim speed (m/s). Default 1.
    #[serde(default = "one")]
    pub max_wheel_speed: f64,
}

/// Four-wheel mecanum drive (lecture 2.2.5 names XR4000/Holbos; standard kinematics).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MecanumParams {
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// l_x, half the distance between the front and rear axles (m).
    pub half_length: f64,
    /// l_y, half the distance between the left and right wheels (m).
    pub half_width: f64,
    /// Largest |v_i| wheel rim speed (m/s). Default 1.
    #[serde(default = "one")]
    pub max_wheel_speed: f64,
}
