//! The server task: it owns the world, steps it on the clock, applies commands and
//! serves every query. [`run`] is the whole server: `main` and the tests differ only by
//! the shutdown future they pass.

use crate::clock::Clock;
use crate::config::{Config, WorldConfig};
use crate::net::{Inbound, Net};
use crate::sim::World;
use anyhow::Context;
use fleetsim_proto::codec;
use fleetsim_proto::control::{
    ClockMode, ClockStatus, ControlRequest, DespawnReply, DespawnRequest, Event, EventKind,
    RobotInfo, RobotsReply, SpawnReply, Stats,
};
use fleetsim_proto::keys::{glob, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::{Command, DriveKind, ErrorCode, Frame, ProtoError, RobotSpec};
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::query::Query;

/// How long a fast-mode tick steps before it looks at the network again.
const FAST_SLICE: Duration = Duration::from_millis(2);

/// Run a server until `shutdown` completes: open the Zenoh session, spawn the config's
/// robots, serve, then publish a last frame, undeclare every liveliness token and close.
pub async fn run(config: Config, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let zconf = config.zenoh.to_config()?;
    let session = zenoh::open(zconf)
        .await
        .map_err(|e| anyhow::anyhow!("opening the Zenoh session: {e}"))?;
    let keys = WorldKeys::new(&config.world.name)?;
    let (tx, rx) = mpsc::unbounded_channel();
    let net = Net::declare(session, keys, config.world.server.clone(), tx)
        .await
        .map_err(|e| anyhow::anyhow!("declaring the server's keys: {e}"))?;
    let mut server = Server::new(config.world.clone(), net)?;
    server.start(config.specs()).await?;
    server.serve(rx, shutdown).await;
    server.stop().await;
    Ok(())
}

#[derive(Debug, Default)]
struct Counters {
    commands: u64,
    frames: u64,
    errors: BTreeMap<ErrorCode, u64>,
}

struct Server {
    cfg: WorldConfig,
    world: World,
    clock: Clock,
    net: Net,
    pool: Option<rayon::ThreadPool>,
    /// Robot ids alive on any server of the world (liveliness).
    roster: HashSet<String>,
    /// Server ids alive in the world (liveliness), this one included.
    servers: BTreeSet<String>,
    counters: Counters,
}

impl Server {
    fn new(cfg: WorldConfig, net: Net) -> anyhow::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("fleetsim-step-{i}"))
            .build()
            .context("building the stepping thread pool")?;
        let clock = Clock::new(cfg.clock, cfg.step_hz, cfg.publish_hz, cfg.realtime_factor);
        let servers = BTreeSet::from([cfg.server.clone()]);
        let world = World::with_seed(cfg.seed);
        Ok(Server {
            cfg,
            world,
            clock,
            net,
            pool: Some(pool),
            roster: HashSet::new(),
            servers,
            counters: Counters::default(),
        })
    }

    fn keys(&self) -> &WorldKeys {
        self.net.keys()
    }

    fn stamp(&self) -> f64 {
        self.clock.stamp()
    }

    /// The world's default server: the alive server with the smallest id. It answers
    /// for robots no server owns and takes spawns that name no server.
    fn is_default(&self) -> bool {
        self.servers.first().is_none_or(|s| *s == self.cfg.server)
    }

    /// Whether this server answers for robot `id`: it owns it, or nobody does and this
    /// is the default server.
    fn responsible(&self, id: &str) -> bool {
        self.world.contains(id) || (!self.roster.contains(id) && self.is_default())
    }

    async fn start(&mut self, specs: Vec<RobotSpec>) -> anyhow::Result<()> {
        self.roster = self
            .net
            .alive_robots(Duration::from_millis(300))
            .await
            .into_iter()
            .collect();
        if let Some(dup) = specs.iter().find(|s| self.roster.contains(&s.id)) {
            anyhow::bail!(
                "robot id {:?} already exists on another server of world {:?}",
                dup.id,
                self.cfg.name
            );
        }
        let n = specs.len();
        let stamp = self.stamp();
        self.world
            .spawn(specs, self.cfg.command_timeout, stamp)
            .map_err(|e| anyhow::anyhow!("spawning the config's robots: {e}"))?;
        let ids: Vec<String> = self.world.ids().map(String::from).collect();
        self.add_tokens(&ids).await;
        self.banner(n);
        self.publish().await;
        Ok(())
    }

    async fn add_tokens(&mut self, ids: &[String]) {
        if self.cfg.robot_liveliness {
            self.net.add_robots(ids).await;
        }
    }

    fn banner(&self, robots: usize) {
        use std::fmt::Write as _;
        let k = self.keys();
        let drives: BTreeSet<DriveKind> = self.world.kinds().collect();
        let drives: Vec<&str> = drives.iter().map(|d| d.as_str()).collect();
        let mut out = String::new();
        let _ = writeln!(
            out,
            "fleetsim server {:?} serving world {:?}: {robots} robots ({}), clock {}, {} Hz step, {} Hz publish",
            self.cfg.server,
            self.cfg.name,
            drives.join(", "),
            self.cfg.clock.as_str(),
            self.cfg.step_hz,
            self.cfg.publish_hz
        );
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
        let _ = writeln!(out, "  whole-fleet frames sub   {}", k.frame("*"));
        let _ = writeln!(out, "  errors and events: sub   {}", k.events("*"));
        for verb in Verb::ALL {
            let _ = writeln!(out, "  {:<18} get   {}", verb.as_str(), k.query(verb, "*"));
        }
        let _ = writeln!(out, "  (protocol: PROTOCOL.md)");
        // A closed standard output is not a reason to stop serving.
        let _ = std::io::Write::write_all(&mut std::io::stdout(), out.as_bytes());
    }

    async fn serve(
        &mut self,
        mut rx: mpsc::UnboundedReceiver<Inbound>,
        shutdown: impl Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        loop {
            let due = self.clock.next_due();
            let sleep = async move {
                match due {
                    Some(t) => tokio::time::sleep_until(t.into()).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                msg = rx.recv() => match msg {
                    Some(m) => self.handle(m).await,
                    None => break,
                },
                _ = sleep => self.tick().await,
            }
        }
    }

    async fn stop(mut self) {
        let (_, last) = self.publish().await;
        // Again, blocking: the frame above may be dropped under congestion; this one
        // waits for room so that subscribers see the final state.
        self.net
            .put_as(
                self.keys().frame(&self.cfg.server),
                last,
                self.cfg.frame_encoding.zenoh_encoding(),
                true,
            )
            .await;
        tracing::info!(server = %self.cfg.server, "shutting down");
        self.pool = None;
        self.net.close().await;
    }

    /// Steps due on the clock, then a publish if one is due.
    async fn tick(&mut self) {
        let began = Instant::now();
        loop {
            self.step_once().await;
            if self.clock.mode != ClockMode::Fast || began.elapsed() >= FAST_SLICE {
                break;
            }
        }
        if self.clock.publish_due() {
            self.publish().await;
        }
    }

    async fn step_once(&mut self) {
        let t0 = Instant::now();
        let dt = self.clock.dt();
        let world = &mut self.world;
        match &self.pool {
            Some(pool) => pool.install(|| world.step(dt)),
            None => world.step(dt),
        }
        self.clock.stepped(t0, t0.elapsed(), self.world.time());
        if self.clock.mode == ClockMode::Lockstep {
            return;
        }
        let stale = self.world.stop_stale(self.stamp());
        for id in stale {
            self.event(
                EventKind::Stopped,
                None,
                "command timeout".into(),
                Some(id),
                None,
            )
            .await;
        }
    }

    /// Take `steps` lockstep steps in one pass over the world ([`World::step_many`]: the
    /// same result as one at a time); the clock's step-time stats get their mean.
    fn step_lockstep(&mut self, steps: u32) {
        if steps == 0 {
            return;
        }
        let t0 = Instant::now();
        let dt = self.clock.dt();
        let world = &mut self.world;
        match &self.pool {
            Some(pool) => pool.install(|| world.step_many(dt, u64::from(steps))),
            None => world.step_many(dt, u64::from(steps)),
        }
        let each = t0.elapsed().div_f64(f64::from(steps));
        for _ in 0..steps {
            self.clock.stepped(t0, each, self.world.time());
        }
    }

    /// Publish the frame (and, if configured, every robot's state and odometry); returns
    /// the frame (the lockstep reply, always JSON) and its published bytes.
    async fn publish(&mut self) -> (Frame, Vec<u8>) {
        let robots = self.world.states();
        if self.cfg.publish_states {
            for s in &robots {
                let key = self.keys().robot(&s.id, RobotTopic::State);
                self.net.put(key, codec::encode(s)).await;
            }
        }
        let odometry = if self.cfg.publish_odometry || self.cfg.frame_odometry {
            self.world.odom_states()
        } else {
            Vec::new()
        };
        if self.cfg.publish_odometry {
            for o in &odometry {
                let key = self.keys().robot(&o.id, RobotTopic::Odom);
                self.net.put(key, codec::encode(o)).await;
            }
        }
        let frame = Frame {
            server: self.cfg.server.clone(),
            step: self.world.steps(),
            time: self.world.time(),
            robots,
            odometry: if self.cfg.frame_odometry {
                odometry
            } else {
                Vec::new()
            },
        };
        let encoding = self.cfg.frame_encoding;
        let bytes = encoding.encode(&frame);
        self.net
            .put_as(
                self.keys().frame(&self.cfg.server),
                bytes.clone(),
                encoding.zenoh_encoding(),
                false,
            )
            .await;
        self.counters.frames += 1;
        self.clock.published();
        (frame, bytes)
    }

    async fn event(
        &self,
        kind: EventKind,
        code: Option<ErrorCode>,
        message: String,
        robot: Option<String>,
        key: Option<String>,
    ) {
        let ev = Event {
            server: self.cfg.server.clone(),
            time: self.world.time(),
            kind,
            code,
            message,
            robot,
            key,
        };
        self.net
            .put(self.keys().events(&self.cfg.server), codec::encode(&ev))
            .await;
    }

    fn count(&mut self, e: &ProtoError) {
        *self.counters.errors.entry(e.code).or_default() += 1;
    }

    /// A rejected put: counted, logged, and reported on the events key.
    async fn reject(&mut self, e: ProtoError, robot: Option<String>, key: Option<String>) {
        self.count(&e);
        tracing::warn!(code = %e.code, robot = ?robot, key = ?key, "{}", e.message);
        self.event(EventKind::Error, Some(e.code), e.message, robot, key)
            .await;
    }

    async fn handle(&mut self, msg: Inbound) {
        match msg {
            Inbound::Command { id, key, command } => match command {
                Err(e) => {
                    if self.responsible(&id) {
                        self.reject(e, Some(id), Some(key)).await;
                    }
                }
                Ok(cmd) => {
                    if self.world.contains(&id) {
                        let stamp = self.stamp();
                        match self.world.command(&id, &cmd, stamp) {
                            Ok(()) => self.counters.commands += 1,
                            Err(e) => self.reject(e, Some(id), Some(key)).await,
                        }
                    } else if self.responsible(&id) {
                        let e = crate::sim::world::unknown_robot(&id);
                        self.reject(e, Some(id), Some(key)).await;
                    }
                }
            },
            Inbound::BadKey { key, error } => {
                if self.is_default() {
                    self.reject(error, None, Some(key)).await;
                }
            }
            Inbound::Query { verb, query } => self.query(verb, query).await,
            Inbound::Controller { id, alive } => {
                if !alive && self.world.stop(&id) {
                    self.event(
                        EventKind::Stopped,
                        None,
                        "controller liveliness token disappeared".into(),
                        Some(id),
                        None,
                    )
                    .await;
                }
            }
            Inbound::Robot { id, alive } => {
                if alive {
                    self.roster.insert(id);
                } else {
                    self.roster.remove(&id);
                }
            }
            Inbound::Server { id, alive } => {
                if alive {
                    self.servers.insert(id);
                } else if id != self.cfg.server {
                    self.servers.remove(&id);
                }
            }
        }
    }

    async fn query(&mut self, verb: Verb, query: Query) {
        // Errors about the request itself are answered by the server it was addressed
        // to, or by the default server for a wildcard query, so a client gets one.
        let answers = self.net.addressed_to_me(verb, &query) || self.is_default();
        let payload = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let result = match verb {
            Verb::Spawn => self.spawn(&payload, &query).await,
            Verb::Despawn => self.despawn(&payload, &query).await,
            Verb::Robots => self.robots(&query).map(Some).map_err(Refusal::from),
            Verb::Control => self
                .control(&payload)
                .await
                .map(Some)
                .map_err(Refusal::from),
            Verb::Stats => Ok(Some(codec::encode(&self.stats()))),
        };
        match result {
            Ok(Some(bytes)) => self.net.reply(verb, &query, Ok(bytes)).await,
            Ok(None) => {}
            Err(Refusal { error: e, owned }) => {
                if answers || owned {
                    self.count(&e);
                    tracing::warn!(verb = verb.as_str(), code = %e.code, "{}", e.message);
                    self.net.reply(verb, &query, Err(e)).await;
                }
            }
        }
    }

    /// `Ok(None)`: nothing in the request for this server.
    async fn spawn(&mut self, payload: &[u8], query: &Query) -> Handled {
        let specs = codec::decode_specs(payload)?;
        let explicit = self.net.addressed_to_me(Verb::Spawn, query);
        let takes_unassigned = explicit || self.is_default();
        if specs.is_empty() && takes_unassigned {
            return Ok(Some(codec::encode(&SpawnReply {
                server: self.cfg.server.clone(),
                spawned: Vec::new(),
            })));
        }
        let mut mine = Vec::new();
        for s in specs {
            match s.server.as_deref() {
                Some(srv) if srv == self.cfg.server => mine.push(s),
                None if takes_unassigned => mine.push(s),
                None => {}
                // Another server's robot: its server answers for it, unless it does not
                // exist or the request was addressed to this server.
                Some(srv) if explicit || !self.servers.contains(srv) => {
                    return Err(Refusal::from(ProtoError::new(
                        ErrorCode::UnknownServer,
                        format!(
                            "robot {:?} names server {srv:?}, which is not serving world {:?} here (servers: {:?})",
                            s.id, self.cfg.name, self.servers
                        ),
                    )));
                }
                Some(_) => {}
            }
        }
        if mine.is_empty() {
            return Ok(None);
        }
        // From here on the specs are this server's: it answers for them.
        if let Some(dup) = mine
            .iter()
            .find(|s| self.roster.contains(&s.id) && !self.world.contains(&s.id))
        {
            return Err(Refusal::owned(ProtoError::new(
                ErrorCode::DuplicateId,
                format!(
                    "a robot with id {:?} already exists on another server",
                    dup.id
                ),
            )));
        }
        let stamp = self.stamp();
        let handles = self
            .world
            .spawn(mine, self.cfg.command_timeout, stamp)
            .map_err(Refusal::owned)?;
        let ids: Vec<String> = handles
            .iter()
            .filter_map(|h| self.world.id(*h).map(String::from))
            .collect();
        self.add_tokens(&ids).await;
        self.event(
            EventKind::Spawned,
            None,
            format!("spawned {}", ids.join(", ")),
            None,
            None,
        )
        .await;
        Ok(Some(codec::encode(&SpawnReply {
            server: self.cfg.server.clone(),
            spawned: ids,
        })))
    }

    async fn despawn(&mut self, payload: &[u8], query: &Query) -> Handled {
        let req: DespawnRequest = codec::decode(payload)?;
        if req.ids.is_empty()
            && (self.net.addressed_to_me(Verb::Despawn, query) || self.is_default())
        {
            return Ok(Some(codec::encode(&DespawnReply {
                server: self.cfg.server.clone(),
                despawned: Vec::new(),
            })));
        }
        self.check_known(req.ids.iter())?;
        let mine: Vec<String> = req
            .ids
            .into_iter()
            .filter(|id| self.world.contains(id))
            .collect();
        if mine.is_empty() {
            return Ok(None);
        }
        for id in &mine {
            self.world.despawn(id);
        }
        self.net.remove_robots(&mine).await;
        self.event(
            EventKind::Despawned,
            None,
            format!("despawned {}", mine.join(", ")),
            None,
            None,
        )
        .await;
        Ok(Some(codec::encode(&DespawnReply {
            server: self.cfg.server.clone(),
            despawned: mine,
        })))
    }

    /// Every id must exist on some server of the world; else the whole request fails
    /// (every server sees the same roster, so all of them refuse alike).
    fn check_known<'a>(&self, ids: impl Iterator<Item = &'a String>) -> Result<(), ProtoError> {
        let unknown: Vec<&String> = ids
            .filter(|id| !self.world.contains(id) && !self.roster.contains(*id))
            .collect();
        if unknown.is_empty() {
            Ok(())
        } else {
            Err(ProtoError::new(
                ErrorCode::UnknownRobot,
                format!("no robot {unknown:?} in world {:?}", self.cfg.name),
            ))
        }
    }

    fn robots(&self, query: &Query) -> Result<Vec<u8>, ProtoError> {
        let filter = Filter::parse(query.parameters().iter())?;
        let robots = self
            .world
            .specs()
            .into_iter()
            .filter(|s| filter.matches(s))
            .filter_map(|s| {
                let state = self.world.state(&s.id)?;
                Some(RobotInfo { spec: s, state })
            })
            .collect();
        Ok(codec::encode(&RobotsReply {
            server: self.cfg.server.clone(),
            robots,
        }))
    }

    fn status(&self) -> ClockStatus {
        ClockStatus {
            server: self.cfg.server.clone(),
            mode: self.clock.mode,
            paused: self.clock.paused,
            step_hz: self.clock.step_hz,
            publish_hz: self.clock.publish_hz,
            realtime_factor: self.clock.realtime_factor,
            step: self.world.steps(),
            time: self.world.time(),
        }
    }

    fn stats(&self) -> Stats {
        Stats {
            server: self.cfg.server.clone(),
            world: self.cfg.name.clone(),
            clock: self.status(),
            robots: self.world.len(),
            realtime_factor_measured: self.clock.realtime_factor_measured(),
            step_time_us_mean: self.clock.step_time_mean_us(),
            step_time_us_max: self.clock.step_time_max_us(),
            overruns: self.clock.overruns,
            commands: self.counters.commands,
            frames_published: self.counters.frames,
            errors: self.counters.errors.clone(),
            errors_total: self.counters.errors.values().sum(),
        }
    }

    async fn control(&mut self, payload: &[u8]) -> Result<Vec<u8>, ProtoError> {
        let req: ControlRequest = codec::decode(payload)?;
        match req {
            ControlRequest::Pause {} => self.clock.paused = true,
            ControlRequest::Resume {} => {
                self.clock.paused = false;
                self.clock.reanchor();
                // A pause is not a silent client: command timeouts start afresh.
                let stamp = self.stamp();
                self.world.restamp(stamp);
            }
            ControlRequest::Reset {} => {
                let stamp = self.stamp();
                self.world.reset(stamp);
                self.clock.world_reset();
                self.clock.reanchor();
                self.publish().await;
            }
            ControlRequest::SetRate {
                step_hz,
                publish_hz,
                realtime_factor,
            } => {
                if let Some(v) = step_hz {
                    self.clock.step_hz = v;
                }
                if let Some(v) = publish_hz {
                    self.clock.publish_hz = v;
                }
                if let Some(v) = realtime_factor {
                    self.clock.realtime_factor = v;
                }
                self.clock.reanchor();
            }
            ControlRequest::SetMode { mode } => {
                self.clock.mode = mode;
                self.clock.reanchor();
                let stamp = self.stamp();
                self.world.restamp(stamp);
            }
            ControlRequest::Step { steps, commands } => {
                return self.lockstep(steps, commands).await;
            }
            ControlRequest::ResetOdometry { ids, pose } => {
                // Robots of other servers (a wildcard request) are theirs to reset.
                let named = !ids.is_empty();
                let mine: Vec<String> = ids
                    .into_iter()
                    .filter(|id| self.world.contains(id) || !self.roster.contains(id))
                    .collect();
                let reset = if named && mine.is_empty() {
                    Vec::new()
                } else {
                    self.world.reset_odometry(&mine, pose)?
                };
                self.publish().await;
                return Ok(codec::encode(&OdometryReset {
                    server: self.cfg.server.clone(),
                    reset,
                }));
            }
        }
        Ok(codec::encode(&self.status()))
    }

    /// Apply `commands` (all or none), take `steps` steps, publish and return the frame.
    async fn lockstep(
        &mut self,
        steps: u32,
        commands: BTreeMap<String, Command>,
    ) -> Result<Vec<u8>, ProtoError> {
        if self.clock.mode != ClockMode::Lockstep {
            return Err(ProtoError::new(
                ErrorCode::WrongMode,
                format!(
                    "`step` needs the lockstep clock; this server runs {} (send {{\"op\":\"set_mode\",\"mode\":\"lockstep\"}} first)",
                    self.clock.mode.as_str()
                ),
            ));
        }
        self.check_known(commands.keys())?;
        // Check every command against a copy first, so that a bad one applies none.
        for (id, cmd) in &commands {
            if let Some(r) = self.world.handle(id).and_then(|h| self.world.robot(h)) {
                let mut probe = r.model;
                probe
                    .command(cmd)
                    .map_err(|e| e.at(format!("commands.{id}")))?;
            }
        }
        let stamp = self.stamp();
        for (id, cmd) in &commands {
            if self.world.contains(id) {
                self.world.command(id, cmd, stamp)?;
                self.counters.commands += 1;
            }
        }
        self.step_lockstep(steps);
        Ok(codec::encode(&self.publish().await.0))
    }
}

