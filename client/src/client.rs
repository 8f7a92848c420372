//! [`Client`] (the Zenoh session) and [`World`] (one world's requests and streams).

use crate::robot::Robot;
use crate::subscription::Subscription;
use crate::ClientError;
use fleetsim_proto::codec::{self, Validate};
use fleetsim_proto::control::{
    ClockMode, ClockStatus, ControlRequest, DespawnReply, DespawnRequest, Event, RobotInfo,
    RobotsReply, SpawnReply, Stats,
};
use fleetsim_proto::keys::{Key, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::{Command, Frame, OdomState, Pose, ProtoError, RobotSpec, RobotState};
use fleetsim_zenoh_args::ZenohSettings;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::time::Duration;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Session;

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

    /// Query `<verb>/<server>` (`server` may be `*`) and decode every reply. A server's
    /// error reply becomes [`ClientError::Server`].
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
        let mut get = self
            .session
            .get(selector)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(self.timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = get.await?;
        let mut out = Vec::new();
        let mut error = None;
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => out.push(crate::subscription::decode(sample)?),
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
        let req = ControlRequest::Step { steps, commands };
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

    /// Every robot's state (`robot/*/state`), from every server.
    pub async fn states(&self) -> Result<Subscription<RobotState>, ClientError> {
        self.subscribe(self.keys.all_robots(RobotTopic::State))
            .await
    }

    /// The states of the robots whose ids match a Zenoh key chunk pattern (e.g. `car-*`).
    pub async fn states_of(&self, pattern: &str) -> Result<Subscription<RobotState>, ClientError> {
        self.subscribe(self.keys.robot(pattern, RobotTopic::State))
            .await
    }

    /// The odometry of the robots whose ids match a key chunk pattern (`*`: all), from
    /// `robot/<id>/odom`.
    pub async fn odometry_of(&self, pattern: &str) -> Result<Subscription<OdomState>, ClientError> {
        self.subscribe(self.keys.robot(pattern, RobotTopic::Odom))
            .await
    }

    /// Every server's frames (`frame/*`).
    pub async fn frames(&self) -> Result<Subscription<Frame>, ClientError> {
        self.subscribe(self.keys.frame("*")).await
    }

    /// Every server's events (`events/*`): rejected puts, spawns, despawns, stops.
    pub async fn events(&self) -> Result<Subscription<Event>, ClientError> {
        self.subscribe(self.keys.events("*")).await
    }
}
