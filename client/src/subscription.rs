//! Typed streams over Zenoh subscribers.

use crate::client::World;
use crate::ClientError;
use fleetsim_proto::codec::{self, Validate};
use fleetsim_proto::keys::{Key, WorldKeys};
use futures::Stream;
use serde::de::DeserializeOwned;
use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};

/// Decoded messages from a subscriber; dropping it undeclares the subscriber.
#[derive(Debug)]
pub struct Subscription<T> {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    /// The token list that filters this subscription (checked as messages arrive).
    _only_from: Option<LiveServers>,
    _t: PhantomData<fn() -> T>,
}

/// The ids of a world's live `server/<id>` tokens, kept by a liveliness subscriber.
#[derive(Debug)]
pub(crate) struct LiveServers {
    admit: Admit,
    _sub: Subscriber<()>,
}

/// How long after its token went a server's messages still pass: a token's end can
/// overtake the server's last frame (declarations travel ahead of data).
pub const GONE_GRACE: Duration = Duration::from_secs(2);

/// Whether a message's key names a live server (a handle on [`LiveServers`]' set).
#[derive(Debug, Clone)]
pub(crate) struct Admit {
    keys: WorldKeys,
    /// Server id → `None` while its token lives, else when it went.
    ids: Arc<Mutex<HashMap<String, Option<Instant>>>>,
}

impl LiveServers {
    pub(crate) async fn declare(world: &World) -> Result<LiveServers, ClientError> {
        let ids: Arc<Mutex<HashMap<String, Option<Instant>>>> = Arc::default();
        let (keys, set) = (world.keys.clone(), ids.clone());
        let sub = world
            .session
            .liveliness()
            .declare_subscriber(world.keys.server("*"))
            .history(true)
            .callback(move |sample| {
                if let Some(Key::Server { server }) = keys.parse(sample.key_expr().as_str()) {
                    let mut ids = set.lock().unwrap_or_else(PoisonError::into_inner);
                    let now = Instant::now();
                    ids.retain(|_, gone| gone.is_none_or(|t| now.duration_since(t) < GONE_GRACE));
                    let alive = sample.kind() == SampleKind::Put;
                    ids.insert(server.to_string(), (!alive).then_some(now));
                }
            })
            .await?;
        Ok(LiveServers {
            admit: Admit {
                keys: world.keys.clone(),
                ids,
            },
            _sub: sub,
        })
    }

    pub(crate) fn admit(&self) -> Admit {
        self.admit.clone()
    }
}

impl Admit {
    /// Whether `key` (`frame/<server>`, `events/<server>`) is a live server's.
    pub(crate) fn admits(&self, key: &str) -> bool {
        let server = match self.keys.parse(key) {
            Some(Key::Frame { server } | Key::Events { server }) => server,
            _ => return false,
        };
        self.ids
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(server)
            .is_some_and(|gone| gone.is_none_or(|t| t.elapsed() < GONE_GRACE))
    }
}

impl<T: DeserializeOwned + Validate> Subscription<T> {
    pub(crate) fn new(sub: Subscriber<FifoChannelHandler<Sample>>) -> Self {
        Subscription {
            sub,
            _only_from: None,
            _t: PhantomData,
        }
    }

    /// Keep the token list whose [`Admit`] filters this subscription's callback.
    pub(crate) fn filtered_by(mut self, live: LiveServers) -> Self {
        self._only_from = Some(live);
        self
    }

    /// The next message; `None` once the session is closed.
    pub async fn next(&mut self) -> Option<Result<T, ClientError>> {
        let sample = self.sub.recv_async().await.ok()?;
        Some(decode(&sample))
    }

    /// The next message that satisfies `pred`, or `None` after `timeout`.
    pub async fn next_where(
        &mut self,
        timeout: std::time::Duration,
        mut pred: impl FnMut(&T) -> bool,
    ) -> Option<T> {
        tokio::time::timeout(timeout, async {
            while let Some(msg) = self.next().await {
                if let Ok(m) = msg {
                    if pred(&m) {
                        return Some(m);
                    }
                }
            }
            None
        })
        .await
        .ok()
        .flatten()
    }

    /// As a `futures::Stream`.
    pub fn into_stream(self) -> impl Stream<Item = Result<T, ClientError>> {
        futures::stream::unfold(self, |mut s| async move { s.next().await.map(|m| (m, s)) })
    }
}

pub(crate) fn decode<T: DeserializeOwned + Validate>(sample: &Sample) -> Result<T, ClientError> {
    let encoding = sample.encoding().to_string();
    codec::decode_as(&sample.payload().to_bytes(), &encoding).map_err(|error| ClientError::Decode {
        key: sample.key_expr().as_str().to_string(),
        error,
    })
}
