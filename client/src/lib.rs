//! fleetsim-client: drive fleetsim robots from Rust over Zenoh.
//!
//! # Layout
//! - [`Client`]: a Zenoh session opened with the same options as the server
//!   ([`fleetsim_zenoh_args::ZenohSettings`]); [`Client::world`] opens a world.
//! - [`World`]: spawn, despawn, list, control (pause, resume, reset, rates, lockstep
//!   [`World::step`]), stats, and streams of states, frames and events — across every
//!   server of the world.
//! - [`Robot`]: typed commands for each drive, the universal twist and stop;
//!   [`Robot::control`] holds a controller liveliness token so the robot stops at once
//!   if this client dies.
//! - [`Subscription`]: a typed stream of decoded messages.
//! - [`goto`]: inverse-kinematics helpers and go-to-pose controllers for every drive,
//!   built on the pure core the server steps with (`fleetsim_sim`).
//! - [`ClientError`]: every failure, carrying the server's stable error codes.
//! - [`cli`]: the `fleetsim` command-line tool (`src/bin/fleetsim.rs` only calls it).
//!
//! ```no_run
//! # async fn demo() -> Result<(), fleetsim_client::ClientError> {
//! use fleetsim_client::{Client, ZenohSettings};
//! let client = Client::connect(ZenohSettings::client_default()).await?;
//! let world = client.world("demo")?;
//! let diff = world.robot("diff")?;
//! diff.twist(0.3, 0.0, 0.5).await?;          // every drive accepts a body twist
//! let state = diff.state().await?;
//! println!("diff at ({:.2}, {:.2})", state.pose.x, state.pose.y);
//! # Ok(()) }
//! ```

pub mod cli;
mod client;
mod error;
pub mod goto;
mod robot;
mod subscription;

pub use client::{Client, World};
pub use error::ClientError;
pub use fleetsim_proto as proto;
pub use fleetsim_zenoh_args::{ZenohArgs, ZenohSettings};
pub use robot::{Controller, Robot};
pub use subscription::Subscription;
