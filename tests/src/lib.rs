//! Harness for fleetsim's end-to-end tests: real servers (in-process through
//! [`fleetsim_server::start`], or as processes) and real clients over Zenoh on loopback,
//! with multicast scouting off. Every wait is bounded.
//!
//! Ports: a test picks one with [`port`] (never bound and released here) and the server
//! binds it itself; a server that finds its port taken is started again on another one,
//! at most [`BIND_TRIES`] times, so a [`TestServer`] or [`ServerProcess`] is always one
//! that is listening.
//!
//! # Layout
//! - [`port`], [`endpoint`], [`config`], [`client_settings`]: a loopback server config
//!   and the client settings that reach it.
//! - [`TestServer`]: a server in this process ([`fleetsim_server::start`] then
//!   `serve`); [`ServerProcess`]: the server binary as a process, started once its
//!   banner says it listens, with [`Lines`] of its standard output.
//! - [`wait_answers`], [`eventually`]: bounded waits on a condition ([`WAIT`]).
//! - [`mixed_specs`], [`differential`]: robots of every drive type.
//! - [`python`], [`repo`]: a Python with `zenoh` and `rerun`, and the repository root.
//! - `secure`: the secured deployment of `examples/secure/` (mutual TLS, access
//!   control) on a port and with certificates of the test's own.
//! - `src/bin/`: the server, the rerun logger and a flooding client as binaries of this
//!   package, for tests that need real processes.

pub mod secure;

use fleetsim_client::{Client, World, ZenohSettings};
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{Pose, RobotSpec};
use fleetsim_server::Config;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{mpsc, OnceLock};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// The longest any test waits for a condition.
pub const WAIT: Duration = Duration::from_secs(20);

/// How many ports a server is tried on before a bind failure is the test's failure.
pub const BIND_TRIES: usize = 20;

/// The first and one past the last port [`port`] picks.
const PORTS: std::ops::Range<u32> = 20_000..60_000;

