//! fleetsim-rerun: turns a world's frames into a rerun recording — a live viewer, an
//! `.rrd` file, or the web viewer — and runs the one-command demo.
//!
//! # Layout
//! - [`draw`]: a robot's body, wheels and heading arrow in the world frame, from the
//!   body each drive model describes (`fleetsim_sim::DriveModel::body`), and a colour
//!   per drive type.
//! - [`logger`]: [`logger::Logger`] logs a frame as batched archetypes per drive type
//!   (one entity per drive type, not per robot), trail points, time series and events.
//! - [`layout`]: the blueprint each recording carries: the world beside its trails (a
//!   visible time range on the trail points), the time series and the events.
//! - [`app`]: the binary: arguments, the demo server, the Zenoh subscription loop and
//!   signal handling (a recording is flushed and closed on SIGINT/SIGTERM). The demo
//!   drives each robot with its model's `DriveModel::demo` motion.

pub mod app;
pub mod draw;
pub mod layout;
pub mod logger;
