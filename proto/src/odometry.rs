//! Simulated wheel encoders and their error model (a spec's `odometry`), and the odometry
//! message a server publishes beside the ground truth.

use crate::error::{finite, ErrorCode, ProtoError};
use crate::spec::{DriveKind, Pose};
use serde::{Deserialize, Serialize};

/// Encoders on a robot and the errors of its odometry (lecture 2.2: slip, uneven floor,
/// a wheel radius that differs from the nominal one). All errors default to zero, which
/// leaves only the encoders' quantisation.
///
/// The wheel order of `radius_error` (and of published counts) is
/// [`DriveKind::encoder_wheels`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometrySpec {
    /// Counts per wheel revolution of every rolling encoder (C_e).
    #[serde(default = "default_counts")]
    pub counts_per_rev: u32,
    /// Counts per revolution of the steering encoder (synchronous: incremental on the
    /// steering axis; tricycle and Ackermann: absolute steering-angle sensor).
    #[serde(default = "default_counts")]
    pub steer_counts_per_rev: u32,
    /// Relative error ε of the wheel radius the odometry assumes: r_assumed = r·(1 + ε).
    /// Empty: none; one value: every wheel; else one value per encoded wheel.
    /// |ε| < 0.5.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub radius_error: Vec<f64>,
    /// Longitudinal slip (s²/m): a wheel whose rim speed grows in magnitude at a (m/s²)
    /// turns `slip_accel`·a more than the ground it covers (it spins), and less while it
    /// brakes (it skids). The ratio is clamped to ±1.
    #[serde(default)]
    pub slip_accel: f64,
    /// Lateral slip (s): the robot slides outward in a turn at `slip_lateral` times its
    /// centripetal acceleration |v|·|ω|. The wheels do not see it; the ground truth does.
    #[serde(default)]
    pub slip_lateral: f64,
    /// Random error of every wheel's measured travel (√m): a normal draw of standard
    /// deviation `noise`·√|s| over a travel s, so its variance grows with distance.
    #[serde(default)]
    pub noise: f64,
    /// Random lateral slide (√m): standard deviation `lateral_noise`·√|s| over a
    /// travel s of the reference point; moves the ground truth, unseen by the wheels.
    #[serde(default)]
    pub lateral_noise: f64,
    /// Seed of this robot's random stream; absent: derived from the world seed and the
    /// robot id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Publish the raw encoder counts with each odometry message.
    #[serde(default)]
    pub encoders: bool,
}

fn default_counts() -> u32 {
    4096
}

impl Default for OdometrySpec {
    fn default() -> Self {
        OdometrySpec {
            counts_per_rev: default_counts(),
            steer_counts_per_rev: default_counts(),
            radius_error: Vec::new(),
            slip_accel: 0.0,
            slip_lateral: 0.0,
            noise: 0.0,
            lateral_noise: 0.0,
            seed: None,
            encoders: false,
        }
    }
}

impl OdometrySpec {
    /// Check ranges for a robot of drive type `kind`.
    pub fn validate(&self, kind: DriveKind) -> Result<(), ProtoError> {
        let place = |e: ProtoError| e.at("odometry");
        for (name, c) in [
            ("counts_per_rev", self.counts_per_rev),
            ("steer_counts_per_rev", self.steer_counts_per_rev),
        ] {
            if c == 0 {
                return Err(place(ProtoError::new(
                    ErrorCode::OutOfRange,
                    format!("`{name}` must be at least 1"),
                )));
            }
        }
        let wheels = kind.encoder_wheels().len();
        let n = self.radius_error.len();
        if n > 1 && n != wheels {
            return Err(place(ProtoError::new(
                ErrorCode::OutOfRange,
                format!(
                    "`radius_error` has {n} values; a {kind} robot has {wheels} encoded wheels ({})",
                    kind.encoder_wheels().join(", ")
                ),
            )));
        }
        for e in &self.radius_error {
            finite("radius_error", *e).map_err(place)?;
            if e.abs() >= 0.5 {
                return Err(place(ProtoError::new(
                    ErrorCode::OutOfRange,
                    format!("`radius_error` = {e} must be within ±0.5"),
                )));
            }
        }
        for (name, v) in [
            ("slip_accel", self.slip_accel),
            ("slip_lateral", self.slip_lateral),
            ("noise", self.noise),
            ("lateral_noise", self.lateral_noise),
        ] {
            crate::limits::between(name, v, (0.0, crate::limits::ODOMETRY_COEFFICIENT))
                .map_err(place)?;
        }
        Ok(())
    }

    /// ε of encoded wheel `i`.
    pub fn radius_error_of(&self, i: usize) -> f64 {
        match self.radius_error.as_slice() {
            [] => 0.0,
            [all] => *all,
            per => per.get(i).copied().unwrap_or(0.0),
        }
    }
}

/// Raw encoder counts, published when the spec asks for `encoders`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderCounts {
    /// Accumulated counts of each encoded wheel ([`DriveKind::encoder_wheels`] order);
    /// positive when the wheel rolls forward.
    pub wheels: Vec<i64>,
    /// Synchronous: accumulated steering counts (counter-clockwise positive); tricycle
    /// and Ackermann: the steering angle in counts (α = steer·2π/steer_counts_per_rev);
    /// absent for other drives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steer: Option<i64>,
    pub counts_per_rev: u32,
    pub steer_counts_per_rev: u32,
}

/// A robot's dead-reckoning estimate beside its ground truth, on `robot/<id>/odom`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdomState {
    pub id: String,
    /// Sim time (s).
    pub time: f64,
    /// The estimate of `world_from_robot`, integrated from the encoder counts.
    pub pose: Pose,
    /// The ground truth at the same time (the robot's `state` pose).
    pub truth: Pose,
    /// |position(truth) − position(pose)| (m).
    pub position_error: f64,
    /// θ(truth) − θ(pose), wrapped to (−π, π].
    pub heading_error: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoders: Option<EncoderCounts>,
}

/// Payload of the `reset_odometry` control request's reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryReset {
    pub server: String,
    /// The robots whose estimate was reset.
    pub reset: Vec<String>,
}
