//! fleetsim-server: a Zenoh-networked multi-robot simulation server.
//!
//! # Layout
//! - [`sim`]: the pure simulation core — one file per drive model of the lecture
//!   (`sim/drive/*.rs`), exact SE(2) integration (`sim/se2.rs`) and the world with its
//!   parallel, deterministic step (`sim/world/`: one store per drive type, an id arena). Always built; no Zenoh, no tokio.
//!
//! Built with the default feature `net` only:
//! - `config`: the TOML fleet config (world, Zenoh, robots, fleets with layouts) and
//!   the embedded default.
//! - `clock`: the realtime / fast / lockstep schedule and the stats it keeps.
//! - `net`: the only Zenoh code — subscribers, publishers, queryables, liveliness —
//!   with the bounded queues that keep the step loop off the network.
//! - `membership`: the world's servers and the other servers' rosters, with tombstones.
//! - `server`: [`run`]`(config, shutdown)`, the entry point of the binary and the tests;
//!   the task that owns the world and serves every request.
//! - `cli`: the binary's argument parsing, tracing and signal handling.
//!
//! The Zenoh command-line options and their `zenoh::Config` live in the
//! `fleetsim-zenoh-args` crate, shared with the client tools.

pub mod sim;

#[cfg(feature = "net")]
pub mod cli;
#[cfg(feature = "net")]
pub mod clock;
#[cfg(feature = "net")]
pub mod config;
#[cfg(feature = "net")]
pub mod membership;
#[cfg(feature = "net")]
pub mod net;
#[cfg(feature = "net")]
pub mod server;

#[cfg(feature = "net")]
pub use config::Config;
#[cfg(feature = "net")]
pub use server::run;
