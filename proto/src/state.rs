//! Robot states and whole-fleet frames, as published by the server.

use crate::command::Twist;
pub use crate::drive::DriveState;
use crate::spec::Pose;
use serde::{Deserialize, Serialize};

/// One robot's state at sim time `time`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    pub id: String,
    /// Sim time (s) of this state.
    pub time: f64,
    /// `world_from_robot`, θ in (−π, π].
    pub pose: Pose,
    /// Body twist (robot frame) the current inputs produce in the current drive state.
    pub twist: Twist,
    /// True when the last command asked for more than the robot can do (a twist with
    /// lateral speed for a non-holonomic robot, or beyond a limit) and was clamped.
    #[serde(default)]
    pub saturated: bool,
    /// True while the robot stands at a contact it drove into (its wheels stopped), until
    /// a step moves it free.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub stalled: bool,
    /// What a stalled robot touches: robot ids and obstacle ids.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub contacts: Vec<String>,
    /// Drive-specific state.
    pub drive: DriveState,
}

/// Every robot of one server at one publish tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// The server that owns these robots.
    pub server: String,
    /// Steps taken since start (or the last reset).
    pub step: u64,
    /// Sim time (s).
    pub time: f64,
    pub robots: Vec<RobotState>,
    /// Odometry of the robots that have it, when the server is configured to carry it
    /// in frames (`world.frame_odometry`); absent otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub odometry: Vec<crate::OdomState>,
    /// The latest scans of the robots a lockstep `step` asked for (`scans`); absent in
    /// published frames (scans have keys of their own).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scans: Vec<crate::sensor::LaserScan>,
}
