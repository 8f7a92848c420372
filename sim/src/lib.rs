//! fleetsim-sim: the pure simulation core the server steps and clients reuse. No Zenoh,
//! no tokio, no clock, no I/O: clients take their inverse kinematics and turning radii
//! from here, so every equation is written once.
//!
//! # Layout
//! - [`se2`]: exact planar motion for a body twist held over a step, and the 4th-order
//!   integrator used where no closed form exists.
//! - [`drive`]: one file per drive model of the lecture (kinematics, inverse kinematics,
//!   encoders, demo motion, body shape), tied together by [`drive::DriveModel`] and
//!   [`drive::Model`], both generated from the drive registry
//!   ([`fleetsim_proto::drives!`]).
//! - [`odometry`]: simulated wheel encoders with the lecture's error sources and dead
//!   reckoning through each drive's own encoder kinematics.
//! - [`collide`]: footprints, static obstacles and where a step's motion first touches
//!   something (stop at first contact, deterministic, cascades included).
//! - [`sense`]: range sensors: a planar lidar's scan, ray by ray, against obstacles and
//!   other robots' footprints.
//! - [`world`]: robots in one columnar store per drive type, addressed by handles; a
//!   stateless, deterministic step, parallel on rayon with feature `parallel`
//!   (bit-identical for any thread count).

pub mod collide;
pub mod drive;
pub mod odometry;
mod rng;
pub mod se2;
pub mod sense;
pub mod world;

pub use drive::{Body, DriveModel, Ik, Model, WheelAt};
pub use world::{Handle, Memory, Robot, World};
