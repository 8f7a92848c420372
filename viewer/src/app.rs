//! The `fleetsim-rerun` binary: arguments, the optional demo, the logging loop.

use crate::logger::{due, Logger, Options, SERVER_GONE};
use anyhow::Context;
use clap::{CommandFactory, FromArgMatches, Parser};
use fleetsim_client::{Client, World, ZenohArgs, ZenohSettings};
use fleetsim_proto::control::EventKind;
use fleetsim_proto::keys::glob;
use fleetsim_proto::sensor::LaserScan;
use fleetsim_proto::RobotSpec;
use fleetsim_zenoh_args::values;
use std::collections::{BTreeMap, BTreeSet};
use std::ffi::OsString;
use std::future::Future;
use std::time::Duration;

/// Log a fleetsim world to rerun: a live viewer (default: spawn one; the web viewer is
/// served instead when a spawned one does not answer within 8 s, and by the demo with no
/// `rerun` on PATH), an .rrd file (`--save`), the web viewer (`--serve`), or standard
/// output (`--stdout`: status lines then go to standard error).
///
/// With `--demo`, first start a server with the embedded mixed fleet and drive every
/// robot with a demo motion.
#[derive(Debug, Parser)]
#[command(name = "fleetsim-rerun", version)]
pub struct Args {
    /// World to log.
    #[arg(long, default_value = "demo")]
    pub world: String,
    /// Only robots whose ids match this pattern (`*` wildcards).
    #[arg(long, default_value = "*")]
    pub robots: String,
    /// Log at most this many frames per second of sim time (decimation); 0: every frame.
    #[arg(long, default_value_t = 20.0, value_parser = values::rate_or_zero, allow_negative_numbers = true)]
    pub hz: f64,
    /// Seconds of sim time each trail reaches back: the trails view shows the trail
    /// points of that range on the `sim_time` timeline (the layout opens on it). 0: no
    /// trails (no trail points logged, no trails view).
    #[arg(long, default_value_t = 10.0, value_parser = values::seconds, allow_negative_numbers = true)]
    pub trail: f64,
    /// The most trail points the trails view holds at once, over all robots: a fleet
    /// whose trails would hold more gets a trail point less often than every frame (at
    /// 10,000 robots, 10 s trails: one every 0.4 s of sim time).
    #[arg(long, default_value_t = 250_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub trail_points: u64,
    /// Robots (first by id) that get velocity and steering time series.
    #[arg(long, default_value_t = 8)]
    pub plot_robots: usize,
    /// Start the embedded mixed fleet and drive it with demo motions.
    #[arg(long)]
    pub demo: bool,
    /// Stop after this many wall seconds (0 or absent: run until Ctrl-C or SIGTERM).
    #[arg(long, value_parser = values::seconds, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Stop after logging this many frames (at least 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub frames: Option<u64>,
    /// With `--serve` (and the demo's web viewer): the web viewer's HTTP port (on
    /// `--bind`, 127.0.0.1).
    #[arg(long, default_value_t = 9090, value_parser = clap::value_parser!(u16).range(1..))]
    pub web_port: u16,
    /// With `--serve` (and the demo's web viewer): the port of the gRPC server the web
    /// viewer reads from (on `--bind`, 127.0.0.1).
    #[arg(long, default_value_t = 9876, value_parser = clap::value_parser!(u16).range(1..))]
    pub grpc_port: u16,
    /// `--serve` (taken from rerun's options): serve the web viewer on loopback.
    #[arg(skip)]
    pub serve: bool,
    /// `--save PATH` (taken from rerun's options): record to an .rrd file, in chunks of
    /// up to [`SAVE_FLUSH`] of data per entity.
    #[arg(skip)]
    pub save: Option<std::path::PathBuf>,
    /// rerun's other output options, as parsed ([`parse_with`]).
    #[arg(skip)]
    pub out: Output,
    /// Nothing answered at the `--connect` URL when the recording began.
    #[arg(skip)]
    pub unanswered: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub rerun: rerun::clap::RerunArgs,
}

/// rerun's output options that the recording is built from here (its fields are
/// private to [`rerun::clap::RerunArgs`]): read from the parsed command line.
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// `-o/--stdout`.
    pub stdout: bool,
    /// `--connect [URL]`: the viewer to connect to.
    pub connect: Option<String>,
    /// `--bind`: the address rerun's gRPC server binds (the served one, and a spawned
    /// viewer's).
    pub bind: String,
    /// `--server-memory-limit`, and whether it was given.
    pub server_memory_limit: (String, bool),
    /// `--newest-first`.
    pub newest_first: bool,
}

