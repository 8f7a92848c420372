//! Synchronous drive (lecture 2.2.2): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

/// Synchronous drive (lecture 2.2.2): all wheels roll at v and steer at ω together.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynchronousParams {
    /// Wheel radius (m), for the wheel angle and the odometry d = 2πN·R_e/C_e.
    pub wheel_radius: f64,
    /// Largest |v| (m/s). Default 1.
    #[serde(default = "super::one")]
    pub max_speed: f64,
    /// Largest |ω| steering rate (rad/s). Default 2.
    #[serde(default = "super::two")]
    pub max_steer_rate: f64,
}

super::drive_state! {
    /// The `synchronous` part of a published state (`drive`, tagged `"type": "synchronous"`).
    SynchronousState {
        /// Rolling speed v.
        speed: f64,
        /// Steering rate ω.
        steer_rate: f64,
        wheel_angle: f64,
    }
}

impl Drive for SynchronousParams {
    const KIND: DriveKind = DriveKind::Synchronous;
    const ENCODERS: &'static [&'static str] = &["rolling"];
    const STEER_ENCODER: bool = true;
    type State = SynchronousState;
}
