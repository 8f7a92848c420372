//! The only Zenoh code of the server. It declares one server's subscribers, queryables
//! and tokens, and stands between the network and the server task so that the step
//! loop never waits on the network:
//!
//! - commands land in a bounded *latest per robot* table, decoded in Zenoh's callback;
//! - queries pass a bounded queue and a decoder task, and reach the server task as typed
//!   [`Request`]s with a [`Reply`] handle that replies from a task of its own;
//! - frames, states and events go out from a publisher task, the newest publish tick
//!   superseding one not yet sent; roster changes (never dropped) from a task of their
//!   own;
//! - liveliness and rosters update the shared [`Membership`] in their callbacks.
//!
//! Every queue is bounded and every drop counted ([`InboundStats`]); PROTOCOL.md §9
//! documents the limits.

use crate::membership::{Applied, Membership};
use crate::ros2_net::{Ros, RosChange};
use anyhow::Context as _;
use fleetsim_proto::codec::{self, FrameEncoding, JSON_ENCODING};
use fleetsim_proto::control::{
    ControlRequest, DespawnRequest, InboundStats, RobotsReply, RosterDelta, RosterReply,
};
use fleetsim_proto::keys::{Key, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::limits;
use fleetsim_proto::sensor::LaserScan;
use fleetsim_proto::{Command, ErrorCode, Frame, OdomState, Pose, ProtoError, RobotSpec};
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, Notify, Semaphore};
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// Robots with a command waiting to be applied, at most (further robots' commands are
/// dropped and counted until the server task takes the table).
pub const PENDING_ROBOTS: usize = 262_144;
/// Refused puts kept for error events between two drains (the rest are only counted).
pub const REFUSED_KEPT: usize = 256;
/// Superseded commands kept between two drains, to be checked against their robots
/// (the rest are only counted as superseded).
pub const SUPERSEDED_CHECKED: usize = 4096;
/// Queries waiting for the decoder, at most (further ones are dropped unanswered).
pub const QUERY_QUEUE: usize = 256;
/// Decoded requests waiting for the server task.
pub const REQUEST_QUEUE: usize = 16;
/// Replies in flight to clients at once (further ones are dropped).
pub const REPLIES_IN_FLIGHT: usize = 256;
/// Scans waiting for the publisher (the oldest are dropped past this).
pub const SCANS_QUEUED: usize = 4096;
/// Events waiting for the publisher (further ones are dropped).
pub const EVENT_QUEUE: usize = 1024;
/// How long a reply, a blocking put or the session's close may take.
pub const NETWORK_TIMEOUT: Duration = Duration::from_secs(2);
/// Payloads larger than this are decoded on a blocking thread, not on the runtime's.
const BIG_PAYLOAD: usize = 64 * 1024;
/// Per-robot puts between two looks at whether a newer publish tick is waiting.
const STATES_BETWEEN_LOOKS: usize = 64;

/// Lock a mutex whose data stays consistent even if a holder panicked.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Counts kept by the network side (the server task adds its own).
#[derive(Debug, Default)]
struct Counts {
    commands_received: AtomicU64,
    commands_superseded: AtomicU64,
    commands_dropped: AtomicU64,
    queries_dropped: AtomicU64,
    replies_dropped: AtomicU64,
    events_dropped: AtomicU64,
    frames_published: AtomicU64,
    frames_skipped: AtomicU64,
    states_skipped: AtomicU64,
    scans_published: AtomicU64,
    scans_dropped: AtomicU64,
    ros2_published: AtomicU64,
    ros2_dropped: AtomicU64,
    batches_received: AtomicU64,
}

