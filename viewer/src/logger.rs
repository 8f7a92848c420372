//! Frames into rerun: batched archetypes per drive type and tick.
//!
//! Entity layout (all under `world/` use the world frame, metres):
//! - `world/robots/<drive>/position`: `Points2D`, one point per robot, labelled by id;
//! - `world/robots/<drive>/body`, `.../wheels`: `LineStrips2D` (outlines, wheels);
//! - `world/robots/<drive>/heading`: `Arrows2D`;
//! - `world/trails/<drive>`: `Points2D`, every robot's reference point again, unlabelled:
//!   at most one point per robot and logged frame, never re-logged. The layout's trails view
//!   ([`crate::layout`]) shows it over a visible time range of the last `--trail`
//!   seconds, which draws each robot's recent path (not logged with `--trail 0`; a
//!   fleet whose trails would hold more than `--trail-points` points gets a point per
//!   robot less often, see [`trail_interval`]);
//! - `world/map/obstacles`: `LineStrips2D`, the static obstacles (logged once, static);
//! - `world/map/grid`: `LineStrips2D`, the occupancy grid's occupied cells, a rectangle
//!   per run of a row (static);
//! - `world/robots/stalled`: `Points2D`, a red ring on every robot stalled at a contact;
//! - `world/scans/lidar/hits`: `Points2D`, where every lidar's latest scan returned (one
//!   batch for all sensors, logged with each frame); `world/scans/lidar/sensors`: each
//!   sensor's pose, labelled `<robot>/<sensor>`;
//! - `world/odometry/<id>/estimate`: the dead-reckoning estimate (a heading arrow);
//!   `world/trails/odometry/<id>`: its point at each estimate, a trail as above;
//! - `plots/<id>/{vx,vy,omega,steer}`: `Scalars` for the first robots (bounded);
//! - `odometry/<id>/{position_error,heading_error}`: `Scalars`, the estimate's drift;
//! - `events`: `TextLog` of spawns, despawns, stops and errors.
//!
//! Timelines: `sim_time` (the frame's sim time) and `tick` (its step count).

use crate::draw;
use fleetsim_proto::control::{Event, EventKind};
use fleetsim_proto::drive::{AckermannState, TricycleState};
use fleetsim_proto::{DriveKind, DriveState, Frame, OdomState, RobotSpec};
use rerun::RecordingStream;
use std::collections::{BTreeMap, HashMap};

/// How much to log.
#[derive(Debug, Clone)]
pub struct Options {
    /// Seconds of sim time a trail reaches back (the trails view's visible time range);
    /// 0: no trail points and no trails view.
    pub trail: f64,
    /// The most trail points the trails view holds at once, over all robots (what a
    /// viewer draws each frame): a large fleet's robots get a trail point less often than
    /// every frame, see [`trail_interval`].
    pub trail_points: usize,
    /// Robots (first by id) that get time series.
    pub plot_robots: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            trail: 10.0,
            trail_points: 250_000,
            plot_robots: 8,
        }
    }
}

/// The sim time between two trail points of a robot, so that `trails` trails (robots
/// and odometry estimates) of `seconds` hold at most about `points` points together:
/// 0 (every frame) while they fit.
pub fn trail_interval(seconds: f64, trails: usize, points: usize) -> f64 {
    seconds * trails as f64 / points.max(1) as f64
}

/// Whether what was last logged at sim time `last` is due again at `now`, `interval`
/// apart (within 1 ns): a frame under `--hz`, a trail point. A clock that went back, as
/// after a `reset`, starts afresh.
pub fn due(last: Option<f64>, now: f64, interval: f64) -> bool {
    last.is_none_or(|t| now < t || now - t >= interval - 1e-9)
}

/// Turns frames into rerun logs.
pub struct Logger {
    rec: RecordingStream,
    opts: Options,
    specs: HashMap<String, RobotSpec>,
    plotted: Vec<String>,
    frames: u64,
    /// The sim time of the last robot trail points.
    trailed: Option<f64>,
    /// The sim time of each odometry estimate's last trail point.
    odom_trailed: HashMap<String, f64>,
    /// Each server's robots as of its latest frame, and when that came (wall clock): a
    /// frame draws the robots of every server's latest, so that the servers of one world
    /// do not draw over each other's robots; a server silent for [`SERVER_GONE`] is
    /// dropped.
    latest: BTreeMap<String, (Vec<fleetsim_proto::RobotState>, std::time::Instant)>,
    /// The drive types drawn by the last frame (one no robot has any more is cleared).
    drawn: std::collections::BTreeSet<DriveKind>,
    /// Whether scans were drawn last (cleared when none are left).
    scanned: bool,
    /// The ids of the robots the last frame drew.
    drawn_ids: std::collections::HashSet<String>,
}

