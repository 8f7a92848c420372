//! Differential drive (lecture 2.2.1): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

/// Differential drive (lecture 2.2.1): two driven wheels on one axle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DifferentialParams {
    /// D, distance between the wheels (m).
    pub wheel_separation: f64,
    /// r, wheel radius (m).
    pub wheel_radius: f64,
    /// Largest |v_L|, |v_R| (wheel rim speed, m/s). Default 1.
    #[serde(default = "super::one")]
    pub max_wheel_speed: f64,
}

super::drive_state! {
    /// The `differential` part of a published state (`drive`, tagged `"type": "differential"`).
    DifferentialState {
        /// v_L, v_R.
        wheel_speeds: [f64; 2],
        wheel_angles: [f64; 2],
    }
}

impl Drive for DifferentialParams {
    const KIND: DriveKind = DriveKind::Differential;
    const ENCODERS: &'static [&'static str] = &["left", "right"];
    const STEER_ENCODER: bool = false;
    type State = DifferentialState;
}
