//! The one place that encodes and decodes the wire format (JSON, UTF-8).
//!
//! Decoding rejects unknown fields and non-finite numbers and maps every failure to a
//! [`ProtoError`] with a stable [`ErrorCode`].

use crate::command::Command;
use crate::control::{ControlRequest, DespawnRequest};
use crate::error::{ErrorCode, ProtoError};
use crate::spec::{validate_id, RobotSpec};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The Zenoh encoding the server puts on JSON payloads.
pub const JSON_ENCODING: &str = "application/json";

/// Messages that check their own values after decoding.
pub trait Validate {
    fn validate(&self) -> Result<(), ProtoError> {
        Ok(())
    }

    /// Decode the binary form of the message ([`crate::binary`]); only frames have one.
    fn decode_binary(_bytes: &[u8]) -> Result<Self, ProtoError>
    where
        Self: Sized,
    {
        Err(ProtoError::new(
            ErrorCode::Schema,
            "this message has no binary encoding",
        ))
    }
}

/// How a server encodes the frames it publishes (`world.frame_encoding`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameEncoding {
    /// JSON, Zenoh encoding `application/json` (the default).
    #[default]
    Json,
    /// [`crate::binary`], Zenoh encoding [`crate::binary::FRAME_BINARY_ENCODING`].
    Binary,
    /// [`crate::columns`]: pose and twist as whole columns, for clients that read them
    /// as arrays; Zenoh encoding [`crate::columns::FRAME_COLUMNS_ENCODING`]. Scans are
    /// binary.
    Columns,
}

impl FrameEncoding {
    /// The Zenoh encoding string frames carry.
    pub fn zenoh_encoding(self) -> &'static str {
        match self {
            FrameEncoding::Json => JSON_ENCODING,
            FrameEncoding::Binary => crate::binary::FRAME_BINARY_ENCODING,
            FrameEncoding::Columns => crate::columns::FRAME_COLUMNS_ENCODING,
        }
    }

    /// Encode a frame.
    pub fn encode(self, frame: &crate::state::Frame) -> Vec<u8> {
        match self {
            FrameEncoding::Json => encode(frame),
            FrameEncoding::Binary => crate::binary::encode_frame(frame),
            FrameEncoding::Columns => crate::columns::encode_frame(frame),
        }
    }

    /// The Zenoh encoding string scans carry.
    pub fn zenoh_scan_encoding(self) -> &'static str {
        match self {
            FrameEncoding::Json => JSON_ENCODING,
            FrameEncoding::Binary | FrameEncoding::Columns => crate::binary::SCAN_BINARY_ENCODING,
        }
    }

    /// Encode a scan.
    pub fn encode_scan(self, scan: &crate::sensor::LaserScan) -> Vec<u8> {
        match self {
            FrameEncoding::Json => encode(scan),
            FrameEncoding::Binary | FrameEncoding::Columns => crate::binary::encode_scan(scan),
        }
    }
}

impl Validate for Command {
    fn validate(&self) -> Result<(), ProtoError> {
        Command::validate(self)
    }
}
impl Validate for RobotSpec {
    fn validate(&self) -> Result<(), ProtoError> {
        RobotSpec::validate(self)
    }
}
impl Validate for ControlRequest {
    fn validate(&self) -> Result<(), ProtoError> {
        ControlRequest::validate(self)
    }
}
impl Validate for DespawnRequest {
    fn validate(&self) -> Result<(), ProtoError> {
        crate::limits::count("ids", self.ids.len(), crate::limits::IDS_PER_REQUEST)?;
        let mut seen = std::collections::HashSet::with_capacity(self.ids.len());
        for id in &self.ids {
            validate_id(id)?;
            if !seen.insert(id.as_str()) {
                return Err(ProtoError::new(
                    crate::ErrorCode::DuplicateId,
                    format!(
                        "robot {:?} is named twice in one despawn",
                        crate::limits::echo(id)
                    ),
                ));
            }
        }
        Ok(())
    }
}
impl Validate for crate::state::Frame {
    /// A binary (`FSF1`) or columnar (`FSC1`) frame, by its magic.
    fn decode_binary(bytes: &[u8]) -> Result<Self, ProtoError> {
        if bytes.starts_with(b"FSC1") {
            crate::columns::decode_frame(bytes)
        } else {
            crate::binary::decode_frame(bytes)
        }
    }
}
impl Validate for crate::state::RobotState {}
impl Validate for crate::sensor::LaserScan {
    fn decode_binary(bytes: &[u8]) -> Result<Self, ProtoError> {
        crate::binary::decode_scan(bytes)
    }
}
impl Validate for crate::control::SpawnReply {}
impl Validate for crate::control::DespawnReply {}
impl Validate for crate::control::RobotsReply {}
impl Validate for crate::control::ClockStatus {}
impl Validate for crate::control::Stats {}
impl Validate for crate::control::Event {}
impl Validate for crate::control::RosterReply {}
impl Validate for crate::control::RosterDelta {}
impl Validate for crate::control::MapReply {}
impl Validate for crate::odometry::OdomState {}
impl Validate for crate::odometry::OdometryReset {}
impl Validate for ProtoError {}