/// A server whose frames stop for this long (wall clock) is taken to be gone: its robots
/// are no longer drawn.
pub const SERVER_GONE: std::time::Duration = std::time::Duration::from_secs(3);

impl std::fmt::Debug for Logger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Logger")
            .field("frames", &self.frames)
            .finish()
    }
}

impl Logger {
    pub fn new(rec: RecordingStream, opts: Options) -> Self {
        Logger {
            rec,
            opts,
            specs: HashMap::new(),
            plotted: Vec::new(),
            frames: 0,
            trailed: None,
            odom_trailed: HashMap::new(),
            latest: BTreeMap::new(),
            drawn: std::collections::BTreeSet::new(),
            scanned: false,
            drawn_ids: std::collections::HashSet::new(),
        }
    }

    /// Whether the robots drawn include `id` (from some server's latest frame).
    pub fn draws(&self, id: &str) -> bool {
        self.drawn_ids.contains(id)
    }

    pub fn recording(&self) -> &RecordingStream {
        &self.rec
    }

    /// Frames logged so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Remember robot specs (for footprints); returns whether any was new.
    pub fn add_specs(&mut self, specs: impl IntoIterator<Item = RobotSpec>) {
        for s in specs {
            self.specs.insert(s.id.clone(), s);
        }
        let mut ids: Vec<&String> = self.specs.keys().collect();
        ids.sort();
        self.plotted = ids
            .into_iter()
            .take(self.opts.plot_robots)
            .cloned()
            .collect();
    }

    /// Ids in the frame without a known spec.
    pub fn unknown(&self, frame: &Frame) -> Vec<String> {
        frame
            .robots
            .iter()
            .filter(|r| !self.specs.contains_key(&r.id))
            .map(|r| r.id.clone())
            .collect()
    }

    /// A robot despawned at sim time `time`: its spec forgotten and its odometry
    /// estimate cleared from the world view then (its drawing leaves with its server's
    /// next frame).
    pub fn forget(&mut self, id: &str, time: f64) -> anyhow::Result<()> {
        self.rec.set_duration_secs("sim_time", time);
        self.rec.disable_timeline("tick");
        self.specs.remove(id);
        self.odom_trailed.remove(id);
        self.rec
            .log(format!("world/odometry/{id}"), &rerun::Clear::recursive())?;
        Ok(())
    }

    /// The sim time between two trail points of a robot, for trails of this many robots
    /// and the odometry estimates seen.
    fn interval(&self, robots: usize) -> f64 {
        let trails = robots.max(self.specs.len()) + self.odom_trailed.len();
        trail_interval(self.opts.trail, trails, self.opts.trail_points)
    }

    /// Send the viewer's layout ([`crate::layout`]) with the recording.
    pub fn log_layout(&self) -> anyhow::Result<()> {
        crate::layout::send(&self.rec, self.opts.trail)
    }

    fn time(&self, frame: &Frame) {
        self.rec.set_duration_secs("sim_time", frame.time);
        self.rec
            .set_time_sequence("tick", i64::try_from(frame.step).unwrap_or(i64::MAX));
    }

    /// The servers' static obstacles (`map/*`), once, as static data.
    pub fn log_map(&self, maps: &[fleetsim_proto::control::MapReply]) -> anyhow::Result<()> {
        let cells: Vec<Vec<[f32; 2]>> = maps
            .iter()
            .filter_map(|m| m.grid.as_ref())
            .flat_map(draw::grid)
            .collect();
        if !cells.is_empty() {
            self.rec.log_static(
                "world/map/grid",
                &rerun::LineStrips2D::new(cells)
                    .with_colors([rerun::Color::from_rgb(60, 60, 60)])
                    .with_radii([0.01]),
            )?;
        }
        let strips: Vec<Vec<[f32; 2]>> = maps
            .iter()
            .flat_map(|m| m.obstacles.iter().map(draw::obstacle))
            .collect();
        if strips.is_empty() {
            return Ok(());
        }
        let labels: Vec<String> = maps
            .iter()
            .flat_map(|m| m.obstacles.iter().map(|o| o.id().unwrap_or("").to_string()))
            .collect();
        self.rec.log_static(
            "world/map/obstacles",
            &rerun::LineStrips2D::new(strips)
                .with_labels(labels)
                .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                .with_radii([0.02]),
        )?;
        Ok(())
    }