fn add(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

/// A put the network side refused (bad key, too large, undecodable).
#[derive(Debug)]
pub struct Refused {
    pub robot: Option<String>,
    pub key: String,
    pub error: ProtoError,
}

/// What the callbacks leave for the server task.
#[derive(Debug, Default)]
struct Pending {
    /// The newest valid command per robot.
    commands: HashMap<String, Command>,
    /// Commands replaced by a newer one for the same robot, in arrival order: the
    /// server task checks them (without applying them), so that a bad one is still
    /// reported. At most [`SUPERSEDED_CHECKED`].
    superseded: Vec<(String, Command)>,
    refused: Vec<Refused>,
    /// Refused puts beyond [`REFUSED_KEPT`], by code.
    refused_uncounted: HashMap<ErrorCode, u64>,
    /// Robots whose controller token disappeared.
    controllers_gone: Vec<String>,
    /// The tags of each robot's live `robot/<id>/controller/<tag>` tokens: while a robot
    /// has one, only puts whose attachment is one of them pass (the safety interlock).
    controllers: HashMap<String, Controllers>,
}

/// Everything the server task takes from the callbacks at once.
#[derive(Debug, Default)]
pub struct Drained {
    pub commands: Vec<(String, Command)>,
    /// Commands replaced before they were applied, to check, in arrival order.
    pub superseded: Vec<(String, Command)>,
    pub refused: Vec<Refused>,
    pub refused_uncounted: HashMap<ErrorCode, u64>,
    pub controllers_gone: Vec<String>,
}

/// The other servers' robots as their latest frames show them, and the specs fetched for
/// them (their footprints): moving obstacles for contact, one publish period late.
#[derive(Debug, Default)]
struct Foreign {
    /// Whether this server's world needs the other servers' robots (it checks contact,
    /// or has sensors that see them): their frames are decoded only then
    /// ([`Net::set_foreign_wanted`]).
    wanted: bool,
    /// Bumped by every frame and spec that arrives (and every server that leaves).
    version: u64,
    /// Server → its latest frame's robots (id and pose).
    frames: HashMap<String, Vec<(String, Pose)>>,
    /// Robot id → its spec, from the owner's `robots` reply.
    specs: HashMap<String, RobotSpec>,
    /// When each server's robots were last asked for.
    asked: HashMap<String, Instant>,
}

/// Another server's robot: its id, its pose in that server's latest frame, its spec once
/// fetched.
pub type ForeignRobot = (String, Pose, Option<RobotSpec>);

/// State shared by the callbacks and the server task.
#[derive(Debug)]
struct Shared {
    foreign: Mutex<Foreign>,
    pending: Mutex<Pending>,
    wake: Notify,
    membership: Mutex<Membership>,
    counts: Counts,
}

impl Shared {
    fn command(&self, id: &str, key: &str, payload: &[u8], attachment: Option<&[u8]>) {
        let decoded = if payload.len() > limits::COMMAND_BYTES {
            Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!(
                    "a command of {} bytes; at most {} bytes",
                    payload.len(),
                    limits::COMMAND_BYTES
                ),
            ))
        } else {
            codec::decode::<Command>(payload)
        };
        self.accept(id, key, decoded, attachment);
    }

    /// A decoded command (or why it is refused) for robot `id`, through the controller
    /// interlock into the latest-per-robot table: native puts and ROS 2 `cmd_vel` alike.
    fn accept(
        &self,
        id: &str,
        key: &str,
        decoded: Result<Command, ProtoError>,
        attachment: Option<&[u8]>,
    ) {
        let mut p = lock(&self.pending);
        self.accept_locked(&mut p, id, &|| key.to_string(), decoded, attachment);
        drop(p);
        self.wake.notify_one();
    }

    /// `key`: the key to name in a refusal (made only then).
    fn accept_locked(
        &self,
        p: &mut Pending,
        id: &str,
        key: &dyn Fn() -> String,
        decoded: Result<Command, ProtoError>,
        attachment: Option<&[u8]>,
    ) {
        let decoded = decoded.and_then(|cmd| match p.controllers.get(id) {
            Some(c)
                if !attachment.is_some_and(|a| c.tags.iter().any(|(t, _)| t.as_bytes() == a)) =>
            {
                let tags: Vec<&str> = c.tags.iter().map(|(t, _)| t.as_str()).collect();
                Err(ProtoError::new(
                    ErrorCode::NotController,
                    format!(
                        "robot {id:?} is controlled by another session (token {:?}{}); \
                         a put must carry its controller's tag as attachment",
                        limits::echo(&tags.join(",")),
                        if c.more > 0 {
                            format!(" and {} more", c.more)
                        } else {
                            String::new()
                        }
                    ),
                ))
            }
            _ => Ok(cmd),
        });
        match decoded {
            Ok(cmd) => {
                add(&self.counts.commands_received, 1);
                if let Some(old) = p.commands.get_mut(id) {
                    let replaced = std::mem::replace(old, cmd);
                    if p.superseded.len() < SUPERSEDED_CHECKED {
                        p.superseded.push((id.to_string(), replaced));
                    }
                    add(&self.counts.commands_superseded, 1);
                } else if p.commands.len() < PENDING_ROBOTS {
                    p.commands.insert(id.to_string(), cmd);
                } else {
                    add(&self.counts.commands_dropped, 1);
                }
            }
            Err(error) => {
                Self::refuse(p, Some(id.to_string()), &key(), error);
            }
        }
    }

    /// A `cmd_batch` put: every command through [`Shared::accept`]'s interlock and
    /// table, under one lock; a batch that does not decode is refused whole.
    fn batch(&self, keys: &WorldKeys, key: &str, payload: &[u8], attachment: Option<&[u8]>) {
        let decoded = if payload.len() > limits::BATCH_BYTES {
            Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!(
                    "a batch of {} bytes; at most {} bytes",
                    payload.len(),
                    limits::BATCH_BYTES
                ),
            ))
        } else {
            fleetsim_proto::batch::decode(payload)
        };
        let commands = match decoded {
            Ok(c) => c,
            Err(error) => {
                Self::refuse(&mut lock(&self.pending), None, key, error);
                self.wake.notify_one();
                return;
            }
        };
        add(&self.counts.batches_received, 1);
        let mut p = lock(&self.pending);
        for (id, cmd) in commands {
            // A command its robot's interlock refuses is that robot's, as a refused put
            // on `robot/<id>/cmd` is.
            let robot_key = || keys.robot(&id, RobotTopic::Cmd);
            self.accept_locked(&mut p, &id, &robot_key, Ok(cmd), attachment);
        }
        drop(p);
        self.wake.notify_one();
    }

    fn refuse(p: &mut Pending, robot: Option<String>, key: &str, error: ProtoError) {
        if p.refused.len() < REFUSED_KEPT {
            p.refused.push(Refused {
                robot,
                key: limits::echo(key),
                error,
            });
        } else {
            *p.refused_uncounted.entry(error.code).or_default() += 1;
        }
    }
}

/// A decoded request's body.
#[derive(Debug)]
pub enum Body {
    Spawn(Vec<RobotSpec>),
    Despawn(DespawnRequest),
    Control(ControlRequest),
    /// A binary lockstep step (`FSQ1`): its step count and commands.
    Step(u32, fleetsim_proto::batch::Commands),
    /// The selector's parameters.
    Robots(Vec<(String, String)>),
    Stats,
    Roster,
    Map,
}

/// A query for the server task: its verb, whether it named this server (not a
/// wildcard), the decoded body or why it could not be decoded, and its reply handle.
#[derive(Debug)]
pub struct Request {
    pub verb: Verb,
    pub addressed: bool,
    pub body: Result<Body, ProtoError>,
    pub reply: Reply,
    /// Handed back by [`Net::recheck`], after fresh rosters.
    pub rechecked: bool,
    /// A despawn's [`fleetsim_proto::control::request_fingerprint`], the same at every
    /// server (empty for other verbs: only a despawn removes robots).
    pub fingerprint: String,
}

/// The reply to one query. Replies go out from blocking threads (Zenoh waits there
/// for room in a slow client's queue when the client asked for congestion control
/// BLOCK), at most [`REPLIES_IN_FLIGHT`] at once; past that the query ends unanswered.
/// Dropping it without [`Reply::send`] ends the query with no reply; that too happens
/// on a blocking thread, as ending a query sends a message.
#[derive(Debug)]
pub struct Reply {
    query: Option<Query>,
    key: String,
    ctx: Arc<ReplyCtx>,
}

#[derive(Debug)]
struct ReplyCtx {
    json: Encoding,
    slots: Arc<Semaphore>,
    /// Held while a reply of [`Reply::send_with`] is built: those replies (`robots` of a
    /// big fleet, a big `map`) are encoded one at a time, so that a burst of them takes
    /// one core at most, never the stepping's; replies already made do not wait.
    building: Mutex<()>,
    shared: Arc<Shared>,
    runtime: tokio::runtime::Handle,
}

impl Reply {
    /// Reply with a JSON payload or an error.
    pub fn send(self, result: Result<Vec<u8>, ProtoError>) {
        self.send_as(result, None);
    }

    /// Reply with a payload of Zenoh encoding `encoding` (JSON when `None`), or a JSON
    /// error.
    pub fn send_as(self, result: Result<Vec<u8>, ProtoError>, encoding: Option<&'static str>) {
        self.send_made(move || result, encoding);
    }

    /// Reply with the JSON payload `make` builds, on the reply's own thread: a large
    /// reply (`robots` of a large fleet, a big `map`) is encoded off the server task.
    pub fn send_with(self, make: impl FnOnce() -> Vec<u8> + Send + 'static) {
        let ctx = self.ctx.clone();
        self.send_made(
            move || {
                let _one = lock(&ctx.building);
                Ok(make())
            },
            None,
        );
    }

