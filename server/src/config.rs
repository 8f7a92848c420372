//! The TOML fleet config: world, Zenoh, single robots and fleets placed by a layout.

use fleetsim_proto::control::ClockMode;
use fleetsim_proto::error::{non_negative, positive};
use fleetsim_proto::geometry::Collisions;
use fleetsim_proto::spec::validate_id;
use fleetsim_proto::{DriveSpec, ErrorCode, Pose, ProtoError, RobotSpec};
use fleetsim_sim::Model;
use fleetsim_zenoh_args::ZenohSettings;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::path::Path;

/// The shipped mixed fleet, every drive type: what the server runs with no arguments.
pub const EMBEDDED_DEFAULT: &str = include_str!("../../examples/mixed.toml");

/// A whole fleet config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub world: WorldConfig,
    #[serde(default = "ZenohSettings::server_default")]
    pub zenoh: ZenohSettings,
    /// `[[robot]]` tables: one robot each.
    #[serde(default, rename = "robot")]
    pub robots: Vec<RobotSpec>,
    /// `[[fleet]]` tables: many robots from one template.
    #[serde(default, rename = "fleet")]
    pub fleets: Vec<FleetConfig>,
    /// `[[obstacle]]` tables: the world's static geometry.
    #[serde(default, rename = "obstacle", skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<fleetsim_proto::geometry::Obstacle>,
    /// `[map]`: an occupancy grid from a ROS map_server map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map: Option<crate::map::MapConfig>,
    /// The `[map]`'s grid, read by [`Config::parse`].
    #[serde(skip)]
    pub grid: Option<fleetsim_proto::geometry::Grid>,
    /// Print the start-up banner on standard error, not standard output: for a process
    /// whose standard output carries data (`fleetsim-rerun --demo --stdout`). Not a
    /// config key.
    #[serde(skip)]
    pub banner_on_stderr: bool,
    /// `[ros2]`: offer every selected robot as a ROS 2 node over rmw_zenoh (off when
    /// absent; `--ros2` turns it on with the defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<fleetsim_ros2::Ros2Config>,
}

/// The `[world]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// World name: keys live under `fleetsim/<name>/`.
    pub name: String,
    /// This server's id, unique among the world's servers.
    pub server: String,
    /// Simulation steps per second of sim time (dt = 1/step_hz).
    pub step_hz: f64,
    /// Frames (and robot states) published per second of wall time.
    pub publish_hz: f64,
    pub clock: ClockMode,
    /// Sim seconds per wall second in `realtime`.
    pub realtime_factor: f64,
    /// Seed of every random draw (layouts, and each robot's odometry stream).
    pub seed: u64,
    /// Default command timeout (s); 0 disables.
    pub command_timeout: f64,
    /// Publish `robot/<id>/state` for every robot each publish tick (frames are always
    /// published). Turn off for very large fleets.
    pub publish_states: bool,
    /// Threads that step the world; 0: one per core.
    pub threads: usize,
    /// Also declare a liveliness token per robot (`robot/<id>/alive`), for clients that
    /// watch robots come and go by liveliness. Off by default: servers learn each
    /// other's robots from rosters (`roster/<server>`), and Zenoh 1.10 declares tokens
    /// in time that grows with the number already declared (20,000 take minutes), so
    /// they are declared by a task of their own, after the spawn reply.
    pub robot_liveliness: bool,
    /// Publish `robot/<id>/odom` for every robot with odometry each publish tick.
    pub publish_odometry: bool,
    /// Carry the odometry of every robot that has it in each frame (`odometry`).
    pub frame_odometry: bool,
    /// How frames are encoded: `json` (the default), `binary`, the compact form for
    /// large fleets at high rates (PROTOCOL.md, "Binary frames"), or `columns`, whole
    /// f64 columns for array clients (PROTOCOL.md, "Columnar frames"). Binary lockstep
    /// steps are answered in it too.
    pub frame_encoding: fleetsim_proto::codec::FrameEncoding,
    /// Contact: `off` or `stop`; absent: `stop` when the world has obstacles, else `off`
    /// (PROTOCOL.md §4, "Contact").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collisions: Option<Collisions>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            name: "demo".into(),
            server: "s0".into(),
            step_hz: 100.0,
            publish_hz: 20.0,
            clock: ClockMode::Realtime,
            realtime_factor: 1.0,
            seed: 0,
            command_timeout: 0.5,
            publish_states: true,
            threads: 0,
            robot_liveliness: false,
            publish_odometry: true,
            frame_odometry: false,
            frame_encoding: fleetsim_proto::codec::FrameEncoding::Json,
            collisions: None,
        }
    }
}

impl WorldConfig {
    pub fn validate(&self) -> Result<(), ProtoError> {
        validate_id(&self.name).map_err(|e| e.at("world.name"))?;
        validate_id(&self.server).map_err(|e| e.at("world.server"))?;
        fleetsim_proto::limits::check_rates(
            Some(self.step_hz),
            Some(self.publish_hz),
            Some(self.realtime_factor),
        )
        .map_err(|e| e.at("world"))?;
        fleetsim_proto::limits::between(
            "world.command_timeout",
            self.command_timeout,
            (0.0, fleetsim_proto::limits::COMMAND_TIMEOUT),
        )?;
        // (0: one per core.)
        fleetsim_proto::limits::between(
            "world.threads",
            self.threads as f64,
            (0.0, fleetsim_proto::limits::STEP_THREADS as f64),
        )
    }
}