    /// Log one frame: the world's robots (this frame's, and every other server's as of
    /// its latest frame) drawn, this frame's robots' trail points and time series, and
    /// its odometry.
    pub fn log_frame(&mut self, frame: &Frame) -> anyhow::Result<()> {
        self.time(frame);
        self.latest.insert(
            frame.server.clone(),
            (frame.robots.clone(), std::time::Instant::now()),
        );
        self.draw_world()?;
        let trail = self.opts.trail > 0.0
            && due(self.trailed, frame.time, self.interval(frame.robots.len()));
        if trail {
            self.trailed = Some(frame.time);
        }
        self.log_trails(frame, trail)?;
        self.frames += 1;
        Ok(())
    }

    /// Drop the servers whose frames stopped [`SERVER_GONE`] ago, and draw the world
    /// without their robots (at the last frame's time): the servers dropped, by name.
    /// Called between frames, so that the last server's going is drawn too.
    pub fn expire(&mut self) -> anyhow::Result<Vec<String>> {
        self.expire_at(std::time::Instant::now())
    }

    /// [`Logger::expire`] as of `now`.
    pub fn expire_at(&mut self, now: std::time::Instant) -> anyhow::Result<Vec<String>> {
        let gone: Vec<String> = self
            .latest
            .iter()
            .filter(|(_, (_, at))| now.duration_since(*at) >= SERVER_GONE)
            .map(|(s, _)| s.clone())
            .collect();
        if !gone.is_empty() {
            self.latest.retain(|s, _| !gone.contains(s));
            self.draw_world()?;
        }
        Ok(gone)
    }

    /// Draw the robots of every server's latest frame: the stalled ones marked, each
    /// drive type's bodies, wheels and headings, and a clear for a drive type none of
    /// them has any more.
    fn draw_world(&mut self) -> anyhow::Result<()> {
        let world: Vec<&fleetsim_proto::RobotState> =
            self.latest.values().flat_map(|(rs, _)| rs).collect();
        self.drawn_ids = world.iter().map(|r| r.id.clone()).collect();
        let stalled: Vec<[f32; 2]> = world
            .iter()
            .filter(|r| r.stalled)
            .map(|r| [r.pose.x as f32, r.pose.y as f32])
            .collect();
        self.rec.log(
            "world/robots/stalled",
            &rerun::Points2D::new(stalled)
                .with_colors([rerun::Color::from_rgb(229, 57, 53)])
                .with_radii([0.12]),
        )?;
        let mut by_kind: BTreeMap<DriveKind, Vec<&fleetsim_proto::RobotState>> = BTreeMap::new();
        for r in &world {
            by_kind.entry(r.drive.kind()).or_default().push(r);
        }
        // A drive type no robot has any more (its last one despawned, its server gone).
        for kind in std::mem::take(&mut self.drawn) {
            if !by_kind.contains_key(&kind) {
                self.rec.log(
                    format!("world/robots/{}", kind.as_str()),
                    &rerun::Clear::recursive(),
                )?;
            }
        }
        self.drawn = by_kind.keys().copied().collect();
        for (kind, robots) in &by_kind {
            let c = draw::color(*kind);
            let color = rerun::Color::from_rgb(c[0], c[1], c[2]);
            let base = format!("world/robots/{}", kind.as_str());
            let positions: Vec<[f32; 2]> = robots
                .iter()
                .map(|r| [r.pose.x as f32, r.pose.y as f32])
                .collect();
            let labels: Vec<&str> = robots.iter().map(|r| r.id.as_str()).collect();
            self.rec.log(
                format!("{base}/position"),
                &rerun::Points2D::new(positions)
                    .with_labels(labels)
                    .with_colors([color])
                    .with_radii([0.03]),
            )?;
            let mut outlines = Vec::with_capacity(robots.len());
            let mut wheels = Vec::new();
            let mut origins = Vec::with_capacity(robots.len());
            let mut vectors = Vec::with_capacity(robots.len());
            for r in robots {
                let Some(spec) = self.specs.get(&r.id) else {
                    continue;
                };
                let s = draw::shape(&spec.drive, r);
                outlines.push(s.outline);
                wheels.extend(s.wheels.into_iter().map(|w| w.to_vec()));
                origins.push(s.arrow.0);
                vectors.push(s.arrow.1);
            }
            self.rec.log(
                format!("{base}/body"),
                &rerun::LineStrips2D::new(outlines).with_colors([color]),
            )?;
            self.rec.log(
                format!("{base}/wheels"),
                &rerun::LineStrips2D::new(wheels)
                    .with_colors([rerun::Color::from_rgb(40, 40, 40)])
                    .with_radii([0.015]),
            )?;
            self.rec.log(
                format!("{base}/heading"),
                &rerun::Arrows2D::from_vectors(vectors)
                    .with_origins(origins)
                    .with_colors([color]),
            )?;
        }
        Ok(())
    }