    fn send_made(
        mut self,
        make: impl FnOnce() -> Result<Vec<u8>, ProtoError> + Send + 'static,
        encoding: Option<&'static str>,
    ) {
        let Some(query) = self.query.take() else {
            return;
        };
        let ctx = self.ctx.clone();
        let key = std::mem::take(&mut self.key);
        let permit = ctx.slots.clone().try_acquire_owned().ok();
        ctx.runtime.clone().spawn_blocking(move || {
            let Some(_permit) = permit else {
                add(&ctx.shared.counts.replies_dropped, 1);
                drop(query);
                return;
            };
            let json = ctx.json.clone();
            let sent = match make() {
                Ok(bytes) => query
                    .reply(key, bytes)
                    .encoding(encoding.map_or(json, Encoding::from))
                    .wait(),
                Err(e) => query.reply_err(codec::encode(&e)).encoding(json).wait(),
            };
            if let Err(e) = sent {
                add(&ctx.shared.counts.replies_dropped, 1);
                tracing::debug!(error = %e, "could not reply");
            }
        });
    }
}

impl Drop for Reply {
    fn drop(&mut self) {
        if let Some(query) = self.query.take() {
            self.ctx.runtime.spawn_blocking(move || drop(query));
        }
    }
}

/// One publish tick's content.
#[derive(Debug)]
pub struct Snapshot {
    pub frame: Frame,
    /// Already encoded (a lockstep reply encoded it): the frame's bytes.
    pub frame_bytes: Option<Vec<u8>>,
    pub encoding: FrameEncoding,
    /// Put every robot's `state`.
    pub states: bool,
    /// The odometry estimates of this tick (for `odom` puts, and the ROS 2 `odom`).
    pub odometry: Vec<OdomState>,
    /// Put each of `odometry` on `robot/<id>/odom`.
    pub put_odometry: bool,
    /// Put these scans, each on `robot/<id>/scan/<sensor>`.
    pub scans: Vec<LaserScan>,
}

/// A reply to send once a roster change is out, and its payload.
pub type ReplyAfter = (Reply, Vec<u8>);

/// What the server task hands the publisher task.
#[derive(Debug, Default)]
struct Outbox {
    latest: Option<Snapshot>,
    events: VecDeque<Vec<u8>>,
    /// Roster changes for the ROS 2 bridge.
    ros: VecDeque<RosChange>,
    closing: bool,
}

#[derive(Debug)]
struct Publisher {
    outbox: Mutex<Outbox>,
    wake: std::sync::Condvar,
    /// Roster changes (never dropped), each with a reply to send once it is out, for a
    /// thread of their own: they are put with congestion control *block*, and a peer
    /// that stops reading must not hold up frames and events behind them.
    rosters: Mutex<Rosters>,
    rosters_wake: std::sync::Condvar,
}

#[derive(Debug, Default)]
struct Rosters {
    queue: VecDeque<(Vec<u8>, Option<ReplyAfter>)>,
    closing: bool,
}

impl Publisher {
    fn notify(&self) {
        self.wake.notify_one();
    }

    /// Both threads end (the roster thread once its queue is out).
    fn close(&self) {
        lock(&self.outbox).closing = true;
        lock(&self.rosters).closing = true;
        self.wake.notify_one();
        self.rosters_wake.notify_one();
    }
}

/// One server's Zenoh declarations.
#[derive(Debug)]
pub struct Net {
    session: Session,
    keys: WorldKeys,
    server: String,
    shared: Arc<Shared>,
    publisher: Arc<Publisher>,
    publisher_task: Option<tokio::task::JoinHandle<()>>,
    roster_task: Option<tokio::task::JoinHandle<()>>,
    /// This run of the server ([`RosterReply::epoch`]).
    epoch: String,
    roster_version: u64,
    /// Where [`Net::recheck`] hands requests back.
    requests: mpsc::Sender<Request>,
    _subscribers: Vec<Subscriber<()>>,
    _queryables: Vec<Queryable<()>>,
    server_token: Option<LivelinessToken>,
    /// Per-robot `robot/<id>/alive` tokens, declared by a task of their own (off by
    /// default: `robot_liveliness`).
    tokens: Option<mpsc::UnboundedSender<TokenOp>>,
    token_task: Option<tokio::task::JoinHandle<()>>,
    /// The ROS 2 bridge's config, when it is on (`[ros2]`).
    ros2: Option<fleetsim_ros2::Ros2Config>,
}

#[derive(Debug)]
enum TokenOp {
    Declare(Vec<String>),
    Undeclare(Vec<String>),
}

type ZResult<T> = Result<T, zenoh::Error>;

impl Net {
    /// Declare everything; decoded requests arrive on the returned receiver.
    /// Open a Zenoh session with `settings` (binding its listeners) and [`Net::declare`]
    /// this server on it.
    pub async fn open(
        settings: &fleetsim_zenoh_args::ZenohSettings,
        keys: WorldKeys,
        server: String,
        robot_liveliness: bool,
        ros2: Option<fleetsim_ros2::Ros2Config>,
    ) -> anyhow::Result<(Net, mpsc::Receiver<Request>)> {
        let session = zenoh::open(settings.to_config()?)
            .await
            .map_err(anyhow::Error::from_boxed)
            .context("opening the Zenoh session")?;
        Net::declare(session, keys, server, robot_liveliness, ros2)
            .await
            .map_err(anyhow::Error::from_boxed)
            .context("declaring the server's keys")
    }

