//! Torque-driven differential drive (lecture 2.2.1, Lagrange model): the wire parameters and state.

use super::{Drive, DriveKind};
use serde::{Deserialize, Serialize};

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
    #[serde(default = "super::two")]
    pub max_torque: f64,
}

super::drive_state! {
    /// The `diff_dynamics` part of a published state (`drive`, tagged `"type": "diff_dynamics"`).
    DiffDynamicsState {
        /// θ̇_L, θ̇_R (rad/s).
        wheel_rates: [f64; 2],
        wheel_angles: [f64; 2],
        /// τ_L, τ_R applied.
        torques: [f64; 2],
    }
}

impl Drive for DiffDynamicsParams {
    const KIND: DriveKind = DriveKind::DiffDynamics;
    const ENCODERS: &'static [&'static str] = &["left", "right"];
    const STEER_ENCODER: bool = false;
    type State = DiffDynamicsState;
}
