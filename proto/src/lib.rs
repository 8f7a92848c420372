//! The fleetsim wire vocabulary, shared by the server and every client.
//!
//! # Layout
//! - [`drive`]: the drive registry ([`drives!`]) and each drive's wire types, one file
//!   per drive; the tables every crate derives from the registry.
//! - [`spec`]: what a robot *is* — id, drive type with its parameters and limits, initial pose.
//! - [`command`]: what a robot is *told* — each drive's native inputs, a universal body
//!   twist every robot accepts, and stop.
//! - [`state`]: what a robot *reports* — pose, body twist, drive-specific state; and the
//!   whole-fleet [`state::Frame`].
//! - [`control`]: spawn, despawn, list, control (pause, resume, reset, rates, lockstep
//!   step) and stats requests and replies, plus the events published on bad input.
//! - [`geometry`]: static obstacles, robot footprints and the contact setting.
//! - [`odometry`]: simulated wheel encoders with their error model, and the odometry
//!   estimate published beside the ground truth.
//! - [`sensor`]: range sensors (a planar lidar) a robot may carry.
//! - [`keys`]: every Zenoh key expression, built and parsed in one place.
//! - [`codec`]: the one place that turns messages into bytes and back (JSON), with
//!   [`binary`], the compact encoding of frames for large fleets.
//! - [`error`]: the error type and its stable codes.
//! - [`limits`]: every documented limit — rates, magnitudes, sizes, counts per request.
//!
//! This crate has no Zenoh and no async dependency: any transport can carry these
//! messages, and `PROTOCOL.md` at the repository root documents them for other languages.

pub mod batch;
pub mod binary;
pub mod codec;
pub mod columns;
pub mod command;
pub mod control;
pub mod drive;
pub mod error;
pub mod geometry;
pub mod keys;
pub mod limits;
pub mod odometry;
pub mod sensor;
pub mod spec;
pub mod state;

pub use command::{Command, Twist};
pub use error::{ErrorCode, ProtoError};
pub use odometry::{EncoderCounts, OdomState, OdometrySpec};
pub use spec::{DriveKind, DriveSpec, Pose, RobotSpec};
pub use state::{DriveState, Frame, RobotState};