    pub async fn declare(
        session: Session,
        keys: WorldKeys,
        server: String,
        robot_liveliness: bool,
        ros2: Option<fleetsim_ros2::Ros2Config>,
    ) -> ZResult<(Net, mpsc::Receiver<Request>)> {
        let shared = Arc::new(Shared {
            foreign: Mutex::new(Foreign::default()),
            pending: Mutex::new(Pending::default()),
            wake: Notify::new(),
            membership: Mutex::new(Membership::new(&server)),
            counts: Counts::default(),
        });
        let mut subscribers = Vec::new();
        let mut queryables = Vec::new();

        let (k, sh) = (keys.clone(), shared.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.all_robots(RobotTopic::Cmd))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    match k.parse(key) {
                        Some(Key::Robot {
                            id,
                            topic: RobotTopic::Cmd,
                        }) => sh.command(
                            id,
                            key,
                            &sample.payload().to_bytes(),
                            sample.attachment().map(|a| a.to_bytes()).as_deref(),
                        ),
                        _ => {
                            let error = ProtoError::new(
                                ErrorCode::BadKey,
                                format!("{:?} is not a robot command key", limits::echo(key)),
                            );
                            Shared::refuse(&mut lock(&sh.pending), None, key, error);
                            sh.wake.notify_one();
                        }
                    }
                })
                .await?,
        );

        // Command batches: one put, many robots' commands.
        let (batch_key, sh, k) = (keys.cmd_batch(), shared.clone(), keys.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.cmd_batch())
                .callback(move |sample| {
                    sh.batch(
                        &k,
                        &batch_key,
                        &sample.payload().to_bytes(),
                        sample.attachment().map(|a| a.to_bytes()).as_deref(),
                    )
                })
                .await?,
        );

        let (k, sh) = (keys.clone(), shared.clone());
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.all_controllers())
                .history(true)
                .callback(move |sample| {
                    let Some(Key::Controller { id, tag }) = k.parse(sample.key_expr().as_str())
                    else {
                        return;
                    };
                    let mut p = lock(&sh.pending);
                    if sample.kind() == SampleKind::Put {
                        if let Some(tag) = tag {
                            controlled(&mut p.controllers, id, tag);
                        }
                        return;
                    }
                    if let Some(tag) = tag {
                        released(&mut p.controllers, id, tag);
                    }
                    if p.controllers_gone.len() < PENDING_ROBOTS {
                        p.controllers_gone.push(id.to_string());
                    }
                    drop(p);
                    sh.wake.notify_one();
                })
                .await?,
        );

        // Rosters of the other servers: fetched whole when a server appears or a change
        // was missed, by a task of their own.
        let (fetch_tx, fetch_rx) = mpsc::unbounded_channel::<String>();
        let (k, sh, ftx) = (keys.clone(), shared.clone(), fetch_tx.clone());
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.server("*"))
                .history(true)
                .callback(move |sample| {
                    if let Some(Key::Server { server }) = k.parse(sample.key_expr().as_str()) {
                        let alive = sample.kind() == SampleKind::Put;
                        lock(&sh.membership).server(server, alive);
                        if !alive {
                            let mut f = lock(&sh.foreign);
                            f.frames.remove(server);
                            f.version += 1;
                        }
                        if alive {
                            let _ = ftx.send(server.to_string());
                        }
                    }
                })
                .await?,
        );
        let (sh, ftx, k) = (shared.clone(), fetch_tx.clone(), keys.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.query(Verb::Roster, "*"))
                .callback(move |sample| {
                    let Ok(d) = codec::decode::<RosterDelta>(&sample.payload().to_bytes()) else {
                        return;
                    };
                    // A change put on `roster/x` is server x's only.
                    if !names_server(&k, sample.key_expr().as_str(), &d.server) {
                        return;
                    }
                    let server = d.server.clone();
                    // Robots that left another server are not in its next frame, which a
                    // lockstep world may not publish for a while: they stop being seen
                    // (obstacles, lidar returns) now.
                    if !d.removed.is_empty() {
                        let gone: std::collections::HashSet<&str> =
                            d.removed.iter().map(String::as_str).collect();
                        let mut f = lock(&sh.foreign);
                        if let Some(robots) = f.frames.get_mut(&d.server) {
                            robots.retain(|(id, _)| !gone.contains(id.as_str()));
                            f.version += 1;
                        }
                    }
                    let applied = lock(&sh.membership).change(
                        &d.server,
                        (&d.epoch, d.version),
                        d.added,
                        d.removed,
                        d.cause,
                        Instant::now(),
                    );
                    if applied == Applied::Fetch {
                        let _ = ftx.send(server);
                    }
                })
                .await?,
        );
        tokio::spawn(fetch_rosters(
            session.clone(),
            keys.clone(),
            shared.clone(),
            fetch_rx,
        ));

        // Other servers' frames: their robots are obstacles here (contact on) and what
        // sensors see. A frame
        // with robots whose specs are unknown asks their server for them (at most once a
        // second per server, on a task of its own).
        let (spec_tx, spec_rx) = mpsc::unbounded_channel::<String>();
        let (k, sh, me) = (keys.clone(), shared.clone(), server.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.frame("*"))
                .callback(move |sample| {
                    let Some(Key::Frame { server }) = k.parse(sample.key_expr().as_str()) else {
                        return;
                    };
                    if server == me || !lock(&sh.foreign).wanted {
                        return;
                    }
                    let encoding = sample.encoding().to_string();
                    let Ok(frame) =
                        codec::decode_as::<Frame>(&sample.payload().to_bytes(), &encoding)
                    else {
                        return;
                    };
                    let mut f = lock(&sh.foreign);
                    let unknown = frame.robots.iter().any(|r| !f.specs.contains_key(&r.id));
                    let robots = frame.robots.into_iter().map(|r| (r.id, r.pose)).collect();
                    f.frames.insert(server.to_string(), robots);
                    f.version += 1;
                    let now = Instant::now();
                    let due = f.asked.get(server).is_none_or(|t| {
                        now.saturating_duration_since(*t) >= Duration::from_secs(1)
                    });
                    if unknown && due {
                        f.asked.insert(server.to_string(), now);
                        let _ = spec_tx.send(server.to_string());
                    }
                })
                .await?,
        );
        tokio::spawn(fetch_specs(
            session.clone(),
            keys.clone(),
            shared.clone(),
            spec_rx,
        ));

        // Queries: a bounded queue to the decoder task, which feeds the server task.
        let (raw_tx, raw_rx) = mpsc::channel::<(Verb, Query)>(QUERY_QUEUE);
        for &verb in Verb::ALL {
            let (t, sh) = (raw_tx.clone(), shared.clone());
            queryables.push(
                session
                    .declare_queryable(keys.query(verb, &server))
                    .callback(move |query| {
                        tracing::trace!(verb = verb.as_str(), "query");
                        if t.try_send((verb, query)).is_err() {
                            add(&sh.counts.queries_dropped, 1);
                        }
                    })
                    .await?,
            );
        }
        let (req_tx, req_rx) = mpsc::channel(REQUEST_QUEUE);
        let ctx = Arc::new(ReplyCtx {
            json: Encoding::from(JSON_ENCODING),
            slots: Arc::new(Semaphore::new(REPLIES_IN_FLIGHT)),
            building: Mutex::new(()),
            shared: shared.clone(),
            runtime: tokio::runtime::Handle::current(),
        });
        tokio::spawn(decode_requests(
            keys.clone(),
            server.clone(),
            ctx,
            raw_rx,
            req_tx.clone(),
        ));

        // ROS 2 (`[ros2]`): `cmd_vel` of every bridged robot, routed by namespace.
        let ros2_cfg = ros2.clone();
        let ros = match ros2 {
            Some(cfg) => {
                let bridge = fleetsim_ros2::Bridge::new(cfg, session.zid().to_string(), &server);
                let domain = bridge.config().domain_id;
                for key in bridge.cmd_vel_keys() {
                    let (routes, sh) = (bridge.routes(), shared.clone());
                    subscribers.push(
                        session
                            .declare_subscriber(key)
                            .callback(move |sample| {
                                let key = sample.key_expr().as_str();
                                let Some((ns, ty)) = fleetsim_ros2::parse_cmd_vel_key(domain, key)
                                else {
                                    return;
                                };
                                // Another server's robot (or nobody's): not ours to refuse.
                                let Some(id) = lock(&routes).get(&ns).cloned() else {
                                    return;
                                };
                                let decoded = fleetsim_ros2::cmd_vel_command(
                                    ty,
                                    &sample.payload().to_bytes(),
                                );
                                sh.accept(
                                    &id,
                                    key,
                                    decoded,
                                    sample.attachment().map(|a| a.to_bytes()).as_deref(),
                                );
                            })
                            .await?,
                    );
                }
                Some(Ros::new(&session, bridge))
            }
            None => None,
        };

        let publisher = Arc::new(Publisher {
            outbox: Mutex::new(Outbox::default()),
            wake: std::sync::Condvar::new(),
            rosters: Mutex::new(Rosters::default()),
            rosters_wake: std::sync::Condvar::new(),
        });
        let roster_task = Some(tokio::task::spawn_blocking(publish_rosters(
            session.clone(),
            keys.query(Verb::Roster, &server),
            publisher.clone(),
        )));
        let publisher_task = Some(tokio::task::spawn_blocking(publish(
            session.clone(),
            keys.clone(),
            server.clone(),
            publisher.clone(),
            shared.clone(),
            ros,
        )));

        let (tokens, token_task) = if robot_liveliness {
            let (tx, rx) = mpsc::unbounded_channel();
            let task = tokio::spawn(robot_tokens(session.clone(), keys.clone(), rx));
            (Some(tx), Some(task))
        } else {
            (None, None)
        };

        let server_token = Some(
            session
                .liveliness()
                .declare_token(keys.server(&server))
                .await?,
        );

        Ok((
            Net {
                session,
                keys,
                server,
                shared,
                publisher,
                publisher_task,
                roster_task,
                epoch: run_epoch(),
                roster_version: 0,
                requests: req_tx,
                _subscribers: subscribers,
                _queryables: queryables,
                server_token,
                tokens,
                token_task,
                ros2: ros2_cfg,
            },
            req_rx,
        ))
    }

    pub fn keys(&self) -> &WorldKeys {
        &self.keys
    }

    /// Wakes when the callbacks left something in the pending table.
    pub async fn pending(&self) {
        self.shared.wake.notified().await
    }

    /// Take everything the callbacks left.
    pub fn drain(&self) -> Drained {
        use std::mem::take;
        // The live controller tags stay: they are state, not news.
        let mut p = lock(&self.shared.pending);
        Drained {
            commands: take(&mut p.commands).into_iter().collect(),
            superseded: take(&mut p.superseded),
            refused: take(&mut p.refused),
            refused_uncounted: take(&mut p.refused_uncounted),
            controllers_gone: take(&mut p.controllers_gone),
        }
    }

    /// Whether this server's world needs the other servers' robots (contact on, or a
    /// sensor that sees them): only then are their frames decoded ([`Net::foreign`]).
    pub fn set_foreign_wanted(&self, on: bool) {
        let mut f = lock(&self.shared.foreign);
        if f.wanted && !on {
            f.frames.clear();
            f.version += 1;
        }
        f.wanted = on;
    }

    /// The other servers' robots, as their latest frames show them: id, pose and spec
    /// (`None` until fetched), with the version they are at; `None` while nothing
    /// changed since version `seen`.
    pub fn foreign(&self, seen: u64) -> Option<(Vec<ForeignRobot>, u64)> {
        let f = lock(&self.shared.foreign);
        if f.version == seen {
            return None;
        }
        let robots = f
            .frames
            .values()
            .flatten()
            .map(|(id, pose)| (id.clone(), *pose, f.specs.get(id).cloned()))
            .collect();
        Some((robots, f.version))
    }

    /// The world's servers and the other servers' robots.
    pub fn membership(&self) -> MutexGuard<'_, Membership> {
        lock(&self.shared.membership)
    }

    /// Ask every server for its roster now and wait (bounded) for the answers: what a
    /// starting server does before it spawns its config's robots.
    pub async fn fetch_rosters(&self, timeout: Duration) {
        fetch_roster(&self.session, &self.keys, &self.shared, "*", timeout).await;
    }

    /// Fetch every other server's roster (bounded by [`NETWORK_TIMEOUT`]), then hand
    /// `req` back to the server task, marked rechecked. For a request that names a robot
    /// this server does not know: another server's roster change may not have arrived
    /// yet (its reply to the client can outrun it on another path).
    pub fn recheck(&self, mut req: Request) {
        req.rechecked = true;
        let (session, keys, shared) =
            (self.session.clone(), self.keys.clone(), self.shared.clone());
        let tx = self.requests.clone();
        tokio::spawn(async move {
            fetch_roster(&session, &keys, &shared, "*", NETWORK_TIMEOUT).await;
            let _ = tx.send(req).await;
        });
    }

    /// The network side's counts; `commands_refused` is the server task's.
    pub fn inbound(&self) -> InboundStats {
        let c = &self.shared.counts;
        InboundStats {
            commands_received: get(&c.commands_received),
            commands_superseded: get(&c.commands_superseded),
            commands_dropped: get(&c.commands_dropped),
            commands_refused: 0,
            queries_dropped: get(&c.queries_dropped),
            replies_dropped: get(&c.replies_dropped),
            events_dropped: get(&c.events_dropped),
            frames_skipped: get(&c.frames_skipped),
            states_skipped: get(&c.states_skipped),
            batches_received: get(&c.batches_received),
        }
    }

    pub fn frames_published(&self) -> u64 {
        get(&self.shared.counts.frames_published)
    }

    /// Scans put, and scans dropped on the way (before the publisher could put them).
    pub fn scans_counted(&self) -> (u64, u64) {
        let c = &self.shared.counts;
        (get(&c.scans_published), get(&c.scans_dropped))
    }

    /// ROS 2 samples put, and those whose put failed.
    pub fn ros2_counted(&self) -> (u64, u64) {
        let c = &self.shared.counts;
        (get(&c.ros2_published), get(&c.ros2_dropped))
    }

    /// Whether the ROS 2 bridge is on.
    pub fn ros2_on(&self) -> bool {
        self.ros2.is_some()
    }

    /// The ROS 2 bridge's config, when it is on.
    pub fn ros2(&self) -> Option<&fleetsim_ros2::Ros2Config> {
        self.ros2.as_ref()
    }

    /// Robots spawned (their specs) and despawned, for the ROS 2 bridge: it declares or
    /// undeclares their nodes.
    pub fn ros2_roster(&self, added: Vec<RobotSpec>, removed: Vec<String>) {
        if self.ros2.is_none() {
            return;
        }
        let mut o = lock(&self.publisher.outbox);
        if !added.is_empty() {
            o.ros.push_back(RosChange::Added(added));
        }
        if !removed.is_empty() {
            o.ros.push_back(RosChange::Removed(removed));
        }
        drop(o);
        self.publisher.notify();
    }

    /// Hand a publish tick to the publisher; one it has not sent yet is superseded, its
    /// scans carried over (the oldest dropped past [`SCANS_QUEUED`]).
    pub fn publish(&self, mut snapshot: Snapshot) {
        let mut o = lock(&self.publisher.outbox);
        if let Some(old) = o.latest.take() {
            add(&self.shared.counts.frames_skipped, 1);
            if !old.scans.is_empty() {
                let mut scans = old.scans;
                scans.append(&mut snapshot.scans);
                let over = scans.len().saturating_sub(SCANS_QUEUED);
                scans.drain(..over);
                add(&self.shared.counts.scans_dropped, over as u64);
                snapshot.scans = scans;
            }
        }
        o.latest = Some(snapshot);
        drop(o);
        self.publisher.notify();
    }

    /// Queue an event (JSON); dropped and counted past [`EVENT_QUEUE`].
    pub fn event(&self, bytes: Vec<u8>) {
        let mut o = lock(&self.publisher.outbox);
        if o.events.len() >= EVENT_QUEUE {
            add(&self.shared.counts.events_dropped, 1);
            return;
        }
        o.events.push_back(bytes);
        drop(o);
        self.publisher.notify();
    }

    /// The tags of the live controller tokens, by robot (only robots that have one).
    pub fn controller_tags(&self) -> HashMap<String, Vec<String>> {
        lock(&self.shared.pending)
            .controllers
            .iter()
            .map(|(id, c)| (id.clone(), c.tags.iter().map(|(t, _)| t.clone()).collect()))
            .collect()
    }

    /// Count events the server task did not queue (over its rate limit).
    pub fn events_dropped(&self, n: u64) {
        add(&self.shared.counts.events_dropped, n);
    }

    /// The roster changed: publish the change on `roster/<server>`, then send `reply`
    /// (so that a client that saw the reply finds the change at the other servers).
    pub fn roster_changed(
        &mut self,
        added: Vec<String>,
        removed: Vec<String>,
        cause: Option<String>,
        reply: Option<ReplyAfter>,
    ) {
        if let Some(t) = &self.tokens {
            if !added.is_empty() {
                let _ = t.send(TokenOp::Declare(added.clone()));
            }
            if !removed.is_empty() {
                let _ = t.send(TokenOp::Undeclare(removed.clone()));
            }
        }
        self.roster_version += 1;
        let delta = RosterDelta {
            server: self.server.clone(),
            epoch: self.epoch.clone(),
            version: self.roster_version,
            added,
            removed,
            cause,
        };
        lock(&self.publisher.rosters)
            .queue
            .push_back((codec::encode(&delta), reply));
        self.publisher.rosters_wake.notify_one();
    }

    /// The reply to `roster/<server>`.
    pub fn roster_reply(&self, robots: Vec<String>) -> RosterReply {
        RosterReply {
            server: self.server.clone(),
            epoch: self.epoch.clone(),
            version: self.roster_version,
            robots,
        }
    }

    /// Publish the last frame (waiting for room, at most [`NETWORK_TIMEOUT`]), undeclare
    /// every token and close the session, each step bounded in time.
    pub async fn close(mut self, last: Snapshot) {
        {
            let mut o = lock(&self.publisher.outbox);
            o.latest = Some(last);
            o.closing = true;
        }
        self.publisher.close();
        // The last frame and the last roster changes, side by side.
        let (frames, rosters) = (self.publisher_task.take(), self.roster_task.take());
        let within = |task: Option<tokio::task::JoinHandle<()>>| async move {
            if let Some(task) = task {
                let _ = tokio::time::timeout(NETWORK_TIMEOUT * 2, task).await;
            }
        };
        tokio::join!(within(frames), within(rosters));
        drop(self.tokens.take());
        if let Some(task) = self.token_task.take() {
            let _ = tokio::time::timeout(NETWORK_TIMEOUT, task).await;
        }
        if let Some(tok) = self.server_token.take() {
            let _ = tokio::time::timeout(NETWORK_TIMEOUT, tok.undeclare()).await;
        }
        match tokio::time::timeout(NETWORK_TIMEOUT, self.session.close()).await {
            Ok(Err(e)) => tracing::warn!(error = %e, "closing the Zenoh session"),
            Err(_) => tracing::warn!("closing the Zenoh session timed out"),
            Ok(Ok(())) => {}
        }
    }
}

