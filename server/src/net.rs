//! The only Zenoh code of the server: it declares the subscribers, queryables and
//! liveliness tokens of one server and turns everything that arrives into [`Inbound`]
//! messages for the server task, which owns the world.

use fleetsim_proto::codec::{self, JSON_ENCODING};
use fleetsim_proto::keys::{Key, RobotTopic, Verb, WorldKeys};
use fleetsim_proto::{Command, ErrorCode, ProtoError};
use std::collections::HashMap;
use std::time::Duration;
use tokio::sync::mpsc::UnboundedSender;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::Session;

/// What the network hands the server task.
#[derive(Debug)]
pub enum Inbound {
    /// A put on `robot/<id>/cmd`, decoded (or not).
    Command {
        id: String,
        key: String,
        command: Result<Command, ProtoError>,
    },
    /// A put on a command key that is not a valid robot key.
    BadKey { key: String, error: ProtoError },
    /// A query on one of this server's queryables.
    Query { verb: Verb, query: Query },
    /// A controller liveliness token appeared or disappeared.
    Controller { id: String, alive: bool },
    /// Some server's robot liveliness token appeared or disappeared.
    Robot { id: String, alive: bool },
    /// A server liveliness token appeared or disappeared.
    Server { id: String, alive: bool },
}

/// One server's Zenoh declarations.
#[derive(Debug)]
pub struct Net {
    session: Session,
    keys: WorldKeys,
    server: String,
    json: Encoding,
    _subscribers: Vec<Subscriber<()>>,
    _queryables: Vec<Queryable<()>>,
    server_token: Option<LivelinessToken>,
    robot_tokens: HashMap<String, LivelinessToken>,
}

type ZResult<T> = Result<T, zenoh::Error>;

