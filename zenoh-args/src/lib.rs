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
//! - `certs`: [`certs::generate`], a certificate authority and one TLS identity per role
//!   for a secured deployment (`examples/secure/`).
//! - `support`: [`check_supported`], which refuses a Zenoh option this build cannot honour
//!   (a link, an authentication or a plugin it was built without) instead of ignoring it.
//! - `values`: the numbers the binaries' command lines take (seconds, rates,
//!   tolerances), as clap value parsers that refuse NaN, infinities and out-of-range
//!   values with a short error.
//!
//! Defaults are safe for a shared machine: peer mode, multicast scouting **off**, and (for
//! the server) listening on `tcp/127.0.0.1:7447` only. Clients connect to that endpoint
//! by default. A Zenoh json5 file (`--zenoh-config`, or `config` in a `[zenoh]` table)
//! brings its own mode and endpoints; only the options given alongside it override them.

pub mod certs;
mod process;
mod support;
pub mod values;

pub use process::{init_tracing, shutdown_signal};
pub use support::{check_supported, LINK_PROTOCOLS};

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

/// Zenoh settings as written in a fleet config's `[zenoh]` table. The default is a peer
/// that neither listens nor connects, multicast scouting off.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSettings {
    /// The session mode; without it, the config file's mode, or else peer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<Mode>,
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

    /// The endpoints the session listens on: [`listen`](Self::listen), or else its
    /// Zenoh file's `listen/endpoints`.
    pub fn listen_endpoints(&self) -> Result<Vec<String>, ZenohArgsError> {
        Ok(support::mode_endpoints(
            &self.to_config()?,
            "listen/endpoints",
        ))
    }

    /// Check every `listen` and `connect` endpoint as a session would take it, without
    /// opening one: `<protocol>/<address>`, an IP transport's address with a host and a
    /// port.
    pub fn check_endpoints(&self) -> Result<(), ZenohArgsError> {
        for (key, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for e in list {
                check_endpoint(key, e)?;
            }
        }
        Ok(())
    }

    /// Build the Zenoh config, refusing options this build does not support
    /// ([`check_supported`]) and endpoints that do not parse
    /// ([`ZenohSettings::check_endpoints`]).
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
        self.check_endpoints()?;
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        match (self.mode, &self.config) {
            (Some(m), _) => set(&mut c, "mode", format!("\"{}\"", m.as_str()))?,
            (None, None) => set(&mut c, "mode", format!("\"{}\"", Mode::Peer.as_str()))?,
            (None, Some(_)) => {}
        }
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
        check_supported(&c)?;
        Ok(c)
    }
}

/// Check one endpoint as a session would take it, without opening one: it parses as
/// `<protocol>/<address>`, and an IP transport's address has a host and a port.
fn check_endpoint(key: &str, e: &str) -> Result<(), ZenohArgsError> {
    let invalid = |message: String| ZenohArgsError::Value {
        key: key.to_string(),
        message,
    };
    let ep = <zenoh::config::EndPoint as std::str::FromStr>::from_str(e).map_err(|_| {
        invalid(format!(
            "{:?} is not an endpoint (`<protocol>/<address>`, e.g. `tcp/127.0.0.1:7447`)",
            echo(e)
        ))
    })?;
    let protocol = ep.protocol();
    let protocol = protocol.as_str();
    if !support::LINK_PROTOCOLS.contains(&protocol) {
        return Err(ZenohArgsError::Unsupported {
            key: key.to_string(),
            message: format!(
                "{:?}: this build supports the links {} only",
                echo(e),
                support::LINK_PROTOCOLS.join(", ")
            ),
        });
    }
    if matches!(protocol, "tcp" | "udp" | "tls") {
        let address = ep.address();
        let like = format!("e.g. `{protocol}/127.0.0.1:7447`");
        match address.as_str().rsplit_once(':') {
            Some((host, port)) if !host.is_empty() => {
                if port.parse::<u16>().is_err() {
                    return Err(invalid(format!(
                        "{:?}: the port must be a number 0 to 65535 ({like})",
                        echo(e)
                    )));
                }
            }
            _ => {
                return Err(invalid(format!(
                    "{:?}: a {protocol} address is `host:port` ({like})",
                    echo(e)
                )))
            }
        }
    }
    Ok(())
}

/// At most this much of a given value in a message.
fn echo(s: &str) -> String {
    s.chars().take(200).collect()
}