impl Drop for Net {
    /// A server that ends without [`Net::close`] (a failed start) still ends its
    /// publisher thread, which a runtime waits for at shutdown.
    fn drop(&mut self) {
        self.publisher.close();
    }
}

/// Decode queries into [`Request`]s, large payloads on a blocking thread.
async fn decode_requests(
    keys: WorldKeys,
    server: String,
    ctx: Arc<ReplyCtx>,
    mut raw: mpsc::Receiver<(Verb, Query)>,
    out: mpsc::Sender<Request>,
) {
    // The last binary step's names (a control loop sends the same ones every step).
    let mut names: Option<Arc<fleetsim_proto::batch::Names>> = None;
    while let Some((verb, query)) = raw.recv().await {
        let me = keys.query(verb, &server);
        let addressed = query.key_expr().as_str() == me;
        let payload: Vec<u8> = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        // Only a despawn's removals carry a cause (a step removes nothing): the hash of
        // a large binary step is not worked out.
        let fingerprint = if verb == Verb::Despawn {
            fleetsim_proto::control::request_fingerprint(
                query.key_expr().as_str(),
                query.parameters().as_str(),
                &payload,
            )
        } else {
            String::new()
        };
        let params: Vec<(String, String)> = query
            .parameters()
            .iter()
            .map(|(k, v)| (limits::echo(k), v.to_string()))
            .collect();
        let body = if payload.len() > limits::REQUEST_BYTES {
            Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!(
                    "a request of {} bytes; at most {} bytes",
                    payload.len(),
                    limits::REQUEST_BYTES
                ),
            ))
        } else if payload.len() > BIG_PAYLOAD {
            let began = Instant::now();
            let n = payload.len();
            let last = names.clone();
            let body = tokio::task::spawn_blocking(move || {
                decode_body(verb, &payload, params, last.as_ref())
            })
            .await
            .unwrap_or_else(|e| {
                Err(ProtoError::new(
                    ErrorCode::Internal,
                    format!("decoding failed: {e}"),
                ))
            });
            tracing::debug!(
                bytes = n,
                took_ms = began.elapsed().as_secs_f64() * 1e3,
                "decoded a large request"
            );
            body
        } else {
            decode_body(verb, &payload, params, names.as_ref())
        };
        if let Ok(Body::Step(_, c)) = &body {
            names = Some(c.names.clone());
        }
        let reply = Reply {
            query: Some(query),
            key: me,
            ctx: ctx.clone(),
        };
        let req = Request {
            verb,
            addressed,
            body,
            reply,
            rechecked: false,
            fingerprint,
        };
        if out.send(req).await.is_err() {
            return;
        }
    }
}