impl Net {
    /// Declare everything and start forwarding to `tx`.
    pub async fn declare(
        session: Session,
        keys: WorldKeys,
        server: String,
        tx: UnboundedSender<Inbound>,
    ) -> ZResult<Net> {
        let mut subscribers = Vec::new();
        let mut queryables = Vec::new();

        let (k, t) = (keys.clone(), tx.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.all_robots(RobotTopic::Cmd))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str().to_string();
                    let msg = match k.parse(&key) {
                        Some(Key::Robot {
                            id,
                            topic: RobotTopic::Cmd,
                        }) => Inbound::Command {
                            id: id.to_string(),
                            command: codec::decode::<Command>(&sample.payload().to_bytes()),
                            key,
                        },
                        _ => Inbound::BadKey {
                            error: ProtoError::new(
                                ErrorCode::BadKey,
                                format!("{key:?} is not a robot command key"),
                            ),
                            key,
                        },
                    };
                    let _ = t.send(msg);
                })
                .await?,
        );

        for (topic, make) in [(RobotTopic::Controller, true), (RobotTopic::Alive, false)] {
            let (k, t) = (keys.clone(), tx.clone());
            subscribers.push(
                session
                    .liveliness()
                    .declare_subscriber(keys.all_robots(topic))
                    .history(true)
                    .callback(move |sample| {
                        let key = sample.key_expr().as_str();
                        if let Some(Key::Robot { id, .. }) = k.parse(key) {
                            let alive = sample.kind() == SampleKind::Put;
                            let id = id.to_string();
                            let _ = t.send(if make {
                                Inbound::Controller { id, alive }
                            } else {
                                Inbound::Robot { id, alive }
                            });
                        }
                    })
                    .await?,
            );
        }

        let (k, t) = (keys.clone(), tx.clone());
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.server("*"))
                .history(true)
                .callback(move |sample| {
                    if let Some(Key::Server { server }) = k.parse(sample.key_expr().as_str()) {
                        let alive = sample.kind() == SampleKind::Put;
                        let _ = t.send(Inbound::Server {
                            id: server.to_string(),
                            alive,
                        });
                    }
                })
                .await?,
        );

        for verb in Verb::ALL {
            let t = tx.clone();
            queryables.push(
                session
                    .declare_queryable(keys.query(verb, &server))
                    .callback(move |query| {
                        let _ = t.send(Inbound::Query { verb, query });
                    })
                    .await?,
            );
        }

        let server_token = Some(
            session
                .liveliness()
                .declare_token(keys.server(&server))
                .await?,
        );

        Ok(Net {
            session,
            keys,
            server,
            json: Encoding::from(JSON_ENCODING),
            _subscribers: subscribers,
            _queryables: queryables,
            server_token,
            robot_tokens: HashMap::new(),
        })
    }

    pub fn keys(&self) -> &WorldKeys {
        &self.keys
    }

    /// The ids of every robot whose liveliness token is alive now, on any server.
    pub async fn alive_robots(&self, timeout: Duration) -> Vec<String> {
        let mut out = Vec::new();
        let Ok(replies) = self
            .session
            .liveliness()
            .get(self.keys.all_robots(RobotTopic::Alive))
            .timeout(timeout)
            .await
        else {
            return out;
        };
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                if let Some(Key::Robot { id, .. }) = self.keys.parse(sample.key_expr().as_str()) {
                    out.push(id.to_string());
                }
            }
        }
        out
    }

    /// Whether `query` was sent to this server by name (not through a wildcard).
    pub fn addressed_to_me(&self, verb: Verb, query: &Query) -> bool {
        query.key_expr().as_str() == self.keys.query(verb, &self.server)
    }

    /// Reply to a query with a JSON payload, or with an error reply.
    pub async fn reply(&self, verb: Verb, query: &Query, result: Result<Vec<u8>, ProtoError>) {
        let sent = match result {
            Ok(bytes) => {
                query
                    .reply(self.keys.query(verb, &self.server), bytes)
                    .encoding(self.json.clone())
                    .await
            }
            Err(e) => {
                query
                    .reply_err(codec::encode(&e))
                    .encoding(self.json.clone())
                    .await
            }
        };
        if let Err(e) = sent {
            tracing::warn!(verb = verb.as_str(), error = %e, "could not reply");
        }
    }

    /// Put a JSON payload on `key`; dropped rather than blocking under congestion.
    pub async fn put(&self, key: String, bytes: Vec<u8>) {
        self.put_with(key, bytes, CongestionControl::Drop).await;
    }

    /// Put a payload of Zenoh encoding `encoding` (a frame); `block`: wait for room
    /// rather than drop under congestion (the last frame).
    pub async fn put_as(&self, key: String, bytes: Vec<u8>, encoding: &str, block: bool) {
        let cc = if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        let encoding = if encoding == JSON_ENCODING {
            self.json.clone()
        } else {
            Encoding::from(encoding)
        };
        self.send(key, bytes, encoding, cc).await;
    }

    async fn put_with(&self, key: String, bytes: Vec<u8>, cc: CongestionControl) {
        self.send(key, bytes, self.json.clone(), cc).await;
    }

    async fn send(&self, key: String, bytes: Vec<u8>, encoding: Encoding, cc: CongestionControl) {
        if let Err(e) = self
            .session
            .put(key, bytes)
            .encoding(encoding)
            .congestion_control(cc)
            .await
        {
            tracing::debug!(error = %e, "put failed");
        }
    }

    /// Declare the liveliness tokens of newly spawned robots.
    pub async fn add_robots(&mut self, ids: &[String]) {
        for id in ids {
            match self
                .session
                .liveliness()
                .declare_token(self.keys.robot(id, RobotTopic::Alive))
                .await
            {
                Ok(tok) => {
                    self.robot_tokens.insert(id.clone(), tok);
                }
                Err(e) => tracing::warn!(robot = %id, error = %e, "no liveliness token"),
            }
        }
    }

    /// Undeclare the liveliness tokens of despawned robots.
    pub async fn remove_robots(&mut self, ids: &[String]) {
        for id in ids {
            if let Some(tok) = self.robot_tokens.remove(id) {
                let _ = tok.undeclare().await;
            }
        }
    }

    /// Undeclare every token and close the session.
    pub async fn close(mut self) {
        for (_, tok) in self.robot_tokens.drain() {
            let _ = tok.undeclare().await;
        }
        if let Some(tok) = self.server_token.take() {
            let _ = tok.undeclare().await;
        }
        if let Err(e) = self.session.close().await {
            tracing::warn!(error = %e, "closing the Zenoh session");
        }
    }
}