/// Encode a message as JSON bytes.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // Serialising these plain data types cannot fail: no maps with non-string keys, no
    // custom serialisers. A failure would be a bug in this crate, reported as JSON.
    serde_json::to_vec(msg).unwrap_or_else(|e| {
        format!(r#"{{"code":"internal","message":"encoding failed: {e}"}}"#).into_bytes()
    })
}

/// Encode a message as a JSON string.
pub fn encode_string<T: Serialize>(msg: &T) -> String {
    String::from_utf8(encode(msg)).unwrap_or_default()
}

/// Decode and validate a message.
pub fn decode<T: DeserializeOwned + Validate>(bytes: &[u8]) -> Result<T, ProtoError> {
    let msg: T = serde_json::from_slice(bytes).map_err(|e| json_error(bytes, &e))?;
    msg.validate()?;
    Ok(msg)
}

/// Decode a payload that arrived with the Zenoh encoding `encoding`: a binary frame
/// ([`crate::binary::FRAME_BINARY_ENCODING`]) or, for anything else, JSON.
pub fn decode_as<T: DeserializeOwned + Validate>(
    bytes: &[u8],
    encoding: &str,
) -> Result<T, ProtoError> {
    if encoding == crate::binary::FRAME_BINARY_ENCODING
        || encoding == crate::binary::SCAN_BINARY_ENCODING
        || encoding == crate::columns::FRAME_COLUMNS_ENCODING
    {
        T::decode_binary(bytes)
    } else {
        decode(bytes)
    }
}

/// Decode a spawn payload: one spec (a JSON object) or many (a JSON array).
pub fn decode_specs(bytes: &[u8]) -> Result<Vec<RobotSpec>, ProtoError> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    let specs: Vec<RobotSpec> = if first == Some(&b'[') {
        serde_json::from_slice(bytes).map_err(|e| json_error(bytes, &e))?
    } else {
        vec![serde_json::from_slice(bytes).map_err(|e| json_error(bytes, &e))?]
    };
    crate::limits::count("spawn", specs.len(), crate::limits::SPAWN_ROBOTS)?;
    for (i, s) in specs.iter().enumerate() {
        s.validate()
            .map_err(|e| e.at(format!("robot {i} ({:?})", crate::limits::echo(&s.id))))?;
    }
    Ok(specs)
}

/// Map a serde_json error to a stable code.
fn json_error(bytes: &[u8], e: &serde_json::Error) -> ProtoError {
    // The text may quote the input (an unknown field's name): cut it.
    let text = crate::limits::echo(&e.to_string());
    let code = match e.classify() {
        serde_json::error::Category::Io | serde_json::error::Category::Eof => ErrorCode::Malformed,
        serde_json::error::Category::Syntax => {
            if text.contains("number out of range") || non_finite_literal_at(bytes, e) {
                ErrorCode::NonFinite
            } else {
                ErrorCode::Malformed
            }
        }
        serde_json::error::Category::Data => {
            if text.starts_with("unknown field") {
                ErrorCode::UnknownField
            } else {
                ErrorCode::Schema
            }
        }
    };
    ProtoError::new(code, text)
}

