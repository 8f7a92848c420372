//! fleetsim-server: a Zenoh-networked multi-robot simulation server.
//!
//! # Layout
//! - [`sim`]: the pure simulation core — one file per drive model of the lecture
//!   (`sim/drive/*.rs`), exact SE(2) integration (`sim/se2.rs`) and the world with its
//!   parallel, deterministic step (`sim/world.rs`). Always built; no Zenoh, no tokio.
//!
//! Built with the default feature `net` only:
//! - `config`: the TOML fleet config (world, Zenoh, robots, fleets with layouts) and
//!   the embedded default.
//! - `zenoh_args`: the Zenoh CLI options shared by every binary, turned into a
//!   `zenoh::Config` in one place.
//! - `clock`: realtime, fast and lockstep stepping.
//! - `net`: the only Zenoh code — subscribers, publishers, queryables, liveliness.
//! - `server`: [`run`]`(config, shutdown)`, the entry point of the binary and the tests.
//! - `cli`: the binary's argument parsing, tracing and signal handling.

pub mod sim;
