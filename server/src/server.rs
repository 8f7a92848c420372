//! The server task: it owns the world, steps it on the clock, applies commands and
//! serves every request. [`run`] is the whole server: `main` and the tests differ only by
//! the shutdown future they pass.
//!
//! The task never waits on the network: commands, requests and membership come from
//! [`Net`]'s bounded tables and queues, and replies and publications leave through its
//! tasks. Each turn of the loop first takes a step if one is due, then one batch of
//! inbound work, so that neither starves the other.

use crate::clock::Clock;
use crate::config::{Config, WorldConfig};
use crate::membership::Membership;
use crate::net::{Body, Drained, Net, Reply, Request, Snapshot};
use anyhow::Context;
use fleetsim_proto::codec;
use fleetsim_proto::control::{
    ClockMode, ClockStatus, ControlRequest, DespawnReply, DespawnRequest, Event, EventKind,
    RobotInfo, RobotsReply, SpawnReply, Stats,
};
use fleetsim_proto::keys::{glob, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::limits::{echo, echo_ids};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::{Command, DriveKind, ErrorCode, Frame, ProtoError, RobotSpec};
use fleetsim_sim::World;
use std::collections::{BTreeMap, BTreeSet};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// How long a fast-mode tick steps before it looks at the network again.
const FAST_SLICE: Duration = Duration::from_millis(2);
/// Error events (refused puts) published per second at most; the rest are counted.
pub const ERROR_EVENTS_PER_SECOND: u64 = 100;

/// Run a server until `shutdown` completes: [`start`], then [`Started::serve`].
pub async fn run(config: Config, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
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
    let zconf = config.zenoh.to_config()?;
    let session = zenoh::open(zconf)
        .await
        .map_err(|e| anyhow::anyhow!("opening the Zenoh session: {e}"))?;
    let keys = WorldKeys::new(&config.world.name)?;
    let (net, requests) = Net::declare(
        session,
        keys,
        config.world.server.clone(),
        config.world.robot_liveliness,
    )
    .await
    .map_err(|e| anyhow::anyhow!("declaring the server's keys: {e}"))?;
    let mut server = Server::new(config.world.clone(), net)?;
    server.start(config.specs(), &config.zenoh.listen).await?;
    Ok(Started {
        server,
        requests,
        listening: config.zenoh.listen.clone(),
    })
}

impl Started {
    /// The endpoints this server listens on (bound by [`start`]).
    pub fn listening(&self) -> &[String] {
        &self.listening
    }

    /// Serve until `shutdown` completes, then publish a last frame, undeclare every
    /// token and close the session.
    pub async fn serve(self, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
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
struct Counters {
    commands: u64,
    refused: u64,
    errors: BTreeMap<ErrorCode, u64>,
}

/// A once-per-second budget for error events and a summary log line of what went over.
#[derive(Debug)]
struct ErrorLog {
    window: Instant,
    events: u64,
    /// Refused puts by code in this window (logged once per second).
    by_code: BTreeMap<ErrorCode, u64>,
}

impl ErrorLog {
    fn new() -> Self {
        ErrorLog {
            window: Instant::now(),
            events: 0,
            by_code: BTreeMap::new(),
        }
    }

    /// Roll the window; logs a summary of the one that ended.
    fn roll(&mut self, server: &str) {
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
    fn admit(&mut self) -> bool {
        self.events += 1;
        self.events <= ERROR_EVENTS_PER_SECOND
    }
}

#[derive(Debug)]
struct Server {
    cfg: WorldConfig,
    world: World,
    clock: Clock,
    net: Net,
    pool: Option<rayon::ThreadPool>,
    counters: Counters,
    errors: ErrorLog,
    /// How long the last publish tick took the server task (the snapshot).
    publish_cost: Duration,
}

/// A handler's answer: a reply, nothing (the request is not for this server), or a
/// refusal.
type Handled = Result<Option<Vec<u8>>, Refusal>;

impl Server {
    fn new(cfg: WorldConfig, net: Net) -> anyhow::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("fleetsim-step-{i}"))
            .build()
            .context("building the stepping thread pool")?;
        let clock = Clock::new(cfg.clock, cfg.step_hz, cfg.publish_hz, cfg.realtime_factor);
        let world = World::with_seed(cfg.seed);
        Ok(Server {
            cfg,
            world,
            clock,
            net,
            pool: Some(pool),
            counters: Counters::default(),
            errors: ErrorLog::new(),
            publish_cost: Duration::ZERO,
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
        self.net.membership().is_default()
    }

    /// Whether this server answers for robot `id`: it owns it, or nobody does and this
    /// is the default server.
    fn responsible(&self, id: &str) -> bool {
        if self.world.contains(id) {
            return true;
        }
        let m = self.net.membership();
        !m.elsewhere(id) && m.is_default()
    }

    async fn start(&mut self, specs: Vec<RobotSpec>, listen: &[String]) -> anyhow::Result<()> {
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
        let n = specs.len();
        let stamp = self.stamp();
        self.world
            .spawn(specs, self.cfg.command_timeout, stamp)
            .map_err(|e| anyhow::anyhow!("spawning the config's robots: {e}"))?;
        let ids: Vec<String> = self.world.ids().map(String::from).collect();
        if !ids.is_empty() {
            self.net.roster_changed(ids, Vec::new(), None);
        }
        self.banner(n, listen);
        self.publish();
        Ok(())
    }

    fn banner(&self, robots: usize, listen: &[String]) {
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
        mut requests: mpsc::Receiver<Request>,
        shutdown: impl Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        loop {
            let due = self.clock.next_due();
            if due.is_some_and(|t| t <= Instant::now()) {
                self.tick();
            }
            let due = self.clock.next_due();
            let sleep = async move {
                match due {
                    Some(t) => tokio::time::sleep_until(t.into()).await,
                    None => std::future::pending().await,
                }
            };
            // Unbiased: a flood of puts must not starve requests, nor requests puts.
            tokio::select! {
                _ = &mut shutdown => break,
                _ = self.net.pending() => self.drain(),
                req = requests.recv() => match req {
                    Some(r) => self.request(r),
                    None => break,
                },
                _ = sleep => {}
            }
        }
    }

    async fn stop(mut self) {
        let last = self.snapshot();
        tracing::info!(server = %self.cfg.server, "shutting down");
        self.pool = None;
        self.net.close(last).await;
    }

    /// Steps due on the clock, then a publish if one is due.
    fn tick(&mut self) {
        let began = Instant::now();
        loop {
            self.step_once();
            if self.clock.mode != ClockMode::Fast || began.elapsed() >= FAST_SLICE {
                break;
            }
        }
        // While catching up on late steps, skip the publish tick if a snapshot costs
        // more than a step period: the steps come first, the next tick publishes.
        let catching_up = self.clock.behind() && self.publish_cost > self.clock.step_period();
        if self.clock.publish_due() && !catching_up {
            let t0 = Instant::now();
            self.publish();
            self.publish_cost = t0.elapsed();
        }
    }

    fn step_once(&mut self) {
        let t0 = Instant::now();
        let dt = self.clock.dt();
        let world = &mut self.world;
        match &self.pool {
            Some(pool) => pool.install(|| world.step(dt)),
            None => world.step(dt),
        }
        self.clock.stepped(t0, t0.elapsed(), self.world.time());
        self.report_non_finite();
        if self.clock.mode == ClockMode::Lockstep {
            return;
        }
        let stale = self.world.stop_stale(self.stamp());
        if !stale.is_empty() {
            self.event_about(EventKind::Stopped, "command timeout", stale);
        }
    }

    /// Report robots the step's last guard stopped (see [`World::take_non_finite`]).
    fn report_non_finite(&mut self) {
        let ids = self.world.take_non_finite();
        if ids.is_empty() {
            return;
        }
        tracing::error!(robots = %echo_ids(&ids), "stopped: the step would have made their state non-finite");
        self.event_about(
            EventKind::NonFiniteState,
            "a step would have made the state non-finite; undone and stopped",
            ids,
        );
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
        self.report_non_finite();
    }

    /// This tick's frame (and what the publisher puts per robot).
    fn snapshot(&self) -> Snapshot {
        let robots = self.world.states();
        let odometry = if self.cfg.publish_odometry || self.cfg.frame_odometry {
            self.world.odom_states()
        } else {
            Vec::new()
        };
        let frame = Frame {
            server: self.cfg.server.clone(),
            step: self.world.steps(),
            time: self.world.time(),
            robots,
            odometry: if self.cfg.frame_odometry {
                odometry.clone()
            } else {
                Vec::new()
            },
        };
        Snapshot {
            frame,
            frame_bytes: None,
            encoding: self.cfg.frame_encoding,
            states: self.cfg.publish_states,
            odometry: if self.cfg.publish_odometry {
                odometry
            } else {
                Vec::new()
            },
        }
    }

    /// Hand this tick's frame to the publisher.
    fn publish(&mut self) {
        let snap = self.snapshot();
        self.net.publish(snap);
        self.clock.published();
    }

    /// [`Server::publish`], returning the frame as JSON (the lockstep reply); a JSON
    /// world publishes those same bytes.
    fn publish_json(&mut self) -> Vec<u8> {
        let mut snap = self.snapshot();
        let json = codec::encode(&snap.frame);
        if self.cfg.frame_encoding == codec::FrameEncoding::Json {
            snap.frame_bytes = Some(json.clone());
        }
        self.net.publish(snap);
        self.clock.published();
        json
    }

    fn event(&self, ev: Event) {
        self.net.event(codec::encode(&ev));
    }

    fn new_event(&self, kind: EventKind, message: String) -> Event {
        Event {
            server: self.cfg.server.clone(),
            time: self.world.time(),
            kind,
            code: None,
            message,
            robot: None,
            key: None,
            robots: Vec::new(),
        }
    }

    /// An event about some robots: one names its robot, more are counted.
    fn event_about(&self, kind: EventKind, why: &str, robots: Vec<String>) {
        let message = match robots.len() {
            1 => why.to_string(),
            n => format!("{why} ({n} robots)"),
        };
        let mut ev = self.new_event(kind, message);
        if robots.len() == 1 {
            ev.robot = robots.first().cloned();
        }
        ev.robots = robots;
        self.event(ev);
    }

    fn count(&mut self, e: &ProtoError) {
        *self.counters.errors.entry(e.code).or_default() += 1;
    }

    /// A refused put: counted, summarised in the log once a second, and reported on the
    /// events key within [`ERROR_EVENTS_PER_SECOND`].
    fn reject(&mut self, e: ProtoError, robot: Option<String>, key: Option<String>) {
        self.count(&e);
        self.counters.refused += 1;
        self.errors.roll(&self.cfg.server);
        *self.errors.by_code.entry(e.code).or_default() += 1;
        if !self.errors.admit() {
            self.net.events_dropped(1);
            return;
        }
        let mut ev = self.new_event(EventKind::Error, e.message);
        ev.code = Some(e.code);
        ev.robot = robot.map(|r| echo(&r));
        ev.key = key.map(|k| echo(&k));
        self.event(ev);
    }

    /// Apply what the callbacks left: the newest command of each robot, refused puts,
    /// controllers gone.
    fn drain(&mut self) {
        let Drained {
            commands,
            refused,
            refused_uncounted,
            controllers_gone,
        } = self.net.drain();
        let stamp = self.stamp();
        for (id, cmd) in commands {
            if self.world.contains(&id) {
                match self.world.command(&id, &cmd, stamp) {
                    Ok(()) => self.counters.commands += 1,
                    Err(e) => {
                        let key = self.keys().robot(&id, RobotTopic::Cmd);
                        self.reject(e, Some(id), Some(key));
                    }
                }
            } else if self.responsible(&id) {
                let e = fleetsim_sim::world::unknown_robot(&id);
                let key = self.keys().robot(&id, RobotTopic::Cmd);
                self.reject(e, Some(id), Some(key));
            }
        }
        for r in refused {
            let mine = match &r.robot {
                Some(id) => self.responsible(id),
                None => self.is_default(),
            };
            if mine {
                self.reject(r.error, r.robot, Some(r.key));
            }
        }
        if !refused_uncounted.is_empty() && self.is_default() {
            for (code, n) in refused_uncounted {
                *self.counters.errors.entry(code).or_default() += n;
                *self.errors.by_code.entry(code).or_default() += n;
                self.counters.refused += n;
                self.net.events_dropped(n);
            }
        }
        let mut stopped = Vec::new();
        for id in controllers_gone {
            if self.world.stop(&id) {
                stopped.push(id);
            }
        }
        if !stopped.is_empty() {
            self.event_about(
                EventKind::Stopped,
                "controller liveliness token disappeared",
                stopped,
            );
        }
    }

    fn request(&mut self, req: Request) {
        if !req.rechecked && self.names_unknown(&req) {
            self.net.recheck(req);
            return;
        }
        let Request {
            verb,
            addressed,
            body,
            reply,
            ..
        } = req;
        let began = Instant::now();
        let _took = scopeguard(move || {
            tracing::debug!(
                verb = verb.as_str(),
                took_ms = began.elapsed().as_secs_f64() * 1e3,
                "request"
            )
        });
        // Errors about the request itself are answered by the server it was addressed
        // to, or by the default server for a wildcard query, so a client gets one.
        let answers = addressed || self.is_default();
        let result: Handled = match body {
            Err(e) => Err(Refusal::from(e)),
            Ok(Body::Spawn(specs)) => return self.spawn(specs, addressed, reply),
            Ok(Body::Despawn(req)) => return self.despawn(req, addressed, reply),
            Ok(Body::Robots(params)) => self.robots(&params).map(Some).map_err(Refusal::from),
            Ok(Body::Control(req)) => self.control(req),
            Ok(Body::Stats) => Ok(Some(codec::encode(&self.stats()))),
            Ok(Body::Roster) => {
                let ids = self.world.ids().map(String::from).collect();
                Ok(Some(codec::encode(&self.net.roster_reply(ids))))
            }
        };
        self.answer(verb, answers, result, reply);
    }

    /// Whether `req` names a robot that exists nowhere this server knows of, in a world
    /// of several servers: then it is checked again against fresh rosters before it is
    /// refused ([`Net::recheck`]).
    fn names_unknown(&self, req: &Request) -> bool {
        let ids: Vec<&String> = match &req.body {
            Ok(Body::Despawn(d)) => d.ids.iter().collect(),
            Ok(Body::Control(ControlRequest::Step { commands, .. })) => commands.keys().collect(),
            Ok(Body::Control(ControlRequest::ResetOdometry { ids, .. })) => ids.iter().collect(),
            _ => return false,
        };
        let now = Instant::now();
        let m = self.net.membership();
        m.servers().len() > 1
            && ids
                .into_iter()
                .any(|id| self.unknown(&m, id, now) == Some(Refused::Nowhere))
    }

    /// Whether robot `id` is unknown for a request's checks at `now`, and how: a robot
    /// this server removed a moment ago, or one no server has (or had a moment ago).
    fn unknown(&self, m: &Membership, id: &str, now: Instant) -> Option<Refused> {
        if self.world.contains(id) {
            None
        } else if m.was_mine(id, now) {
            Some(Refused::RemovedHere)
        } else if m.exists_elsewhere(id, now) {
            None
        } else {
            Some(Refused::Nowhere)
        }
    }

    fn answer(&mut self, verb: Verb, answers: bool, result: Handled, reply: Reply) {
        match result {
            Ok(Some(bytes)) => reply.send(Ok(bytes)),
            Ok(None) => {}
            Err(Refusal { error: e, owned }) => {
                if answers || owned {
                    self.count(&e);
                    tracing::debug!(verb = verb.as_str(), code = %e.code, "{}", echo(&e.message));
                    reply.send(Err(e));
                }
            }
        }
    }

    fn spawn(&mut self, specs: Vec<RobotSpec>, explicit: bool, reply: Reply) {
        let answers = explicit || self.is_default();
        match self.spawn_mine(specs, explicit) {
            Ok(Some(ids)) if !ids.is_empty() => {
                let bytes = codec::encode(&SpawnReply {
                    server: self.cfg.server.clone(),
                    spawned: ids.clone(),
                });
                self.event_about(EventKind::Spawned, "spawned", ids.clone());
                // The reply goes out after the roster change, so that other servers
                // know the new robots before the client does.
                self.net
                    .roster_changed(ids, Vec::new(), Some((reply, bytes)));
            }
            Ok(Some(_)) => reply.send(Ok(codec::encode(&SpawnReply {
                server: self.cfg.server.clone(),
                spawned: Vec::new(),
            }))),
            Ok(None) => {}
            Err(e) => self.answer(Verb::Spawn, answers, Err(e), reply),
        }
    }

    /// `Ok(None)`: nothing in the request for this server; `Ok(Some(ids))`: spawned.
    fn spawn_mine(
        &mut self,
        specs: Vec<RobotSpec>,
        explicit: bool,
    ) -> Result<Option<Vec<String>>, Refusal> {
        let takes_unassigned = explicit || self.is_default();
        if specs.is_empty() && takes_unassigned {
            return Ok(Some(Vec::new()));
        }
        let mut mine = Vec::new();
        {
            let m = self.net.membership();
            for s in specs {
                match s.server.as_deref() {
                    Some(srv) if srv == self.cfg.server => mine.push(s),
                    None if takes_unassigned => mine.push(s),
                    None => {}
                    // Another server's robot: its server answers for it, unless it does
                    // not exist or the request was addressed to this server.
                    Some(srv) if explicit || !m.servers().contains(srv) => {
                        return Err(Refusal::from(ProtoError::new(
                            ErrorCode::UnknownServer,
                            format!(
                                "robot {:?} names server {:?}, which is not serving world {:?} here (servers: {})",
                                s.id,
                                echo(srv),
                                self.cfg.name,
                                echo_ids(&m.servers().iter().collect::<Vec<_>>())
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
            if let Some(dup) = mine.iter().find(|s| m.elsewhere(&s.id)) {
                return Err(Refusal::owned(ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!(
                        "a robot with id {:?} already exists on another server",
                        dup.id
                    ),
                )));
            }
        }
        let stamp = self.stamp();
        let handles = self
            .world
            .spawn(mine, self.cfg.command_timeout, stamp)
            .map_err(Refusal::owned)?;
        Ok(Some(
            handles
                .iter()
                .filter_map(|h| self.world.id(*h).map(String::from))
                .collect(),
        ))
    }

    fn despawn(&mut self, req: DespawnRequest, explicit: bool, reply: Reply) {
        let answers = explicit || self.is_default();
        let result = self.despawn_mine(req, answers);
        match result {
            Ok(Some(mine)) if !mine.is_empty() => {
                let bytes = codec::encode(&DespawnReply {
                    server: self.cfg.server.clone(),
                    despawned: mine.clone(),
                });
                self.event_about(EventKind::Despawned, "despawned", mine.clone());
                self.net
                    .roster_changed(Vec::new(), mine, Some((reply, bytes)));
            }
            Ok(Some(_)) => {
                let bytes = codec::encode(&DespawnReply {
                    server: self.cfg.server.clone(),
                    despawned: Vec::new(),
                });
                reply.send(Ok(bytes));
            }
            Ok(None) => {}
            Err(e) => self.answer(Verb::Despawn, answers, Err(e), reply),
        }
    }

    /// `Ok(None)`: nothing for this server; `Ok(Some(ids))`: removed (empty: an empty
    /// request, answered by the server that answers for the request).
    fn despawn_mine(
        &mut self,
        req: DespawnRequest,
        answers: bool,
    ) -> Result<Option<Vec<String>>, Refusal> {
        if req.ids.is_empty() {
            return Ok(answers.then(Vec::new));
        }
        self.check_known(&req.ids)?;
        let mine: Vec<String> = req
            .ids
            .into_iter()
            .filter(|id| self.world.contains(id))
            .collect();
        if mine.is_empty() {
            return Ok(None);
        }
        let now = Instant::now();
        for id in &mine {
            self.world.despawn(id);
            self.net.membership().removed_here(id, now);
        }
        Ok(Some(mine))
    }

    /// Every id must exist on some server of the world (or have left it a moment ago,
    /// see [`crate::membership`]); else the whole request fails on every server alike.
    /// The refusal is this server's own (always answered) if it removed one of the
    /// unknown robots itself a moment ago.
    fn check_known<'a, I>(&self, ids: I) -> Result<(), Refusal>
    where
        I: IntoIterator<Item = &'a String>,
    {
        let now = Instant::now();
        let m = self.net.membership();
        let mut owned = false;
        let unknown: Vec<&String> = ids
            .into_iter()
            .filter(|id| match self.unknown(&m, id, now) {
                Some(how) => {
                    owned |= how == Refused::RemovedHere;
                    true
                }
                None => false,
            })
            .collect();
        if unknown.is_empty() {
            return Ok(());
        }
        let error = ProtoError::new(
            ErrorCode::UnknownRobot,
            format!(
                "no robot {} in world {:?}",
                echo_ids(&unknown),
                self.cfg.name
            ),
        );
        Err(Refusal { error, owned })
    }

    fn robots(&self, params: &[(String, String)]) -> Result<Vec<u8>, ProtoError> {
        let filter = Filter::parse(params.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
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
        let mut inbound = self.net.inbound();
        inbound.commands_refused = self.counters.refused;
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
            inbound,
            frames_published: self.net.frames_published(),
            errors: self.counters.errors.clone(),
            errors_total: self.counters.errors.values().sum(),
        }
    }

    fn control(&mut self, req: ControlRequest) -> Handled {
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
                self.publish();
            }
            ControlRequest::SetRate {
                step_hz,
                publish_hz,
                realtime_factor,
            } => {
                // Decoding checked the ranges (fleetsim_proto::limits); check again here
                // so that no other path can set a rate outside them.
                fleetsim_proto::limits::check_rates(step_hz, publish_hz, realtime_factor)?;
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
                return self.lockstep(steps, commands).map(Some);
            }
            ControlRequest::ResetOdometry { ids, pose } => {
                // Robots of other servers (a wildcard request) are theirs to reset.
                let named = !ids.is_empty();
                let mine: Vec<String> = {
                    let m = self.net.membership();
                    ids.into_iter()
                        .filter(|id| self.world.contains(id) || !m.elsewhere(id))
                        .collect()
                };
                let reset = if named && mine.is_empty() {
                    Vec::new()
                } else {
                    self.world.reset_odometry(&mine, pose)?
                };
                self.publish();
                return Ok(Some(codec::encode(&OdometryReset {
                    server: self.cfg.server.clone(),
                    reset,
                })));
            }
        }
        Ok(Some(codec::encode(&self.status())))
    }

    /// Apply `commands` (all or none), take `steps` steps, publish and return the frame.
    fn lockstep(
        &mut self,
        steps: u32,
        commands: BTreeMap<String, Command>,
    ) -> Result<Vec<u8>, Refusal> {
        if self.clock.mode != ClockMode::Lockstep {
            return Err(Refusal::from(ProtoError::new(
                ErrorCode::WrongMode,
                format!(
                    "`step` needs the lockstep clock; this server runs {} (send {{\"op\":\"set_mode\",\"mode\":\"lockstep\"}} first)",
                    self.clock.mode.as_str()
                ),
            )));
        }
        self.check_known(commands.keys())?;
        let stamp = self.stamp();
        let applied = self.world.command_batch(commands.iter(), stamp)?;
        self.counters.commands += applied as u64;
        self.step_lockstep(steps);
        Ok(self.publish_json())
    }
}

/// Run `f` when the returned value is dropped.
fn scopeguard(f: impl FnOnce()) -> impl Drop {
    struct Guard<F: FnOnce()>(Option<F>);
    impl<F: FnOnce()> Drop for Guard<F> {
        fn drop(&mut self) {
            if let Some(f) = self.0.take() {
                f();
            }
        }
    }
    Guard(Some(f))
}

/// Why a named robot is unknown ([`Server::unknown`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refused {
    /// This server removed it a moment ago: it answers for it.
    RemovedHere,
    /// No server has it, nor had it a moment ago.
    Nowhere,
}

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
                            ProtoError::new(
                                ErrorCode::Schema,
                                format!("unknown drive type {:?}", echo(d)),
                            )
                        })?);
                    }
                }
                // Zenoh's own parameters start with an underscore.
                k if k.starts_with('_') => {}
                k => {
                    return Err(ProtoError::new(
                        ErrorCode::UnknownField,
                        format!(
                            "unknown selector parameter {:?} (use `id` and `drive`)",
                            echo(k)
                        ),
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
