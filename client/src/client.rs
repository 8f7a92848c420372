//! [`Client`] (the Zenoh session) and [`World`] (one world's requests and streams).

use crate::robot::Robot;
use crate::subscription::Subscription;
use crate::ClientError;
use fleetsim_proto::codec::{self, Validate};
use fleetsim_proto::control::{
    ClockMode, ClockStatus, ControlRequest, DespawnReply, DespawnRequest, Event, RobotInfo,
    RobotsReply, SpawnReply, Stats,
};
use fleetsim_proto::keys::{key_chunk, Key, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::sensor::LaserScan;
use fleetsim_proto::{Command, Frame, OdomState, Pose, ProtoError, RobotSpec, RobotState};
use fleetsim_zenoh_args::ZenohSettings;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::time::Duration;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Session;

/// How many times a query that got no reply at all, or the token list that does not name
/// a replying server, is asked again (see `World::query`).
const QUERY_RETRIES: u32 = 4;

/// How long a request waits for replies unless told otherwise.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(5);

/// A Zenoh session to fleetsim servers.
#[derive(Debug, Clone)]
pub struct Client {
    session: Session,
    timeout: Duration,
}

impl Client {
    /// Open a session with these settings (see [`ZenohSettings::client_default`]: peer,
    /// connecting to `tcp/127.0.0.1:7447`, multicast scouting off).
    pub async fn connect(settings: ZenohSettings) -> Result<Client, ClientError> {
        let session = zenoh::open(settings.to_config()?).await?;
        Ok(Client {
            session,
            timeout: DEFAULT_TIMEOUT,
        })
    }

    /// Use an already open session.
    pub fn from_session(session: Session) -> Client {
        Client {
            session,
            timeout: DEFAULT_TIMEOUT,
        }
    }

    /// Change how long requests wait for replies.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Open world `name` (no network traffic yet).
    pub fn world(&self, name: &str) -> Result<World, ClientError> {
        Ok(World {
            session: self.session.clone(),
            keys: WorldKeys::new(name).map_err(ClientError::Invalid)?,
            timeout: self.timeout,
        })
    }

    pub async fn close(self) -> Result<(), ClientError> {
        self.session.close().await?;
        Ok(())
    }
}

/// One world, served by one or more servers.
#[derive(Debug, Clone)]
pub struct World {
    pub(crate) session: Session,
    pub(crate) keys: WorldKeys,
    pub(crate) timeout: Duration,
}

impl World {
    /// The same world with another reply timeout.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    pub fn keys(&self) -> &WorldKeys {
        &self.keys
    }

    /// The Zenoh session, for raw puts and queries.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Wait until at least `n` servers of this world are alive; returns their ids.
    pub async fn wait_for_servers(
        &self,
        n: usize,
        timeout: Duration,
    ) -> Result<Vec<String>, ClientError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let servers = self.servers().await?;
            if servers.len() >= n {
                return Ok(servers);
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(ClientError::NoReply {
                    key: self.keys.server("*"),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// The ids of the servers alive in this world now (liveliness).
    pub async fn servers(&self) -> Result<Vec<String>, ClientError> {
        let replies = self
            .session
            .liveliness()
            .get(self.keys.server("*"))
            .timeout(self.timeout)
            .await?;
        let mut out = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                if let Some(Key::Server { server }) = self.keys.parse(sample.key_expr().as_str()) {
                    out.push(server.to_string());
                }
            }
        }
        out.sort();
        out.dedup();
        Ok(out)
    }

    /// This session's tag: the last chunk of the controller tokens it declares, and the
    /// attachment of every command it puts (PROTOCOL.md, `robot/<id>/controller`).
    pub fn tag(&self) -> String {
        self.session.zid().to_string()
    }

    /// One query, its replies collected until it ends (at the latest after `timeout`).
    async fn ask(
        &self,
        selector: &str,
        payload: Option<Vec<u8>>,
        timeout: Duration,
    ) -> Result<Vec<zenoh::query::Reply>, ClientError> {
        let mut get = self
            .session
            .get(selector)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = get.await?;
        let mut v = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            v.push(reply);
        }
        Ok(v)
    }

    /// Query `<verb>/<server>` (`server` may be `*`) and decode every reply. A server's
    /// error reply becomes [`ClientError::Server`]. Replies from a key whose server has
    /// no `server/<id>` token are not a server's and are ignored (the token list is
    /// fetched once the query is over).
    async fn query<T: DeserializeOwned + Validate>(
        &self,
        verb: Verb,
        server: &str,
        selector_params: &str,
        payload: Option<Vec<u8>>,
    ) -> Result<Vec<T>, ClientError> {
        let key = self.keys.query(verb, server);
        let selector = if selector_params.is_empty() {
            key.clone()
        } else {
            format!("{key}?{selector_params}")
        };
        // The token list is asked for after the query, not alongside it: a liveliness
        // get running concurrently with a query in the same client-mode session made
        // Zenoh 1.10 end the query at once, routed nowhere (seen over TLS, a few
        // queries in a hundred; `every_request_over_tls_is_answered`). Asked one after
        // the other it still happened, rarely (once in a CI run of the security tests):
        // a query that got no reply at all is asked again, at most [`QUERY_RETRIES`]
        // times, 5, 10, 20 and 40 ms apart, within the timeout. A server that acts on a
        // request answers it (PROTOCOL.md §2), so a query nobody answered did nothing
        // and asking again repeats nothing.
        let deadline = tokio::time::Instant::now() + self.timeout;
        let mut pause = Duration::from_millis(5);
        let mut tries = 0;
        let received = loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let received = self.ask(&selector, payload.clone(), left).await?;
            tries += 1;
            if !received.is_empty()
                || tries > QUERY_RETRIES
                || tokio::time::Instant::now() + pause >= deadline
            {
                break received;
            }
            tokio::time::sleep(pause).await;
            pause *= 2;
        };
        let mut servers = self.servers().await?;
        let replier = |reply: &zenoh::query::Reply| match reply.result() {
            Ok(sample) => match self.keys.parse(sample.key_expr().as_str()) {
                Some(Key::Query { server, .. }) => Some(server.to_string()),
                _ => None,
            },
            Err(_) => None,
        };
        // A liveliness answer can miss a token now and then: ask again (up to
        // [`QUERY_RETRIES`] times, 5 ms and more apart) before a reply is taken for a
        // stranger's. The query itself is not repeated: a server answered it.
        let mut pause = Duration::from_millis(5);
        for _ in 0..QUERY_RETRIES {
            let strangers = received
                .iter()
                .filter_map(replier)
                .any(|s| !servers.contains(&s));
            if !strangers {
                break;
            }
            tokio::time::sleep(pause).await;
            pause *= 2;
            servers = self.servers().await?;
        }
        let mut out = Vec::new();
        let mut error = None;
        tracing::trace!(replies = received.len(), ?servers, "query answered");
        for reply in received {
            match reply.result() {
                Ok(sample) => {
                    let key = sample.key_expr().as_str();
                    match self.keys.parse(key) {
                        Some(Key::Query { server, .. }) if servers.iter().any(|s| s == server) => {
                            out.push(crate::subscription::decode(sample)?)
                        }
                        _ => tracing::debug!(key, ?servers, "ignored a reply from no known server"),
                    }
                }
                Err(err) => {
                    // A server's error is a JSON `ProtoError`; anything else is Zenoh's
                    // own (e.g. "Timeout") and means no answer.
                    if let Ok(e) = codec::decode::<ProtoError>(&err.payload().to_bytes()) {
                        error.get_or_insert(e);
                    }
                }
            }
        }
        if let Some(e) = error {
            return Err(ClientError::Server(e));
        }
        if out.is_empty() {
            return Err(ClientError::NoReply {
                key,
                timeout_s: self.timeout.as_secs_f64(),
            });
        }
        Ok(out)
    }

    /// Spawn robots; each goes to the server its spec names, or the world's default
    /// server. Returns the spawned ids.
    pub async fn spawn(&self, specs: &[RobotSpec]) -> Result<Vec<String>, ClientError> {
        self.spawn_on("*", specs).await
    }

    /// Spawn robots on server `server`.
    pub async fn spawn_on(
        &self,
        server: &str,
        specs: &[RobotSpec],
    ) -> Result<Vec<String>, ClientError> {
        let replies: Vec<SpawnReply> = self
            .query(Verb::Spawn, server, "", Some(codec::encode(&specs)))
            .await?;
        Ok(replies.into_iter().flat_map(|r| r.spawned).collect())
    }

    /// Despawn robots by id; returns the ids removed.
    pub async fn despawn(&self, ids: &[&str]) -> Result<Vec<String>, ClientError> {
        let req = DespawnRequest {
            ids: ids.iter().map(|s| s.to_string()).collect(),
        };
        let replies: Vec<DespawnReply> = self
            .query(Verb::Despawn, "*", "", Some(codec::encode(&req)))
            .await?;
        Ok(replies.into_iter().flat_map(|r| r.despawned).collect())
    }

    /// Every robot (spec and state) of every server, filtered by a selector such as
    /// `id=car-*` or `drive=ackermann` (empty: all), sorted by id.
    pub async fn robots(&self, filter: &str) -> Result<Vec<RobotInfo>, ClientError> {
        let replies: Vec<RobotsReply> = self.query(Verb::Robots, "*", filter, None).await?;
        let mut all: Vec<RobotInfo> = replies.into_iter().flat_map(|r| r.robots).collect();
        all.sort_by(|a, b| a.spec.id.cmp(&b.spec.id));
        Ok(all)
    }

    /// Send a control request to every server; one status per server.
    pub async fn control(&self, req: &ControlRequest) -> Result<Vec<ClockStatus>, ClientError> {
        self.query(Verb::Control, "*", "", Some(codec::encode(req)))
            .await
    }

    pub async fn pause(&self) -> Result<Vec<ClockStatus>, ClientError> {
        self.control(&ControlRequest::Pause {}).await
    }

    pub async fn resume(&self) -> Result<Vec<ClockStatus>, ClientError> {
        self.control(&ControlRequest::Resume {}).await
    }

    pub async fn reset(&self) -> Result<Vec<ClockStatus>, ClientError> {
        self.control(&ControlRequest::Reset {}).await
    }

    pub async fn set_mode(&self, mode: ClockMode) -> Result<Vec<ClockStatus>, ClientError> {
        self.control(&ControlRequest::SetMode { mode }).await
    }

    /// Lockstep: apply `commands` (robot id → command), take `steps` steps on every
    /// server, and return the resulting frames (one per server), in one round trip.
    pub async fn step(
        &self,
        steps: u32,
        commands: BTreeMap<String, Command>,
    ) -> Result<Vec<Frame>, ClientError> {
        self.step_scans(steps, commands, &[]).await
    }

    /// As [`World::step`], each frame also carrying the latest scans of the robots
    /// `scans` names (ids, or patterns with `*`) that its server hosts: a control or RL
    /// loop's observations in the same round trip.
    pub async fn step_scans(
        &self,
        steps: u32,
        commands: BTreeMap<String, Command>,
        scans: &[&str],
    ) -> Result<Vec<Frame>, ClientError> {
        let req = ControlRequest::Step {
            steps,
            commands,
            scans: scans.iter().map(|s| s.to_string()).collect(),
        };
        self.query(Verb::Control, "*", "", Some(codec::encode(&req)))
            .await
    }

    /// As [`World::step`], with the frames merged into one list of states sorted by id.
    pub async fn step_states(
        &self,
        steps: u32,
        commands: BTreeMap<String, Command>,
    ) -> Result<Vec<RobotState>, ClientError> {
        let mut states: Vec<RobotState> = self
            .step(steps, commands)
            .await?
            .into_iter()
            .flat_map(|f| f.robots)
            .collect();
        states.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(states)
    }

    /// Set the odometry estimate of `ids` (empty: every robot with odometry) to `pose`
    /// (`None`: each robot's ground truth), on every server. Returns the ids reset.
    pub async fn reset_odometry(
        &self,
        ids: &[&str],
        pose: Option<Pose>,
    ) -> Result<Vec<String>, ClientError> {
        let req = ControlRequest::ResetOdometry {
            ids: ids.iter().map(|s| s.to_string()).collect(),
            pose,
        };
        let replies: Vec<OdometryReset> = self
            .query(Verb::Control, "*", "", Some(codec::encode(&req)))
            .await?;
        let mut out: Vec<String> = replies.into_iter().flat_map(|r| r.reset).collect();
        out.sort();
        Ok(out)
    }

    /// Stats of every server.
    pub async fn stats(&self) -> Result<Vec<Stats>, ClientError> {
        self.query(Verb::Stats, "*", "", None).await
    }

    /// Every server's static geometry (`map/*`).
    pub async fn map(&self) -> Result<Vec<fleetsim_proto::control::MapReply>, ClientError> {
        self.query(Verb::Map, "*", "", None).await
    }

    /// A handle on robot `id` (no network traffic yet).
    pub fn robot(&self, id: &str) -> Result<Robot, ClientError> {
        Robot::new(self.clone(), id)
    }

    async fn subscribe<T: DeserializeOwned + Validate>(
        &self,
        key: String,
    ) -> Result<Subscription<T>, ClientError> {
        Ok(Subscription::new(
            self.session.declare_subscriber(key).await?,
        ))
    }

    /// A subscription to a per-server key (`frame/*`, `events/*`) that passes only
    /// messages of servers with a live `server/<id>` token.
    async fn subscribe_servers<T: DeserializeOwned + Validate>(
        &self,
        key: String,
    ) -> Result<Subscription<T>, ClientError> {
        use zenoh::handlers::IntoHandler as _;
        let live = crate::subscription::LiveServers::declare(self).await?;
        let admit = live.admit();
        // Checked as a message arrives, not as it is read: a server's last frame, sent
        // just before its token goes, still passes.
        let (deliver, handler) = zenoh::handlers::FifoChannel::default().into_handler();
        let filter = move |sample: zenoh::sample::Sample| {
            if admit.admits(sample.key_expr().as_str()) {
                deliver.call(sample);
            } else {
                tracing::debug!(key = %sample.key_expr(), "ignored a message from no live server");
            }
        };
        let sub = self
            .session
            .declare_subscriber(key)
            .with((filter, handler))
            .await?;
        Ok(Subscription::new(sub).filtered_by(live))
    }

    /// Every robot's state (`robot/*/state`), from every server.
    pub async fn states(&self) -> Result<Subscription<RobotState>, ClientError> {
        self.subscribe(self.keys.all_robots(RobotTopic::State))
            .await
    }

    /// The states of the robots whose ids match `pattern` (`*` for any run of
    /// characters: `car-*`, `*`).
    pub async fn states_of(&self, pattern: &str) -> Result<Subscription<RobotState>, ClientError> {
        self.subscribe(self.keys.robot(&key_chunk(pattern), RobotTopic::State))
            .await
    }

    /// The odometry of the robots whose ids match `pattern` (`*`: all), from
    /// `robot/<id>/odom`.
    pub async fn odometry_of(&self, pattern: &str) -> Result<Subscription<OdomState>, ClientError> {
        self.subscribe(self.keys.robot(&key_chunk(pattern), RobotTopic::Odom))
            .await
    }

    /// The scans of the sensors matching `sensor` on the robots matching `robot`
    /// (patterns, `*` for any run of characters), from `robot/<id>/scan/<sensor>`; JSON
    /// or binary, as the world publishes them.
    pub async fn scans_of(
        &self,
        robot: &str,
        sensor: &str,
    ) -> Result<Subscription<LaserScan>, ClientError> {
        self.subscribe(self.keys.scan(&key_chunk(robot), &key_chunk(sensor)))
            .await
    }

    /// Every server's frames (`frame/*`), from servers with a live `server/<id>` token
    /// only (frames that arrive before the token list are dropped).
    pub async fn frames(&self) -> Result<Subscription<Frame>, ClientError> {
        self.subscribe_servers(self.keys.frame("*")).await
    }

    /// Every server's events (`events/*`): rejected puts, spawns, despawns, stops; from
    /// servers with a live `server/<id>` token only.
    pub async fn events(&self) -> Result<Subscription<Event>, ClientError> {
        self.subscribe_servers(self.keys.events("*")).await
    }
}
