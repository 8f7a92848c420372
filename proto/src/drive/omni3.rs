//! Three-wheel omnidirectional drive (lecture 2.2.5): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

/// Three-wheel omnidirectional drive (lecture 2.2.5, Holland 1983).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Omni3Params {
    /// r, effective wheel radius (m).
    pub wheel_radius: f64,
    /// R, effective distance of each wheel from the pivot axis C (m).
    pub base_radius: f64,
    /// Largest |v_i| wheel rim speed (m/s). Default 1.
    #[serde(default = "super::one")]
    pub max_wheel_speed: f64,
}

super::drive_state! {
    /// The `omni3` part of a published state (`drive`, tagged `"type": "omni3"`).
    Omni3State {
        wheel_speeds: [f64; 3],
        wheel_angles: [f64; 3],
    }
}

impl Drive for Omni3Params {
    const KIND: DriveKind = DriveKind::Omni3;
    const ENCODERS: &'static [&'static str] = &["1", "2", "3"];
    const STEER_ENCODER: bool = false;
    type State = Omni3State;
}