impl Output {
    fn from_matches(m: &clap::ArgMatches) -> Output {
        let given = |id: &str| m.value_source(id) == Some(clap::parser::ValueSource::CommandLine);
        let text = |id: &str| m.get_one::<String>(id).cloned().unwrap_or_default();
        Output {
            stdout: m.get_flag("stdout"),
            connect: given("connect").then(|| {
                m.get_one::<String>("connect")
                    .cloned()
                    .unwrap_or_else(|| rerun::DEFAULT_CONNECT_URL.to_string())
            }),
            bind: text("bind"),
            server_memory_limit: (text("server_memory_limit"), given("server_memory_limit")),
            newest_first: m.get_flag("newest_first"),
        }
    }
}

impl Args {
    /// Print a status line: on standard output, or on standard error when the recording
    /// goes to standard output (`--stdout`). A closed stream (`| head`) is not an error.
    pub fn say(&self, line: std::fmt::Arguments<'_>) {
        use std::io::Write;
        let _ = if self.out.stdout {
            writeln!(std::io::stderr(), "{line}")
        } else {
            writeln!(std::io::stdout(), "{line}")
        };
    }

    /// The logger's options from `--trail`, `--trail-points` and `--plot-robots`.
    pub fn options(&self) -> Options {
        Options {
            trail: self.trail,
            trail_points: usize::try_from(self.trail_points).unwrap_or(usize::MAX),
            plot_robots: self.plot_robots,
        }
    }

    /// How long to log: `--duration` (0 or absent: until Ctrl-C or SIGTERM, the demo
    /// included).
    pub fn run_for(&self) -> anyhow::Result<Option<Duration>> {
        self.duration
            .filter(|d| *d > 0.0)
            .map(|d| Duration::try_from_secs_f64(d.min(1e9)))
            .transpose()
            .context("--duration")
    }

    /// The viewer page to open after `--serve`.
    pub fn web_url(&self) -> String {
        format!(
            "http://127.0.0.1:{}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{}%2Fproxy",
            self.web_port, self.grpc_port
        )
    }

    /// The recording, as rerun's own options choose it (`--stdout`, `--save`, `--serve`,
    /// `--connect`, else spawn a viewer), built here: the live ones batch rows for
    /// [`LIVE_FLUSH`], `--serve` binds both its servers on `--bind` (127.0.0.1 unless
    /// told otherwise) on known ports with `--server-memory-limit` and opens no browser,
    /// and a spawned viewer binds `--bind` too.
    ///
    /// A spawned viewer that does not answer within [`VIEWER_START`] (no display, say)
    /// is given up, and the web viewer served instead, as without one on `PATH`.
    fn recording(&mut self) -> anyhow::Result<rerun::RecordingStream> {
        let builder = rerun::RecordingStreamBuilder::new("fleetsim");
        if self.out.stdout {
            return builder.stdout().context("logging to standard output");
        }
        if let Some(path) = &self.save {
            return builder
                .batcher_config(save_batching())
                .save(path)
                .with_context(|| format!("recording to {}", path.display()));
        }
        let builder = builder.batcher_config(live_batching());
        if self.serve {
            return self.served(builder);
        }
        let out = &self.out;
        if let Some(url) = &out.connect {
            if let Some(addr) = grpc_addr(url).filter(|a| !answers(*a, CONNECT_CHECK)) {
                self.unanswered = true;
                tracing::warn!(
                    "no rerun viewer answers at {url} ({addr}) yet: the rows wait for one \
                     (and at the end, {} s at most)",
                    VIEWER_FLUSH.as_secs()
                );
            }
            return builder
                .connect_grpc_opts(url.clone())
                .with_context(|| format!("connecting to the rerun viewer at {url}"));
        }
        let mut spawn = rerun::SpawnOptions {
            extra_args: vec!["--bind".into(), out.bind.clone()],
            ..Default::default()
        };
        if out.server_memory_limit.1 {
            spawn.server_memory_limit = out.server_memory_limit.0.clone();
        }
        let port = rerun::spawn(&spawn)
            .context("spawning the rerun viewer")?
            .port;
        let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
        if answers(addr, VIEWER_START) {
            return builder
                .connect_grpc_opts(format!("rerun+http://{addr}/proxy"))
                .context("connecting to the spawned rerun viewer");
        }
        note(format_args!(
            "the rerun viewer did not start within {} s (no display?): serving the web viewer instead",
            VIEWER_START.as_secs()
        ));
        self.serve = true;
        self.served(builder)
    }