/// `names`: the last binary step's names, reused when this step's are the same bytes.
fn decode_body(
    verb: Verb,
    payload: &[u8],
    params: Vec<(String, String)>,
    names: Option<&Arc<fleetsim_proto::batch::Names>>,
) -> Result<Body, ProtoError> {
    Ok(match verb {
        Verb::Spawn => Body::Spawn(codec::decode_specs(payload)?),
        Verb::Despawn => Body::Despawn(codec::decode(payload)?),
        Verb::Control if fleetsim_proto::batch::is_step(payload) => {
            let (steps, commands) = fleetsim_proto::batch::decode_step_with(payload, names)?;
            Body::Step(steps, commands)
        }
        Verb::Control => Body::Control(codec::decode(payload)?),
        Verb::Robots => Body::Robots(params),
        Verb::Stats => Body::Stats,
        Verb::Roster => Body::Roster,
        Verb::Map => Body::Map,
    })
}

/// The publisher (a blocking thread: Zenoh may wait for room on the calling thread):
/// events, the newest frame, then per-robot states until a newer tick is waiting
/// (roster changes have a thread of their own, [`publish_rosters`]). Returns a closure for `spawn_blocking`.
fn publish(
    session: Session,
    keys: WorldKeys,
    server: String,
    publisher: Arc<Publisher>,
    shared: Arc<Shared>,
    mut ros: Option<Ros>,
) -> impl FnOnce() + Send + 'static {
    move || {
        let json = Encoding::from(JSON_ENCODING);
        let put =
            |key: String, bytes: Vec<u8>, encoding: Encoding, cc: CongestionControl| match session
                .put(key, bytes)
                .encoding(encoding)
                .congestion_control(cc)
                .wait()
            {
                Ok(()) => true,
                Err(e) => {
                    tracing::debug!(error = %e, "put failed");
                    false
                }
            };
        let events_key = keys.events(&server);
        let frame_key = keys.frame(&server);
        loop {
            let (events, latest, closing, ros_changes) = {
                let mut o = lock(&publisher.outbox);
                while o.events.is_empty() && o.latest.is_none() && o.ros.is_empty() {
                    if o.closing {
                        return;
                    }
                    o = publisher.wake.wait(o).unwrap_or_else(|p| p.into_inner());
                }
                (
                    std::mem::take(&mut o.events),
                    o.latest.take(),
                    o.closing,
                    std::mem::take(&mut o.ros),
                )
            };
            if let Some(r) = ros.as_mut() {
                for change in ros_changes {
                    r.apply(change);
                }
            }
            for ev in events {
                put(
                    events_key.clone(),
                    ev,
                    json.clone(),
                    CongestionControl::Drop,
                );
            }
            let Some(snap) = latest else { continue };
            let bytes = snap
                .frame_bytes
                .unwrap_or_else(|| snap.encoding.encode(&snap.frame));
            // The last frame waits for room; others are dropped under congestion.
            let cc = if closing {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            };
            let encoding = Encoding::from(snap.encoding.zenoh_encoding());
            if put(frame_key.clone(), bytes, encoding, cc) {
                add(&shared.counts.frames_published, 1);
            }
            let scan_encoding = Encoding::from(snap.encoding.zenoh_scan_encoding());
            for scan in &snap.scans {
                let key = keys.scan(&scan.robot, &scan.sensor);
                let bytes = snap.encoding.encode_scan(scan);
                if put(key, bytes, scan_encoding.clone(), CongestionControl::Drop) {
                    add(&shared.counts.scans_published, 1);
                } else {
                    add(&shared.counts.scans_dropped, 1);
                }
            }
            if closing {
                continue;
            }
            if let Some(r) = ros.as_mut() {
                let wall_ns = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
                let samples = r
                    .bridge
                    .tick(&snap.frame, &snap.odometry, &snap.scans, wall_ns);
                let (ok, failed) = r.put(&session, samples);
                add(&shared.counts.ros2_published, ok);
                add(&shared.counts.ros2_dropped, failed);
            }
            let states = if snap.states {
                &snap.frame.robots[..]
            } else {
                &[]
            };
            let odometry = if snap.put_odometry {
                snap.odometry.len()
            } else {
                0
            };
            let total = states.len() + odometry;
            let mut done = 0usize;
            let newer = |done: usize| {
                done % STATES_BETWEEN_LOOKS == 0
                    && done > 0
                    && lock(&publisher.outbox).latest.is_some()
            };
            let mut superseded = false;
            for s in states {
                if newer(done) {
                    superseded = true;
                    break;
                }
                let key = keys.robot(&s.id, RobotTopic::State);
                put(key, codec::encode(s), json.clone(), CongestionControl::Drop);
                done += 1;
            }
            if !superseded && snap.put_odometry {
                for o in &snap.odometry {
                    if newer(done) {
                        break;
                    }
                    let key = keys.robot(&o.id, RobotTopic::Odom);
                    put(key, codec::encode(o), json.clone(), CongestionControl::Drop);
                    done += 1;
                }
            }
            add(&shared.counts.states_skipped, (total - done) as u64);
        }
    }
}

