//! fleetsim-server: hosts a world of the pure core's robots ([`fleetsim_sim`]) behind
//! Zenoh.
//!
//! # Layout
//! - `config`: the TOML fleet config (world, Zenoh, robots, fleets with layouts) and
//!   the embedded default.
//! - `clock`: the realtime / fast / lockstep schedule and the stats it keeps.
//! - `net`: the only Zenoh code — subscribers, publishers, queryables, liveliness —
//!   with the bounded queues that keep the step loop off the network.
//! - `membership`: the world's servers and the other servers' rosters, with tombstones.
//! - `server`: [`run`]`(config, shutdown)`, the entry point of the binary and the tests;
//!   the task that owns the world and serves every request.
//! - `cli`: the binary's arguments → [`run`].
//!
//! The Zenoh command-line options and their `zenoh::Config`, tracing setup and the
//! shutdown signal live in the `fleetsim-zenoh-args` crate, shared with the client tools.

pub mod cli;
pub mod clock;
pub mod config;
pub mod membership;
pub mod net;
pub mod server;

pub use config::Config;
pub use server::{run, start, Started};
