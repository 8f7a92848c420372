//! The server task's state and its start: it owns the world, steps it on the clock
//! (`run_loop`), applies commands and serves every request (`cmd/`). [`run`] is the
//! whole server: `main` and the tests differ only by the shutdown future they pass.
//!
//! The task never waits on the network: commands, requests and membership come from
//! [`Net`]'s bounded tables and queues, and replies and publications leave through its
//! tasks.

use crate::clock::Clock;
use crate::config::{Config, WorldConfig};
use crate::net::{Net, Request};
use anyhow::Context;
use fleetsim_proto::keys::{RobotTopic, Verb, WorldKeys};
use fleetsim_proto::{DriveKind, ErrorCode, RobotSpec};
use fleetsim_sim::World;
use std::collections::{BTreeMap, BTreeSet};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

pub use crate::events::ERROR_EVENTS_PER_SECOND;

/// Run a server until `shutdown` completes: [`start`], then [`Started::serve`].
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    start(config).await?.serve(shutdown).await
}

/// A server that has opened its Zenoh session (its listeners are bound), declared its
/// keys and spawned the config's robots, and has printed its banner; not yet serving.
#[derive(Debug)]
pub struct Started {
    server: Server,
    requests: mpsc::Receiver<Request>,
    listening: Vec<String>,
}

/// Open the Zenoh session, declare the server's keys and spawn the config's robots. An
/// error here (an endpoint that cannot be bound, a robot id taken elsewhere) means
/// nothing is served.
pub async fn start(config: Config) -> anyhow::Result<Started> {
    let keys = WorldKeys::new(&config.world.name)?;
    let (net, requests) = Net::open(
        &config.zenoh,
        keys,
        config.world.server.clone(),
        config.world.robot_liveliness,
        config.ros2.clone(),
    )
    .await?;
    // What the session listens on: the settings' endpoints, or its Zenoh file's.
    let listening = config.zenoh.listen_endpoints()?;
    let mut server = Server::new(config.world.clone(), net)?;
    server
        .world
        .set_geometry(&config.obstacles, config.grid.as_ref())
        .context("the config's obstacles")?;
    let banner = server.start(config.specs(), &listening).await?;
    // A closed standard output is not a reason to stop serving.
    let _ = if config.banner_on_stderr {
        std::io::Write::write_all(&mut std::io::stderr(), banner.as_bytes())
    } else {
        std::io::Write::write_all(&mut std::io::stdout(), banner.as_bytes())
    };
    Ok(Started {
        server,
        requests,
        listening,
    })
}

impl Started {
    /// The endpoints this server listens on (bound by [`start`]).
    pub fn listening(&self) -> &[String] {
        &self.listening
    }

    /// Serve until `shutdown` completes, then publish a last frame, undeclare every
    /// token and close the session.
    pub async fn serve(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let Started {
            mut server,
            requests,
            ..
        } = self;
        server.serve(requests, shutdown).await;
        server.stop().await;
        Ok(())
    }
}

#[derive(Debug, Default)]
pub(crate) struct Counters {
    pub(crate) commands: u64,
    pub(crate) refused: u64,
    pub(crate) errors: BTreeMap<ErrorCode, u64>,
    pub(crate) contacts: u64,
}

/// A once-per-second budget for error events and a summary log line of what went over.
#[derive(Debug)]
pub(crate) struct ErrorLog {
    pub(crate) window: Instant,
    pub(crate) events: u64,
    /// Refused puts by code in this window (logged once per second).
    pub(crate) by_code: BTreeMap<ErrorCode, u64>,
}

impl ErrorLog {
    pub(crate) fn new() -> Self {
        ErrorLog {
            window: Instant::now(),
            events: 0,
            by_code: BTreeMap::new(),
        }
    }

