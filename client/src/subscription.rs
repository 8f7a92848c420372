//! Typed streams over Zenoh subscribers.

use crate::ClientError;
use fleetsim_proto::codec::{self, Validate};
use futures::Stream;
use serde::de::DeserializeOwned;
use std::marker::PhantomData;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// Decoded messages from a subscriber; dropping it undeclares the subscriber.
#[derive(Debug)]
pub struct Subscription<T> {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    _t: PhantomData<fn() -> T>,
}

impl<T: DeserializeOwned + Validate> Subscription<T> {
    pub(crate) fn new(sub: Subscriber<FifoChannelHandler<Sample>>) -> Self {
        Subscription {
            sub,
            _t: PhantomData,
        }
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
