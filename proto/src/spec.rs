//! Robot specifications: id, drive type with parameters and limits, initial pose.

use crate::error::{ErrorCode, ProtoError};
use nalgebra::{Isometry2, Vector2};
use serde::{Deserialize, Serialize};

/// A planar pose in the world frame: x right, y up, θ counter-clockwise from x (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub theta: f64,
}

impl Pose {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose { x, y, theta }
    }

    /// The transform `world_from_robot`.
    pub fn to_isometry(self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.theta)
    }

    /// From a transform `world_from_robot`; θ in (−π, π]. (atan2 gives −π for a
    /// heading of −π, which is published as π.)
    pub fn from_isometry(iso: &Isometry2<f64>) -> Self {
        let theta = iso.rotation.angle();
        Pose {
            x: iso.translation.vector.x,
            y: iso.translation.vector.y,
            theta: if theta <= -std::f64::consts::PI {
                theta + std::f64::consts::TAU
            } else {
                theta
            },
        }
    }

    /// Finite, |x|, |y| ≤ [`crate::limits::COORDINATE`], |θ| ≤ [`crate::limits::HEADING`].
    pub fn validate(&self) -> Result<(), ProtoError> {
        use crate::error::within;
        use crate::limits::{COORDINATE, HEADING};
        within("pose.x", self.x, COORDINATE)?;
        within("pose.y", self.y, COORDINATE)?;
        within("pose.theta", self.theta, HEADING)
    }
}

/// What a robot is: the payload of a spawn request (one spec, or an array of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Unique in the world; a key chunk: `[A-Za-z0-9_.-]`, 1 to 64 characters.
    pub id: String,
    pub drive: DriveSpec,
    /// Initial pose (default: the origin).
    #[serde(default)]
    pub pose: Pose,
    /// Seconds without a new command after which the robot stops; 0 disables; absent:
    /// the world's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_timeout: Option<f64>,
    /// The server that should host the robot; absent: the world's default server.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server: Option<String>,
    /// Simulated wheel encoders and a dead-reckoning estimate; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry: Option<crate::OdometrySpec>,
    /// The robot's outline for contact; absent: its drive's default (PROTOCOL.md §4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub footprint: Option<crate::geometry::Footprint>,
    /// Contact for this robot; absent: the world's setting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collisions: Option<crate::geometry::Collisions>,
    /// Range sensors the robot carries (PROTOCOL.md, `robot/<id>/scan/<sensor>`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensors: Vec<crate::sensor::SensorSpec>,
}

impl RobotSpec {
    /// Checks the id and the pose. The drive's own parameters are checked by its model
    /// in the server's simulation core (`DriveModel::validate`).
    pub fn validate(&self) -> Result<(), ProtoError> {
        validate_id(&self.id)?;
        self.pose.validate()?;
        if let Some(t) = self.command_timeout {
            crate::limits::between("command_timeout", t, (0.0, crate::limits::COMMAND_TIMEOUT))?;
        }
        if let Some(s) = &self.server {
            validate_id(s).map_err(|e| e.at("server"))?;
        }
        if let Some(f) = &self.footprint {
            f.validate()?;
        }
        if let Some(o) = &self.odometry {
            o.validate(self.drive.kind())?;
        }
        crate::sensor::validate_sensors(&self.sensors)
    }
}

/// Ids of robots, servers and worlds are single Zenoh key chunks, so they are kept to a
/// safe alphabet.
pub fn validate_id(id: &str) -> Result<(), ProtoError> {
    let ok = !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if ok {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::InvalidId,
            format!(
                "id {:?} must be 1 to 64 characters of [A-Za-z0-9_.-]",
                crate::limits::echo(id)
            ),
        ))
    }
}

pub use crate::drive::{
    AckermannParams, DiffDynamicsParams, DifferentialParams, DriveKind, DriveSpec, MecanumParams,
    Omni3Params, SynchronousParams, TricycleParams,
};

#[cfg(test)]
mod tests {
    use super::Pose;
    use std::f64::consts::PI;

    #[test]
    fn a_published_heading_is_in_minus_pi_exclusive_to_pi() {
        // A heading of −π (as spawned, or turned to) comes back as π; every other one
        // keeps its value within (−π, π].
        let cases = [
            (-PI, PI),
            (PI, PI),
            // (These two come back within an ulp or two of ±π, either side.)
            (3.0 * PI, PI),
            (-3.0 * PI, PI),
            (7.0, 7.0 - 2.0 * PI),
            (-PI + 1e-9, -PI + 1e-9),
            (0.0, 0.0),
        ];
        for (given, want) in cases {
            let theta = Pose::from_isometry(&Pose::new(1.0, 2.0, given).to_isometry()).theta;
            assert!(
                theta > -PI && theta <= PI,
                "θ = {given} published as {theta}"
            );
            let off = (theta - want + PI).rem_euclid(2.0 * PI) - PI;
            assert!(off.abs() < 1e-12, "θ = {given}: {theta}, want {want}");
        }
    }
}
