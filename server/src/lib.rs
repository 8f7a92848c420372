//! fleetsim-server: hosts a world of the pure core's robots ([`fleetsim_sim`]) behind
//! Zenoh.
//!
//! # Layout
//! - `server`: [`run`]`(config, shutdown)` = [`start`] (bind, declare, spawn the
//!   config's robots, print the banner) then [`Started::serve`]; the server task's state.
//! - `run_loop`: the step loop — a step when one is due, then one batch of inbound work;
//!   publishing, lockstep steps, the shutdown.
//! - `cmd/`: one file per request verb (`spawn`, `despawn`, `robots`, `control` with the
//!   lockstep `step`, `stats` with `map`, `roster`) and `commands` for the `robot/<id>/cmd` puts.
//! - `routing`: which server of a world answers for a robot or a request.
//! - `membership`: the world's servers and the other servers' rosters, with tombstones.
//! - `events`: events, and the counted, rate-limited refusals of bad puts.
//! - `net`: the only Zenoh code — session, subscribers, publishers, queryables,
//!   liveliness — handing the loop typed [`net::Request`]s through bounded queues;
//!   `ros2_net` its ROS 2 part (`[ros2]`): `cmd_vel` in, the graph's tokens and each
//!   tick's ROS samples out, as the pure `fleetsim-ros2` crate plans them.
//! - `config`: the TOML fleet config (world, Zenoh, robots, fleets with layouts,
//!   obstacles) and the embedded default; `map`: a `[map]` (ROS map_server YAML and
//!   image) read into an occupancy grid.
//! - `clock`: the realtime / fast / lockstep schedule and the stats it keeps.
//! - `cli`: the binary's arguments → [`run`].
//!
//! The Zenoh command-line options and their `zenoh::Config`, tracing setup and the
//! shutdown signal live in the `fleetsim-zenoh-args` crate, shared with the client tools.

pub mod cli;
pub mod clock;
mod cmd;
pub mod config;
mod events;
pub mod map;
pub mod membership;
pub mod net;
mod ros2_net;
mod routing;
mod run_loop;
pub mod server;

pub use config::Config;
pub use server::{run, start, Started};