/// The roster thread: each roster change put with congestion control *block* (never
/// dropped), in order, then the reply that waited for it. Returns a closure for
/// `spawn_blocking`.
fn publish_rosters(
    session: Session,
    key: String,
    publisher: Arc<Publisher>,
) -> impl FnOnce() + Send + 'static {
    move || loop {
        let batch = {
            let mut r = lock(&publisher.rosters);
            while r.queue.is_empty() {
                if r.closing {
                    return;
                }
                r = publisher
                    .rosters_wake
                    .wait(r)
                    .unwrap_or_else(|p| p.into_inner());
            }
            std::mem::take(&mut r.queue)
        };
        for (delta, reply) in batch {
            if let Err(e) = session
                .put(&key, delta)
                .encoding(Encoding::from(JSON_ENCODING))
                .congestion_control(CongestionControl::Block)
                // Zenoh holds a link's queue of one priority while a blocking put waits
                // for room on it: a peer that subscribes and stops reading would hold
                // every frame put behind it (their route passes its link). Frames and
                // events go on `Data`.
                .priority(Priority::DataHigh)
                .wait()
            {
                tracing::debug!(error = %e, "roster put failed");
            }
            if let Some((reply, bytes)) = reply {
                reply.send(Ok(bytes));
            }
        }
    }
}

/// Whether `key` is `roster/<server>` of this `server` (a roster message names the
/// server whose key it came on, or is ignored).
fn names_server(keys: &WorldKeys, key: &str, server: &str) -> bool {
    matches!(keys.parse(key), Some(Key::Query { verb: Verb::Roster, server: s }) if s == server)
}

/// A run's epoch: 16 hex digits from the wall clock and the process id, new at each
/// start of a server.
fn run_epoch() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    fleetsim_proto::control::request_fingerprint(
        "epoch",
        &format!("{nanos}:{}", std::process::id()),
        &[],
    )
}