    /// The recording served to the web viewer (`--serve`), and the page printed.
    fn served(
        &self,
        builder: rerun::RecordingStreamBuilder,
    ) -> anyhow::Result<rerun::RecordingStream> {
        let out = &self.out;
        let options = rerun::ServerOptions {
            playback_behavior: rerun::PlaybackBehavior::from_newest_first(out.newest_first),
            memory_limit: rerun::MemoryLimit::parse(&out.server_memory_limit.0)
                .map_err(|e| anyhow::anyhow!("--server-memory-limit: {e}"))?,
            ..Default::default()
        };
        // rerun's servers bind on threads of their own and only log a failure to: a port
        // already taken is found here, as an error, before it is handed over (the two
        // ports must differ: each server would take the other's for free here).
        if self.web_port == self.grpc_port {
            anyhow::bail!(
                "--web-port and --grpc-port are both {}: the web viewer and the gRPC proxy \
                 need a port each",
                self.web_port
            );
        }
        for (port, what) in [
            (self.grpc_port, "rerun's gRPC proxy (--grpc-port)"),
            (self.web_port, "the web viewer (--web-port)"),
        ] {
            std::net::TcpListener::bind((out.bind.as_str(), port))
                .with_context(|| format!("serving {what} on {}:{port}", out.bind))?;
        }
        let rec = builder
            .serve_grpc_opts(&out.bind, self.grpc_port, options)
            .context("serving rerun's gRPC proxy")?;
        rerun::serve_web_viewer(rerun::web_viewer::WebViewerConfig {
            bind_ip: out.bind.clone(),
            web_port: re_web_viewer_server::WebViewerServerPort(self.web_port),
            open_browser: false,
            ..Default::default()
        })
        .context("serving the web viewer")?
        .detach();
        self.say(format_args!(
            "fleetsim-rerun: web viewer at {}",
            self.web_url()
        ));
        Ok(rec)
    }

    /// Whether the recording goes to a viewer over the network (spawned, `--connect`,
    /// `--serve`), whose flush at the end is bounded.
    fn live(&self) -> bool {
        !self.out.stdout && self.save.is_none()
    }
}

/// How long a shutdown waits for served rows to reach a web viewer (one that has closed
/// never takes them: rerun's flush then waited about 20 s).
pub const SERVE_FLUSH: Duration = Duration::from_secs(2);

/// How long a shutdown waits for a spawned or connected viewer to take the last rows:
/// one that has gone away (a viewer that could not open a window) never does, and an
/// unbounded flush then waited for ever, deaf to Ctrl-C.
pub const VIEWER_FLUSH: Duration = Duration::from_secs(10);

/// How many frames may wait for the logger before it catches up: it then logs only each
/// server's newest waiting frame and drops the others undecoded
/// ([`fleetsim_client::Subscription::next_latest`]). A logger that keeps up never
/// waits on more than one frame per server; one that cannot (a debug build on the
/// 10,000-robot example logs about 3 frames a second of the 10 published) stays this
/// close to live instead of falling up to 256 frames (the subscription's queue, 25 s
/// there) behind, and holding up its Zenoh session while that queue is full.
pub const FRAMES_BEHIND: usize = 16;

/// How often, at most, the logger warns that it dropped frames to catch up.
const BEHIND_WARNING: Duration = Duration::from_secs(10);

/// How long a spawned viewer has to answer on its port before the web viewer is served
/// instead (one without a display exits at once).
pub const VIEWER_START: Duration = Duration::from_secs(8);

/// How long `--connect` looks for a viewer at its URL before it warns that none answers.
const CONNECT_CHECK: Duration = Duration::from_secs(1);

/// The socket address of a viewer URL (`rerun+http://127.0.0.1:9876/proxy`), if it
/// names one.
fn grpc_addr(url: &str) -> Option<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let host = rest.split('/').next()?;
    host.to_socket_addrs().ok()?.next()
}

/// Whether something accepts connections on `addr` within `within`.
fn answers(addr: std::net::SocketAddr, within: Duration) -> bool {
    let end = std::time::Instant::now() + within;
    loop {
        if std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return true;
        }
        if std::time::Instant::now() >= end {
            return false;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// How long a live recording gathers an entity's rows into one chunk. rerun's default
/// for a network sink (8 ms) made one chunk per row at 20 frames a second: the served
/// demo took a core and its gRPC buffer grew by 2.8 MB a second.
pub const LIVE_FLUSH: Duration = Duration::from_millis(200);

/// The batcher of the live outputs: [`LIVE_FLUSH`].
pub fn live_batching() -> rerun::log::ChunkBatcherConfig {
    rerun::log::ChunkBatcherConfig {
        flush_tick: LIVE_FLUSH,
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    }
}

/// How long a file recording gathers an entity's rows into one chunk. rerun's default
/// (200 ms) made chunks of about 4 rows at 20 frames a second, and their per-chunk
/// overhead most of a small fleet's file (rerun's `rrd optimize` shrank a 20 s demo
/// from 14 MB to 2.1 MB).
pub const SAVE_FLUSH: Duration = Duration::from_secs(2);

/// The batcher of `--save`: [`SAVE_FLUSH`], or 8 MiB pending.
pub fn save_batching() -> rerun::log::ChunkBatcherConfig {
    rerun::log::ChunkBatcherConfig {
        flush_tick: SAVE_FLUSH,
        flush_num_bytes: 8 * 1024 * 1024,
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    }
}

const OUTPUT_FLAGS: [&str; 6] = [
    "--save",
    "--connect",
    "--serve",
    "--stdout",
    "-o",
    "--spawn",
];

/// A line on standard error; a closed one (its reader gone) is not an error.
fn note(line: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Whether a `rerun` viewer executable is on `PATH` (`pip install rerun-sdk` ships one).
pub fn viewer_installed() -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join("rerun").is_file()))
}

