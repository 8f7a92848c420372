//! What the network benches share: the pure core's bench fleet and figure records
//! (`sim/benches/common`), hostile inputs (`fuzz`) and server processes (`net`).

// Each bench target uses part of it.
#![allow(dead_code, unused_imports)]

#[path = "../../../sim/benches/common/mod.rs"]
mod sim;

pub use sim::*;

pub mod fuzz;
pub mod net;
