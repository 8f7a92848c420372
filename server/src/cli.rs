//! The `fleetsim-server` binary: arguments, tracing, signals → [`crate::run`].

use crate::config::Config;
use anyhow::Context;
use clap::Parser;
use fleetsim_proto::control::ClockMode;
use fleetsim_zenoh_args::ZenohArgs;
use std::path::PathBuf;

/// Host a world of robots over Zenoh.
///
/// With no FLEET file the server runs the embedded mixed fleet (every drive type) in
/// world "demo", as a Zenoh peer listening on tcp/127.0.0.1:7447 with multicast
/// scouting off.
#[derive(Debug, Parser)]
#[command(name = "fleetsim-server", version)]
pub struct Args {
    /// Fleet config (TOML); the embedded mixed fleet when absent.
    pub fleet: Option<PathBuf>,
    /// Override `world.name`.
    #[arg(long)]
    pub world: Option<String>,
    /// Override `world.server`, this server's id (needed for a second server).
    #[arg(long = "server-id")]
    pub server_id: Option<String>,
    /// Override `world.clock`.
    #[arg(long, value_parser = parse_clock)]
    pub clock: Option<ClockMode>,
    /// Override `world.step_hz`.
    #[arg(long, allow_negative_numbers = true)]
    pub step_hz: Option<f64>,
    /// Override `world.publish_hz`.
    #[arg(long, allow_negative_numbers = true)]
    pub publish_hz: Option<f64>,
    /// Override `world.realtime_factor`.
    #[arg(long, allow_negative_numbers = true)]
    pub realtime_factor: Option<f64>,
    /// Override `world.threads` (0: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Start with no robots (ignore the config's robots and fleets).
    #[arg(long)]
    pub empty: bool,
    /// Offer every robot as a ROS 2 node over rmw_zenoh (the config's `[ros2]`, or its
    /// defaults: domain 0, namespace `/<robot id>`, every topic, Jazzy type hashes).
    #[arg(long)]
    pub ros2: bool,
    /// Override `ros2.domain_id` (implies `--ros2`).
    #[arg(long, value_name = "ID")]
    pub ros_domain_id: Option<u32>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_clock(s: &str) -> Result<ClockMode, String> {
    use strum::VariantNames as _;
    s.parse()
        .map_err(|_| format!("{s:?}: expected one of {}", ClockMode::VARIANTS.join(", ")))
}

impl Args {
    /// The config file (or the embedded default) with the command line applied.
    pub fn config(&self) -> anyhow::Result<Config> {
        let mut c = match &self.fleet {
            Some(p) => {
                Config::load(p).with_context(|| format!("in fleet config {}", p.display()))?
            }
            None => Config::embedded().context("in the embedded default config")?,
        };
        let w = &mut c.world;
        if let Some(v) = &self.world {
            w.name = v.clone();
        }
        if let Some(v) = &self.server_id {
            w.server = v.clone();
        }
        if let Some(v) = self.clock {
            w.clock = v;
        }
        if let Some(v) = self.step_hz {
            w.step_hz = v;
        }
        if let Some(v) = self.publish_hz {
            w.publish_hz = v;
        }
        if let Some(v) = self.realtime_factor {
            w.realtime_factor = v;
        }
        if let Some(v) = self.threads {
            w.threads = v;
        }
        w.validate().context("in the command-line options")?;
        if self.ros2 || self.ros_domain_id.is_some() {
            let r = c.ros2.get_or_insert_with(Default::default);
            if let Some(d) = self.ros_domain_id {
                r.domain_id = d;
            }
            r.validate().context("in the command-line options")?;
        }
        if self.empty {
            c.robots.clear();
            c.fleets.clear();
        }
        c.zenoh = self.zenoh.apply(c.zenoh);
        Ok(c)
    }
}

/// The whole binary.
pub fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    fleetsim_zenoh_args::init_tracing("info,zenoh=warn");
    let config = args.config()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let result = rt.block_on(crate::run(config, fleetsim_zenoh_args::shutdown_signal()));
    // A reply or put still waiting for a stopped peer must not hold up the exit.
    rt.shutdown_timeout(std::time::Duration::from_millis(500));
    result
}
