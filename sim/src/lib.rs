//! The pure simulation core: drive models and the world step. No Zenoh, no tokio, no
//! clock, no I/O — clients reuse it (`fleetsim-server` with `default-features = false`)
//! for inverse kinematics and turning radii, so every equation is written once.
//!
//! - [`se2`]: exact planar motion for a body twist held over a step, and the 4th-order
//!   integrator used where no closed form exists.
//! - [`drive`]: one file per drive model of the lecture, tied together by
//!   [`drive::DriveModel`] and [`drive::Model`].
//! - [`odometry`]: simulated wheel encoders with the lecture's error sources and a
//!   dead-reckoning estimator per drive type.
//! - [`world`]: robots in one columnar store per drive type, addressed by handles; a stateless,
//!   deterministic, optionally parallel step.

pub mod drive;
pub mod odometry;
pub mod se2;
pub mod world;

pub use drive::{Body, DriveModel, Ik, Model, WheelAt};
pub use world::{Handle, Memory, Robot, World};
