//! Range sensors: a planar lidar's spec (a robot's `sensors`), checked against the
//! documented limits.

use crate::error::{ErrorCode, ProtoError};
use crate::limits;
use crate::spec::validate_id;
use serde::{Deserialize, Serialize};

pub use crate::limits::{LIDAR_BEAMS, LIDAR_RANGE, LIDAR_RATE, SENSORS_PER_ROBOT};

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

/// A sensor a robot carries (`sensors = [...]` in its spec), tagged by `type`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SensorSpec {
    Lidar(LidarSpec),
}

impl SensorSpec {
    /// The sensor's name on its robot.
    pub fn id(&self) -> &str {
        match self {
            SensorSpec::Lidar(l) => &l.id,
        }
    }

    /// Scans per second.
    pub fn rate_hz(&self) -> f64 {
        match self {
            SensorSpec::Lidar(l) => l.rate_hz,
        }
    }

    pub fn validate(&self) -> Result<(), ProtoError> {
        match self {
            SensorSpec::Lidar(l) => l.validate(),
        }
    }
}

/// A robot's sensors: at most [`SENSORS_PER_ROBOT`], each valid, ids unique. Errors
/// name the sensor (`sensors[<n>].<field>`).
pub fn validate_sensors(sensors: &[SensorSpec]) -> Result<(), ProtoError> {
    limits::count("sensors", sensors.len(), SENSORS_PER_ROBOT)?;
    for (n, s) in sensors.iter().enumerate() {
        s.validate().map_err(|e| e.at(format!("sensors[{n}]")))?;
        if sensors[..n].iter().any(|o| o.id() == s.id()) {
            return Err(ProtoError::new(
                ErrorCode::DuplicateId,
                format!("sensors[{n}]: a second sensor named {:?}", s.id()),
            ));
        }
    }
    Ok(())
}

/// One scan of a lidar as published on `robot/<id>/scan/<sensor>`: sensor_msgs/LaserScan
/// with the robot, the sensor and where it stood. Ranges follow REP 117: +∞ where
/// nothing was within `range_max` (JSON: `null`), −∞ where the first thing was nearer
/// than `range_min` (JSON: `-1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserScan {
    pub robot: String,
    pub sensor: String,
    /// Sim time of the scan (s): every beam is cast at once, at the end of a step.
    pub time: f64,
    /// `world_from_sensor` when it scanned.
    pub pose: crate::Pose,
    /// First beam's angle, in the sensor frame (rad).
    pub angle_min: f64,
    /// Last beam's angle (rad).
    pub angle_max: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Time between beams (s): 0, all at once.
    pub time_increment: f64,
    /// Time between scans (s): 1 / `rate_hz`.
    pub scan_time: f64,
    pub range_min: f64,
    pub range_max: f64,
    #[serde(with = "json_ranges")]
    pub ranges: Vec<f32>,
    /// Never filled by this simulator (no reflectivity model); kept for LaserScan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intensities: Option<Vec<f32>>,
}

impl LaserScan {
    /// The message for `ranges` (one per beam) taken by `spec` at `time` from `pose`.
    pub fn new(
        robot: &str,
        spec: &LidarSpec,
        time: f64,
        pose: crate::Pose,
        ranges: Vec<f32>,
    ) -> Self {
        let (first, step) = spec.angles();
        LaserScan {
            robot: robot.to_string(),
            sensor: spec.id.clone(),
            time,
            pose,
            angle_min: first,
            angle_max: first + f64::from(spec.beams.saturating_sub(1)) * step,
            angle_increment: step,
            time_increment: 0.0,
            scan_time: 1.0 / spec.rate_hz,
            range_min: spec.range_min,
            range_max: spec.range_max,
            ranges,
            intensities: None,
        }
    }
}

/// Ranges in JSON: numbers, `null` for +∞ (no return), `-1` for −∞ (too near).
mod json_ranges {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(ranges: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let out: Vec<Option<f32>> = ranges
            .iter()
            .map(|&r| {
                if r == f32::INFINITY || r.is_nan() {
                    None
                } else if r == f32::NEG_INFINITY {
                    Some(-1.0)
                } else {
                    Some(r)
                }
            })
            .collect();
        out.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let raw: Vec<Option<f32>> = Vec::deserialize(d)?;
        Ok(raw
            .into_iter()
            .map(|r| match r {
                None => f32::INFINITY,
                Some(v) if v < 0.0 => f32::NEG_INFINITY,
                Some(v) => v,
            })
            .collect())
    }
}

/// Each of `sensors` scans at most once a step: `rate_hz` no more than the world's
/// `step_hz`.
pub fn check_rates(sensors: &[SensorSpec], step_hz: f64) -> Result<(), ProtoError> {
    for (n, s) in sensors.iter().enumerate() {
        if s.rate_hz() > step_hz {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                format!(
                    "sensors[{n}].rate_hz: {} is above the world's step rate of {step_hz} Hz",
                    s.rate_hz()
                ),
            ));
        }
    }
    Ok(())
}
