//! Spawn, despawn, list, control, stats and events: the request/reply messages of the
//! server's queryables and the events it publishes.

use crate::command::Command;
use crate::error::{ErrorCode, ProtoError};
use crate::spec::RobotSpec;
use crate::state::RobotState;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How the world's clock advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Fixed step rate × real-time factor; late steps are counted as overruns.
    #[default]
    Realtime,
    /// As fast as the machine steps.
    Fast,
    /// Only on `step` requests.
    Lockstep,
}

impl ClockMode {
    pub fn as_str(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Fast => "fast",
            ClockMode::Lockstep => "lockstep",
        }
    }
}

/// Reply to `spawn`: the ids this server spawned (in request order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpawnReply {
    pub server: String,
    pub spawned: Vec<String>,
}

/// Payload of `despawn`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DespawnRequest {
    pub ids: Vec<String>,
}

/// Reply to `despawn`: the ids this server removed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DespawnReply {
    pub server: String,
    pub despawned: Vec<String>,
}

/// One robot in a `robots` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotInfo {
    pub spec: RobotSpec,
    pub state: RobotState,
}

/// Reply to `robots`: the robots of one server matching the selector's filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotsReply {
    pub server: String,
    pub robots: Vec<RobotInfo>,
}

/// Payload of `control`, tagged by `op`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControlRequest {
    /// Stop advancing time (commands are still accepted).
    Pause {},
    /// Advance time again.
    Resume {},
    /// Every robot back to its spawn pose and rest state; time and step count to 0.
    Reset {},
    /// Change any of the rates; absent fields keep their value.
    SetRate {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        step_hz: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        publish_hz: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        realtime_factor: Option<f64>,
    },
    /// Switch the clock mode.
    SetMode { mode: ClockMode },
    /// Lockstep only: apply `commands` (robot id → command), take `steps` steps, reply
    /// with the resulting [`crate::Frame`]. One round trip per step.
    Step {
        #[serde(default = "one_step")]
        steps: u32,
        #[serde(default)]
        commands: BTreeMap<String, Command>,
    },
    /// Set the odometry estimate of `ids` (empty: every robot of this server that has
    /// odometry) to `pose` (absent: each robot's ground truth now). Encoder counts keep
    /// counting. Replies with [`crate::odometry::OdometryReset`].
    ResetOdometry {
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        ids: Vec<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pose: Option<crate::Pose>,
    },
}

fn one_step() -> u32 {
    1
}

/// The most steps one `step` request may ask for.
pub const MAX_STEPS_PER_REQUEST: u32 = 1_000_000;

impl ControlRequest {
    pub fn validate(&self) -> Result<(), ProtoError> {
        match self {
            ControlRequest::SetRate {
                step_hz,
                publish_hz,
                realtime_factor,
            } => {
                let rates = [
                    ("step_hz", step_hz),
                    ("publish_hz", publish_hz),
                    ("realtime_factor", realtime_factor),
                ];
                for (name, v) in rates {
                    if let Some(v) = v {
                        crate::error::positive(name, *v)?;
                    }
                }
                if let Some(hz) = step_hz {
                    if *hz > 100_000.0 {
                        return Err(ProtoError::new(
                            ErrorCode::OutOfRange,
                            format!("`step_hz` = {hz} is above 100000"),
                        ));
                    }
                }
                Ok(())
            }
            ControlRequest::Step { steps, commands } => {
                if *steps == 0 || *steps > MAX_STEPS_PER_REQUEST {
                    return Err(ProtoError::new(
                        ErrorCode::OutOfRange,
                        format!("`steps` must be 1..={MAX_STEPS_PER_REQUEST}, got {steps}"),
                    ));
                }
                for (id, c) in commands {
                    crate::spec::validate_id(id).map_err(|e| e.at("commands"))?;
                    c.validate().map_err(|e| e.at(format!("commands.{id}")))?;
                }
                Ok(())
            }
            ControlRequest::ResetOdometry { ids, pose } => {
                for id in ids {
                    crate::spec::validate_id(id).map_err(|e| e.at("ids"))?;
                }
                if let Some(p) = pose {
                    p.validate().map_err(|e| e.at("pose"))?;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// Reply to every `control` request but `step`: the server's clock status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockStatus {
    pub server: String,
    pub mode: ClockMode,
    pub paused: bool,
    pub step_hz: f64,
    pub publish_hz: f64,
    pub realtime_factor: f64,
    pub step: u64,
    pub time: f64,
}

/// Reply to `stats`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    pub server: String,
    pub world: String,
    pub clock: ClockStatus,
    pub robots: usize,
    /// Measured sim-time / wall-time ratio over the last second of stepping.
    pub realtime_factor_measured: f64,
    /// World step duration (µs): mean over the last 1000 steps and the largest seen.
    pub step_time_us_mean: f64,
    pub step_time_us_max: f64,
    /// Realtime steps that started later than one step period behind schedule.
    pub overruns: u64,
    /// Commands applied (puts and lockstep commands).
    pub commands: u64,
    pub frames_published: u64,
    /// Errors by code.
    pub errors: BTreeMap<ErrorCode, u64>,
    pub errors_total: u64,
}

/// What an [`Event`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A put (command) was rejected; `code`, `message` and `key` say why and where.
    Error,
    Spawned,
    Despawned,
    /// A robot was stopped by its command timeout or because its controller left.
    Stopped,
}

/// Published on `events/<server>` for bad puts and lifecycle changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    pub server: String,
    pub time: f64,
    pub kind: EventKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<ErrorCode>,
    pub message: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
}
