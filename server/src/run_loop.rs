//! The step loop: a step when one is due, then one batch of inbound work; publishing,
//! lockstep steps and the shutdown.

use crate::net::{Request, Snapshot};
use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, EventKind};
use fleetsim_proto::keys::IdPatterns;
use fleetsim_proto::limits::echo_ids;
use fleetsim_proto::sensor::{LaserScan, LidarSpec};
use fleetsim_proto::{Frame, Pose};
use fleetsim_sim::world::Scan;
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// How long a fast-mode tick steps before it looks at the network again.
const FAST_SLICE: Duration = Duration::from_millis(2);

/// The wall time of one chunk of a long lockstep `step`, between which it looks whether
/// shutdown was asked for.
const LOCKSTEP_CHUNK: Duration = Duration::from_millis(100);

impl Server {
    pub(crate) async fn serve(
        &mut self,
        mut requests: mpsc::Receiver<Request>,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) {
        // Awaited by a task of its own, which raises the flag a long request watches
        // (this task is busy while it runs) and then wakes this loop.
        let stopping = self.stopping.clone();
        let stopped = std::sync::Arc::new(tokio::sync::Notify::new());
        let wake = stopped.clone();
        let watch = tokio::spawn(async move {
            shutdown.await;
            stopping.store(true, std::sync::atomic::Ordering::SeqCst);
            wake.notify_one();
        });
        // Not left behind when the loop ends otherwise (its request channel closed).
        struct Abort(tokio::task::JoinHandle<()>);
        impl Drop for Abort {
            fn drop(&mut self) {
                self.0.abort();
            }
        }
        let _watch = Abort(watch);
        let shutdown = stopped.notified();
        tokio::pin!(shutdown);
        // The other servers' frames are decoded from the start when this world checks
        // contact or has sensors (a lockstep server takes no step before its first
        // request, and a frame another sent before then would be lost to a spawn check).
        self.update_foreign();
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
            // Unbiased: a flood of puts must not starve requests, nor requests puts. A
            // request first takes the puts that arrived before it (a client's put then
            // `step`: the step applies the put, whichever branch is picked first).
            tokio::select! {
                _ = &mut shutdown => break,
                _ = self.net.pending() => self.drain(),
                req = requests.recv() => match req {
                    Some(r) => {
                        self.drain();
                        self.request(r);
                    }
                    None => break,
                },
                _ = sleep => {}
            }
        }
    }

    pub(crate) async fn stop(mut self) {
        let last = self.snapshot();
        tracing::info!(server = %self.cfg.server, "shutting down");
        self.pool = None;
        self.net.close(last).await;
    }

    /// Steps due on the clock, then a publish if one is due.
    pub(crate) fn tick(&mut self) {
        let began = Instant::now();
        loop {
            self.step_once();
            if self.clock.mode != ClockMode::Fast || began.elapsed() >= FAST_SLICE {
                break;
            }
        }
        // While catching up on late steps, skip the publish tick if a snapshot costs
        // more than a step period: the steps come first, the next tick publishes. But
        // never for a whole publish period: a step rate near the timer's resolution
        // keeps the loop a little behind for good.
        let slow = self.clock.behind() && self.publish_cost > self.clock.step_period();
        let overdue = self.clock.publish_overdue();
        if self.clock.publish_due() && (!slow || overdue) {
            let t0 = Instant::now();
            self.publish();
            self.publish_cost = t0.elapsed();
            // A tick taken only because it was overdue restarts the schedule from now:
            // else every catch-up step would be overdue in turn and publish.
            if slow {
                self.clock.restart_publish_schedule();
            }
        }
    }

    /// The other servers' robots, from their latest frames, as obstacles for this
    /// server's next steps (contact on) and for its sensors: one publish period late,
    /// documented.
    pub(crate) fn update_foreign(&mut self) {
        // Contact can come on with a spawned robot's own setting, sensors with a spawned
        // robot: the flag follows.
        let on = self.world.contact_on() || self.world.has_sensors();
        self.net.set_foreign_wanted(on);
        if !on {
            return;
        }
        let Some((foreign, version)) = self.net.foreign(self.foreign_seen) else {
            return; // nothing new since the last step
        };
        self.foreign_seen = version;
        let mut robots = Vec::new();
        for (id, pose, spec) in foreign {
            let Some(spec) = spec else { continue };
            if self.world.contains(&id) {
                continue;
            }
            let shape = self
                .foreign_shapes
                .entry(id.clone())
                .or_insert_with(|| {
                    let shape = fleetsim_sim::Model::new(&spec.drive)
                        .map(|m| fleetsim_sim::World::shape_of(&spec, &m))
                        .unwrap_or_else(|_| {
                            fleetsim_sim::collide::footprint(
                                &fleetsim_proto::geometry::Footprint::Circle {
                                    radius: 0.1,
                                    offset: [0.0, 0.0],
                                },
                            )
                        });
                    std::sync::Arc::new(shape)
                })
                .clone();
            robots.push((id, pose.to_isometry(), shape));
        }
        self.world.set_foreign(robots);
    }

    /// `f` on the world from inside the stepping pool (when there is one): the steps,
    /// and the command batches before them, so that the threads that write a batch's
    /// inputs are the ones that step those robots next (their columns are then in
    /// those threads' caches; a batch written from elsewhere leaves them dirty in
    /// another core's), and a large batch's parallel part runs on this pool rather than
    /// rayon's global one.
    pub(crate) fn on_pool<R: Send>(
        &mut self,
        f: impl FnOnce(&mut fleetsim_sim::World) -> R + Send,
    ) -> R {
        let world = &mut self.world;
        match &self.pool {
            Some(pool) => pool.install(|| f(world)),
            None => f(world),
        }
    }

    pub(crate) fn step_once(&mut self) {
        self.update_foreign();
        let t0 = Instant::now();
        let dt = self.clock.dt();
        self.on_pool(|world| world.step(dt));
        self.clock.stepped(t0, t0.elapsed(), self.world.time());
        self.report_non_finite();
        self.report_contacts();
        if self.clock.mode == ClockMode::Lockstep {
            return;
        }
        let stale = self.world.stop_stale(self.stamp());
        if !stale.is_empty() {
            self.event_about(EventKind::Stopped, "command timeout", stale);
        }
    }

    /// Report robots the step's last guard stopped (see [`World::take_non_finite`]).
    pub(crate) fn report_non_finite(&mut self) {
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
    /// Take `steps` lockstep steps: how many were taken (fewer only when shutdown was
    /// asked for meanwhile).
    pub(crate) fn step_lockstep(&mut self, steps: u32) -> u32 {
        if steps == 0 {
            return 0;
        }
        self.update_foreign();
        let t0 = Instant::now();
        let dt = self.clock.dt();
        // In chunks of about LOCKSTEP_CHUNK of wall time (a chunk's steps are one
        // `step_many`: the same bits as any other grouping), so that a shutdown asked
        // for meanwhile ends the request between two of them.
        let mut taken: u32 = 0;
        let mut chunk: u32 = 1;
        while taken < steps {
            if self.stopping.load(std::sync::atomic::Ordering::SeqCst) {
                break;
            }
            let n = chunk.min(steps - taken);
            let c0 = Instant::now();
            self.on_pool(|world| world.step_many(dt, u64::from(n)));
            taken += n;
            let per_step = c0
                .elapsed()
                .div_f64(f64::from(n))
                .max(Duration::from_nanos(1));
            chunk = (LOCKSTEP_CHUNK.as_secs_f64() / per_step.as_secs_f64())
                .clamp(1.0, f64::from(u32::MAX)) as u32;
        }
        if taken > 0 {
            let each = t0.elapsed().div_f64(f64::from(taken));
            for _ in 0..taken {
                self.clock.stepped(t0, each, self.world.time());
            }
        }
        self.report_non_finite();
        self.report_contacts();
        taken
    }

    /// This tick's frame (and what the publisher puts per robot).
    pub(crate) fn snapshot(&self) -> Snapshot {
        self.snapshot_with(true)
    }

    /// [`Server::snapshot`]; without `robots` its frame has none (its bytes are made
    /// apart).
    fn snapshot_with(&self, robots: bool) -> Snapshot {
        let robots = if robots {
            self.world.states()
        } else {
            Vec::new()
        };
        let odometry = if self.cfg.publish_odometry || self.cfg.frame_odometry || self.net.ros2_on()
        {
            self.world.odom_states()
        } else {
            Vec::new()
        };
        let frame = Frame {
            scans: Vec::new(),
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
            odometry,
            put_odometry: self.cfg.publish_odometry,
            scans: Vec::new(),
        }
    }

    /// The scans taken since the last publish tick, as messages.
    fn fresh_scans(&mut self) -> Vec<LaserScan> {
        self.world
            .take_scans()
            .into_iter()
            .map(|(id, spec, scan)| message(&id, &spec, &scan))
            .collect()
    }

    /// The latest scans of the robots of this server that `patterns` name (ids, or
    /// patterns with `*`), by id.
    pub(crate) fn latest_scans(&self, patterns: &[String]) -> Vec<LaserScan> {
        if patterns.is_empty() || !self.world.has_sensors() {
            return Vec::new();
        }
        // Checked with the request (`ControlRequest::validate`): this cannot fail.
        let Ok(patterns) = IdPatterns::new("scans", patterns.to_vec()) else {
            return Vec::new();
        };
        let mut ids: Vec<&str> = self.world.ids().filter(|id| patterns.matches(id)).collect();
        ids.sort_unstable();
        ids.into_iter()
            .flat_map(|id| {
                self.world
                    .scans(id)
                    .unwrap_or_default()
                    .into_iter()
                    .map(move |(spec, scan)| message(id, &spec, &scan))
            })
            .collect()
    }

    /// Hand this tick's frame to the publisher.
    pub(crate) fn publish(&mut self) {
        let mut snap = self.snapshot();
        snap.scans = self.fresh_scans();
        self.net.publish(snap);
        self.clock.published();
    }

    /// [`Server::publish`], returning the frame in `encoding` (a binary lockstep reply);
    /// the publisher puts the same bytes when the world's encoding is `encoding`.
    pub(crate) fn publish_encoded(&mut self, encoding: codec::FrameEncoding) -> Vec<u8> {
        // Columns need no RobotState each (an id allocated per robot) unless the
        // publisher puts states or ROS 2 messages from them, or encodes the frame itself.
        let rows = encoding == codec::FrameEncoding::Columns
            && encoding == self.cfg.frame_encoding
            && !self.cfg.publish_states
            && !self.net.ros2_on();
        let mut snap = if rows {
            self.snapshot_with(false)
        } else {
            self.snapshot()
        };
        snap.scans = self.fresh_scans();
        let bytes = if rows {
            let w = &self.world;
            fleetsim_proto::columns::encode_rows(w.steps(), w.time(), &self.cfg.server, &w.rows())
        } else {
            encoding.encode(&snap.frame)
        };
        if encoding == self.cfg.frame_encoding {
            snap.frame_bytes = Some(bytes.clone());
        }
        self.net.publish(snap);
        self.clock.published();
        bytes
    }

    /// [`Server::publish`], returning the frame as JSON with `scans` in it (the lockstep
    /// reply); a JSON world publishes those same bytes when it carries no scans.
    pub(crate) fn publish_json(&mut self, scans: Vec<LaserScan>) -> Vec<u8> {
        let mut snap = self.snapshot();
        snap.scans = self.fresh_scans();
        let plain = scans.is_empty();
        snap.frame.scans = scans;
        let json = codec::encode(&snap.frame);
        snap.frame.scans = Vec::new();
        if plain && self.cfg.frame_encoding == codec::FrameEncoding::Json {
            snap.frame_bytes = Some(json.clone());
        }
        self.net.publish(snap);
        self.clock.published();
        json
    }
}

/// A scan as the world took it, as the message for robot `id`.
fn message(id: &str, spec: &LidarSpec, scan: &Scan) -> LaserScan {
    LaserScan::new(
        id,
        spec,
        scan.time,
        Pose::from_isometry(&scan.world_from_sensor),
        scan.ranges.clone(),
    )
}