/// Parse arguments: rerun's `--connect` keeps its name, Zenoh's becomes
/// `--zenoh-connect` (short `-e`); rerun's server binds loopback unless told otherwise.
/// The demo without an output flag and without a viewer on `PATH` serves the web viewer
/// on 127.0.0.1 (as `--serve`) and prints the page to open.
pub fn parse(argv: Vec<OsString>) -> anyhow::Result<Args> {
    parse_with(argv, viewer_installed())
}

/// [`parse`], told whether a native viewer is installed.
pub fn parse_with(mut argv: Vec<OsString>, viewer: bool) -> anyhow::Result<Args> {
    let has = |argv: &[OsString], flag: &str| {
        argv.iter()
            .filter_map(|a| a.to_str())
            .any(|a| a == flag || a.starts_with(&format!("{flag}=")))
    };
    if has(&argv, "--demo") && ["-e", "--zenoh-connect"].iter().any(|f| has(&argv, f)) {
        anyhow::bail!(
            "--demo runs its own server and logs it: -e/--zenoh-connect names another \
             (log a running server without --demo)"
        );
    }
    let saves = argv
        .iter()
        .filter_map(|a| a.to_str())
        .filter(|a| *a == "--save" || a.starts_with("--save="))
        .count();
    if saves > 1 {
        anyhow::bail!("--save is given {saves} times: the recording goes to one file");
    }
    if has(&argv, "--demo") && !OUTPUT_FLAGS.iter().any(|f| has(&argv, f)) && !viewer {
        note(format_args!(
            "no `rerun` viewer on PATH: serving the web viewer instead \
             (`--save demo.rrd` records to a file)"
        ));
        argv.push("--serve".into());
    }
    let serve = has(&argv, "--serve");
    argv.retain(|a| a != "--serve");
    // `--save PATH` or `--save=PATH`: the recording is built here, with its batching.
    let mut save = None;
    if let Some(i) = argv.iter().position(|a| {
        a.to_str()
            .is_some_and(|a| a == "--save" || a.starts_with("--save="))
    }) {
        let flag = argv.remove(i);
        save = match flag.to_str().and_then(|f| f.strip_prefix("--save=")) {
            Some(path) => Some(std::path::PathBuf::from(path)),
            None if i < argv.len() && !argv[i].to_string_lossy().starts_with('-') => {
                Some(std::path::PathBuf::from(argv.remove(i)))
            }
            None => anyhow::bail!("--save needs a file name (`--save demo.rrd`)"),
        };
    }
    // One output at a time: a second would be dropped without a word.
    let outputs: Vec<&str> = [
        ("--save", save.is_some()),
        ("--serve", serve),
        ("--stdout", has(&argv, "--stdout") || has(&argv, "-o")),
        ("--connect", has(&argv, "--connect")),
        ("--spawn", has(&argv, "--spawn")),
    ]
    .into_iter()
    .filter_map(|(flag, given)| given.then_some(flag))
    .collect();
    if outputs.len() > 1 {
        anyhow::bail!(
            "{}: the recording goes to one output; give one of them",
            outputs.join(" and ")
        );
    }
    // `--help`, `--version` and usage errors print and exit as clap's own do.
    let matches = command()
        .try_get_matches_from(argv)
        .unwrap_or_else(|e| e.exit());
    let mut args = Args::from_arg_matches(&matches)?;
    args.serve = serve;
    args.save = save;
    args.out = Output::from_matches(&matches);
    Ok(args)
}

/// The command line [`parse_with`] parses: [`Args`], Zenoh's `--connect` renamed.
fn command() -> clap::Command {
    Args::command()
        .mut_arg("zenoh_connect", |a| a.long("zenoh-connect"))
        .mut_arg("bind", |a| a.default_value("127.0.0.1"))
}

/// Drive every robot of `specs` with its demo motion, under controller tokens.
async fn drive_demo(world: World, specs: Vec<RobotSpec>) -> anyhow::Result<()> {
    let mut controllers = Vec::new();
    for s in &specs {
        let model =
            fleetsim_sim::Model::new(&s.drive).with_context(|| format!("robot {:?}", s.id))?;
        controllers.push((model, world.robot(&s.id)?.control().await?));
    }
    let start = tokio::time::Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tick.tick().await;
        let t = start.elapsed().as_secs_f64();
        for (model, ctl) in &controllers {
            ctl.send(&model.demo(t)).await?;
        }
    }
}