/// A `[[fleet]]` table: `count` robots named `<prefix><index>` from one drive template.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetConfig {
    pub prefix: String,
    pub count: usize,
    pub drive: DriveSpec,
    pub layout: Layout,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_timeout: Option<f64>,
    /// Encoders and odometry errors of every robot of the fleet (each robot draws its
    /// own random stream).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry: Option<fleetsim_proto::OdometrySpec>,
    /// Every robot's footprint; absent: the drive's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub footprint: Option<fleetsim_proto::geometry::Footprint>,
    /// Contact for the fleet's robots; absent: the world's setting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collisions: Option<Collisions>,
    /// Sensors every robot of the fleet carries (each with its own noise stream).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensors: Vec<fleetsim_proto::sensor::SensorSpec>,
}

/// Where a fleet's robots start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Layout {
    /// Rows of `columns` robots `spacing` apart, starting at `origin`, all facing
    /// `origin.theta`.
    Grid {
        #[serde(default)]
        origin: Pose,
        spacing: f64,
        #[serde(default)]
        columns: Option<usize>,
    },
    /// A line from `origin` along `origin.theta`, robots facing that way.
    Line {
        #[serde(default)]
        origin: Pose,
        spacing: f64,
    },
    /// Evenly on a circle about `center`, facing counter-clockwise along it.
    Circle {
        #[serde(default)]
        center: Pose,
        radius: f64,
    },
    /// Uniform in the box [min, max], uniform heading; seeded from the world seed.
    Random { min: [f64; 2], max: [f64; 2] },
}

/// How many poses a `random` layout draws for one robot before it gives up on free space
/// (the config then fails with `occupied`).
pub const RANDOM_TRIES: usize = 1000;

/// Where a config's robots stand, for those that take part in contact: each robot's
/// own setting, else the world's.
pub struct Placing<'a> {
    placer: fleetsim_sim::collide::Placer<'a>,
    world: Collisions,
}

impl std::fmt::Debug for Placing<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Placing")
            .field("world", &self.world)
            .finish_non_exhaustive()
    }
}

impl Placing<'_> {
    /// `spec`'s footprint at its pose, if it takes part in contact.
    fn shape(&self, spec: &RobotSpec) -> Option<fleetsim_sim::collide::shape::Shape> {
        if !Collisions::takes_part(spec.collisions, self.world) {
            return None;
        }
        let m = Model::new(&spec.drive).ok()?;
        Some(fleetsim_sim::World::shape_of(spec, &m).moved(&spec.pose.to_isometry()))
    }

    /// Whether `spec` stands free of everything placed (always, if it takes no part).
    fn free(&self, spec: &RobotSpec) -> bool {
        self.shape(spec)
            .is_none_or(|shape| self.placer.blocker(&shape).is_none())
    }

    /// Add `spec`'s footprint (if it takes part).
    fn place(&mut self, spec: &RobotSpec) {
        if let Some(shape) = self.shape(spec) {
            self.placer.put(shape, format!("robot {:?}", spec.id));
        }
    }
}

/// An error in a fleet config, pointing at the line and field where possible.
///
/// Each message is whole (it says its cause), and has no `source`: a chain of causes
/// printed under it (anyhow's `Caused by:`) would say the same again.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{0}")]
    Toml(toml::de::Error),
    /// A value of the wrong type or shape in a table whose error names only the table
    /// (an `[[obstacle]]`, or a `drive`, `footprint`, `layout` or `sensors` table): the
    /// field found by [`field_at_fault`].
    #[error("{error}in `{field}`")]
    Field {
        error: toml::de::Error,
        field: String,
    },
    #[error("{}{place}: {error}", line.map(|l| format!("line {l}: ")).unwrap_or_default())]
    Invalid {
        line: Option<usize>,
        place: String,
        error: ProtoError,
    },
}

impl From<toml::de::Error> for ConfigError {
    fn from(e: toml::de::Error) -> Self {
        ConfigError::Toml(e)
    }
}

