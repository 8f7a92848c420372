//! The error type shared by server and clients, with stable machine-readable codes.

use serde::{Deserialize, Serialize};

/// A stable error code. The `snake_case` spelling is part of the wire protocol and never
/// changes meaning; new codes may be added.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::VariantArray,
    strum::Display,
    strum::EnumString,
)]
#[strum(serialize_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The payload is not valid JSON (or not UTF-8).
    Malformed,
    /// Valid JSON, but not the expected message: a missing field, a wrong type, an unknown
    /// `type`/`op` tag.
    Schema,
    /// The message has a field this protocol version does not know.
    UnknownField,
    /// A number is NaN or infinite (`NaN`, `Infinity`, or a literal that overflows f64).
    NonFinite,
    /// A number is finite but outside its allowed range (a negative wheel radius, a
    /// wheel speed above the robot's limit, a step count of zero, ...).
    OutOfRange,
    /// A robot id that is not a valid key chunk (`[A-Za-z0-9_.-]`, 1 to 64 characters).
    InvalidId,
    /// No robot with that id exists in the world.
    UnknownRobot,
    /// A robot with that id already exists in the world (or twice in one request).
    DuplicateId,
    /// A native command for another drive type than the robot's (e.g. `wheels` sent to
    /// an Ackermann robot).
    WrongDrive,
    /// A spawn names a server that is not serving this world.
    UnknownServer,
    /// The request is not valid in the current clock mode (e.g. `step` outside lockstep).
    WrongMode,
    /// A put on a command key whose robot chunk is not a valid id (e.g. `robot/r+1/cmd`).
    BadKey,
    /// The robot has no odometry (its spec has no `odometry`).
    NoOdometry,
    /// A payload, a string or a count above its documented limit (PROTOCOL.md §9).
    TooLarge,
    /// A command put on a robot that another session controls (a live
    /// `robot/<id>/controller/<tag>` token whose tag the put's attachment does not carry).
    NotController,
    /// A spawn whose footprint, at its pose, would overlap an obstacle or another robot.
    Occupied,
    /// The server failed internally; the request may be retried.
    Internal,
}

impl ErrorCode {
    /// Every variant, in declaration order.
    pub const ALL: &'static [ErrorCode] = <ErrorCode as strum::VariantArray>::VARIANTS;

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// An error with a stable code and a human-readable message. This is also the payload
/// of every error reply: `{"code": "unknown_robot", "message": "no robot 'r9'"}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[serde(deny_unknown_fields)]
#[error("{code}: {message}")]
pub struct ProtoError {
    pub code: ErrorCode,
    pub message: String,
}

impl ProtoError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        ProtoError {
            code,
            message: message.into(),
        }
    }

    /// Prefix the message with where the error was found (a field path or an index).
    pub fn at(mut self, place: impl std::fmt::Display) -> Self {
        self.message = format!("{place}: {}", self.message);
        self
    }
}

/// Check a number is finite, naming the field when it is not.
pub fn finite(field: &str, value: f64) -> Result<(), ProtoError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::NonFinite,
            format!("`{field}` must be a finite number, got {value}"),
        ))
    }
}

/// Check a number is finite and strictly positive.
pub fn positive(field: &str, value: f64) -> Result<(), ProtoError> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("`{field}` must be > 0, got {value:?}"),
        ))
    }
}

/// Check a number is finite and not negative.
pub fn non_negative(field: &str, value: f64) -> Result<(), ProtoError> {
    finite(field, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("`{field}` must be >= 0, got {value:?}"),
        ))
    }
}

/// Check a number is finite and |value| ≤ limit.
pub fn within(field: &str, value: f64, limit: f64) -> Result<(), ProtoError> {
    finite(field, value)?;
    if value.abs() <= limit {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("`{field}` = {value:?} exceeds the limit ±{limit:?}"),
        ))
    }
}
