//! Harness for fleetsim's end-to-end tests: real servers (in-process through
//! `fleetsim_server::run`, or as processes) and real clients over Zenoh on loopback,
//! on free ports, with multicast scouting off. Every wait is bounded.

use fleetsim_client::{Client, World, ZenohSettings};
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{Pose, RobotSpec};
use fleetsim_server::Config;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;
use tokio::sync::oneshot;

/// The longest any test waits for a condition.
pub const WAIT: Duration = Duration::from_secs(20);

/// A TCP port free on 127.0.0.1 right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// Log to the test output when `RUST_LOG` is set.
pub fn init_tracing() {
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
    }
}

/// A server config: world `world`, `clock`, listening on a free loopback port, no robots.
pub fn config(world: &str, clock: ClockMode) -> Config {
    let mut c = Config::parse("").expect("the empty config is valid");
    c.world.name = world.into();
    c.world.clock = clock;
    c.zenoh.listen = vec![endpoint(free_port())];
    c.zenoh.connect.clear();
    c.zenoh.multicast_scouting = false;
    c
}

/// Client settings that connect to `endpoint` only.
pub fn client_settings(endpoint: &str) -> ZenohSettings {
    ZenohSettings {
        connect: vec![endpoint.to_string()],
        ..ZenohSettings::default()
    }
}

/// A server running in this process.
#[derive(Debug)]
pub struct TestServer {
    pub endpoint: String,
    pub world: String,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl TestServer {
    /// Start `config` and wait (bounded) until it answers `stats`.
    pub async fn start(config: Config) -> anyhow::Result<TestServer> {
        init_tracing();
        let endpoint = config.zenoh.listen.first().cloned().unwrap_or_default();
        let world = config.world.name.clone();
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(fleetsim_server::run(config, async move {
            let _ = rx.await;
        }));
        let server = TestServer {
            endpoint,
            world,
            stop: Some(tx),
            task,
        };
        let (_client, _world) = server.connect().await?;
        Ok(server)
    }

    /// A new client session and the server's world, once the server answers.
    pub async fn connect(&self) -> anyhow::Result<(Client, World)> {
        let client = Client::connect(client_settings(&self.endpoint)).await?;
        let world = client.world(&self.world)?;
        wait_answers(&world).await?;
        Ok((client, world))
    }

    /// Shut down (as SIGTERM would) and return the server's result.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        tokio::time::timeout(WAIT, self.task).await??
    }
}

/// A real `fleetsim-server` process (the `fleetsim-test-server` binary of this package,
/// whose path only integration tests know: `env!("CARGO_BIN_EXE_fleetsim-test-server")`).
/// Killed when dropped.
#[derive(Debug)]
pub struct ServerProcess {
    pub child: std::process::Child,
    /// Where its standard error goes.
    pub stderr: PathBuf,
    /// The config's first listen endpoint.
    pub endpoint: String,
}

impl ServerProcess {
    /// Write `config` to a file and start `bin` on it with `args`.
    pub fn start(bin: &str, config: &Config, args: &[&str]) -> ServerProcess {
        let dir = std::env::temp_dir().join(format!("fleetsim-proc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        let stem = format!("{}-{}", config.world.name, config.world.server);
        let path = dir.join(format!("{stem}.toml"));
        let text = toml::to_string(config).expect("a config serialises");
        std::fs::write(&path, text).expect("the config is written");
        let stderr = dir.join(format!("{stem}.stderr"));
        let err = std::fs::File::create(&stderr).expect("a stderr file");
        let child = Command::new(bin)
            .arg(&path)
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(err)
            .spawn()
            .expect("the server binary starts");
        let endpoint = config.zenoh.listen.first().cloned().unwrap_or_default();
        ServerProcess {
            child,
            stderr,
            endpoint,
        }
    }

    /// Send `signal` (e.g. "TERM", "INT", "STOP") to the process.
    pub fn signal(&self, signal: &str) {
        let pid = self.child.id().to_string();
        let sent = Command::new("kill")
            .args([format!("-{signal}"), pid])
            .status()
            .expect("kill runs");
        assert!(sent.success(), "kill -{signal} failed");
    }

    /// Wait (at most `within`) for the process to exit.
    pub fn wait(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + within;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            if std::time::Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM, then wait (bounded) for the exit.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        self.signal("TERM");
        self.wait(WAIT).expect("the server exits on SIGTERM")
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Wait until some server of `world` answers `stats`.
pub async fn wait_answers(world: &World) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        match world.stats().await {
            Ok(_) => return Ok(()),
            Err(e) if tokio::time::Instant::now() >= deadline => {
                anyhow::bail!("server never answered: {e}")
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}

/// Poll `f` until it returns `Some`, at most [`WAIT`].
pub async fn eventually<T, F, Fut>(what: &str, mut f: F) -> anyhow::Result<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        if let Some(v) = f().await {
            return Ok(v);
        }
        if tokio::time::Instant::now() >= deadline {
            anyhow::bail!("timed out waiting for {what}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// One robot of every drive type (the embedded default fleet's drives), at distinct
/// poses, with ids `<prefix><drive type>`.
pub fn mixed_specs(prefix: &str) -> Vec<RobotSpec> {
    Config::embedded()
        .expect("the embedded config is valid")
        .robots
        .into_iter()
        .enumerate()
        .map(|(i, s)| RobotSpec {
            id: format!("{prefix}{}", s.drive.kind()),
            drive: s.drive,
            pose: Pose::new(i as f64, -(i as f64), 0.1 * i as f64),
            command_timeout: None,
            server: None,
            odometry: None,
        })
        .collect()
}

pub fn differential(id: &str) -> RobotSpec {
    mixed_specs("")
        .into_iter()
        .find(|s| s.drive.kind() == fleetsim_proto::DriveKind::Differential)
        .map(|mut s| {
            s.id = id.into();
            s.pose = Pose::default();
            s
        })
        .expect("mixed_specs has a differential robot")
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python packages the tests use (the versions named by DEVELOPERS.md).
pub const PYTHON_PACKAGES: [&str; 2] = ["eclipse-zenoh==1.10.2", "rerun-sdk==0.36.3"];

/// A Python interpreter with `zenoh` and `rerun` importable: `$FLEETSIM_PYTHON` (CI sets
/// it to a virtual environment with [`PYTHON_PACKAGES`]), else a virtual environment made
/// once under `target/py-venv`.
pub fn python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        if let Some(p) = std::env::var_os("FLEETSIM_PYTHON") {
            return PathBuf::from(p);
        }
        let venv = repo().join("target/py-venv");
        let py = venv.join("bin/python");
        let ok = |py: &Path| {
            Command::new(py)
                .args(["-c", "import zenoh, rerun"])
                .status()
                .is_ok_and(|s| s.success())
        };
        if !ok(&py) {
            let made = Command::new("python3")
                .arg("-m")
                .arg("venv")
                .arg(&venv)
                .status()
                .expect("python3 runs");
            assert!(made.success(), "python3 -m venv failed");
            let pip = Command::new(venv.join("bin/pip"))
                .args(["install", "--quiet"])
                .args(PYTHON_PACKAGES)
                .status()
                .expect("pip runs");
            assert!(pip.success(), "pip install {PYTHON_PACKAGES:?} failed");
        }
        assert!(ok(&py), "{} cannot import zenoh and rerun", py.display());
        py
    })
    .clone()
}