impl Config {
    /// The embedded default (the shipped mixed fleet).
    pub fn embedded() -> Result<Config, ConfigError> {
        Config::parse(EMBEDDED_DEFAULT)
    }

    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: path.display().to_string(),
            error,
        })?;
        Config::parse_at(&text, path.parent())
    }

    /// Parse and validate; errors name the line of the offending table (from the TOML
    /// parser's spans).
    pub fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse_at(text, None)
    }

    /// [`Config::parse`] for a config in directory `dir`: a relative `[map] yaml` is
    /// read from there (without one, from the current directory).
    pub fn parse_at(text: &str, dir: Option<&Path>) -> Result<Config, ConfigError> {
        let mut config: Config = toml::from_str(text).map_err(|e| name_the_field(text, e))?;
        // The same text again, keeping where each table is: it parsed once, so it does
        // again; no spans only means no line numbers.
        let spans: Spans = toml::from_str(text).unwrap_or_default();
        let line = |span: Option<&toml::Spanned<toml::Value>>| {
            span.map(|s| 1 + text[..s.span().start.min(text.len())].matches('\n').count())
        };
        let invalid = |line: Option<usize>, place: String, error: ProtoError| {
            ConfigError::Invalid { line, place, error }
        };
        config
            .world
            .validate()
            .map_err(|e| invalid(line(spans.world.as_ref()), "[world]".into(), e))?;
        for (i, r) in config.robots.iter().enumerate() {
            let place = format!("[[robot]] #{} ({:?})", i + 1, r.id);
            r.validate()
                .and_then(|_| Model::new(&r.drive).map(|_| ()))
                .and_then(|_| check_rates(&r.sensors, config.world.step_hz))
                .map_err(|e| invalid(line(spans.robot.get(i)), place, e))?;
        }
        for (i, f) in config.fleets.iter().enumerate() {
            let place = format!("[[fleet]] #{} ({:?})", i + 1, f.prefix);
            f.validate()
                .and_then(|_| check_rates(&f.sensors, config.world.step_hz))
                .map_err(|e| invalid(line(spans.fleet.get(i)), place, e))?;
        }
        for (i, o) in config.obstacles.iter().enumerate() {
            let place = format!(
                "[[obstacle]] #{}{}",
                i + 1,
                o.id().map_or(String::new(), |id| format!(" ({id:?})"))
            );
            o.validate()
                .map_err(|e| invalid(line(spans.obstacle.get(i)), place, e))?;
        }
        fleetsim_proto::geometry::obstacle_names(&config.obstacles, config.map.is_some()).map_err(
            |(i, e)| {
                let place = format!("[[obstacle]] #{}", i + 1);
                invalid(line(spans.obstacle.get(i)), place, e)
            },
        )?;
        if let Some(r) = &config.ros2 {
            r.validate()
                .map_err(|e| invalid(line(spans.ros2.as_ref()), "[ros2]".into(), e))?;
        }
        // A bad endpoint is the table's error, not the session's.
        config.zenoh.check_endpoints().map_err(|e| {
            let error = ProtoError::new(fleetsim_proto::ErrorCode::Schema, e.to_string());
            invalid(line(spans.zenoh.as_ref()), "[zenoh]".into(), error)
        })?;
        if let Some(m) = &config.map {
            let mut m = m.clone();
            if let Some(dir) = dir.filter(|_| m.yaml.is_relative()) {
                m.yaml = dir.join(&m.yaml);
            }
            let grid = m
                .load()
                .map_err(|e| invalid(line(spans.map.as_ref()), "[map]".into(), e))?;
            config.grid = Some(grid);
        }
        // Where robots would stand on obstacles or each other: the world's own check, so
        // that a config fails as a spawn would.
        let mut world = fleetsim_sim::World::new();
        world
            .set_geometry(&config.obstacles, config.grid.as_ref())
            .map_err(|e| invalid(None, "[[obstacle]]".into(), e))?;
        world.set_collisions(config.world.collisions);
        let specs = config.specs();
        if let Err(e) = world.check_spawn(&specs) {
            // The table to blame: the first whose robots, with those of the tables
            // before it (in `specs` order: `[[robot]]`s, then `[[fleet]]`s), fail.
            // (end, line, place, whether its layout is `random`)
            let mut ends: Vec<(usize, Option<usize>, String, bool)> = Vec::new();
            for (i, r) in config.robots.iter().enumerate() {
                let place = format!("[[robot]] #{} ({:?})", i + 1, r.id);
                ends.push((i + 1, line(spans.robot.get(i)), place, false));
            }
            let mut end = config.robots.len();
            for (i, f) in config.fleets.iter().enumerate() {
                end += f.count;
                let place = format!("[[fleet]] #{} ({:?})", i + 1, f.prefix);
                let random = matches!(f.layout, Layout::Random { .. });
                ends.push((end, line(spans.fleet.get(i)), place, random));
            }
            let fails = |end: usize| world.check_spawn(&specs[..end.min(specs.len())]).err();
            let first = ends.partition_point(|(end, ..)| fails(*end).is_none());
            return Err(match ends.get(first) {
                Some((end, line, place, random)) => {
                    let mut e = fails(*end).unwrap_or(e);
                    if *random && e.code == ErrorCode::Occupied {
                        e.message.push_str(&format!(
                            " (no free pose in {RANDOM_TRIES} draws: the layout's area has no room left for it)"
                        ));
                    }
                    invalid(*line, place.clone(), e)
                }
                None => invalid(None, "the config's robots".into(), e),
            });
        }
        Ok(config)
    }

    /// Every robot of the config, fleets expanded, in file order. With contact on, a
    /// `random` layout draws each robot's pose again (at most [`RANDOM_TRIES`] times)
    /// until its footprint is free of the obstacles and of the robots before it.
    pub fn specs(&self) -> Vec<RobotSpec> {
        let statics = fleetsim_sim::collide::Static::new(&self.obstacles, self.grid.as_ref()).ok();
        let world = Collisions::of_world(
            self.world.collisions,
            statics.as_ref().is_some_and(|s| !s.is_empty()),
        );
        let mut placing = Placing {
            placer: fleetsim_sim::collide::Placer::new(statics.as_ref()),
            world,
        };
        let mut out = Vec::new();
        for r in &self.robots {
            placing.place(r);
            out.push(r.clone());
        }
        for (i, f) in self.fleets.iter().enumerate() {
            out.extend(f.specs_placed(self.world.seed, i as u64, Some(&mut placing)));
        }
        out
    }
}

