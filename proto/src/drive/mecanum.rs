//! Four-wheel mecanum drive (lecture 2.2.5): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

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
    #[serde(default = "super::one")]
    pub max_wheel_speed: f64,
}

super::drive_state! {
    /// The `mecanum` part of a published state (`drive`, tagged `"type": "mecanum"`).
    MecanumState {
        /// Front-left, front-right, rear-left, rear-right.
        wheel_speeds: [f64; 4],
        wheel_angles: [f64; 4],
    }
}

impl Drive for MecanumParams {
    const KIND: DriveKind = DriveKind::Mecanum;
    const ENCODERS: &'static [&'static str] = &["front_left", "front_right", "rear_left", "rear_right"];
    const STEER_ENCODER: bool = false;
    type State = MecanumState;
}
