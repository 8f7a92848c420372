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
    #[arg(long)]
    pub step_hz: Option<f64>,
    /// Override `world.publish_hz`.
    #[arg(long)]
    pub publish_hz: Option<f64>,
    /// Override `world.realtime_factor`.
    #[arg(long)]
    pub realtime_factor: Option<f64>,
    /// Override `world.threads` (0: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Start with no robots (ignore the config's robots and fleets).
    #[arg(long)]
    pub empty: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_clock(s: &str) -> Result<ClockMode, String> {
    match s {
        "realtime" => Ok(ClockMode::Realtime),
        "fast" => Ok(ClockMode::Fast),
        "lockstep" => Ok(ClockMode::Lockstep),
        _ => Err(format!("{s:?}: expected realtime, fast or lockstep")),
    }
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
        w.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        if self.empty {
            c.robots.clear();
            c.fleets.clear();
        }
        c.zenoh = self.zenoh.apply(c.zenoh);
        Ok(c)
    }
}

/// Install a `tracing` subscriber reading `RUST_LOG` (default `info`, Zenoh at `warn`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Completes on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::warn!(error = %e, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT"),
        _ = term => tracing::info!("SIGTERM"),
    }
}

/// The whole binary.
pub fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    init_tracing();
    let config = args.config()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let result = rt.block_on(crate::run(config, shutdown_signal()));
    // A reply or put still waiting for a stopped peer must not hold up the exit.
    rt.shutdown_timeout(std::time::Duration::from_millis(500));
    result
}