/// Did the parser stop at `NaN`, `Infinity` or `-Infinity` (what Python's `json.dumps`
/// writes for non-finite floats)?
fn non_finite_literal_at(bytes: &[u8], e: &serde_json::Error) -> bool {
    let Some(line) = std::str::from_utf8(bytes)
        .ok()
        .and_then(|s| s.lines().nth(e.line().saturating_sub(1)))
    else {
        return false;
    };
    // serde_json's column is 1-based and points at (or just past) the offending char.
    let col = e.column().saturating_sub(1);
    let start = col.saturating_sub(2).min(line.len());
    let window = line.get(start..).unwrap_or("");
    ["NaN", "Infinity"]
        .iter()
        .any(|lit| window.find(lit).is_some_and(|pos| pos <= 3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{DifferentialParams, DriveSpec, Pose};

    fn code<T: DeserializeOwned + Validate + std::fmt::Debug>(s: &str) -> ErrorCode {
        decode::<T>(s.as_bytes()).expect_err("must fail").code
    }

    #[test]
    fn a_despawn_names_each_robot_once() {
        assert_eq!(
            code::<DespawnRequest>(r#"{"ids":["n1","n2","n1"]}"#),
            ErrorCode::DuplicateId
        );
        assert_eq!(
            code::<DespawnRequest>(r#"{"ids":["a/b"]}"#),
            ErrorCode::InvalidId
        );
        assert!(decode::<DespawnRequest>(br#"{"ids":["n1","n2"]}"#).is_ok());
    }

    #[test]
    fn command_errors_have_stable_codes() {
        assert_eq!(code::<Command>("{not json"), ErrorCode::Malformed);
        assert_eq!(code::<Command>(""), ErrorCode::Malformed);
        assert_eq!(
            code::<Command>(r#"{"type":"wheels","left":1}"#),
            ErrorCode::Schema
        );
        assert_eq!(code::<Command>(r#"{"type":"fly"}"#), ErrorCode::Schema);
        assert_eq!(
            code::<Command>(r#"{"type":"wheels","left":1,"right":1,"extra":0}"#),
            ErrorCode::UnknownField
        );
        assert_eq!(
            code::<Command>(r#"{"type":"wheels","left":NaN,"right":1}"#),
            ErrorCode::NonFinite
        );
        assert_eq!(
            code::<Command>(r#"{"type":"wheels","left":1,"right":-Infinity}"#),
            ErrorCode::NonFinite
        );
        assert_eq!(
            code::<Command>(r#"{"type":"twist","vx":1e999}"#),
            ErrorCode::NonFinite
        );
        assert_eq!(
            code::<Command>(r#"{"type":"omni3","wheels":[1,2]}"#),
            ErrorCode::Schema
        );
    }

    #[test]
    fn commands_round_trip() {
        let cmds = [
            Command::Stop {},
            Command::Twist {
                vx: 0.5,
                vy: 0.0,
                omega: -0.25,
            },
            Command::Wheels {
                left: 0.1,
                right: 0.2,
            },
            Command::Ackermann { v: 1.0, steer: 0.3 },
            Command::AckermannRate {
                v: 1.0,
                steer_rate: -0.3,
            },
            Command::Mecanum {
                wheels: [1.0, 2.0, 3.0, 4.0],
            },
        ];
        for c in cmds {
            let back: Command = decode(&encode(&c)).expect("round trip");
            assert_eq!(back, c);
        }
        let twist: Command = decode(br#"{"type":"twist","vx":1}"#).expect("defaults");
        assert_eq!(
            twist,
            Command::Twist {
                vx: 1.0,
                vy: 0.0,
                omega: 0.0
            }
        );
    }

    #[test]
    fn specs_one_or_many() {
        let one = r#"{"id":"r1","drive":{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05}}"#;
        let specs = decode_specs(one.as_bytes()).expect("one spec");
        assert_eq!(specs.len(), 1);
        assert_eq!(
            specs[0].drive,
            DriveSpec::Differential(DifferentialParams {
                wheel_separation: 0.4,
                wheel_radius: 0.05,
                max_wheel_speed: 1.0
            })
        );
        assert_eq!(specs[0].pose, Pose::default());
        let many = format!("[{one}, {}]", one.replace("r1", "r2"));
        assert_eq!(decode_specs(many.as_bytes()).expect("many").len(), 2);
        let unknown = one.replace("\"wheel_radius\"", "\"wheel_radius\":1,\"wheel_radus\"");
        assert_eq!(
            decode_specs(unknown.as_bytes())
                .expect_err("unknown field")
                .code,
            ErrorCode::UnknownField
        );
        let bad_id = one.replace("r1", "r/1");
        assert_eq!(
            decode_specs(bad_id.as_bytes()).expect_err("bad id").code,
            ErrorCode::InvalidId
        );
    }

    #[test]
    fn control_validation() {
        assert_eq!(
            code::<ControlRequest>(r#"{"op":"step","steps":0}"#),
            ErrorCode::OutOfRange
        );
        assert_eq!(
            code::<ControlRequest>(r#"{"op":"set_rate","step_hz":-5}"#),
            ErrorCode::OutOfRange
        );
        let step: ControlRequest = decode(br#"{"op":"step"}"#).expect("defaults");
        assert_eq!(
            step,
            ControlRequest::Step {
                steps: 1,
                commands: Default::default(),
                scans: Vec::new(),
            }
        );
        assert_eq!(
            code::<ControlRequest>(r#"{"op":"step","scans":["a b"]}"#),
            ErrorCode::InvalidId
        );
    }
}

#[cfg(test)]
mod unit_variant_tests {
    use super::*;

    #[test]
    fn unit_variants_reject_unknown_fields() {
        let e = decode::<Command>(br#"{"type":"stop","x":1}"#).expect_err("extra field");
        assert_eq!(e.code, ErrorCode::UnknownField);
        let e = decode::<ControlRequest>(br#"{"op":"pause","now":true}"#).expect_err("extra field");
        assert_eq!(e.code, ErrorCode::UnknownField);
    }
}
