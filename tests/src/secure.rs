//! The secured deployment of `examples/secure/`, as shipped, on a port and with
//! certificates of the test's own.
//!
//! [`Deployment::start`] generates a fresh certificate authority and one certificate per
//! role ([`fleetsim_zenoh_args::certs`]), copies the example's Zenoh configs with their
//! `examples/secure/certs/` paths and their `127.0.0.1:7447` endpoint replaced, and
//! starts `examples/secure/server.toml` (the first server, which is the router) in this
//! process. Nothing else in the configs changes: the access control tested is the one
//! shipped.

use crate::{address_in_use, init_tracing, port, repo, TestServer, BIND_TRIES};
use anyhow::Context as _;
use fleetsim_client::{Client, World, ZenohSettings};
use fleetsim_server::Config;
use fleetsim_zenoh_args::certs;
use std::path::{Path, PathBuf};

/// The world of the example.
pub const WORLD: &str = "demo";

/// Certificates the example does not know: a client of the right authority whose
/// common name no ACL subject names.
pub const INTRUDER: &str = "intruder";

/// A running secured deployment.
#[derive(Debug)]
pub struct Deployment {
    /// The test's directory: `certs/`, the copied configs, `rogue/` (another authority).
    pub dir: PathBuf,
    /// The router's TLS port.
    pub port: u16,
    pub server: TestServer,
}

impl Deployment {
    /// Certificates, configs and the first server (the router), on a fresh port (another
    /// one if it was taken). `name` keeps parallel tests' directories apart.
    pub async fn start(name: &str) -> anyhow::Result<Deployment> {
        init_tracing();
        let dir =
            std::env::temp_dir().join(format!("fleetsim-secure-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut roles = certs::ROLES.to_vec();
        roles.push(INTRUDER);
        certs::generate(&dir.join("certs"), &roles)?;
        certs::generate(&dir.join("rogue"), certs::ROLES)?;
        let mut tries = 1;
        loop {
            let port = port();
            copy_configs(&dir, port)?;
            let config = example_server(&dir, "server.toml")?;
            match fleetsim_server::start(config).await {
                Ok(started) => {
                    let server = TestServer::serve(started, WORLD);
                    return Ok(Deployment { dir, port, server });
                }
                Err(e) if tries < BIND_TRIES && address_in_use(&format!("{e:#}")) => tries += 1,
                Err(e) => {
                    return Err(e.context(format!("starting the secured server (try {tries})")))
                }
            }
        }
    }

    /// The copied Zenoh config of `role` (`operator`, `driver`, `team-a`, `viewer`,
    /// `server`).
    pub fn config(&self, role: &str) -> PathBuf {
        self.dir.join(format!("{role}.json5"))
    }

    /// Client settings of `role`: its config file, nothing else.
    pub fn settings(&self, role: &str) -> ZenohSettings {
        settings(self.config(role))
    }

    /// A Zenoh config of the example's shape, for `role`'s client, written to the test's
    /// directory with its certificate and key replaced (`cert_dir/<name>.pem/key`) and,
    /// with `mtls = false`, no client certificate at all.
    pub fn variant(
        &self,
        file: &str,
        cert_dir: &Path,
        name: &str,
        mtls: bool,
    ) -> anyhow::Result<PathBuf> {
        let text = std::fs::read_to_string(self.config("viewer"))?;
        let certs = self.dir.join("certs");
        let mut text = text
            .replace(
                &certs.join("viewer.key").display().to_string(),
                &cert_dir.join(format!("{name}.key")).display().to_string(),
            )
            .replace(
                &certs.join("viewer.pem").display().to_string(),
                &cert_dir.join(format!("{name}.pem")).display().to_string(),
            );
        if !mtls {
            text = text
                .lines()
                .filter(|l| {
                    !l.contains("connect_private_key")
                        && !l.contains("connect_certificate")
                        && !l.contains("enable_mtls")
                })
                .collect::<Vec<_>>()
                .join("\n");
        }
        let path = self.dir.join(file);
        std::fs::write(&path, text)?;
        Ok(path)
    }

    /// A client session of `role` and the world, once the server answers it.
    pub async fn client(&self, role: &str) -> anyhow::Result<(Client, World)> {
        let client = Client::connect(self.settings(role))
            .await
            .with_context(|| format!("connecting as {role}"))?;
        let world = client.world(WORLD)?;
        crate::wait_answers(&world).await?;
        Ok((client, world))
    }

    /// Another server's config of the example (`server-b.toml`), its paths the test's.
    pub fn server_config(&self, file: &str) -> anyhow::Result<Config> {
        example_server(&self.dir, file)
    }

    pub async fn stop(self) -> anyhow::Result<()> {
        let r = self.server.stop().await;
        let _ = std::fs::remove_dir_all(&self.dir);
        r
    }
}

/// Settings that take everything from the Zenoh file `config`.
pub fn settings(config: PathBuf) -> ZenohSettings {
    ZenohSettings {
        config: Some(config),
        ..ZenohSettings::default()
    }
}

fn example() -> PathBuf {
    repo().join("examples/secure")
}

/// Copy every `examples/secure/*.json5` into `dir`, pointing at `dir/certs/` and `port`.
fn copy_configs(dir: &Path, port: u16) -> anyhow::Result<()> {
    let certs = format!("{}/", dir.join("certs").display());
    for entry in std::fs::read_dir(example())? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "json5") {
            let text = std::fs::read_to_string(&path)?
                .replace("examples/secure/certs/", &certs)
                .replace("127.0.0.1:7447", &format!("127.0.0.1:{port}"));
            let name = path.file_name().context("a file name")?;
            std::fs::write(dir.join(name), text)?;
        }
    }
    Ok(())
}

/// `examples/secure/<file>` (a fleet config) with its Zenoh config in `dir`.
fn example_server(dir: &Path, file: &str) -> anyhow::Result<Config> {
    let text = std::fs::read_to_string(example().join(file))?
        .replace("examples/secure/", &format!("{}/", dir.display()));
    Ok(Config::parse(&text)?)
}
