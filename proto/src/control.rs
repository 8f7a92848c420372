//! Spawn, despawn, list, control, stats and events: the request/reply messages of the
//! server's queryables and the events it publishes.

use crate::command::Command;
use crate::error::{ErrorCode, ProtoError};
use crate::spec::RobotSpec;
use crate::state::RobotState;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How the world's clock advances.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::Display,
    strum::EnumString,
    strum::VariantNames,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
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
    /// The wire name.
    pub fn as_str(self) -> &'static str {
        self.into()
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
    /// The largest |v_x|, |v_y| and |ω| a `twist` command reaches on this robot (its
    /// drive's inverse kinematics and limits: `fleetsim_sim::Model::twist_bounds`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist_max: Option<crate::Twist>,
    /// The tags of the robot's live controller tokens (§3, at most
    /// [`crate::limits::CONTROLLER_TAGS`]); absent while nobody controls it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub controllers: Vec<String>,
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
    /// with the resulting [`crate::Frame`], carrying the latest scans of the robots
    /// `scans` names (ids, or patterns with `*`). One round trip per step.
    Step {
        #[serde(default = "one_step")]
        steps: u32,
        #[serde(default)]
        commands: BTreeMap<String, Command>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        scans: Vec<String>,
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

/// The `robots/<server>` selector's filter: `id` (comma-separated, `*` globs) and
/// `drive` (comma-separated drive types); its parameters parsed, or why not.
#[derive(Debug, Default)]
pub struct RobotFilter {
    ids: crate::keys::IdPatterns,
    drives: Vec<crate::DriveKind>,
}

impl RobotFilter {
    pub fn parse<'a>(
        params: impl Iterator<Item = (&'a str, &'a str)>,
    ) -> Result<RobotFilter, crate::ProtoError> {
        let mut f = RobotFilter::default();
        let mut ids = Vec::new();
        // An empty value (`id=`, or `a,,b`) filters nothing the sender can have meant:
        // an error, not every robot.
        let empty = |k: &str, code| {
            crate::ProtoError::new(
                code,
                format!("`{k}=` has an empty item: give one, or leave `{k}` out for every robot"),
            )
        };
        for (k, v) in params {
            match k {
                "id" => {
                    for id in v.split(',') {
                        if id.is_empty() {
                            return Err(empty("id", crate::ErrorCode::InvalidId));
                        }
                        ids.push(id.to_string());
                    }
                }
                "drive" => {
                    for d in v.split(',') {
                        if d.is_empty() {
                            return Err(empty("drive", crate::ErrorCode::Schema));
                        }
                        f.drives.push(crate::DriveKind::parse(d).ok_or_else(|| {
                            crate::ProtoError::new(
                                crate::ErrorCode::Schema,
                                format!("unknown drive type {:?}", crate::limits::echo(d)),
                            )
                        })?);
                    }
                }
                // Zenoh's own parameters start with an underscore.
                k if k.starts_with('_') => {}
                k => {
                    return Err(crate::ProtoError::new(
                        crate::ErrorCode::UnknownField,
                        format!(
                            "unknown selector parameter {:?} (use `id` and `drive`)",
                            crate::limits::echo(k)
                        ),
                    ))
                }
            }
        }
        f.ids = crate::keys::IdPatterns::new("id", ids)?;
        Ok(f)
    }

    /// Whether a robot of this id and drive type passes.
    pub fn matches(&self, id: &str, drive: crate::DriveKind) -> bool {
        (self.ids.is_empty() || self.ids.matches(id))
            && (self.drives.is_empty() || self.drives.contains(&drive))
    }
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
            } => crate::limits::check_rates(*step_hz, *publish_hz, *realtime_factor),
            ControlRequest::Step {
                steps,
                commands,
                scans,
            } => {
                if *steps == 0 || *steps > MAX_STEPS_PER_REQUEST {
                    return Err(ProtoError::new(
                        ErrorCode::OutOfRange,
                        format!("`steps` must be 1..={MAX_STEPS_PER_REQUEST}, got {steps}"),
                    ));
                }
                crate::limits::count("commands", commands.len(), crate::limits::IDS_PER_REQUEST)?;
                for (id, c) in commands {
                    crate::spec::validate_id(id).map_err(|e| e.at("commands"))?;
                    c.validate().map_err(|e| e.at(format!("commands.{id}")))?;
                }
                crate::keys::check_patterns("scans", scans)
            }
            ControlRequest::ResetOdometry { ids, pose } => {
                crate::limits::count("ids", ids.len(), crate::limits::IDS_PER_REQUEST)?;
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
    /// Inbound traffic: what arrived, what was applied, dropped or refused, and why.
    #[serde(default)]
    pub inbound: InboundStats,
    pub frames_published: u64,
    /// Errors by code.
    pub errors: BTreeMap<ErrorCode, u64>,
    pub errors_total: u64,
    /// Scans put on `robot/<id>/scan/<sensor>`.
    #[serde(default)]
    pub scans_published: u64,
    /// Scans taken but never put: more than 4 per sensor between two publish ticks, or
    /// superseded while a slow network held the publisher.
    #[serde(default)]
    pub scans_dropped: u64,
    /// ROS 2 samples put (`[ros2]` on): odometry, `/tf`, scans and `/clock`.
    #[serde(default)]
    pub ros2_published: u64,
    /// ROS 2 samples whose put failed.
    #[serde(default)]
    pub ros2_dropped: u64,
    /// Contacts made (a robot stopping at something new); the `contact` events beyond
    /// 100 a second are only counted here.
    #[serde(default)]
    pub contacts: u64,
}

