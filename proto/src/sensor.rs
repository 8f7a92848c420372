//! Range sensors: a planar lidar's spec (a robot's `sensors`), checked against the
//! documented limits.

use crate::error::{ErrorCode, ProtoError};
use crate::limits;
use crate::spec::validate_id;
use serde::{Deserialize, Serialize};

/// Most beams of one lidar.
pub const LIDAR_BEAMS: u32 = 4096;
/// Farthest range of a lidar (m).
pub const LIDAR_RANGE: f64 = 1000.0;
/// Highest scan rate of a lidar (Hz).
pub const LIDAR_RATE: f64 = 1000.0;

/// A planar lidar: `beams` rays spread evenly over `fov` about the mount's heading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarSpec {
    /// The sensor's name on its robot (a key chunk).
    pub id: String,
    /// `robot_from_sensor`: [x, y, θ] on the robot (m, m, rad).
    #[serde(default)]
    pub pose: [f64; 3],
    /// Field of view (rad), in (0, 2π]. A full circle has no beam twice.
    #[serde(default = "full_circle")]
    pub fov: f64,
    /// Number of beams, 1 to [`LIDAR_BEAMS`].
    pub beams: u32,
    /// Nearest range it reports (m), ≥ 0.
    #[serde(default)]
    pub range_min: f64,
    /// Farthest range it reports (m), above `range_min`, at most [`LIDAR_RANGE`].
    pub range_max: f64,
    /// Scans per second, at most [`LIDAR_RATE`] (and never more than the world steps).
    pub rate_hz: f64,
    /// Measurement noise; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<LidarNoise>,
}

/// A lidar's noise: each return gets a normal error of deviation `std` (m), and is lost
/// (no return) with probability `dropout`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarNoise {
    #[serde(default)]
    pub std: f64,
    #[serde(default)]
    pub dropout: f64,
}

fn full_circle() -> f64 {
    std::f64::consts::TAU
}

impl LidarSpec {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), ProtoError> {
        validate_id(&self.id).map_err(|e| e.at("id"))?;
        limits::between(
            "pose.x",
            self.pose[0],
            (-limits::COORDINATE, limits::COORDINATE),
        )?;
        limits::between(
            "pose.y",
            self.pose[1],
            (-limits::COORDINATE, limits::COORDINATE),
        )?;
        limits::between(
            "pose.theta",
            self.pose[2],
            (-limits::HEADING, limits::HEADING),
        )?;
        limits::between("fov", self.fov, (0.0, std::f64::consts::TAU))?;
        if self.fov == 0.0 {
            return Err(out_of_range("fov must be above 0"));
        }
        if self.beams == 0 || self.beams > LIDAR_BEAMS {
            return Err(out_of_range(&format!(
                "beams must be 1 to {LIDAR_BEAMS}, not {}",
                self.beams
            )));
        }
        limits::between("range_min", self.range_min, (0.0, LIDAR_RANGE))?;
        limits::between("range_max", self.range_max, (0.0, LIDAR_RANGE))?;
        if self.range_max <= self.range_min {
            return Err(out_of_range("range_max must be above range_min"));
        }
        limits::between("rate_hz", self.rate_hz, (0.0, LIDAR_RATE))?;
        if self.rate_hz == 0.0 {
            return Err(out_of_range("rate_hz must be above 0"));
        }
        if let Some(n) = &self.noise {
            limits::between("noise.std", n.std, (0.0, LIDAR_RANGE))?;
            limits::between("noise.dropout", n.dropout, (0.0, 1.0))?;
        }
        Ok(())
    }

    /// The angle of the first beam and the step between beams (rad, sensor frame): the
    /// beams span `fov` from −fov/2; a full circle spreads them over 2π without
    /// repeating the first; a single beam looks straight ahead.
    pub fn angles(&self) -> (f64, f64) {
        if self.beams == 1 {
            return (0.0, 0.0);
        }
        let n = f64::from(self.beams);
        let full = self.fov >= std::f64::consts::TAU;
        let step = if full {
            self.fov / n
        } else {
            self.fov / (n - 1.0)
        };
        (-0.5 * self.fov, step)
    }
}

fn out_of_range(msg: &str) -> ProtoError {
    ProtoError::new(ErrorCode::OutOfRange, msg.to_string())
}