    /// This frame's robots' trail points (when `trail`), its odometry, and its plotted
    /// robots' time series.
    fn log_trails(&mut self, frame: &Frame, trail: bool) -> anyhow::Result<()> {
        // Trail points of this frame's robots only: the other servers' log their own.
        if trail {
            let mut own: BTreeMap<DriveKind, Vec<[f32; 2]>> = BTreeMap::new();
            for r in &frame.robots {
                own.entry(r.drive.kind())
                    .or_default()
                    .push([r.pose.x as f32, r.pose.y as f32]);
            }
            for (kind, positions) in own {
                let c = draw::color(kind);
                self.rec.log(
                    format!("world/trails/{}", kind.as_str()),
                    &rerun::Points2D::new(positions)
                        .with_colors([rerun::Color::from_rgb(c[0], c[1], c[2])])
                        .with_radii([0.008]),
                )?;
            }
        }
        // A frame's estimates get trail points with its robots.
        for o in &frame.odometry {
            self.log_odom(o, trail)?;
        }
        for r in &frame.robots {
            if !self.plotted.contains(&r.id) {
                continue;
            }
            let base = format!("plots/{}", r.id);
            self.rec
                .log(format!("{base}/vx"), &rerun::Scalars::single(r.twist.vx))?;
            self.rec
                .log(format!("{base}/vy"), &rerun::Scalars::single(r.twist.vy))?;
            self.rec.log(
                format!("{base}/omega"),
                &rerun::Scalars::single(r.twist.omega),
            )?;
            let steer = match r.drive {
                DriveState::Tricycle(TricycleState { steer, .. })
                | DriveState::Ackermann(AckermannState { steer, .. }) => Some(steer),
                _ => None,
            };
            if let Some(steer) = steer {
                self.rec
                    .log(format!("{base}/steer"), &rerun::Scalars::single(steer))?;
            }
        }
        Ok(())
    }

    /// Log the latest scan of every sensor (by robot and sensor id) at the last frame's
    /// time: their returns as one batch of points, and the sensors' poses.
    pub fn log_scans(
        &mut self,
        scans: &BTreeMap<(String, String), fleetsim_proto::sensor::LaserScan>,
    ) -> anyhow::Result<()> {
        if scans.is_empty() {
            // The last sensors gone (despawned, their server gone): nothing drawn.
            if std::mem::take(&mut self.scanned) {
                self.rec
                    .log("world/scans/lidar", &rerun::Clear::recursive())?;
            }
            return Ok(());
        }
        self.scanned = true;
        let hits: Vec<[f32; 2]> = scans.values().flat_map(draw::scan_hits).collect();
        self.rec.log(
            "world/scans/lidar/hits",
            &rerun::Points2D::new(hits)
                .with_colors([rerun::Color::from_rgb(255, 179, 0)])
                .with_radii([0.02]),
        )?;
        let (labels, at): (Vec<String>, Vec<[f32; 2]>) = scans
            .iter()
            .map(|((robot, sensor), s)| {
                (
                    format!("{robot}/{sensor}"),
                    [s.pose.x as f32, s.pose.y as f32],
                )
            })
            .unzip();
        self.rec.log(
            "world/scans/lidar/sensors",
            &rerun::Points2D::new(at)
                .with_labels(labels)
                .with_colors([rerun::Color::from_rgb(255, 179, 0)])
                .with_radii([0.04]),
        )?;
        Ok(())
    }

