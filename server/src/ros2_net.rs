//! The server's ROS 2 side on Zenoh (`[ros2]`): the `cmd_vel` subscribers, the graph's
//! liveliness tokens, and the puts of each publish tick's samples, all planned by
//! [`fleetsim_ros2::Bridge`]. Only [`crate::net`] calls in here.

use fleetsim_proto::RobotSpec;
use fleetsim_ros2::{Bridge, Sample};
use std::collections::hash_map::Entry;
use std::collections::HashMap;
use tokio::sync::mpsc;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// A roster change for the bridge, applied by the publisher in order.
#[derive(Debug)]
pub(crate) enum RosChange {
    Added(Vec<RobotSpec>),
    Removed(Vec<String>),
}

/// Token work for [`tokens`]: declare an owner's keys, or undeclare them all.
#[derive(Debug)]
pub(crate) enum TokenWork {
    Declare(String, Vec<String>),
    Undeclare(String),
}

/// The bridge as the publisher thread holds it, with the channel to its token task and
/// a declared publisher per data key (a put through one skips the key's resolution:
/// about a third of a session put's cost at 50,000 small samples a second).
#[derive(Debug)]
pub(crate) struct Ros {
    pub(crate) bridge: Bridge,
    tokens: mpsc::UnboundedSender<TokenWork>,
    publishers: HashMap<String, Publisher<'static>>,
}

/// Payload bytes put back to back before the publisher pauses (a quarter of Zenoh's
/// default data queue of 4 batches of 64 KiB).
const BURST_BYTES: usize = 64 * 1024;
/// How long it pauses.
const BURST_PAUSE: std::time::Duration = std::time::Duration::from_micros(300);

/// Owner of the server node's tokens in [`tokens`].
const WORLD: &str = "";

impl Ros {
    /// The bridge of this session, its server node's tokens declared (by a task of
    /// their own, as Zenoh 1.10 declares tokens in time that grows with their number).
    pub(crate) fn new(session: &Session, bridge: Bridge) -> Ros {
        let (tx, rx) = mpsc::unbounded_channel();
        let _ = tx.send(TokenWork::Declare(
            WORLD.to_string(),
            bridge.world_tokens().to_vec(),
        ));
        tokio::spawn(tokens(session.clone(), rx));
        Ros {
            bridge,
            tokens: tx,
            publishers: HashMap::new(),
        }
    }

    pub(crate) fn apply(&mut self, change: RosChange) {
        match change {
            RosChange::Added(specs) => {
                for s in specs {
                    if let Some(keys) = self.bridge.add(&s) {
                        let _ = self.tokens.send(TokenWork::Declare(s.id, keys));
                    }
                }
            }
            RosChange::Removed(ids) => {
                for id in ids {
                    for key in self.bridge.data_keys(&id) {
                        self.publishers.remove(&key);
                    }
                    if !self.bridge.remove(&id).is_empty() {
                        let _ = self.tokens.send(TokenWork::Undeclare(id));
                    }
                }
            }
        }
    }

    /// Put one tick's samples (congestion control drop, as rmw_zenoh's publishers),
    /// each through its key's publisher (declared on first use): how many went out and
    /// how many failed.
    ///
    /// Past every [`BURST_BYTES`] of payload it pauses [`BURST_PAUSE`], so that Zenoh's
    /// transmit queue drains: a thousand odometry messages put at once overflow it, and
    /// congestion control drop then loses one in ten on loopback (measured).
    pub(crate) fn put(&mut self, session: &Session, samples: Vec<Sample>) -> (u64, u64) {
        let (mut ok, mut failed) = (0, 0);
        let mut burst = 0usize;
        for s in samples {
            burst += s.payload.len();
            if burst > BURST_BYTES {
                burst = s.payload.len();
                std::thread::sleep(BURST_PAUSE);
            }
            let publisher = match self.publishers.entry(s.key) {
                Entry::Occupied(e) => e.into_mut(),
                Entry::Vacant(e) => {
                    let declared = session
                        .declare_publisher(e.key().clone())
                        .congestion_control(CongestionControl::Drop)
                        .wait();
                    match declared {
                        Ok(p) => e.insert(p),
                        Err(err) => {
                            failed += 1;
                            tracing::debug!(error = %err, "no ROS 2 publisher");
                            continue;
                        }
                    }
                }
            };
            match publisher
                .put(s.payload)
                .attachment(&s.attachment[..])
                .wait()
            {
                Ok(()) => ok += 1,
                Err(e) => {
                    failed += 1;
                    tracing::debug!(error = %e, "ROS 2 put failed");
                }
            }
        }
        (ok, failed)
    }
}

/// Declare and undeclare the graph's liveliness tokens, off the publisher thread.
async fn tokens(session: Session, mut rx: mpsc::UnboundedReceiver<TokenWork>) {
    let mut held: HashMap<String, Vec<LivelinessToken>> = HashMap::new();
    while let Some(work) = rx.recv().await {
        match work {
            TokenWork::Declare(owner, keys) => {
                let mut toks = Vec::with_capacity(keys.len());
                for k in keys {
                    match session.liveliness().declare_token(k.as_str()).await {
                        Ok(t) => toks.push(t),
                        Err(e) => tracing::warn!(token = %k, error = %e, "no ROS 2 token"),
                    }
                }
                held.entry(owner).or_default().extend(toks);
            }
            TokenWork::Undeclare(owner) => {
                for t in held.remove(&owner).unwrap_or_default() {
                    let _ = t.undeclare().await;
                }
            }
        }
    }
    // Dropping the rest undeclares them.
}
