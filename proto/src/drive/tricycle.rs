//! Tricycle drive (lecture 2.2.3): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

/// Tricycle drive (lecture 2.2.3): one steered, driven front wheel; passive rear axle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TricycleParams {
    /// d, distance from the front wheel to the rear axle (m).
    pub wheelbase: f64,
    /// Front wheel radius (m).
    pub wheel_radius: f64,
    /// Largest |v_p| front wheel speed (m/s). Default 1.
    #[serde(default = "super::one")]
    pub max_speed: f64,
    /// Largest |α| (rad), at most π/2; π/2 (the default) lets the robot turn in place.
    #[serde(default = "super::half_pi")]
    pub max_steer_angle: f64,
    /// Distance between the passive rear wheels (m), which carry the odometry's
    /// encoders (their radius is `wheel_radius`); absent: equal to `wheelbase`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rear_track: Option<f64>,
}

super::drive_state! {
    /// The `tricycle` part of a published state (`drive`, tagged `"type": "tricycle"`).
    TricycleState {
        /// Front wheel speed v_p.
        speed: f64,
        /// Steering angle α.
        steer: f64,
        /// Front wheel rotation.
        wheel_angle: f64,
    }
}

impl Drive for TricycleParams {
    const KIND: DriveKind = DriveKind::Tricycle;
    const ENCODERS: &'static [&'static str] = &["rear_left", "rear_right"];
    const STEER_ENCODER: bool = true;
    type State = TricycleState;
}