/// Record a live controller token of robot `id`: at most [`PENDING_ROBOTS`] robots and
/// [`limits::CONTROLLER_TAGS`] tags per robot (a further token locks nothing more).
fn controlled(controllers: &mut HashMap<String, Controllers>, id: &str, tag: &str) {
    if !controllers.contains_key(id) && controllers.len() >= PENDING_ROBOTS {
        return;
    }
    let c = controllers.entry(id.to_string()).or_default();
    if let Some(t) = c.tags.iter_mut().find(|(t, _)| t == tag) {
        t.1 += 1;
    } else if c.tags.len() < limits::CONTROLLER_TAGS {
        c.tags.push((tag.to_string(), 1));
    } else {
        c.more += 1;
    }
}

/// A controller token of robot `id` went: its count falls, and the robot is free once
/// no token of it is left.
fn released(controllers: &mut HashMap<String, Controllers>, id: &str, tag: &str) {
    let Some(c) = controllers.get_mut(id) else {
        return;
    };
    if let Some(k) = c.tags.iter().position(|(t, _)| t == tag) {
        c.tags[k].1 -= 1;
        if c.tags[k].1 == 0 {
            c.tags.remove(k);
        }
    } else {
        c.more = c.more.saturating_sub(1);
    }
    if c.tags.is_empty() && c.more == 0 {
        controllers.remove(id);
    }
}

/// A robot's live controller tokens: up to [`limits::CONTROLLER_TAGS`] tags, each with
/// how many live tokens carry it, and how many more tokens live whose tags are not kept.
/// While any token lives the robot is controlled: a put is applied only with a kept tag
/// (a robot with more tokens than that refuses the others' puts until tokens go).
#[derive(Debug, Default)]
struct Controllers {
    tags: Vec<(String, u32)>,
    more: u32,
}

/// Ask the other servers `verb` on `server` (`*`: all; replies from this process are
/// not wanted) and hand each reply that decodes as `T` to `each`.
async fn ask_others<T: serde::de::DeserializeOwned + codec::Validate>(
    session: &Session,
    keys: &WorldKeys,
    verb: Verb,
    server: &str,
    timeout: Duration,
    mut each: impl FnMut(&str, T),
) {
    let Ok(replies) = session
        .get(keys.query(verb, server))
        .allowed_destination(zenoh::sample::Locality::Remote)
        .timeout(timeout)
        .await
    else {
        return;
    };
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        if let Ok(r) = codec::decode::<T>(&sample.payload().to_bytes()) {
            each(sample.key_expr().as_str(), r);
        }
    }
}

/// Fetch the specs of the robots of the servers named on `rx` (`robots/<server>`).
async fn fetch_specs(
    session: Session,
    keys: WorldKeys,
    shared: Arc<Shared>,
    mut rx: mpsc::UnboundedReceiver<String>,
) {
    while let Some(server) = rx.recv().await {
        ask_others(
            &session,
            &keys,
            Verb::Robots,
            &server,
            NETWORK_TIMEOUT,
            |_, r: RobotsReply| {
                let mut f = lock(&shared.foreign);
                for info in r.robots {
                    f.specs.insert(info.spec.id.clone(), info.spec);
                }
                f.version += 1;
            },
        )
        .await;
    }
}

/// Fetch whole rosters of the servers named on `rx` (deduplicated while one is under way).
async fn fetch_rosters(
    session: Session,
    keys: WorldKeys,
    shared: Arc<Shared>,
    mut rx: mpsc::UnboundedReceiver<String>,
) {
    while let Some(first) = rx.recv().await {
        let mut servers = vec![first];
        while let Ok(s) = rx.try_recv() {
            if !servers.contains(&s) {
                servers.push(s);
            }
        }
        for s in servers {
            if s != lock(&shared.membership).me() {
                fetch_roster(&session, &keys, &shared, &s, NETWORK_TIMEOUT).await;
            }
        }
    }
}

async fn fetch_roster(
    session: &Session,
    keys: &WorldKeys,
    shared: &Shared,
    server: &str,
    timeout: Duration,
) {
    ask_others(
        session,
        keys,
        Verb::Roster,
        server,
        timeout,
        |key, r: RosterReply| {
            // A reply is the server's whose queryable it came from.
            if !names_server(keys, key, &r.server) {
                return;
            }
            lock(&shared.membership).roster(
                &r.server,
                (&r.epoch, r.version),
                r.robots,
                Instant::now(),
            );
        },
    )
    .await;
    lock(&shared.membership).unanswered(server);
}

/// Declare and undeclare per-robot `robot/<id>/alive` tokens (`robot_liveliness`), off
/// the step loop: Zenoh 1.10 takes time that grows with the tokens already declared.
async fn robot_tokens(session: Session, keys: WorldKeys, mut rx: mpsc::UnboundedReceiver<TokenOp>) {
    let mut tokens: HashMap<String, LivelinessToken> = HashMap::new();
    while let Some(op) = rx.recv().await {
        match op {
            TokenOp::Declare(ids) => {
                for id in ids {
                    match session
                        .liveliness()
                        .declare_token(keys.robot(&id, RobotTopic::Alive))
                        .await
                    {
                        Ok(tok) => {
                            tokens.insert(id, tok);
                        }
                        Err(e) => tracing::warn!(robot = %id, error = %e, "no liveliness token"),
                    }
                }
            }
            TokenOp::Undeclare(ids) => {
                for id in ids {
                    if let Some(tok) = tokens.remove(&id) {
                        let _ = tok.undeclare().await;
                    }
                }
            }
        }
    }
    // Dropping the tokens undeclares them.
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Controller tokens are counted, each tag by its tokens and those past the kept
    /// tags apart: a robot is free only when the last token goes, never while one lives.
    #[test]
    fn a_robot_stays_controlled_while_any_of_its_tokens_lives() {
        let mut c = HashMap::new();
        let n = limits::CONTROLLER_TAGS;
        for k in 0..=n {
            controlled(&mut c, "r", &format!("T{k}"));
        }
        let kept: Vec<&str> = c["r"].tags.iter().map(|(t, _)| t.as_str()).collect();
        assert_eq!(kept.len(), n);
        assert!(!kept.contains(&format!("T{n}").as_str()));
        assert_eq!(c["r"].more, 1);
        // The kept ones go: the last token still controls the robot.
        for k in 0..n {
            released(&mut c, "r", &format!("T{k}"));
        }
        assert!(c.get("r").is_some_and(|r| r.tags.is_empty() && r.more == 1));
        released(&mut c, "r", &format!("T{n}"));
        assert!(!c.contains_key("r"), "free once no token lives");
        // Two tokens with one tag: the robot is controlled until both have gone.
        controlled(&mut c, "r", "same");
        controlled(&mut c, "r", "same");
        released(&mut c, "r", "same");
        assert_eq!(c["r"].tags, [("same".to_string(), 1)]);
        released(&mut c, "r", "same");
        assert!(!c.contains_key("r"));
    }
}