/// The Zenoh command-line options, as in Zenoh's own examples. Flatten into a binary's
/// clap arguments with `#[command(flatten)]`; they are global, so that a binary with
/// subcommands (the CLI) takes them after its subcommand too.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh session mode.
    // (Its own id: the CLI has a `mode` subcommand whose argument is `mode`.)
    #[arg(
        id = "zenoh_mode",
        short = 'm',
        long = "mode",
        value_enum,
        global = true
    )]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    // The id differs from the long name so that a binary that also flattens rerun's
    // `--connect` can rename this one (`fleetsim-rerun` calls it `--zenoh-connect`).
    #[arg(
        id = "zenoh_connect",
        short = 'e',
        long = "connect",
        value_name = "ENDPOINT",
        global = true
    )]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7448` (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// A Zenoh json5 config file: its mode and endpoints replace those of a fleet
    /// config's `[zenoh]` table (or the built-in default); `-m`, `-l` and `-e` override it.
    #[arg(long = "zenoh-config", value_name = "FILE", global = true)]
    pub config: Option<PathBuf>,
    /// Enable UDP multicast scouting (off by default).
    #[arg(long, conflicts_with = "no_multicast_scouting", global = true)]
    pub multicast_scouting: bool,
    /// Disable UDP multicast scouting (the default; kept for Zenoh-example parity).
    #[arg(long, global = true)]
    pub no_multicast_scouting: bool,
}

impl ZenohArgs {
    /// Apply the command line over `base` (a config file's `[zenoh]` or a default).
    ///
    /// A `--zenoh-config` file brings its own mode and endpoints: those of `base` (a
    /// fleet config's `[zenoh]` table, the embedded fleet's, or a built-in default)
    /// step aside, and only `--mode`, `--listen` and `--connect` override the file.
    /// A session put in client mode by `--mode client` listens on nothing unless
    /// `--listen`, or the `--zenoh-config` file, says so (a Zenoh client takes no
    /// connections).
    pub fn apply(&self, mut base: ZenohSettings) -> ZenohSettings {
        if self.config.is_some() {
            base.mode = None;
            base.listen.clear();
            base.connect.clear();
        }
        if let Some(m) = self.mode {
            base.mode = Some(m);
            if m == Mode::Client {
                base.listen.clear();
            }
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
    /// An option this build of fleetsim cannot honour.
    #[error("unsupported Zenoh setting `{key}`: {message}")]
    Unsupported { key: String, message: String },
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

    #[test]
    fn a_client_config_file_without_endpoints_listens_on_nothing() {
        let dir =
            std::env::temp_dir().join(format!("fleetsim-zenoh-args-c-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let file = dir.join("client.json5");
        std::fs::write(
            &file,
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9004"] } }"#,
        )
        .expect("write");
        let args = ZenohArgs {
            config: Some(file.clone()),
            ..ZenohArgs::default()
        };
        // Zenoh's defaults list endpoints for routers and peers; a client uses none.
        let s = args.apply(ZenohSettings::server_default());
        assert_eq!(s.listen_endpoints().expect("valid"), Vec::<String>::new());
        std::fs::write(&file, r#"{ mode: "peer" }"#).expect("write");
        let s = args.apply(ZenohSettings::server_default());
        assert!(
            !s.listen_endpoints().expect("valid").is_empty(),
            "a peer's default listener"
        );
    }

    #[test]
    fn a_config_file_brings_its_own_mode_and_endpoints() {
        let dir = std::env::temp_dir().join(format!("fleetsim-zenoh-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let file = dir.join("router.json5");
        std::fs::write(
            &file,
            r#"{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:9001"] },
                 connect: { endpoints: ["tcp/127.0.0.1:9002"] } }"#,
        )
        .expect("write");
        let args = ZenohArgs {
            config: Some(file.clone()),
            ..ZenohArgs::default()
        };
        for base in [
            ZenohSettings::server_default(),
            ZenohSettings::client_default(),
        ] {
            let c = args.apply(base).to_config().expect("valid");
            assert_eq!(c.get_json("mode").expect("mode"), "\"router\"");
            assert_eq!(
                c.get_json("listen/endpoints").expect("listen"),
                r#"["tcp/127.0.0.1:9001"]"#
            );
            assert_eq!(
                c.get_json("connect/endpoints").expect("connect"),
                r#"["tcp/127.0.0.1:9002"]"#
            );
        }
        let args = ZenohArgs {
            config: Some(file),
            mode: Some(Mode::Client),
            connect: vec!["tcp/127.0.0.1:9003".into()],
            ..ZenohArgs::default()
        };
        let c = args
            .apply(ZenohSettings::client_default())
            .to_config()
            .expect("valid");
        assert_eq!(c.get_json("mode").expect("mode"), "\"client\"");
        assert_eq!(
            c.get_json("connect/endpoints").expect("connect"),
            r#"["tcp/127.0.0.1:9003"]"#
        );
        // Over a fleet config's own `[zenoh]` table (the embedded fleet's: peer,
        // listening on the default endpoint), the file still brings its own.
        let table = ZenohSettings {
            mode: Some(Mode::Peer),
            ..ZenohSettings::server_default()
        };
        let args = ZenohArgs {
            config: Some(dir.join("router.json5")),
            ..ZenohArgs::default()
        };
        let c = args.apply(table).to_config().expect("valid");
        assert_eq!(c.get_json("mode").expect("mode"), "\"router\"");
        assert_eq!(
            c.get_json("listen/endpoints").expect("listen"),
            r#"["tcp/127.0.0.1:9001"]"#
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn client_mode_listens_on_nothing_unless_told_to() {
        let client = ZenohArgs {
            mode: Some(Mode::Client),
            connect: vec!["tcp/127.0.0.1:9004".into()],
            ..ZenohArgs::default()
        };
        let s = client.apply(ZenohSettings::server_default());
        assert!(s.listen.is_empty(), "{s:?}");
        assert_eq!(s.connect, vec!["tcp/127.0.0.1:9004".to_string()]);
        let listening = ZenohArgs {
            listen: vec!["tcp/127.0.0.1:9005".into()],
            ..client
        };
        let s = listening.apply(ZenohSettings::server_default());
        assert_eq!(s.listen, vec!["tcp/127.0.0.1:9005".to_string()]);
    }
}
