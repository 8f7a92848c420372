//! fleetsim-rerun: turns a world's frames into a rerun recording — a live viewer, an
//! `.rrd` file, or the web viewer — and runs the one-command demo.
//!
//! # Layout
//! - [`draw`]: the geometry of each drive type's body, wheels and heading arrow, from
//!   its spec and state (pure).
//! - [`logger`]: [`logger::Logger`] logs a frame as batched archetypes per drive type
//!   (one entity per drive type, not per robot), trails, time series and events.
//! - [`demo`]: built-in demo motions for every drive type.
//! - [`app`]: the binary: arguments, the demo server, the Zenoh subscription loop and
//!   signal handling (a recording is flushed and closed on SIGINT/SIGTERM).

pub mod app;
pub mod demo;
pub mod draw;
pub mod logger;