/// A handler's answer: a reply, nothing (the request is not for this server), or a
/// refusal.
type Handled = Result<Option<Vec<u8>>, Refusal>;

/// A refused request. Errors about the request as a whole are answered only by the
/// server it was addressed to or the default server (so a client gets one answer);
/// errors about robots this server took on (`owned`) are always answered.
#[derive(Debug)]
struct Refusal {
    error: ProtoError,
    owned: bool,
}

impl Refusal {
    fn owned(error: ProtoError) -> Self {
        Refusal { error, owned: true }
    }
}

impl From<ProtoError> for Refusal {
    fn from(error: ProtoError) -> Self {
        Refusal {
            error,
            owned: false,
        }
    }
}

/// The `robots` selector's filter: `id` (comma-separated, `*` globs) and `drive`.
#[derive(Debug, Default)]
struct Filter {
    ids: Vec<String>,
    drives: Vec<DriveKind>,
}

impl Filter {
    fn parse<'a>(params: impl Iterator<Item = (&'a str, &'a str)>) -> Result<Filter, ProtoError> {
        let mut f = Filter::default();
        for (k, v) in params {
            match k {
                "id" => f
                    .ids
                    .extend(v.split(',').filter(|s| !s.is_empty()).map(String::from)),
                "drive" => {
                    for d in v.split(',').filter(|s| !s.is_empty()) {
                        f.drives.push(DriveKind::parse(d).ok_or_else(|| {
                            ProtoError::new(ErrorCode::Schema, format!("unknown drive type {d:?}"))
                        })?);
                    }
                }
                // Zenoh's own parameters start with an underscore.
                k if k.starts_with('_') => {}
                k => {
                    return Err(ProtoError::new(
                        ErrorCode::UnknownField,
                        format!("unknown selector parameter {k:?} (use `id` and `drive`)"),
                    ))
                }
            }
        }
        Ok(f)
    }

    fn matches(&self, s: &RobotSpec) -> bool {
        (self.ids.is_empty() || self.ids.iter().any(|p| glob(p, &s.id)))
            && (self.drives.is_empty() || self.drives.contains(&s.drive.kind()))
    }
}