use fleetsim_proto::sensor::check_rates;

impl FleetConfig {
    fn validate(&self) -> Result<(), ProtoError> {
        if self.count == 0 {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                "`count` must be ≥ 1",
            ));
        }
        if self.count > 10_000_000 {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                "`count` must be ≤ 10000000",
            ));
        }
        // The longest id must be valid; shorter ones then are too.
        validate_id(&self.id(self.count - 1)).map_err(|e| e.at("prefix"))?;
        if let Some(t) = self.command_timeout {
            non_negative("command_timeout", t)?;
        }
        Model::new(&self.drive).map_err(|e| e.at("drive"))?;
        if let Some(f) = &self.footprint {
            f.validate()?;
        }
        fleetsim_proto::sensor::validate_sensors(&self.sensors)?;
        match &self.layout {
            Layout::Grid {
                origin,
                spacing,
                columns,
            } => {
                origin.validate()?;
                positive("layout.spacing", *spacing)?;
                if *columns == Some(0) {
                    return Err(ProtoError::new(
                        ErrorCode::OutOfRange,
                        "`layout.columns` must be ≥ 1",
                    ));
                }
            }
            Layout::Line { origin, spacing } => {
                origin.validate()?;
                positive("layout.spacing", *spacing)?;
            }
            Layout::Circle { center, radius } => {
                center.validate()?;
                positive("layout.radius", *radius)?;
            }
            Layout::Random { min, max } => {
                let c = fleetsim_proto::limits::COORDINATE;
                for k in 0..2 {
                    fleetsim_proto::limits::between("layout.min", min[k], (-c, c))?;
                    fleetsim_proto::limits::between("layout.max", max[k], (-c, c))?;
                    if min[k] > max[k] {
                        return Err(ProtoError::new(
                            ErrorCode::OutOfRange,
                            "`layout.min` must be ≤ `layout.max`",
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// `<prefix><index>`, the index zero-padded to the width of `count − 1`.
    fn id(&self, i: usize) -> String {
        let width = (self.count.max(2) - 1).to_string().len();
        format!("{}{:0width$}", self.prefix, i)
    }

    /// The fleet's robots; `stream` separates the random draws of different fleets.
    pub fn specs(&self, seed: u64, stream: u64) -> Vec<RobotSpec> {
        self.specs_placed(seed, stream, None)
    }

    /// [`FleetConfig::specs`], each robot placed with `placer` (a `random` layout draws
    /// again where the footprint is not free).
    pub fn specs_placed(
        &self,
        seed: u64,
        stream: u64,
        mut placing: Option<&mut Placing<'_>>,
    ) -> Vec<RobotSpec> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let random = matches!(self.layout, Layout::Random { .. });
        (0..self.count)
            .map(|i| {
                let mut spec = self.spec(i, &mut rng);
                if let Some(p) = placing.as_deref_mut() {
                    let mut tries = 1;
                    while random && tries < RANDOM_TRIES && !p.free(&spec) {
                        spec.pose = self.pose(i, &mut rng);
                        tries += 1;
                    }
                    p.place(&spec);
                }
                spec
            })
            .collect()
    }

    fn spec(&self, i: usize, rng: &mut impl Rng) -> RobotSpec {
        RobotSpec {
            sensors: self.sensors.clone(),
            footprint: self.footprint.clone(),
            collisions: self.collisions,
            id: self.id(i),
            drive: self.drive,
            pose: self.pose(i, rng),
            command_timeout: self.command_timeout,
            server: None,
            odometry: self.odometry.clone(),
        }
    }

    fn pose(&self, i: usize, rng: &mut impl Rng) -> Pose {
        let fi = i as f64;
        match &self.layout {
            Layout::Grid {
                origin,
                spacing,
                columns,
            } => {
                let cols = columns.unwrap_or_else(|| (self.count as f64).sqrt().ceil() as usize);
                let (r, c) = ((i / cols) as f64, (i % cols) as f64);
                let (s, co) = origin.theta.sin_cos();
                // columns along the heading, rows to its left
                let (bx, by) = (c * spacing, r * spacing);
                Pose::new(
                    origin.x + co * bx - s * by,
                    origin.y + s * bx + co * by,
                    origin.theta,
                )
            }
            Layout::Line { origin, spacing } => {
                let (s, c) = origin.theta.sin_cos();
                Pose::new(
                    origin.x + c * fi * spacing,
                    origin.y + s * fi * spacing,
                    origin.theta,
                )
            }
            Layout::Circle { center, radius } => {
                let a = TAU * fi / self.count as f64;
                let heading = (a + PI / 2.0 + PI).rem_euclid(TAU) - PI;
                Pose::new(
                    center.x + radius * a.cos(),
                    center.y + radius * a.sin(),
                    heading,
                )
            }
            Layout::Random { min, max } => {
                let x = if max[0] > min[0] {
                    rng.gen_range(min[0]..max[0])
                } else {
                    min[0]
                };
                let y = if max[1] > min[1] {
                    rng.gen_range(min[1]..max[1])
                } else {
                    min[1]
                };
                Pose::new(x, y, rng.gen_range(-PI..PI))
            }
        }
    }
}

/// `error` with the field at fault named, where its span covers a whole table that
/// serde's tagged enums read as one value (their errors lose the field).
fn name_the_field(text: &str, error: toml::de::Error) -> ConfigError {
    let (Some(at), Ok(spans)) = (error.span(), toml::from_str::<Spans>(text)) else {
        return ConfigError::Toml(error);
    };
    let within = |s: &toml::Spanned<toml::Value>| s.span().contains(&at.start);
    let field = if let Some(o) = spans.obstacle.iter().find(|s| within(s)) {
        field_at_fault::<fleetsim_proto::geometry::Obstacle>(o.get_ref())
    } else if let Some(t) = spans.robot.iter().chain(&spans.fleet).find(|s| within(s)) {
        let t = t.get_ref();
        let part = |key: &'static str| t.get(key).map(|v| (key, v));
        [
            part("drive")
                .and_then(|(k, v)| Some(format!("{k}.{}", field_at_fault::<DriveSpec>(v)?))),
            part("footprint").and_then(|(k, v)| {
                Some(format!(
                    "{k}.{}",
                    field_at_fault::<fleetsim_proto::geometry::Footprint>(v)?
                ))
            }),
            part("layout").and_then(|(k, v)| Some(format!("{k}.{}", field_at_fault::<Layout>(v)?))),
            part("sensors").and_then(|(k, v)| {
                v.as_array()?.iter().enumerate().find_map(|(i, s)| {
                    Some(format!(
                        "{k}[{i}].{}",
                        field_at_fault::<fleetsim_proto::sensor::SensorSpec>(s)?
                    ))
                })
            }),
        ]
        .into_iter()
        .flatten()
        .next()
    } else {
        None
    };
    match field {
        Some(field) => ConfigError::Field { error, field },
        None => ConfigError::Toml(error),
    }
}

/// The field of table `v` that keeps it from reading as a `T`: the first key whose
/// removal changes the error (to a missing field, another error, or none), with the
/// first point of a list of points that is not two numbers (`points[3]`); `None` if `v`
/// reads, or no one key is at fault.
fn field_at_fault<T: serde::de::DeserializeOwned>(v: &toml::Value) -> Option<String> {
    let table = v.as_table()?;
    let first = v.clone().try_into::<T>().err()?.to_string();
    let key = table.keys().filter(|k| *k != "type").find(|k| {
        let mut rest = table.clone();
        rest.remove(*k);
        toml::Value::Table(rest)
            .try_into::<T>()
            .err()
            .is_none_or(|e| e.to_string() != first)
    })?;
    let point = |p: &toml::Value| {
        p.as_array()
            .is_some_and(|xy| xy.len() == 2 && xy.iter().all(|x| x.is_float() || x.is_integer()))
    };
    let at = table[key]
        .as_array()
        .filter(|items| items.iter().any(|p| p.is_array()))
        .and_then(|items| items.iter().position(|p| !point(p)));
    Some(match at {
        Some(i) => format!("{key}[{i}]"),
        None => key.clone(),
    })
}

/// Where the tables of a config are in its text.
#[derive(Debug, Default, Deserialize)]
struct Spans {
    #[serde(default)]
    world: Option<toml::Spanned<toml::Value>>,
    #[serde(default)]
    robot: Vec<toml::Spanned<toml::Value>>,
    #[serde(default)]
    fleet: Vec<toml::Spanned<toml::Value>>,
    #[serde(default)]
    obstacle: Vec<toml::Spanned<toml::Value>>,
    #[serde(default)]
    map: Option<toml::Spanned<toml::Value>>,
    #[serde(default)]
    ros2: Option<toml::Spanned<toml::Value>>,
    #[serde(default)]
    zenoh: Option<toml::Spanned<toml::Value>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_zenoh_endpoint_names_the_table_and_its_line() {
        for (listen, says) in [
            ("bogus", "is not an endpoint"),
            ("tcp/127.0.0.1", "host:port"),
            (
                "udp/127.0.0.1:99999",
                "the port must be a number 0 to 65535 (e.g. `udp/",
            ),
            ("quic/127.0.0.1:7447", "supports the links"),
        ] {
            let text = format!("[world]\nname = \"w\"\n\n[zenoh]\nlisten = [\"{listen}\"]\n");
            let e = Config::parse(&text).expect_err(listen).to_string();
            assert!(e.starts_with("line 4: [zenoh]:") && e.contains(says), "{e}");
            assert!(e.contains("listen"), "{e}");
        }
    }

    #[test]
    fn embedded_default_has_every_drive() {
        let c = Config::embedded().expect("embedded config parses");
        let kinds: std::collections::BTreeSet<_> =
            c.specs().iter().map(|s| s.drive.kind()).collect();
        assert_eq!(kinds.len(), fleetsim_proto::DriveKind::ALL.len());
        assert_eq!(
            c.zenoh.listen,
            vec![fleetsim_zenoh_args::DEFAULT_ENDPOINT.to_string()]
        );
        assert!(!c.zenoh.multicast_scouting);
    }

    #[test]
    fn shipped_examples_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let big = Config::load(&dir.join("fleet-10k.toml")).expect("10k example parses");
        assert_eq!(big.specs().len(), 10_000);
        let mapped = Config::load(&dir.join("mapped.toml")).expect("the mapped example parses");
        let grid = mapped.grid.expect("its map");
        assert_eq!((grid.width, grid.height), (200, 120));
    }

    #[test]
    fn errors_point_to_line_and_field() {
        let text = "[world]\nname = \"w\"\n\n[[fleet]]\nprefix = \"a\"\ncount = 2\nlayout = { type = \"line\", spacing = 1.0 }\ndrive = { type = \"differential\", wheel_separation = 0.4, wheel_radius = 0.05 }\n\n[[fleet]]\nprefix = \"b\"\ncount = 2\nlayout = { type = \"line\", spacing = 1.0 }\ndrive = { type = \"differential\", wheel_separation = -0.4, wheel_radius = 0.05 }\n";
        let e = Config::parse(text)
            .expect_err("negative geometry")
            .to_string();
        assert!(e.starts_with("line 10:"), "{e}");
        assert!(e.contains("wheel_separation"), "{e}");
        let unknown = Config::parse("[world]\nnmae = \"x\"\n")
            .expect_err("typo")
            .to_string();
        assert!(unknown.contains("line 2"), "{unknown}");
        assert!(unknown.contains("nmae"), "{unknown}");
    }

    /// A value of the wrong type or shape inside a table that serde reads whole (an
    /// obstacle, an inline drive or layout): the error names the field, and the point.
    #[test]
    fn a_wrong_type_in_a_tagged_table_names_its_field() {
        let head = "[world]\nname = \"w\"\n\n";
        let robot = |drive: &str| format!("[[robot]]\nid = \"r\"\ndrive = {{ {drive} }}\n");
        for (table, field, line) in [
            (
                "[[obstacle]]\ntype = \"polyline\"\npoints = [[0.0, 0.0], [1.0, 0.0], [1.0, \"2.0\"], [0.0, 3.0]]\n".to_string(),
                "in `points[2]`",
                4,
            ),
            (
                "[[obstacle]]\ntype = \"box\"\ncenter = [0.0, 0.0]\nsize = [1.0, 1.0, 1.0]\n".to_string(),
                "in `size`",
                4,
            ),
            (
                "[[obstacle]]\ntype = \"circle\"\ncenter = [0.0, 0.0]\nradius = \"0.5\"\n".to_string(),
                "in `radius`",
                4,
            ),
            (
                robot("type = \"differential\", wheel_separation = \"0.4\", wheel_radius = 0.05"),
                "in `drive.wheel_separation`",
                6,
            ),
        ] {
            let e = Config::parse(&format!("{head}{table}"))
                .expect_err(field)
                .to_string();
            assert!(e.contains(&format!("line {line}")) && e.ends_with(field), "{e}");
        }
    }

    #[test]
    fn a_world_asks_for_at_most_its_limit_of_stepping_threads() {
        let most = fleetsim_proto::limits::STEP_THREADS;
        let ok = Config::parse(&format!("[world]\nthreads = {most}\n")).expect("at the limit");
        assert_eq!(ok.world.threads, most);
        let e = Config::parse(&format!("[world]\nthreads = {}\n", most + 1))
            .expect_err("past the limit")
            .to_string();
        assert!(e.contains("world.threads") && e.contains("1024"), "{e}");
    }

    #[test]
    fn bad_sensors_name_their_line_and_field() {
        let head = "[world]\nname = \"w\"\nstep_hz = 50\n\n";
        let robot = "[[robot]]\nid = \"r\"\ndrive = { type = \"differential\", wheel_separation = 0.4, wheel_radius = 0.05 }\n";
        // A bad value names the robot's table (line 5); a bad key or type the line of
        // `sensors` itself (line 8).
        for (sensors, says, line) in [
            ("{ type = \"lidar\", id = \"l\", beams = 0, range_max = 5.0, rate_hz = 10.0 }", "beams", 5),
            ("{ type = \"lidar\", id = \"l\", beams = 90, range_max = 5.0, rate_hz = 60.0 }", "step rate", 5),
            ("{ type = \"lidar\", id = \"l\", beams = 90, range_max = 5.0, rate_hz = 10.0, colour = 1 }", "colour", 8),
            ("{ type = \"sonar\", id = \"l\" }", "sonar", 8),
        ] {
            let text = format!("{head}{robot}sensors = [{sensors}]\n");
            let e = Config::parse(&text).expect_err(says).to_string();
            assert!(e.contains(says), "{e}");
            assert!(e.contains(&format!("line {line}")), "{e}");
        }
        let fleet = "[[fleet]]\nprefix = \"f\"\ncount = 3\ndrive = { type = \"differential\", wheel_separation = 0.4, wheel_radius = 0.05 }\nlayout = { type = \"line\", spacing = 1.0 }\nsensors = [{ type = \"lidar\", id = \"l\", beams = 90, range_max = 5.0, rate_hz = 60.0 }]\n";
        let e = Config::parse(&format!("{head}{fleet}"))
            .expect_err("fleet rate")
            .to_string();
        assert!(e.contains("step rate") && e.contains("line 5"), "{e}");
        let ok = format!("{head}{fleet}").replace("60.0", "25.0");
        let c = Config::parse(&ok).expect("a fleet with lidars");
        assert!(c.specs().iter().all(|s| s.sensors.len() == 1));
    }

    #[test]
    fn a_ros2_table_turns_the_bridge_on_and_bad_values_name_their_line() {
        let head = "[world]\nname = \"w\"\n\n";
        assert!(Config::parse(head).expect("no [ros2]").ros2.is_none());
        let c = Config::parse(&format!("{head}[ros2]\n")).expect("an empty [ros2]");
        assert_eq!(c.ros2, Some(fleetsim_ros2::Ros2Config::default()));
        let c = Config::parse(&format!(
            "{head}[ros2]\ndomain_id = 7\ntopics = [\"odom\", \"cmd_vel\"]\n"
        ))
        .expect("a [ros2] with topics");
        assert_eq!(c.ros2.map(|r| r.domain_id), Some(7));
        for (body, says) in [
            ("domain_id = 500", "ros2.domain_id"),
            ("namespace = \"/x-{id}\"", "ros2.namespace"),
            ("robots = \"a b\"", "ros2.robots"),
        ] {
            let e = Config::parse(&format!("{head}[ros2]\n{body}\n"))
                .expect_err(says)
                .to_string();
            assert!(
                e.contains(says) && e.contains("line 4") && e.contains("[ros2]"),
                "{e}"
            );
        }
        for body in ["topics = [\"lidar\"]", "domian_id = 1", "distro = \"foxy\""] {
            let e = Config::parse(&format!("{head}[ros2]\n{body}\n")).expect_err(body);
            assert!(e.to_string().contains("line 5"), "{e}");
        }
    }

    #[test]
    fn the_warehouse_has_walls_and_bad_geometry_names_its_line() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let w = Config::load(&dir.join("warehouse.toml")).expect("the warehouse parses");
        assert_eq!(w.obstacles.len(), 9);
        assert_eq!(w.specs().len(), 11);
        let with_lidar = w.specs().iter().filter(|s| !s.sensors.is_empty()).count();
        assert_eq!(with_lidar, 5, "the mecanum robot and the four movers");
        let head = "[world]\nname = \"w\"\n\n";
        for (table, says) in [
            (
                "[[obstacle]]\ntype = \"segment\"\na = [1.0, 1.0]\nb = [1.0, 1.0]\n",
                "edge of 0 m",
            ),
            (
                "[[obstacle]]\ntype = \"polygon\"\npoints = [[0.0, 0.0], [1.0, 0.0]]\n",
                "at least 3",
            ),
            (
                "[[obstacle]]\ntype = \"polygon\"\npoints = [[0.0, 0.0], [0.1, 0.3], [0.2, 0.6]]\n",
                "on one line",
            ),
            (
                "[[obstacle]]\ntype = \"circle\"\ncenter = [nan, 0.0]\nradius = 1.0\n",
                "center",
            ),
            (
                "[[obstacle]]\ntype = \"box\"\ncenter = [0.0, 0.0]\nsize = [1e9, 1.0]\n",
                "size",
            ),
            (
                "[[obstacle]]\ntype = \"circle\"\ncenter = [0.0, 0.0]\nradius = 0.0\n",
                "radius",
            ),
        ] {
            let e = Config::parse(&format!("{head}{table}"))
                .expect_err(table)
                .to_string();
            assert!(e.starts_with("line 4:") && e.contains(says), "{table}: {e}");
        }
        // Names are unique: an id repeated, or taken by an unnamed obstacle's default
        // name, is an error at the later obstacle's line.
        let circle = |id: &str, x: f64| {
            format!("[[obstacle]]\n{id}type = \"circle\"\ncenter = [{x}, 0.0]\nradius = 1.0\n\n")
        };
        for (first, second, says) in [
            (
                "id = \"twin\"\n",
                "id = \"twin\"\n",
                "\"twin\" is taken (by obstacle #1)",
            ),
            ("id = \"obstacle-1\"\n", "", "\"obstacle-1\" is taken"),
        ] {
            let text = format!("{head}{}{}", circle(first, 0.0), circle(second, 5.0));
            let e = Config::parse(&text).expect_err(says).to_string();
            assert!(e.contains("duplicate_id") && e.contains(says), "{e}");
            assert!(e.starts_with("line 10: [[obstacle]] #2"), "{e}");
        }
        // Robots placed on a shelf, or on each other, are config errors.
        let on_shelf = format!(
            "{head}[[obstacle]]\nid = \"shelf\"\ntype = \"box\"\ncenter = [0.0, 0.0]\nsize = [2.0, 1.0]\n\n[[robot]]\nid = \"r\"\ndrive = {{ type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }}\n"
        );
        let e = Config::parse(&on_shelf)
            .expect_err("on a shelf")
            .to_string();
        assert!(e.contains("shelf") && e.contains("occupied"), "{e}");
        assert!(e.starts_with("line 10: [[robot]] #1 (\"r\")"), "{e}");
        let tight = "[world]\ncollisions = \"stop\"\n[[fleet]]\nprefix = \"g\"\ncount = 4\nlayout = { type = \"grid\", spacing = 0.1 }\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n";
        let e = Config::parse(tight)
            .expect_err("a grid too tight")
            .to_string();
        assert!(e.contains("occupied"), "{e}");
        assert!(e.starts_with("line 3: [[fleet]] #1 (\"g\")"), "{e}");
        Config::parse(&tight.replace("spacing = 0.1", "spacing = 1.0"))
            .expect("a grid wide enough");
        // The fleet's own contact setting counts as the world's does.
        let own = tight
            .replace("collisions = \"stop\"\n", "")
            .replace("count = 4\n", "count = 4\ncollisions = \"stop\"\n");
        assert!(!own.starts_with("[world]\ncollisions"), "{own}");
        let e = Config::parse(&own)
            .expect_err("a grid too tight, contact on for the fleet")
            .to_string();
        assert!(e.contains("occupied"), "{e}");
        Config::parse(&own.replace("collisions = \"stop\"", "collisions = \"off\""))
            .expect("the fleet passes through itself");
        // A fleet's footprint is checked with the fleet's table.
        let e = Config::parse(&tight.replace(
            "spacing = 0.1 }",
            "spacing = 1.0 }\nfootprint = { type = \"circle\", radius = 0.0 }",
        ))
        .expect_err("a footprint of no size")
        .to_string();
        assert!(
            e.starts_with("line 3: [[fleet]] #1") && e.contains("footprint.radius"),
            "{e}"
        );
        let e = Config::parse(&tight.replace(
            "spacing = 0.1 }",
            "spacing = 1.0 }\nfootprint = { type = \"polygon\", points = [[-0.2, 0.0], [0.0, 0.0], [0.2, 0.0]] }",
        ))
        .expect_err("a flat footprint")
        .to_string();
        assert!(
            e.starts_with("line 3: [[fleet]] #1")
                && e.contains("footprint.points")
                && e.contains("one line"),
            "{e}"
        );
    }

    #[test]
    fn a_random_layout_draws_free_space_only() {
        // 100 discs in a 10 m × 10 m square half filled by a box: none lands on the box or
        // on another robot.
        let text = "[world]\nseed = 3\n[[obstacle]]\nid = \"block\"\ntype = \"box\"\ncenter = [2.5, 5.0]\nsize = [5.0, 10.0]\n[[fleet]]\nprefix = \"r\"\ncount = 100\nlayout = { type = \"random\", min = [0.0, 0.0], max = [10.0, 10.0] }\nfootprint = { type = \"circle\", radius = 0.2 }\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n";
        let c = Config::parse(text).expect("free space found for every robot");
        let specs = c.specs();
        assert_eq!(specs, c.specs(), "the same draws each time");
        for (k, a) in specs.iter().enumerate() {
            assert!(
                a.pose.x > 5.0 + 0.2 - 1e-9,
                "{} on the block: {:?}",
                a.id,
                a.pose
            );
            for b in &specs[k + 1..] {
                let d = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
                assert!(d >= 0.4, "{} and {} overlap", a.id, b.id);
            }
        }
    }

    #[test]
    fn a_random_layout_too_full_or_too_wide_is_a_config_error() {
        // 30 discs of 0.5 m in a 2 m × 2 m square with contact on: no room for all.
        let full = "[world]\ncollisions = \"stop\"\n[[fleet]]\nprefix = \"f\"\ncount = 30\nlayout = { type = \"random\", min = [0.0, 0.0], max = [2.0, 2.0] }\nfootprint = { type = \"circle\", radius = 0.5 }\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n";
        let e = Config::parse(full).expect_err("too full").to_string();
        assert!(
            e.starts_with("line 3: [[fleet]] #1")
                && e.contains("occupied")
                && e.contains("no free pose in 1000 draws"),
            "{e}"
        );
        // A box wider than coordinates go (its draws would overflow).
        let wide = full
            .replace("min = [0.0, 0.0]", "min = [-1e308, 0.0]")
            .replace("max = [2.0, 2.0]", "max = [1e308, 1.0]");
        let e = Config::parse(&wide).expect_err("too wide").to_string();
        assert!(
            e.contains("layout.min") && e.contains("out_of_range"),
            "{e}"
        );
    }

    #[test]
    fn layouts_place_and_seed() {
        let text = "[world]\nseed = 7\n[[fleet]]\nprefix = \"r\"\ncount = 20\nlayout = { type = \"random\", min = [0.0, 0.0], max = [10.0, 5.0] }\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n";
        let a = Config::parse(text).expect("parses").specs();
        let b = Config::parse(text).expect("parses").specs();
        assert_eq!(a, b, "same seed, same layout");
        assert_eq!(a[0].id, "r00");
        assert!(a
            .iter()
            .all(|s| (0.0..10.0).contains(&s.pose.x) && (0.0..5.0).contains(&s.pose.y)));
        let c = Config::parse(&text.replace("seed = 7", "seed = 8"))
            .expect("parses")
            .specs();
        assert_ne!(a, c, "another seed, another layout");
        let grid = "[[fleet]]\nprefix = \"g\"\ncount = 6\nlayout = { type = \"grid\", spacing = 2.0, columns = 3 }\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n";
        let g = Config::parse(grid).expect("parses").specs();
        assert_eq!((g[4].pose.x, g[4].pose.y), (2.0, 2.0));
    }
}
