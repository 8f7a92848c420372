//! The Zenoh options shared by the server, the client CLI and the rerun logger, and the
//! one function that turns them into a [`zenoh::Config`].
//!
//! # Layout
//! - this file: [`ZenohArgs`] (the shared command-line options), [`ZenohSettings`] (the
//!   same in a config file) and [`ZenohSettings::to_config`], the one place a
//!   `zenoh::Config` is built.
//! - `process`: [`init_tracing`] and [`shutdown_signal`], the process plumbing every
//!   binary shares.
//!
//! Defaults are safe for a shared machine: peer mode, multicast scouting **off**, and (for
//! the server) listening on `tcp/127.0.0.1:7447` only. Clients connect to that endpoint
//! by default.

mod process;

pub use process::{init_tracing, shutdown_signal};

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The endpoint the server listens on and clients connect to by default.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    #[default]
    Peer,
    Client,
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// Zenoh settings as written in a fleet config's `[zenoh]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSettings {
    #[serde(default)]
    pub mode: Mode,
    /// Endpoints to listen on, e.g. `["tcp/127.0.0.1:7447"]`.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to (routers or peers).
    #[serde(default)]
    pub connect: Vec<String>,
    /// UDP multicast scouting; off unless asked for.
    #[serde(default)]
    pub multicast_scouting: bool,
    /// A Zenoh json5 config file applied first; the fields above override it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<PathBuf>,
}

impl Default for ZenohSettings {
    fn default() -> Self {
        ZenohSettings {
            mode: Mode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            config: None,
        }
    }
}

impl ZenohSettings {
    /// A server's default: peer, listening on [`DEFAULT_ENDPOINT`].
    pub fn server_default() -> Self {
        ZenohSettings {
            listen: vec![DEFAULT_ENDPOINT.to_string()],
            ..ZenohSettings::default()
        }
    }

    /// A client's default: peer, connecting to [`DEFAULT_ENDPOINT`], not listening.
    pub fn client_default() -> Self {
        ZenohSettings {
            connect: vec![DEFAULT_ENDPOINT.to_string()],
            ..ZenohSettings::default()
        }
    }

    /// Build the Zenoh config.
    pub fn to_config(&self) -> Result<zenoh::Config, ZenohArgsError> {
        let mut c = match &self.config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ZenohArgsError::File {
                path: path.clone(),
                message: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| ZenohArgsError::Value {
                    key: key.to_string(),
                    message: e.to_string(),
                })
        };
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        set(&mut c, "mode", format!("\"{}\"", self.mode.as_str()))?;
        if !self.listen.is_empty() || self.config.is_none() {
            set(&mut c, "listen/endpoints", list(&self.listen))?;
        }
        if !self.connect.is_empty() || self.config.is_none() {
            set(&mut c, "connect/endpoints", list(&self.connect))?;
        }
        set(
            &mut c,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        Ok(c)
    }
}

/// The Zenoh command-line options, as in Zenoh's own examples. Flatten into a binary's
/// clap arguments with `#[command(flatten)]`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh session mode.
    #[arg(short, long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    // The id differs from the long name so that a binary that also flattens rerun's
    // `--connect` can rename this one (`fleetsim-rerun` calls it `--zenoh-connect`).
    #[arg(
        id = "zenoh_connect",
        short = 'e',
        long = "connect",
        value_name = "ENDPOINT"
    )]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7448` (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh json5 config file; the other options override it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Enable UDP multicast scouting (off by default).
    #[arg(long, conflicts_with = "no_multicast_scouting")]
    pub multicast_scouting: bool,
    /// Disable UDP multicast scouting (the default; kept for Zenoh-example parity).
    #[arg(long)]
    pub no_multicast_scouting: bool,
}

impl ZenohArgs {
    /// Apply the command line over `base` (a config file's `[zenoh]` or a default).
    pub fn apply(&self, mut base: ZenohSettings) -> ZenohSettings {
        if let Some(m) = self.mode {
            base.mode = m;
        }
        if !self.connect.is_empty() {
            base.connect = self.connect.clone();
        }
        if !self.listen.is_empty() {
            base.listen = self.listen.clone();
        }
        if self.config.is_some() {
            base.config = self.config.clone();
        }
        if self.multicast_scouting {
            base.multicast_scouting = true;
        }
        if self.no_multicast_scouting {
            base.multicast_scouting = false;
        }
        base
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ZenohArgsError {
    #[error("cannot read the Zenoh config {path:?}: {message}")]
    File { path: PathBuf, message: String },
    #[error("invalid Zenoh setting `{key}`: {message}")]
    Value { key: String, message: String },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_loopback_without_multicast() {
        let s = ZenohSettings::server_default();
        assert_eq!(s.listen, vec![DEFAULT_ENDPOINT.to_string()]);
        assert!(!s.multicast_scouting);
        let c = s.to_config().expect("valid config");
        let scouting = c
            .get_json("scouting/multicast/enabled")
            .expect("key exists");
        assert_eq!(scouting, "false");
        let args = ZenohArgs {
            multicast_scouting: true,
            listen: vec!["tcp/127.0.0.1:9000".into()],
            ..ZenohArgs::default()
        };
        let s = args.apply(ZenohSettings::server_default());
        assert!(s.multicast_scouting);
        assert_eq!(s.listen, vec!["tcp/127.0.0.1:9000".to_string()]);
    }
}