/// Counts of inbound traffic and what became of it (PROTOCOL.md §9, queue policies).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InboundStats {
    /// Puts on `robot/<id>/cmd` that decoded to a valid command.
    pub commands_received: u64,
    /// Valid commands replaced by a newer one for the same robot before the server
    /// applied them (latest per robot wins).
    pub commands_superseded: u64,
    /// Valid commands dropped because the pending queue held its limit of robots.
    pub commands_dropped: u64,
    /// Puts refused (bad key, payload, command, unknown robot): also in `errors`.
    pub commands_refused: u64,
    /// Queries dropped unanswered because the request queue was full.
    pub queries_dropped: u64,
    /// Replies dropped because too many were in flight to slow clients.
    pub replies_dropped: u64,
    /// Error events not published (over the rate limit or the queue was full).
    pub events_dropped: u64,
    /// Publish ticks whose frame was superseded before it went out (a slow network).
    pub frames_skipped: u64,
    /// Per-robot `state`/`odom` puts skipped because a newer tick was waiting.
    pub states_skipped: u64,
    /// Puts on `cmd_batch` that decoded (their commands count as `commands_received`).
    pub batches_received: u64,
}

/// Reply to `roster/<server>`: every robot id this server hosts, and the roster
/// version (one more with each change, starting at 1 after the first change).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RosterReply {
    pub server: String,
    /// This run of the server (16 hex digits, new at each start): a server restarted
    /// under the same id counts its versions afresh.
    #[serde(default)]
    pub epoch: String,
    pub version: u64,
    pub robots: Vec<String>,
}

/// Put on `roster/<server>` by the server each time its roster changes: the ids added
/// and removed by change `version`. A receiver that missed a version asks the
/// `roster/<server>` queryable for the whole roster.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RosterDelta {
    pub server: String,
    /// As in [`RosterReply::epoch`]: a change of another epoch than the one known asks
    /// for the whole roster.
    #[serde(default)]
    pub epoch: String,
    pub version: u64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub added: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub removed: Vec<String>,
    /// The request that removed `removed` ([`request_fingerprint`]): for the other
    /// servers, those robots still exist for that same request, for a moment, and for
    /// no other.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<String>,
}

/// A request's fingerprint, the same at every server that receives it: FNV-1a (64 bit)
/// of its key expression, a 0 byte, its selector parameters as sent, a 0 byte and its
/// payload, as 16 lower-case hex digits.
pub fn request_fingerprint(key: &str, parameters: &str, payload: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in [key.as_bytes(), &[0], parameters.as_bytes(), &[0], payload] {
        for &b in part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{h:016x}")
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
    /// A step would have made a robot's pose or twist non-finite: the step was undone
    /// and the robot stopped (`robots` names them). No accepted spec and command should
    /// do this; it is the last guard.
    NonFiniteState,
    /// A robot stopped at a contact: `robot` names it, `touching` what it touches (robot
    /// ids and obstacle ids).
    Contact,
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
    /// The robots a `spawned`, `despawned` or `non_finite_state` event is about (the
    /// message only counts them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<String>,
    /// What a `contact` event's robot touches: robot ids and obstacle ids.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub touching: Vec<String>,
}

/// The reply to `map/<server>`: the static obstacles this server steps against, as its
/// config gave them (obstacles without an id are named `obstacle-<n>`, their place).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapReply {
    pub server: String,
    /// `off` or `stop`: the world's effective contact setting.
    pub collisions: crate::geometry::Collisions,
    pub obstacles: Vec<crate::geometry::Obstacle>,
    /// The occupancy grid (a `[map]`), if the world has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<crate::geometry::Grid>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DriveKind, ErrorCode};

    fn parse(params: &[(&str, &str)]) -> Result<RobotFilter, crate::ProtoError> {
        RobotFilter::parse(params.iter().copied())
    }

    #[test]
    fn a_robots_selector_filters_by_id_and_drive_and_refuses_empty_items() {
        let f = parse(&[("id", "car-*,d1"), ("drive", "ackermann,differential")]).expect("valid");
        assert!(f.matches("car-3", DriveKind::Ackermann));
        assert!(f.matches("d1", DriveKind::Differential));
        assert!(!f.matches("d2", DriveKind::Differential));
        assert!(!f.matches("car-3", DriveKind::Omni3));
        assert!(parse(&[])
            .expect("no filter")
            .matches("any", DriveKind::Omni3));
        for (params, code) in [
            (&[("id", "")][..], ErrorCode::InvalidId),
            (&[("id", "a,,b")][..], ErrorCode::InvalidId),
            (&[("drive", "")][..], ErrorCode::Schema),
            (&[("drive", "hovercraft")][..], ErrorCode::Schema),
            (&[("colour", "red")][..], ErrorCode::UnknownField),
        ] {
            let e = parse(params).expect_err("refused");
            assert_eq!(e.code, code, "{params:?}: {e}");
        }
    }
}
