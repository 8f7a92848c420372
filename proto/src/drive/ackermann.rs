//! Ackermann, car-like drive (lecture 2.2.4): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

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
    #[serde(default = "super::one")]
    pub max_speed: f64,
    /// α_max, largest |α| of the virtual central wheel (rad), below π/2. Default 0.6.
    #[serde(default = "super::default_steer_angle")]
    pub max_steer_angle: f64,
    /// Largest |α̇| (rad/s). Default 1.
    #[serde(default = "super::one")]
    pub max_steer_rate: f64,
}

super::drive_state! {
    /// The `ackermann` part of a published state (`drive`, tagged `"type": "ackermann"`).
    AckermannState {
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
    }
}

impl Drive for AckermannParams {
    const KIND: DriveKind = DriveKind::Ackermann;
    const ENCODERS: &'static [&'static str] = &["rear_left", "rear_right"];
    const STEER_ENCODER: bool = true;
    type State = AckermannState;
}