    /// Log one robot's odometry estimate (from `robot/<id>/odom` or a frame) at its
    /// sim time: the estimated pose, its trail point (`world/trails/odometry/<id>`, in
    /// the trails view) and the drift as time series.
    pub fn log_odometry(&mut self, o: &OdomState) -> anyhow::Result<()> {
        self.rec.set_duration_secs("sim_time", o.time);
        // The message carries no step count: leave it off the `tick` timeline.
        self.rec.disable_timeline("tick");
        let trail = self.opts.trail > 0.0
            && due(
                self.odom_trailed.get(&o.id).copied(),
                o.time,
                self.interval(0),
            );
        self.log_odom(o, trail)
    }

    /// Log an estimate, and a trail point of it if `trail`.
    fn log_odom(&mut self, o: &OdomState, trail: bool) -> anyhow::Result<()> {
        let kind = self.specs.get(&o.id).map(|s| s.drive.kind());
        let c = kind.map_or([128, 128, 128], draw::color);
        // the estimate is drawn lighter than the robot's ground truth
        let light = |v: u8| v / 2 + 128;
        let color = rerun::Color::from_rgb(light(c[0]), light(c[1]), light(c[2]));
        let base = format!("world/odometry/{}", o.id);
        let p = [o.pose.x as f32, o.pose.y as f32];
        let (s, co) = o.pose.theta.sin_cos();
        self.rec.log(
            format!("{base}/estimate"),
            &rerun::Arrows2D::from_vectors([[0.2 * co as f32, 0.2 * s as f32]])
                .with_origins([p])
                .with_labels([format!("{} (odom)", o.id)])
                .with_colors([color]),
        )?;
        if trail {
            self.odom_trailed.insert(o.id.clone(), o.time);
            self.rec.log(
                format!("world/trails/odometry/{}", o.id),
                &rerun::Points2D::new([p])
                    .with_colors([color])
                    .with_radii([0.006]),
            )?;
        }
        let plots = format!("odometry/{}", o.id);
        self.rec.log(
            format!("{plots}/position_error"),
            &rerun::Scalars::single(o.position_error),
        )?;
        self.rec.log(
            format!("{plots}/heading_error"),
            &rerun::Scalars::single(o.heading_error),
        )?;
        Ok(())
    }

