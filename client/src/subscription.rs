//! Typed streams over Zenoh subscribers.

use crate::client::World;
use crate::ClientError;
use fleetsim_proto::codec::{self, Validate};
use fleetsim_proto::keys::{Key, WorldKeys};
use futures::Stream;
use serde::de::DeserializeOwned;
use std::collections::{HashMap, VecDeque};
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
    /// Messages taken from the queue by [`Subscription::next_latest`], not yet returned.
    pending: VecDeque<Sample>,
    /// Messages [`Subscription::next_latest`] dropped undecoded.
    skipped: u64,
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
            pending: VecDeque::new(),
            skipped: 0,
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
        if let Some(sample) = self.pending.pop_front() {
            return Some(decode(&sample));
        }
        let sample = self.sub.recv_async().await.ok()?;
        Some(decode(&sample))
    }

    /// The next message, for a reader that wants the newest and may fall behind (a
    /// viewer): while at most `behind` messages wait in the queue (256 long), as
    /// [`Subscription::next`]; past that, it takes every waiting message and keeps only
    /// the newest of each key (`frame/<server>`: each server's latest frame), in the
    /// order they came, dropping the rest undecoded and counting them in
    /// [`Subscription::skipped`]. A reader that keeps up skips nothing.
    pub async fn next_latest(&mut self, behind: usize) -> Option<Result<T, ClientError>> {
        let queued = self.sub.len();
        if self.pending.is_empty() && queued > behind {
            let taken: Vec<Sample> = self.sub.try_iter().take(queued).collect();
            let mut newest: HashMap<&str, usize> = HashMap::new();
            for (i, s) in taken.iter().enumerate() {
                newest.insert(s.key_expr().as_str(), i);
            }
            let mut keep: Vec<usize> = newest.into_values().collect();
            keep.sort_unstable();
            self.skipped += (taken.len() - keep.len()) as u64;
            let mut taken: Vec<Option<Sample>> = taken.into_iter().map(Some).collect();
            self.pending
                .extend(keep.into_iter().filter_map(|i| taken[i].take()));
        }
        self.next().await
    }

    /// How many messages wait to be read (at most 256 in Zenoh's queue, and those
    /// [`Subscription::next_latest`] kept).
    pub fn queued(&self) -> usize {
        self.sub.len() + self.pending.len()
    }

    /// How many messages [`Subscription::next_latest`] has dropped to catch up.
    pub fn skipped(&self) -> u64 {
        self.skipped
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