/// A loopback TCP port for a server of this test to bind: a per-process counter mixed
/// with the pid, in 20000..60000. Nothing binds it here (a port bound and released would
/// be free for anyone until the server binds it); a server that finds it taken is
/// retried on the next one (see [`BIND_TRIES`]).
pub fn port() -> u16 {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let span = PORTS.end - PORTS.start;
    // Where this process starts (spread by the pid) and a step coprime to the span
    // (40000 = 2⁶·5⁴), so that one process sees every port before it repeats one.
    let pid = std::process::id();
    let start = pid.wrapping_mul(2_654_435_761) % span;
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let offset = (u64::from(start) + u64::from(n) * 7_919) % u64::from(span);
    u16::try_from(u64::from(PORTS.start) + offset).expect("ports are below 65536")
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// Whether `error` (from Zenoh, a server or its standard error) says that an address
/// was already in use: Zenoh's "Can not create a new TCP listener bound to …: [… Address
/// already in use (os error 98) …]".
pub fn address_in_use(error: &str) -> bool {
    let e = error.to_ascii_lowercase();
    e.contains("address already in use") || e.contains("addrinuse") || e.contains("os error 98")
}

/// `config` with a fresh [`port`] for each of its listen endpoints.
fn relisten(config: &mut Config) {
    for l in &mut config.zenoh.listen {
        *l = endpoint(port());
    }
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

/// A server config: world `world`, `clock`, listening on a loopback [`port`], no robots.
pub fn config(world: &str, clock: ClockMode) -> Config {
    let mut c = Config::parse("").expect("the empty config is valid");
    c.world.name = world.into();
    c.world.clock = clock;
    c.zenoh.listen = vec![endpoint(port())];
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
    /// The first endpoint it listens on (bound: the server is serving).
    pub endpoint: String,
    pub world: String,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl TestServer {
    /// Start `config` ([`fleetsim_server::start`]: its listeners are bound when it
    /// returns), on another port if its own was taken, serve it on a task and wait
    /// (bounded) until it answers `stats`.
    pub async fn start(config: Config) -> anyhow::Result<TestServer> {
        let server = TestServer::start_unchecked(config).await?;
        let (_client, _world) = server.connect().await?;
        Ok(server)
    }

    /// [`start`](Self::start) without the check that a plain client is answered (for a
    /// server that wants credentials).
    pub async fn start_unchecked(mut config: Config) -> anyhow::Result<TestServer> {
        init_tracing();
        let world = config.world.name.clone();
        let mut tries = 1;
        let started = loop {
            match fleetsim_server::start(config.clone()).await {
                Ok(started) => break started,
                Err(e) if tries < BIND_TRIES && address_in_use(&format!("{e:#}")) => {
                    tries += 1;
                    relisten(&mut config);
                }
                Err(e) => {
                    return Err(e.context(format!(
                        "starting a server listening on {:?} (try {tries})",
                        config.zenoh.listen
                    )))
                }
            }
        };
        Ok(TestServer::serve(started, &world))
    }

    /// Serve a started server of world `world` on a task (no wait).
    pub fn serve(started: fleetsim_server::Started, world: &str) -> TestServer {
        let endpoint = started.listening().first().cloned().unwrap_or_default();
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(started.serve(async move {
            let _ = rx.await;
        }));
        TestServer {
            endpoint,
            world: world.to_string(),
            stop: Some(tx),
            task,
        }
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

/// The standard output of a child process, line by line: a thread reads it to the end
/// (so that the child never blocks on a full pipe) and forwards every line here.
#[derive(Debug)]
pub struct Lines {
    rx: mpsc::Receiver<String>,
}

impl Lines {
    /// Read `out` on a thread of its own.
    pub fn spawn(out: impl std::io::Read + Send + 'static) -> Lines {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                // Nobody listening any more is no reason to stop draining the pipe.
                let _ = tx.send(line);
            }
        });
        Lines { rx }
    }

    /// The next line, waiting at most until `deadline`: `Err(true)` at the end of the
    /// output, `Err(false)` when the deadline passed first.
    pub fn next_by(&self, deadline: Instant) -> Result<String, bool> {
        let left = deadline.saturating_duration_since(Instant::now());
        match self.rx.recv_timeout(left) {
            Ok(line) => Ok(line),
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(true),
            Err(mpsc::RecvTimeoutError::Timeout) => Err(false),
        }
    }

    /// Wait (at most `within`) for a line that satisfies `f`; the lines before it are
    /// consumed. `None` if the output ended or time ran out first.
    pub fn wait_for(&self, within: Duration, mut f: impl FnMut(&str) -> bool) -> Option<String> {
        let deadline = Instant::now() + within;
        loop {
            match self.next_by(deadline) {
                Ok(line) if f(&line) => return Some(line),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
    }
}

/// The endpoints of a server banner's `  listening on       <endpoint>` lines.
fn banner_endpoint(line: &str) -> Option<&str> {
    line.strip_prefix("  listening on")
        .map(str::trim)
        .filter(|e| !e.is_empty())
}

/// A real `fleetsim-server` process (the `fleetsim-test-server` binary of this package,
/// whose path only integration tests know: `env!("CARGO_BIN_EXE_fleetsim-test-server")`),
/// known to be listening: [`ServerProcess::start`] returns once it printed its banner.
/// Killed when dropped.
#[derive(Debug)]
pub struct ServerProcess {
    pub child: std::process::Child,
    /// Where its standard error goes.
    pub stderr: PathBuf,
    /// The first endpoint its banner says it listens on.
    pub endpoint: String,
    /// Every endpoint its banner names.
    pub listening: Vec<String>,
    /// The banner, and then the rest of its standard output.
    pub stdout: Lines,
}

/// How a server process that was started ended up.
enum Launch {
    Listening(ServerProcess),
    /// It exited before its banner, with this standard error.
    Exited(std::process::ExitStatus, String),
}

impl ServerProcess {
    /// Write `config` to a file and start `bin` on it with `args`; wait (bounded) for its
    /// banner. A server that cannot bind its listen endpoint is started again with
    /// others (at most [`BIND_TRIES`] times); any other failure to start panics.
    pub fn start(bin: &str, config: &Config, args: &[&str]) -> ServerProcess {
        let mut config = config.clone();
        for attempt in 1..=BIND_TRIES {
            match Self::launch(bin, &config, args) {
                Launch::Listening(p) => return p,
                Launch::Exited(_, err) if address_in_use(&err) && attempt < BIND_TRIES => {
                    relisten(&mut config);
                }
                Launch::Exited(status, err) => {
                    panic!(
                        "{bin} on {:?} exited before listening ({status}, try {attempt}):\n{err}",
                        config.zenoh.listen
                    )
                }
            }
        }
        unreachable!("the last try returns or panics")
    }

    fn launch(bin: &str, config: &Config, args: &[&str]) -> Launch {
        let dir = std::env::temp_dir().join(format!("fleetsim-proc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        let stem = format!("{}-{}", config.world.name, config.world.server);
        let path = dir.join(format!("{stem}.toml"));
        let text = toml::to_string(config).expect("a config serialises");
        std::fs::write(&path, text).expect("the config is written");
        let stderr = dir.join(format!("{stem}.stderr"));
        let err = std::fs::File::create(&stderr).expect("a stderr file");
        let mut child = Command::new(bin)
            .arg(&path)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(err)
            .spawn()
            .expect("the server binary starts");
        let stdout = Lines::spawn(child.stdout.take().expect("a piped stdout"));
        let mut proc = ServerProcess {
            child,
            stderr,
            endpoint: String::new(),
            listening: Vec::new(),
            stdout,
        };
        // The banner is printed once the listeners are bound: its first line, then one
        // line per endpoint.
        let deadline = Instant::now() + WAIT;
        let mut banner = false;
        loop {
            match proc.stdout.next_by(deadline) {
                Ok(line) if line.starts_with("fleetsim server") => banner = true,
                Ok(line) if banner => match banner_endpoint(&line) {
                    Some(e) => proc.listening.push(e.to_string()),
                    None => break,
                },
                Ok(_) => {}
                // The output ended: the process is exiting (or closed its stdout).
                Err(true) => {
                    let status = proc
                        .wait(WAIT)
                        .expect("a server that closed its stdout exits");
                    let err = std::fs::read_to_string(&proc.stderr).unwrap_or_default();
                    return Launch::Exited(status, err);
                }
                Err(false) => {
                    let err = std::fs::read_to_string(&proc.stderr).unwrap_or_default();
                    panic!("{bin} printed no banner within {WAIT:?}; stderr:\n{err}");
                }
            }
        }
        proc.endpoint = proc.listening.first().cloned().unwrap_or_default();
        Launch::Listening(proc)
    }

    /// Send `signal` (e.g. "TERM", "INT", "STOP") to the process.
    pub fn signal(&self, signal: &str) {
        send_signal(&self.child, signal);
    }

    /// Wait (at most `within`) for the process to exit.
    pub fn wait(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        wait_exit(&mut self.child, within)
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
            sensors: Vec::new(),
            footprint: None,
            collisions: None,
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

/// The Python packages the tests use: Zenoh and rerun of the versions this workspace
/// builds with, the ROS 2 peer's CDR (`rosbags`) and GID hash (`xxhash`), and the
/// `fleetsim` package's own dependency and test runner (`numpy`, `pytest`) and its
/// environments' (`gymnasium`, `pettingzoo`).
pub const PYTHON_PACKAGES: [&str; 8] = [
    "eclipse-zenoh==1.10.2",
    "rerun-sdk==0.36.3",
    "rosbags==0.11.9",
    "xxhash==3.5.0",
    "numpy",
    "pytest",
    "gymnasium==1.4.0",
    "pettingzoo==1.28.0",
];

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
                .args([
                    "-c",
                    "import zenoh, rerun, rosbags, xxhash, numpy, pytest, gymnasium, pettingzoo",
                ])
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
        assert!(
            ok(&py),
            "{} cannot import one of {PYTHON_PACKAGES:?}",
            py.display()
        );
        py
    })
    .clone()
}

/// Run `cmd` (a Python script: [`python`]) to completion, killed and failed past 120 s;
/// its standard output, or a failure with both outputs if it exits unsuccessfully. Both
/// outputs are read while it runs, so a talkative child never blocks on a full pipe.
pub fn run_python(what: &str, mut cmd: Command) -> String {
    use std::io::Read;
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{what} does not start: {e}"));
    let read = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut out = Vec::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut out);
            }
            String::from_utf8_lossy(&out).into_owned()
        })
    };
    let stdout = read(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = read(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let Some(status) = wait_exit(&mut child, Duration::from_secs(120)) else {
        let _ = child.kill();
        panic!("{what} did not finish in 120 s");
    };
    let (stdout, stderr) = (
        stdout.join().unwrap_or_default(),
        stderr.join().unwrap_or_default(),
    );
    assert!(
        status.success(),
        "{what} failed ({status}):\n{stdout}\n{stderr}"
    );
    stdout
}

/// Send `signal` (e.g. "TERM", "INT", "STOP") to `child` with `kill(1)`.
pub fn send_signal(child: &std::process::Child, signal: &str) {
    let sent = Command::new("kill")
        .args([format!("-{signal}"), child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(sent.success(), "kill -{signal} failed");
}

/// Wait (at most `within`, polling every 20 ms) for `child` to exit: its status, or
/// `None` if it still runs. It blocks the thread: call it from a multi-threaded runtime.
pub fn wait_exit(
    child: &mut std::process::Child,
    within: Duration,
) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + within;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return Some(status);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child process killed (and reaped) when dropped: a test that fails half-way leaves
/// no process behind.
#[derive(Debug)]
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The logger (`fleetsim-rerun`) on world `world` at `endpoint`, logging at `hz` (0:
/// every frame) until it has logged `frames`, saved to `rrd`: its run, to await or spawn.
pub fn record(
    world: &str,
    endpoint: &str,
    hz: u32,
    frames: u32,
    rrd: &Path,
) -> impl std::future::Future<Output = anyhow::Result<()>> {
    let (hz, frames) = (hz.to_string(), frames.to_string());
    let argv: Vec<std::ffi::OsString> = [
        "fleetsim-rerun",
        "--world",
        world,
        "--zenoh-connect",
        endpoint,
        "--hz",
        &hz,
        "--frames",
        &frames,
        "--save",
        rrd.to_str().expect("a UTF-8 temporary path"),
    ]
    .iter()
    .map(Into::into)
    .collect();
    let args = fleetsim_rerun::app::parse(argv).expect("valid logger arguments");
    fleetsim_rerun::app::run(args, std::future::pending())
}