    /// Log a server event as text.
    pub fn log_event(&self, ev: &Event) -> anyhow::Result<()> {
        self.rec.set_duration_secs("sim_time", ev.time);
        // An event carries no step count: leave it off the `tick` timeline (the last
        // frame's tick would date it wrong).
        self.rec.disable_timeline("tick");
        let level = match ev.kind {
            EventKind::Error | EventKind::Contact => rerun::TextLogLevel::WARN,
            _ => rerun::TextLogLevel::INFO,
        };
        let mut text = format!("[{}] {:?}", ev.server, ev.kind);
        if let Some(code) = ev.code {
            text.push_str(&format!(" {code}"));
        }
        if let Some(robot) = &ev.robot {
            text.push_str(&format!(" {robot}"));
        }
        text.push_str(&format!(": {}", ev.message));
        // (A contact's message names what it touches already.)
        if !ev.touching.is_empty() && ev.touching.iter().any(|t| !ev.message.contains(t.as_str())) {
            text.push_str(&format!(" ({})", ev.touching.join(", ")));
        }
        self.rec
            .log("events", &rerun::TextLog::new(text).with_level(level))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_fleets_trails_thin_out_to_the_point_budget() {
        // 7 robots, 10 s: every frame.
        let small = trail_interval(10.0, 7, 250_000);
        assert!(small < 1e-3, "{small}");
        // 10,000 robots, 10 s, 250k points: a point every 0.4 s, 25 per trail.
        let big = trail_interval(10.0, 10_000, 250_000);
        assert!((big - 0.4).abs() < 1e-12, "{big}");
        // Frames at 10 Hz: due at 0, 0.4, 0.8 … (not at 0.1–0.3), whatever the rounding.
        let mut last = None;
        let mut logged = Vec::new();
        for k in 0..13 {
            let now = f64::from(k) * 0.1;
            if due(last, now, big) {
                last = Some(now);
                logged.push(k);
            }
        }
        assert_eq!(logged, [0, 4, 8, 12]);
        // A clock that went back starts afresh.
        assert!(due(Some(5.0), 1.0, big));
        assert!(!due(Some(1.0), 1.1, big));
    }

    /// What a recording logged: each row's entity and its components' names.
    fn logged(
        rec: &RecordingStream,
        storage: &rerun::sink::MemorySinkStorage,
    ) -> Vec<(String, Vec<String>)> {
        rec.flush_blocking().expect("flushed");
        storage
            .take()
            .into_iter()
            .filter_map(|m| match m {
                rerun::log::LogMsg::ArrowMsg(_, a) => rerun::log::Chunk::from_arrow_msg(&a).ok(),
                _ => None,
            })
            .flat_map(|c| {
                let names: Vec<String> =
                    c.components_identifiers().map(|i| i.to_string()).collect();
                vec![(c.entity_path().to_string(), names); c.num_rows()]
            })
            .collect()
    }

    #[test]
    fn every_servers_robots_are_drawn_and_a_drive_type_with_none_left_is_cleared() {
        let specs = fleetsim_server::Config::embedded()
            .expect("embedded")
            .robots;
        let mut w = fleetsim_sim::World::new();
        w.spawn(specs.clone(), 0.0, 0.0).expect("spawn");
        let states = w.states();
        let (rec, storage) = rerun::RecordingStreamBuilder::new("test")
            .memory()
            .expect("memory");
        let mut logger = Logger::new(rec.clone(), Options::default());
        logger.add_specs(specs);
        let kind = |k: DriveKind| move |r: &&fleetsim_proto::RobotState| r.drive.kind() == k;
        let frame = |server: &str, step, robots: Vec<fleetsim_proto::RobotState>| Frame {
            server: server.into(),
            step,
            time: step as f64 * 0.01,
            robots,
            odometry: Vec::new(),
            scans: Vec::new(),
        };
        // Server a has the omni3 robot, server b the others.
        let (a, b): (Vec<_>, Vec<_>) = states.into_iter().partition(|r| kind(DriveKind::Omni3)(&r));
        logger.log_frame(&frame("a", 1, a.clone())).expect("logged");
        logger.log_frame(&frame("b", 1, b.clone())).expect("logged");
        assert!(a.iter().chain(&b).all(|r| logger.draws(&r.id)));
        let first = logged(&rec, &storage);
        // b's frame drew a's robot too.
        assert_eq!(
            first
                .iter()
                .filter(|(e, _)| e == "/world/robots/omni3/position")
                .count(),
            2,
            "{first:?}"
        );
        // a's robot despawned: its drive type is cleared, the others are still drawn.
        logger
            .log_frame(&frame("a", 2, Vec::new()))
            .expect("logged");
        let next = logged(&rec, &storage);
        assert!(
            next.iter()
                .any(|(e, c)| e == "/world/robots/omni3" && c.iter().any(|c| c.contains("Clear"))),
            "{next:?}"
        );
        assert!(b.iter().all(|r| logger.draws(&r.id)) && !logger.draws(&a[0].id));
        // b, the last server, goes quiet: nothing is dropped before SERVER_GONE, then
        // it is, and its drive types are cleared without another frame.
        let now = std::time::Instant::now();
        assert!(logger.expire_at(now).expect("expired").is_empty());
        assert!(b.iter().all(|r| logger.draws(&r.id)));
        let gone = logger
            .expire_at(now + SERVER_GONE + std::time::Duration::from_millis(1))
            .expect("expired");
        assert_eq!(gone, ["a", "b"], "a's frame (no robots) is as old as b's");
        assert!(b.iter().all(|r| !logger.draws(&r.id)));
        let last = logged(&rec, &storage);
        let cleared = |kind: &str| {
            last.iter().any(|(e, c)| {
                e == &format!("/world/robots/{kind}") && c.iter().any(|c| c.contains("Clear"))
            })
        };
        assert!(cleared("differential") && cleared("ackermann"), "{last:?}");
    }
}
