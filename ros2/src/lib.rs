//! fleetsim-ros2: every robot a ROS 2 node over rmw_zenoh, with no bridge to install.
//!
//! rmw_zenoh (ROS 2's Zenoh middleware) speaks plain Zenoh, so a fleetsim server offers
//! ROS 2 topics on **its own Zenoh session**: a ROS node that joins the same Zenoh
//! router sees each robot as a node with `cmd_vel`, `odom`, `ground_truth` and `scan`,
//! and the server's node with `/tf` and `/clock`. Why in the server and not a process on
//! the client library: the samples leave from the publisher thread that already holds
//! every state at each publish tick (no second copy of the fleet over the network, no
//! extra hop of latency), `/clock` is stamped by the clock that steps (lockstep
//! included), and a `cmd_vel` enters the same bounded *latest per robot* table as a
//! native command, under the same controller interlock.
//!
//! This crate is the pure half: no Zenoh, no tokio. The server's `ros2_net` declares
//! what it plans and puts what it produces.
//!
//! # Layout
//! - `cdr`: XCDR1 little-endian writer and reader.
//! - `msg`: the six message types (Twist, TwistStamped, Odometry, TFMessage, LaserScan,
//!   Clock), their DDS names and RIHS01 hashes.
//! - `graph`: data keys, liveliness tokens and their QoS field, GIDs, the 33-byte
//!   attachment, ROS name rules.
//! - `config`: the `[ros2]` table (domain, namespace template, robots, topics, distro).
//! - `bridge`: [`Bridge`] — the nodes and endpoints of one server, and the samples of
//!   each publish tick; `cmd_vel` keys and payloads → fleetsim's `twist` command.

pub mod bridge;
pub mod cdr;
pub mod config;
pub mod graph;
pub mod msg;

pub use bridge::{cmd_vel_command, parse_cmd_vel_key, Bridge, Routes, Sample};
pub use config::{CmdVelType, Distro, Ros2Config, Topic};
pub use msg::MsgType;