    /// Roll the window; logs a summary of the one that ended.
    pub(crate) fn roll(&mut self, server: &str) {
        if self.window.elapsed() < Duration::from_secs(1) {
            return;
        }
        if !self.by_code.is_empty() {
            let total: u64 = self.by_code.values().sum();
            tracing::warn!(server, total, by_code = ?self.by_code, "puts refused in the last second");
        }
        self.window = Instant::now();
        self.events = 0;
        self.by_code.clear();
    }

    /// Whether one more error event fits this second's budget.
    pub(crate) fn admit(&mut self) -> bool {
        self.events += 1;
        self.events <= ERROR_EVENTS_PER_SECOND
    }
}

#[derive(Debug)]
pub(crate) struct Server {
    pub(crate) cfg: WorldConfig,
    pub(crate) world: World,
    pub(crate) clock: Clock,
    pub(crate) net: Net,
    pub(crate) pool: Option<rayon::ThreadPool>,
    pub(crate) counters: Counters,
    pub(crate) errors: ErrorLog,
    /// The contact events' one-second window: its start and the events sent in it.
    pub(crate) contact_window: (Instant, u64),
    /// The version of the other servers' robots last handed to the world.
    pub(crate) foreign_seen: u64,
    /// Footprints of other servers' robots, by id.
    pub(crate) foreign_shapes:
        std::collections::HashMap<String, std::sync::Arc<fleetsim_sim::collide::shape::Shape>>,
    /// How long the last publish tick took the server task (the snapshot).
    pub(crate) publish_cost: Duration,
    /// The names of the last binary step and their robots' handles (`None`: not here
    /// when looked up), so that a loop that names the same robots every step finds
    /// them once.
    pub(crate) batch_handles: Option<(
        std::sync::Arc<fleetsim_proto::batch::Names>,
        Vec<Option<fleetsim_sim::Handle>>,
    )>,
    /// The fingerprint of the request being served
    /// ([`fleetsim_proto::control::request_fingerprint`]): its checks count the robots
    /// it removed at other servers a moment ago, and the roster changes it makes carry it.
    pub(crate) serving: String,
    /// Set once shutdown has been asked for (by a task of its own, while this one may be
    /// busy): a long lockstep `step` stops between its chunks.
    pub(crate) stopping: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Server {
    pub(crate) fn new(cfg: WorldConfig, net: Net) -> anyhow::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("fleetsim-step-{i}"))
            .build()
            .context("building the stepping thread pool")?;
        let clock = Clock::new(cfg.clock, cfg.step_hz, cfg.publish_hz, cfg.realtime_factor);
        let mut world = World::with_seed(cfg.seed);
        world.set_collisions(cfg.collisions);
        Ok(Server {
            cfg,
            world,
            clock,
            net,
            pool: Some(pool),
            counters: Counters::default(),
            errors: ErrorLog::new(),
            contact_window: (Instant::now(), 0),
            foreign_seen: 0,
            foreign_shapes: std::collections::HashMap::new(),
            publish_cost: Duration::ZERO,
            batch_handles: None,
            serving: String::new(),
            stopping: std::sync::Arc::default(),
        })
    }

    pub(crate) fn keys(&self) -> &WorldKeys {
        self.net.keys()
    }

    pub(crate) fn stamp(&self) -> f64 {
        self.clock.stamp()
    }

    /// Spawn the config's robots (none of whose ids may be another server's) and
    /// publish; returns the banner to print.
    pub(crate) async fn start(
        &mut self,
        specs: Vec<RobotSpec>,
        listen: &[String],
    ) -> anyhow::Result<String> {
        self.net.fetch_rosters(Duration::from_millis(300)).await;
        if let Some(dup) = specs
            .iter()
            .find(|s| self.net.membership().elsewhere(&s.id))
        {
            anyhow::bail!(
                "robot id {:?} already exists on another server of world {:?}",
                dup.id,
                self.cfg.name
            );
        }
        // The config checked its lidars against its own `step_hz`; a command line's
        // `--step-hz` may have changed it since.
        self.check_sensor_rates(&specs).map_err(|(i, e)| {
            anyhow::anyhow!(e).context(format!(
                "robot {:?} at the step rate of {} Hz (`--step-hz`)",
                specs[i].id, self.clock.step_hz
            ))
        })?;
        let n = specs.len();
        let stamp = self.stamp();
        self.world
            .spawn(specs, self.cfg.command_timeout, stamp)
            .context("spawning the config's robots")?;
        let ids: Vec<String> = self.world.ids().map(String::from).collect();
        // Always: the other servers learn this run's epoch (a restart under the same id
        // replaces what they knew of the last run, robots or none).
        self.roster_changed(ids, Vec::new(), None);
        let banner = self.banner(n, listen);
        self.publish();
        Ok(banner)
    }

    /// Each spec's lidars against this server's step rate (PROTOCOL §9: checked at
    /// spawn): the first spec that fails, by index, and why.
    pub(crate) fn check_sensor_rates(
        &self,
        specs: &[RobotSpec],
    ) -> Result<(), (usize, fleetsim_proto::ProtoError)> {
        for (i, s) in specs.iter().enumerate() {
            fleetsim_proto::sensor::check_rates(&s.sensors, self.clock.step_hz)
                .map_err(|e| (i, e))?;
        }
        Ok(())
    }

    /// The roster changed: tell the other servers ([`Net::roster_changed`], then
    /// `reply`) and the ROS 2 bridge.
    pub(crate) fn roster_changed(
        &mut self,
        added: Vec<String>,
        removed: Vec<String>,
        reply: Option<crate::net::ReplyAfter>,
    ) {
        if self.net.ros2_on() {
            let specs = added
                .iter()
                .filter_map(|id| self.world.handle(id).and_then(|h| self.world.spec(h)))
                .collect();
            self.net.ros2_roster(specs, removed.clone());
        }
        let cause = (!removed.is_empty()).then(|| self.serving.clone());
        self.net.roster_changed(added, removed, cause, reply);
    }

    /// The start-up banner: what the server serves and the keys to use.
    pub(crate) fn banner(&self, robots: usize, listen: &[String]) -> String {
        use std::fmt::Write as _;
        let k = self.keys();
        let drives: BTreeSet<DriveKind> = self.world.kinds().collect();
        let drives: Vec<&str> = drives.iter().map(|d| d.as_str()).collect();
        let mut out = String::new();
        let _ = writeln!(
            out,
            "fleetsim server {:?} serving world {:?}: {robots} robot{} ({}), clock {}, {} Hz step, {} Hz publish",
            self.cfg.server,
            self.cfg.name,
            if robots == 1 { "" } else { "s" },
            drives.join(", "),
            self.cfg.clock.as_str(),
            self.cfg.step_hz,
            self.cfg.publish_hz
        );
        for l in listen {
            let _ = writeln!(out, "  listening on       {l}");
        }
        let _ = writeln!(
            out,
            "  command a robot:   put   {}",
            k.robot("<id>", RobotTopic::Cmd)
        );
        let _ = writeln!(
            out,
            "  robot states:      sub   {}",
            k.all_robots(RobotTopic::State)
        );
        if self.world.has_sensors() {
            let _ = writeln!(out, "  lidar scans:       sub   {}", k.scan("*", "*"));
        }
        let _ = writeln!(out, "  whole-fleet frames sub   {}", k.frame("*"));
        let _ = writeln!(out, "  errors and events: sub   {}", k.events("*"));
        if let Some(r) = self.net.ros2() {
            let _ = writeln!(
                out,
                "  ROS 2 (rmw_zenoh): domain {}, a node {}/{} per robot, topics {}",
                r.domain_id,
                r.namespace.replace("{id}", "<id>"),
                r.node,
                r.topics
                    .iter()
                    .map(|t| t.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        for &verb in Verb::ALL {
            let _ = writeln!(out, "  {:<18} get   {}", verb.as_str(), k.query(verb, "*"));
        }
        let _ = writeln!(out, "  (protocol: PROTOCOL.md)");
        out
    }
}