/// Log every server's static geometry (replacing what was logged), and note which
/// servers answered.
async fn log_maps(
    world: &World,
    logger: &mut Logger,
    mapped: &mut BTreeSet<String>,
) -> anyhow::Result<()> {
    match world.map().await {
        Ok(maps) => {
            mapped.extend(maps.iter().map(|m| m.server.clone()));
            logger.log_map(&maps)
        }
        Err(e) => {
            tracing::warn!(error = %e, "no map");
            Ok(())
        }
    }
}

/// Log until `shutdown`, the duration or the frame limit; then flush the recording.
pub async fn run(mut args: Args, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let run_for = args.run_for()?;
    tokio::pin!(shutdown);
    // The demo server, in this process: started (its listeners bound, an error here if
    // they cannot be) before anything connects to it, and before the viewer's ports are
    // taken (one of its own ports among them is then an error of the viewer's, before
    // any page is printed).
    let (stop_server, server) = if args.demo {
        let mut config = fleetsim_server::Config::embedded()?;
        config.world.name = args.world.clone();
        config.banner_on_stderr = args.out.stdout;
        config.zenoh = args.zenoh.apply(config.zenoh);
        config.zenoh.connect.clear();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let started = fleetsim_server::start(config)
            .await
            .context("starting the demo server")?;
        let endpoints = started.listening().to_vec();
        let task = tokio::spawn(started.serve(async move {
            let _ = rx.await;
        }));
        (Some((tx, endpoints)), Some(task))
    } else {
        (None, None)
    };
    let rec = args.recording()?;
    // `--duration` counts wall seconds from here (a viewer to log to), the wait for a
    // server included.
    let until = run_for.map(|d| tokio::time::Instant::now() + d);
    let mut logger = Logger::new(rec, args.options());
    logger.log_layout()?;
    logger.add_specs(std::iter::empty());

    let settings = match &stop_server {
        Some((_, endpoints)) => ZenohSettings {
            connect: endpoints.clone(),
            ..ZenohSettings::default()
        },
        None => args.zenoh.apply(ZenohSettings::client_default()),
    };
    let client = Client::connect(settings).await?;
    let world = client.world(&args.world)?;
    // Stopped while waiting for a server: nothing to log, the recording still closed.
    let (specs, stopped) = tokio::select! {
        specs = wait_for_robots(&world, until) => (specs?, false),
        () = &mut shutdown => (Vec::new(), true),
    };
    // The demo drives every robot; `--robots` selects what is logged.
    let all_specs = specs.clone();
    let specs: Vec<RobotSpec> = specs
        .into_iter()
        .filter(|s| glob(&args.robots, &s.id))
        .collect();
    logger.add_specs(specs.clone());
    // The static geometry (a server without obstacles sends none); asked again when a
    // server that had not answered sends its first frame.
    let mut mapped: BTreeSet<String> = BTreeSet::new();
    if !stopped {
        log_maps(&world, &mut logger, &mut mapped).await?;
    }
    let mut frames = world.frames().await?;
    let mut events = world.events().await?;
    let mut odometry = world.odometry_of("*").await?;
    let mut scans = world.scans_of("*", "*").await?;
    // Each sensor's latest scan, drawn with the next frame logged (so `--hz` decimates).
    let mut latest_scans: BTreeMap<(String, String), LaserScan> = BTreeMap::new();
    let mut odom_logged: BTreeMap<String, f64> = BTreeMap::new();
    // Robots whose odometry comes in frames (logged with the frame, not again).
    let mut odom_in_frames: BTreeSet<String> = BTreeSet::new();
    let demo_task = args
        .demo
        .then(|| tokio::spawn(drive_demo(world.clone(), all_specs)));
    if !stopped {
        args.say(format_args!(
            "fleetsim-rerun: logging world {:?} ({} robots){}; Ctrl-C to stop",
            args.world,
            specs.len(),
            if args.demo { " with demo motions" } else { "" }
        ));
    }

    let deadline = async move {
        match until {
            Some(t) => tokio::time::sleep_until(t).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(deadline);
    let mut last_logged: BTreeMap<String, f64> = BTreeMap::new();
    // Frames dropped to catch up, as of the last warning, and when that was.
    let (mut warned_skipped, mut warned_at) = (0, std::time::Instant::now());
    // Between frames, servers whose frames stopped are let go (the last one's too).
    let mut expiry = tokio::time::interval(Duration::from_millis(500));
    expiry.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        if stopped {
            break;
        }
        tokio::select! {
            _ = &mut shutdown => break,
            _ = &mut deadline => break,
            frame = frames.next_latest(FRAMES_BEHIND) => {
                let Some(frame) = frame else { break };
                if frames.skipped() > warned_skipped && warned_at.elapsed() >= BEHIND_WARNING {
                    tracing::warn!(
                        "fell behind the frames: dropped {} of them since {:.0?} ago to catch up \
                         (a debug build is slow for large fleets: build with --release, or log \
                         fewer with --hz or --robots)",
                        frames.skipped() - warned_skipped,
                        warned_at.elapsed()
                    );
                    (warned_skipped, warned_at) = (frames.skipped(), std::time::Instant::now());
                }
                let Ok(mut frame) = frame else { continue };
                frame.robots.retain(|r| glob(&args.robots, &r.id));
                let last = last_logged.get(&frame.server).copied();
                if args.hz > 0.0 && !due(last, frame.time, 1.0 / args.hz) {
                    continue;
                }
                if !mapped.contains(&frame.server) {
                    mapped.insert(frame.server.clone());
                    log_maps(&world, &mut logger, &mut mapped).await?;
                }
                if !logger.unknown(&frame).is_empty() {
                    let fresh = world.robots("").await.unwrap_or_default();
                    logger.add_specs(fresh.into_iter().map(|i| i.spec));
                }
                last_logged.insert(frame.server.clone(), frame.time);
                frame.odometry.retain(|o| glob(&args.robots, &o.id));
                odom_in_frames.extend(frame.odometry.iter().map(|o| o.id.clone()));
                logger.log_frame(&frame)?;
                // Scans of robots no longer drawn (their server gone) are not drawn.
                latest_scans.retain(|(robot, _), _| logger.draws(robot));
                logger.log_scans(&latest_scans)?;
                if args.frames.is_some_and(|n| logger.frames() >= n) {
                    break;
                }
            }
            _ = expiry.tick() => {
                for server in logger.expire()? {
                    // Its map is asked again if it comes back.
                    mapped.remove(&server);
                    args.say(format_args!(
                        "fleetsim-rerun: server {server:?} sent no frame for {} s: its robots \
                         are no longer drawn",
                        SERVER_GONE.as_secs()
                    ));
                }
                if latest_scans.keys().any(|(robot, _)| !logger.draws(robot)) {
                    latest_scans.retain(|(robot, _), _| logger.draws(robot));
                    logger.log_scans(&latest_scans)?;
                }
            }
            odom = odometry.next() => {
                let Some(Ok(o)) = odom else { continue };
                if !glob(&args.robots, &o.id) || odom_in_frames.contains(&o.id) {
                    continue;
                }
                let last = odom_logged.get(&o.id).copied();
                if args.hz > 0.0 && !due(last, o.time, 1.0 / args.hz) {
                    continue;
                }
                odom_logged.insert(o.id.clone(), o.time);
                logger.log_odometry(&o)?;
            }
            scan = scans.next() => {
                let Some(Ok(scan)) = scan else { continue };
                if glob(&args.robots, &scan.robot) {
                    latest_scans.insert((scan.robot.clone(), scan.sensor.clone()), scan);
                }
            }
            ev = events.next() => {
                if let Some(Ok(ev)) = ev {
                    if ev.kind == EventKind::Despawned {
                        for id in &ev.robots {
                            logger.forget(id, ev.time)?;
                            latest_scans.retain(|(robot, _), _| robot != id);
                        }
                    }
                    logger.log_event(&ev)?;
                }
            }
        }
    }
    // Stop subscribing before anything that may take a while: a subscription nobody
    // reads fills its queue, which then holds up this session's link, and with it the
    // embedded server's blocking last frame.
    let skipped = frames.skipped();
    drop((frames, events, odometry, scans));
    if let Some(t) = demo_task {
        t.abort();
    }
    // A file or a connected viewer gets every row; served rows wait for a viewer to take
    // them, and one that has gone away takes none: the wait is bounded there.
    let mut undelivered = false;
    let flushed = if args.serve {
        logger.recording().flush_with_timeout(SERVE_FLUSH)
    } else if args.live() {
        logger.recording().flush_with_timeout(VIEWER_FLUSH)
    } else {
        logger.recording().flush_blocking()
    };
    match flushed {
        Ok(()) => {}
        Err(rerun::sink::SinkFlushError::Timeout) if args.serve => {}
        // No viewer ever answered at the URL: nothing was shown, an error.
        Err(rerun::sink::SinkFlushError::Timeout) if args.unanswered => undelivered = true,
        Err(rerun::sink::SinkFlushError::Timeout) => {
            tracing::warn!(
                "the rerun viewer took no rows for {VIEWER_FLUSH:?}: gave up on the rest"
            );
        }
        Err(e) => return Err(e).context("flushing the recording"),
    }
    args.say(format_args!(
        "fleetsim-rerun: logged {} frames{}",
        logger.frames(),
        if skipped > 0 {
            format!(" (dropped {skipped} waiting frames to keep up)")
        } else {
            String::new()
        }
    ));
    if let Some((tx, _)) = stop_server {
        let _ = tx.send(());
    }
    if let Some(task) = server {
        task.await??;
    }
    let _ = client.close().await;
    if args.live() {
        // Dropping a served recording waits for its gRPC server to wind down (13–17 s
        // measured once the browser has gone), and a connected one for a viewer that
        // may be gone: a thread of its own does that, and the process exits without it.
        std::thread::spawn(move || drop(logger));
    } else {
        drop(logger);
    }
    if undelivered {
        anyhow::bail!(
            "no rerun viewer took the recording: none answered at the --connect URL, and \
             none took rows for {} s at the end",
            VIEWER_FLUSH.as_secs()
        );
    }
    Ok(())
}

/// The robots of the world's servers, once one answers: within 20 s, or by `until`
/// (the end of `--duration`) if that comes first.
async fn wait_for_robots(
    world: &World,
    until: Option<tokio::time::Instant>,
) -> anyhow::Result<Vec<RobotSpec>> {
    let start = tokio::time::Instant::now();
    let limit = start + WAIT_FOR_SERVER;
    let deadline = until.map_or(limit, |u| u.min(limit));
    loop {
        match world.robots("").await {
            Ok(infos) => return Ok(infos.into_iter().map(|i| i.spec).collect()),
            Err(e) if tokio::time::Instant::now() >= deadline => {
                return Err(e).context(format!(
                    "gave up waiting for a fleetsim server under {}/ after {:.1} s",
                    world.keys().prefix(),
                    start.elapsed().as_secs_f64()
                ))
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
}

/// How long the logger waits for a first server (`--duration` may end it sooner).
const WAIT_FOR_SERVER: Duration = Duration::from_secs(20);

/// The whole binary.
pub fn main() -> anyhow::Result<()> {
    let args = parse(std::env::args_os().collect())?;
    fleetsim_zenoh_args::init_tracing("info,zenoh=warn");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(run(args, fleetsim_zenoh_args::shutdown_signal()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn args(argv: &[&str], viewer: bool) -> Args {
        let argv = std::iter::once("fleetsim-rerun")
            .chain(argv.iter().copied())
            .map(OsString::from)
            .collect();
        parse_with(argv, viewer).expect("arguments parse")
    }

    #[test]
    fn the_demo_runs_until_stopped_unless_given_a_duration() {
        assert_eq!(args(&["--demo"], true).run_for().unwrap(), None);
        assert_eq!(
            args(&["--demo", "--duration", "0"], true)
                .run_for()
                .unwrap(),
            None
        );
        assert_eq!(
            args(&["--demo", "--duration", "2.5"], true)
                .run_for()
                .unwrap(),
            Some(Duration::from_millis(2500))
        );
        assert!(args(&["--duration", "1e300"], true).run_for().is_ok());
        // NaN, infinite and negative numbers are usage errors that say what was wanted
        // (a negative number, not taken for a flag).
        for bad in [
            ["--duration", "-1"],
            ["--duration", "nan"],
            ["--hz", "-1"],
            ["--trail", "-2"],
        ] {
            let argv = std::iter::once("fleetsim-rerun").chain(bad);
            let err = command()
                .try_get_matches_from(argv)
                .expect_err(bad[1])
                .to_string();
            assert!(err.contains("is not a"), "{bad:?}: {err}");
        }
    }

    #[test]
    fn the_trail_and_plot_flags_reach_the_logger() {
        let o = args(&["--trail", "64", "--plot-robots", "3"], true).options();
        assert_eq!((o.trail, o.plot_robots), (64.0, 3));
        let d = args(&[], true).options();
        assert_eq!((d.trail, d.plot_robots), (10.0, 8));
        assert_eq!(args(&["--trail=0"], true).options().trail, 0.0);
        assert_eq!(d.trail_points, 250_000);
        let o = args(&["--trail-points", "1000"], true).options();
        assert_eq!(o.trail_points, 1000);
        for bad in ["-1", "nan", "inf", "ten", "1e400"] {
            let err = values::seconds(bad).expect_err(bad);
            assert!(err.contains("seconds"), "{bad}: {err}");
        }
    }

    #[test]
    fn the_decimation_rate_is_a_finite_rate_of_zero_or_more() {
        assert_eq!(args(&[], true).hz, 20.0);
        assert_eq!(args(&["--hz", "0"], true).hz, 0.0);
        assert_eq!(args(&["--hz=2.5"], true).hz, 2.5);
        // (A usage error prints and exits, as clap's own do: the parser is checked alone.)
        for bad in ["-3", "nan", "inf", "fast"] {
            let err = values::rate_or_zero(bad).expect_err(bad);
            assert!(err.contains("rate per second"), "{bad}: {err}");
        }
    }

    /// rerun's output flags reach the recording built here: `--stdout` (the status
    /// lines then go to standard error), `--connect` with and without a URL, and the
    /// served and spawned servers' `--bind` (loopback unless told otherwise),
    /// `--server-memory-limit` and `--newest-first`.
    #[test]
    fn an_output_flag_that_would_be_dropped_is_an_error() {
        let refused = |argv: &[&str]| {
            let argv = argv.iter().map(Into::into).collect();
            parse_with(argv, false).expect_err("refused").to_string()
        };
        let e = refused(&["fleetsim-rerun", "--save", "--demo"]);
        assert!(e.contains("--save needs a file name"), "{e}");
        let e = refused(&["fleetsim-rerun", "--save", "x.rrd", "--serve"]);
        assert!(
            e.contains("--save and --serve: the recording goes to one output"),
            "{e}"
        );
        let e = refused(&["fleetsim-rerun", "--serve", "--stdout"]);
        assert!(e.contains("one output"), "{e}");
        let e = refused(&["fleetsim-rerun", "--save", "x.rrd", "--spawn"]);
        assert!(e.contains("one output"), "{e}");
        let e = refused(&["fleetsim-rerun", "--demo", "-e", "tcp/127.0.0.1:7447"]);
        assert!(e.contains("runs its own server"), "{e}");
        let e = refused(&["fleetsim-rerun", "--save", "a.rrd", "--save=b.rrd"]);
        assert!(e.contains("--save is given 2 times"), "{e}");
    }

    /// The served viewer's ports: each given (0 would be any port, and the page printed
    /// would name none), and two of them; the page names them; a viewer URL's address.
    #[test]
    fn the_served_viewer_needs_two_ports_of_its_own() {
        for flag in ["--web-port", "--grpc-port"] {
            let e = command()
                .try_get_matches_from(["fleetsim-rerun", flag, "0"])
                .expect_err(flag);
            assert!(e.to_string().contains("0"), "{flag}: {e}");
        }
        let mut same = args(
            &["--serve", "--web-port", "18991", "--grpc-port", "18991"],
            true,
        );
        let e = same.recording().map(|_| ()).expect_err("one port for both");
        assert!(e.to_string().contains("need a port each"), "{e}");
        let two = args(
            &["--serve", "--web-port", "18991", "--grpc-port", "18992"],
            true,
        );
        assert_eq!(
            two.web_url(),
            "http://127.0.0.1:18991/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A18992%2Fproxy"
        );
        assert_eq!(
            grpc_addr("rerun+http://127.0.0.1:9876/proxy"),
            Some(std::net::SocketAddr::from(([127, 0, 0, 1], 9876)))
        );
        assert_eq!(grpc_addr("rerun+http://no port here/proxy"), None);
    }

    #[test]
    fn reruns_output_flags_are_honoured() {
        let d = args(&[], true);
        assert!(!d.out.stdout && d.out.connect.is_none() && !d.out.newest_first);
        assert!(d.live());
        assert_eq!(d.out.bind, "127.0.0.1");
        assert_eq!(d.out.server_memory_limit, ("25%".to_string(), false));
        let o = args(&["-o"], true);
        assert!(o.out.stdout && !o.live());
        assert!(args(&["--stdout", "--demo"], false).out.stdout);
        assert!(
            !args(&["--stdout", "--demo"], false).serve,
            "an output flag wins"
        );
        assert_eq!(
            args(&["--connect"], true).out.connect.as_deref(),
            Some(rerun::DEFAULT_CONNECT_URL)
        );
        let url = "rerun+http://127.0.0.1:18999/proxy";
        assert_eq!(
            args(&["--connect", url], true).out.connect.as_deref(),
            Some(url)
        );
        let s = args(
            &[
                "--serve",
                "--bind",
                "127.0.0.2",
                "--server-memory-limit",
                "20MB",
                "--newest-first",
            ],
            true,
        );
        assert!(s.serve && s.live() && s.out.newest_first);
        assert_eq!(s.out.bind, "127.0.0.2");
        assert_eq!(s.out.server_memory_limit, ("20MB".to_string(), true));
        assert!(!args(&["--save", "x.rrd"], true).live());
    }

    #[test]
    fn without_a_native_viewer_the_demo_serves_the_web_viewer() {
        let a = args(&["--demo"], false);
        assert!(a.serve, "no viewer on PATH: --serve");
        assert!(a.web_url().starts_with("http://127.0.0.1:9090/"));
        assert!(
            !args(&["--demo"], true).serve,
            "a viewer on PATH is spawned"
        );
        // An output flag of the user's own wins.
        assert!(!args(&["--demo", "--save", "x.rrd"], false).serve);
        assert!(!args(&["--save", "x.rrd"], false).serve);
        assert_eq!(
            args(&["--save=y.rrd"], true).save,
            Some(std::path::PathBuf::from("y.rrd"))
        );
        assert!(parse_with(vec!["fleetsim-rerun".into(), "--save".into()], true).is_err());
    }
}
