//! Robot states and whole-fleet frames, as published by the server.

use crate::command::Twist;
use crate::spec::{DriveKind, Pose};
use serde::{Deserialize, Serialize};

/// One robot's state at sim time `time`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    pub id: String,
    /// Sim time (s) of this state.
    pub time: f64,
    /// `world_from_robot`, θ in (−π, π].
    pub pose: Pose,
    /// Body twist (robot frame) the current inputs produce in the current drive state.
    pub twist: Twist,
    /// True when the last command asked for more than the robot can do (a twist with
    /// lateral speed for a non-holonomic robot, or beyond a limit) and was clamped.
    #[serde(default)]
    pub saturated: bool,
    /// Drive-specific state.
    pub drive: DriveState,
}

/// Drive-specific state, tagged by `type` (the drive type). Wheel speeds are rim speeds
/// (m/s); wheel angles are accumulated rotations (rad); steering angles in rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum DriveState {
    Differential {
        /// v_L, v_R.
        wheel_speeds: [f64; 2],
        wheel_angles: [f64; 2],
    },
    DiffDynamics {
        /// θ̇_L, θ̇_R (rad/s).
        wheel_rates: [f64; 2],
        wheel_angles: [f64; 2],
        /// τ_L, τ_R applied.
        torques: [f64; 2],
    },
    Synchronous {
        /// Rolling speed v.
        speed: f64,
        /// Steering rate ω.
        steer_rate: f64,
        wheel_angle: f64,
    },
    Tricycle {
        /// Front wheel speed v_p.
        speed: f64,
        /// Steering angle α.
        steer: f64,
        /// Front wheel rotation.
        wheel_angle: f64,
    },
    Ackermann {
        /// Front-wheel speed v (the lecture's u₁).
        speed: f64,
        /// α, the virtual central steering angle.
        steer: f64,
        /// The set-point α is tracking.
        steer_target: f64,
        /// Left and right front wheel angles (corrected Ackermann equation).
        wheel_steer: [f64; 2],
        /// Rear left, rear right wheel rotations.
        wheel_angles: [f64; 2],
    },
    Omni3 {
        wheel_speeds: [f64; 3],
        wheel_angles: [f64; 3],
    },
    Mecanum {
        /// Front-left, front-right, rear-left, rear-right.
        wheel_speeds: [f64; 4],
        wheel_angles: [f64; 4],
    },
}

impl DriveState {
    pub fn kind(&self) -> DriveKind {
        match self {
            DriveState::Differential { .. } => DriveKind::Differential,
            DriveState::DiffDynamics { .. } => DriveKind::DiffDynamics,
            DriveState::Synchronous { .. } => DriveKind::Synchronous,
            DriveState::Tricycle { .. } => DriveKind::Tricycle,
            DriveState::Ackermann { .. } => DriveKind::Ackermann,
            DriveState::Omni3 { .. } => DriveKind::Omni3,
            DriveState::Mecanum { .. } => DriveKind::Mecanum,
        }
    }
}

/// Every robot of one server at one publish tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// The server that owns these robots.
    pub server: String,
    /// Steps taken since start (or the last reset).
    pub step: u64,
    /// Sim time (s).
    pub time: f64,
    pub robots: Vec<RobotState>,
    /// Odometry of the robots that have it, when the server is configured to carry it
    /// in frames (`world.frame_odometry`); absent otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub odometry: Vec<crate::OdomState>,
}
