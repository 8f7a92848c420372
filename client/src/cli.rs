//! The `fleetsim` command-line tool. [`run`] writes to any `Write`, so tests drive it
//! in-process; the binary is [`main`].

use crate::goto::{self, Tolerance};
use crate::{Client, ClientError, World, ZenohArgs, ZenohSettings};
use anyhow::Context as _;
use clap::{Parser, Subcommand};
use fleetsim_proto::control::{ClockMode, ControlRequest, EventKind, RobotFilter, RobotInfo};
use fleetsim_proto::spec::validate_id;
use fleetsim_proto::ErrorCode;
use fleetsim_proto::{Command, DriveSpec, Pose, RobotSpec, RobotState};
use fleetsim_zenoh_args::values;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

/// Drive fleetsim robots from the command line.
#[derive(Debug, Parser)]
#[command(name = "fleetsim", version)]
pub struct Args {
    /// World name.
    #[arg(long, default_value = "demo", global = true)]
    pub world: String,
    /// Seconds to wait for servers to answer.
    #[arg(long, default_value_t = 5.0, global = true, value_parser = values::timeout)]
    pub timeout: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(subcommand)]
    pub command: Cmd,
}

#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// List robots (all servers), optionally filtered: `--filter drive=ackermann`.
    List {
        #[arg(long, default_value = "")]
        filter: String,
    },
    /// Spawn robots from a TOML file of `[[robot]]` tables, or one robot from flags.
    Spawn {
        /// A TOML file with `[[robot]]` tables (as in a fleet config).
        #[arg(long, conflicts_with_all = ["id", "drive"])]
        toml: Option<PathBuf>,
        #[arg(long, requires = "drive")]
        id: Option<String>,
        /// Drive type, e.g. `differential`.
        #[arg(long, requires = "id")]
        drive: Option<String>,
        /// Drive parameters, `name=value` (repeatable).
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = values::finite)]
        x: f64,
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = values::finite)]
        y: f64,
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = values::finite)]
        theta: f64,
        /// Target server (default: the world's default server).
        #[arg(long)]
        server: Option<String>,
    },
    /// Despawn robots.
    Despawn {
        #[arg(required = true)]
        ids: Vec<String>,
    },
    /// Drive a robot for a while with a twist or a native command (JSON), then stop.
    Drive {
        id: String,
        /// Body twist `VX VY OMEGA`.
        #[arg(long, num_args = 3, value_names = ["VX", "VY", "OMEGA"], allow_negative_numbers = true, conflicts_with = "cmd", value_parser = values::finite)]
        twist: Option<Vec<f64>>,
        /// A command as JSON, e.g. '{"type":"wheels","left":0.2,"right":0.3}'.
        #[arg(long)]
        cmd: Option<String>,
        /// Seconds (wall clock; in lockstep, sim seconds stepped by this tool, rounded to
        /// whole steps, then one more step with the robot stopped, so that it is left at
        /// rest).
        #[arg(long, default_value_t = 2.0, value_parser = values::seconds)]
        duration: f64,
        /// Re-send rate (Hz), keeping the command timeout from firing.
        #[arg(long, default_value_t = 20.0, value_parser = values::rate)]
        hz: f64,
    },
    /// Drive a robot to a pose with the go-to-pose controller of its drive type (in a
    /// realtime or lockstep world; a fast one is refused).
    Goto {
        id: String,
        #[arg(allow_negative_numbers = true, value_parser = values::finite)]
        x: f64,
        #[arg(allow_negative_numbers = true, value_parser = values::finite)]
        y: f64,
        #[arg(allow_negative_numbers = true, value_parser = values::finite)]
        theta: f64,
        #[arg(long, default_value_t = 0.05, value_parser = values::positive_tolerance)]
        tol_position: f64,
        #[arg(long, default_value_t = 0.05, value_parser = values::positive_tolerance)]
        tol_heading: f64,
        /// Give up after this many seconds (wall clock in realtime, sim time in lockstep).
        #[arg(long, default_value_t = 120.0, value_parser = values::timeout)]
        limit: f64,
    },
    /// A live table of robot states, refreshing in place.
    Watch {
        /// Robot id pattern, `*` for any run of characters (e.g. `car-*`).
        #[arg(long, default_value = "*")]
        pattern: String,
        /// Stop after this many refreshes (0: until interrupted).
        #[arg(long, default_value_t = 0)]
        count: u32,
        /// Refreshes per second.
        #[arg(long, default_value_t = 5.0, value_parser = values::rate)]
        hz: f64,
    },
    /// Lockstep: take steps, optionally applying commands `ID=JSON` first.
    Step {
        #[arg(default_value_t = 1)]
        steps: u32,
        #[arg(long = "cmd", value_name = "ID=JSON")]
        commands: Vec<String>,
    },
    /// Pause every server's clock.
    Pause,
    /// Resume every server's clock.
    Resume,
    /// Reset every robot to its spawn pose, time to 0.
    Reset,
    /// Switch the clock mode: realtime, fast or lockstep.
    Mode { mode: String },
    /// Stats of every server.
    Stats,
    /// Write TLS material for a secured deployment (`examples/secure/`) into DIR: a
    /// certificate authority (`ca.pem`), the router's certificate and key, and one
    /// client certificate and key per role. No session is opened.
    Certs {
        dir: PathBuf,
        /// Roles (certificate common names and file names: 1 to 64 characters of
        /// [A-Za-z0-9_.-], each once; not `fleetsim-router` or `ca`); default: the
        /// example's roles.
        #[arg(long = "role", value_name = "NAME")]
        roles: Vec<String>,
    },
}

fn mode(s: &str) -> anyhow::Result<ClockMode> {
    Ok(match s {
        "realtime" => ClockMode::Realtime,
        "fast" => ClockMode::Fast,
        "lockstep" => ClockMode::Lockstep,
        _ => anyhow::bail!("unknown mode {s:?}: use realtime, fast or lockstep"),
    })
}

fn parse_command(json: &str) -> anyhow::Result<Command> {
    fleetsim_proto::codec::decode(json.as_bytes()).with_context(|| format!("bad command {json}"))
}

fn spec_from_flags(
    id: String,
    drive: String,
    params: &[String],
    pose: Pose,
    server: Option<String>,
) -> anyhow::Result<RobotSpec> {
    let mut obj = serde_json::Map::new();
    obj.insert("type".into(), drive.into());
    for p in params {
        let (k, v) = p
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--param {p:?}: expected NAME=VALUE"))?;
        let v: f64 = v
            .parse()
            .map_err(|_| anyhow::anyhow!("--param {p:?}: not a number"))?;
        obj.insert(k.into(), v.into());
    }
    let drive: DriveSpec = serde_json::from_value(obj.into())?;
    Ok(RobotSpec {
        sensors: Vec::new(),
        footprint: None,
        collisions: None,
        id,
        drive,
        pose,
        command_timeout: None,
        server,
        odometry: None,
    })
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SpawnFile {
    #[serde(rename = "robot")]
    robots: Vec<RobotSpec>,
}

fn table(out: &mut (dyn Write + Send), states: &[RobotState]) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<16} {:<14} {:>9} {:>9} {:>8} {:>7} {:>7} {:>7} {:>8}",
        "id", "drive", "x", "y", "θ", "vx", "vy", "ω", "t"
    )?;
    for s in states {
        writeln!(
            out,
            "{:<16} {:<14} {:>9.3} {:>9.3} {:>8.3} {:>7.3} {:>7.3} {:>7.3} {:>8.2}{}",
            s.id,
            s.drive.kind().as_str(),
            s.pose.x,
            s.pose.y,
            s.pose.theta,
            s.twist.vx,
            s.twist.vy,
            s.twist.omega,
            s.time,
            notes(s)
        )?;
    }
    Ok(())
}

/// What the table says after a robot's numbers: `saturated`, and `stalled at <what it
/// touches>`.
fn notes(s: &RobotState) -> String {
    let mut out = String::new();
    if s.saturated {
        out.push_str("  saturated");
    }
    if s.stalled {
        out.push_str("  stalled at ");
        out.push_str(&fleetsim_proto::limits::echo_ids(&s.contacts));
    }
    out
}

async fn lockstep(world: &World) -> Result<bool, ClientError> {
    Ok(world
        .stats()
        .await?
        .iter()
        .all(|s| s.clock.mode == ClockMode::Lockstep))
}

/// A duration given on the command line, in seconds: finite, not negative, and one a
/// `Duration` can hold (a clear error, never a panic).
fn secs(what: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s).with_context(|| format!("{what} = {s} s"))
}

fn certs(
    dir: &std::path::Path,
    roles: &[String],
    out: &mut (dyn Write + Send),
) -> anyhow::Result<()> {
    use fleetsim_zenoh_args::certs;
    let roles: Vec<&str> = if roles.is_empty() {
        certs::ROLES.to_vec()
    } else {
        roles.iter().map(String::as_str).collect()
    };
    let w = certs::generate(dir, &roles)?;
    writeln!(out, "wrote {}", w.ca.display())?;
    for name in std::iter::once(certs::ROUTER).chain(roles) {
        writeln!(
            out,
            "wrote {} and {}",
            w.cert(name).display(),
            w.key(name).display()
        )?;
    }
    Ok(())
}

const NO_DRIVE_COMMAND: &str = "give --twist VX VY OMEGA or --cmd JSON";

/// The command a `drive` sends: its twist, or its JSON.
fn drive_command(twist: &Option<Vec<f64>>, cmd: &Option<String>) -> anyhow::Result<Command> {
    match (twist, cmd) {
        (Some(t), _) => Ok(Command::Twist {
            vx: t[0],
            vy: t[1],
            omega: t[2],
        }),
        (None, Some(json)) => parse_command(json),
        (None, None) => anyhow::bail!(NO_DRIVE_COMMAND),
    }
}

/// The specs a `spawn` sends: from its TOML file, or from its flags.
fn spawn_specs(cmd: &Cmd) -> anyhow::Result<Vec<RobotSpec>> {
    let Cmd::Spawn {
        toml,
        id,
        drive,
        params,
        x,
        y,
        theta,
        server,
    } = cmd
    else {
        return Ok(Vec::new());
    };
    Ok(match (toml, id, drive) {
        (Some(path), _, _) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let file: SpawnFile =
                ::toml::from_str(&text).with_context(|| format!("in {}", path.display()))?;
            file.robots
        }
        (None, Some(id), Some(drive)) => vec![spec_from_flags(
            id.clone(),
            drive.clone(),
            params,
            Pose::new(*x, *y, *theta),
            server.clone(),
        )?],
        _ => anyhow::bail!("give --toml FILE, or --id and --drive"),
    })
}

/// What a command sends, worked out (and checked) once before any session opens: the
/// specs of a `spawn`, the command of a `drive`, the commands of a `step`.
#[derive(Default)]
struct Checked {
    specs: Vec<RobotSpec>,
    drive: Option<Command>,
    step: BTreeMap<String, Command>,
}

/// Everything about a command that can be checked without a server, with the checks
/// the server makes (the protocol's own and, for specs, the world's): a mistake on the
/// command line is reported before any session opens.
fn check(cmd: &Cmd) -> anyhow::Result<Checked> {
    let mut checked = Checked::default();
    match cmd {
        Cmd::List { filter } => {
            let params = zenoh::query::Parameters::from(filter.as_str());
            RobotFilter::parse(params.iter()).context("--filter")?;
        }
        Cmd::Spawn { .. } => {
            checked.specs = spawn_specs(cmd)?;
            fleetsim_sim::World::new().check_spawn(&checked.specs)?;
        }
        Cmd::Despawn { ids } => {
            use fleetsim_proto::codec::Validate as _;
            fleetsim_proto::control::DespawnRequest { ids: ids.clone() }.validate()?;
        }
        Cmd::Drive { id, twist, cmd, .. } => {
            validate_id(id)?;
            let c = drive_command(twist, cmd)?;
            c.validate().context("the command")?;
            checked.drive = Some(c);
        }
        Cmd::Goto {
            id, x, y, theta, ..
        } => {
            validate_id(id)?;
            Pose::new(*x, *y, *theta).validate().context("the goal")?;
        }
        Cmd::Step { steps, commands } => {
            let request = ControlRequest::Step {
                steps: *steps,
                commands: step_commands(commands)?,
                scans: Vec::new(),
            };
            request.validate()?;
            if let ControlRequest::Step { commands, .. } = request {
                checked.step = commands;
            }
        }
        Cmd::Mode { mode: m } => {
            mode(m)?;
        }
        Cmd::Watch { pattern, .. } => {
            fleetsim_proto::keys::validate_pattern(pattern).context("--pattern")?;
        }
        Cmd::Pause | Cmd::Resume | Cmd::Reset | Cmd::Stats | Cmd::Certs { .. } => {}
    }
    Ok(checked)
}

/// A `step`'s `--cmd ID=JSON` arguments.
fn step_commands(commands: &[String]) -> anyhow::Result<BTreeMap<String, Command>> {
    let mut map = BTreeMap::new();
    for c in commands {
        let (id, json) = c
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--cmd {c:?}: expected ID=JSON"))?;
        map.insert(id.to_string(), parse_command(json)?);
    }
    Ok(map)
}

/// Stop robot `id` before the session closes, and see it stand (at most
/// [`STOP_CONFIRM`]).
async fn stop_before_leaving(world: &World, id: &str) {
    if let Ok(robot) = world.robot(id) {
        let _ = robot.stop_and_see(STOP_CONFIRM).await;
    }
}

/// How long an interrupted command waits to see its robot stopped.
const STOP_CONFIRM: Duration = Duration::from_secs(3);

/// Most steps one request of a lockstep `drive` asks for (10 s of sim time at 100 Hz).
const DRIVE_CHUNK: u32 = 1000;

/// Run one command, writing its output to `out`.
///
/// Ctrl-C or SIGTERM while it runs ends the command (`fleetsim: interrupted`). The
/// handlers are tokio's and stay installed once it returns: a process that calls `run`
/// no longer ends on Ctrl-C by default.
pub async fn run(args: Args, out: &mut (dyn Write + Send)) -> anyhow::Result<()> {
    if let Cmd::Certs { dir, roles } = &args.command {
        return certs(dir, roles, out);
    }
    let checked = check(&args.command)?;
    let settings = args.zenoh.apply(ZenohSettings::client_default());
    let client = Client::connect(settings)
        .await?
        .with_timeout(secs("--timeout", args.timeout)?);
    let world = client.world(&args.world)?;
    // The robot a command drives: stopped if the command is interrupted.
    let driven = match &args.command {
        Cmd::Drive { id, .. } | Cmd::Goto { id, .. } => Some(id.clone()),
        _ => None,
    };
    // Ctrl-C or SIGTERM ends a long command (`watch`, `drive`, `goto`) cleanly: its
    // controller token goes with it, which stops the robot in real time; in lockstep,
    // where no time passes between requests, a `stop` command does. Then the session
    // closes.
    let finished = tokio::select! {
        r = command(&world, args.command, checked, &mut *out) => Some(r),
        () = fleetsim_zenoh_args::shutdown_signal() => None,
    };
    if finished.is_none() {
        if let Some(id) = driven {
            stop_before_leaving(&world, &id).await;
        }
    }
    let _ = client.close().await;
    match finished {
        Some(result) => result,
        None => {
            writeln!(out, "fleetsim: interrupted")?;
            Ok(())
        }
    }
}

async fn command(
    world: &World,
    cmd: Cmd,
    checked: Checked,
    out: &mut (dyn Write + Send),
) -> anyhow::Result<()> {
    match cmd {
        Cmd::List { filter } => {
            let infos: Vec<RobotInfo> = world.robots(&filter).await?;
            let states: Vec<RobotState> = infos.into_iter().map(|i| i.state).collect();
            table(out, &states)?;
        }
        Cmd::Spawn { .. } => {
            let ids = world.spawn(&checked.specs).await?;
            writeln!(out, "spawned {}", ids.join(", "))?;
        }
        Cmd::Despawn { ids } => {
            let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
            let gone = world.despawn(&ids).await?;
            writeln!(out, "despawned {}", gone.join(", "))?;
        }
        Cmd::Drive {
            id, duration, hz, ..
        } => {
            let c = checked
                .drive
                .ok_or_else(|| anyhow::anyhow!(NO_DRIVE_COMMAND))?;
            let robot = world.robot(&id)?;
            // The robot's own drive checks the command first, with the pure core the
            // server steps with: a command out of the robot's range, or for another
            // drive, fails here, before anything is sent.
            let info = robot.info().await?;
            let mut own = fleetsim_sim::World::new();
            own.spawn(vec![info.spec], 0.0, 0.0)?;
            own.check_command(&id, &c)
                .with_context(|| format!("robot {id:?} refuses the command"))?;
            if lockstep(world).await? {
                let dt = 1.0 / world.stats().await?[0].clock.step_hz;
                // In requests of at most DRIVE_CHUNK steps each: an interrupt waits for
                // the one under way (the server carries out a request it took).
                let mut steps = (duration.min(1e9) / dt).round().min(f64::from(u32::MAX)) as u32;
                while steps > 0 {
                    let n = steps.min(DRIVE_CHUNK);
                    world.step(n, BTreeMap::from([(id.clone(), c)])).await?;
                    steps -= n;
                }
                world
                    .step(1, BTreeMap::from([(id.clone(), Command::Stop {})]))
                    .await?;
            } else {
                // A put has no reply: the server reports a command it refuses on its
                // events (the robot despawned meanwhile, say). While this session
                // controls the robot, a `not_controller` error is another session's.
                let mut events = world.events().await?;
                let ctl = robot.control().await?;
                let period = secs("1 / --hz", 1.0 / hz)?;
                let end = tokio::time::Instant::now() + secs("--duration", duration.min(1e9))?;
                let mut refused = None;
                while refused.is_none() && tokio::time::Instant::now() < end {
                    ctl.send(&c).await?;
                    // Until the next send, or the end: the drive lasts `--duration`.
                    let next = end.min(tokio::time::Instant::now() + period);
                    loop {
                        tokio::select! {
                            _ = tokio::time::sleep_until(next) => break,
                            e = events.next() => match e {
                                Some(Ok(e)) if e.kind == EventKind::Error
                                    && e.robot.as_deref() == Some(id.as_str())
                                    && e.code != Some(ErrorCode::NotController) => {
                                    refused = Some(e);
                                    break;
                                }
                                Some(_) => {}
                                None => {
                                    tokio::time::sleep_until(next).await;
                                    break;
                                }
                            },
                        }
                    }
                }
                ctl.stop().await?;
                ctl.release().await?;
                if let Some(e) = refused {
                    let code = e.code.map_or("error", |c| c.as_str());
                    anyhow::bail!(
                        "server {} refused a command for {id:?}: {code}: {}",
                        e.server,
                        e.message
                    );
                }
            }
            table(out, &[robot.state().await?])?;
        }
        Cmd::Goto {
            id,
            x,
            y,
            theta,
            tol_position,
            tol_heading,
            limit,
        } => {
            let tol = Tolerance {
                position: tol_position,
                heading: tol_heading,
            };
            let goal = Pose::new(x, y, theta);
            let modes: Vec<ClockMode> = world.stats().await?.iter().map(|s| s.clock.mode).collect();
            if modes.contains(&ClockMode::Fast) {
                anyhow::bail!(
                    "goto drives a realtime or lockstep world, and this one runs fast: its \
                     controller sees the states published each wall-clock tick, seconds of sim \
                     time apart there (`fleetsim mode lockstep`, or `mode realtime`, first)"
                );
            }
            let state = if lockstep(world).await? {
                let dt = 1.0 / world.stats().await?[0].clock.step_hz;
                goto::goto_lockstep(world, &id, goal, tol, 5, (limit / dt) as u32).await?
            } else {
                goto::goto_realtime(world, &id, goal, tol, secs("--limit", limit)?).await?
            };
            writeln!(out, "arrived")?;
            table(out, &[state])?;
        }
        Cmd::Watch { pattern, count, hz } => {
            let mut sub = world.states_of(&pattern).await?;
            // The robots as they stand now: a paused or lockstep world publishes no
            // state until it steps.
            let mut latest: BTreeMap<String, RobotState> = world
                .robots(&format!("id={pattern}"))
                .await?
                .into_iter()
                .map(|i| (i.state.id.clone(), i.state))
                .collect();
            // The first refresh one period in, when states have come (not at once, on
            // an empty table).
            let period = secs("1 / --hz", 1.0 / hz)?;
            let now = tokio::time::Instant::now();
            let mut tick = tokio::time::interval_at(now.checked_add(period).unwrap_or(now), period);
            let mut shown = 0;
            loop {
                tokio::select! {
                    msg = sub.next() => match msg {
                        Some(Ok(s)) => { latest.insert(s.id.clone(), s); }
                        Some(Err(e)) => tracing::warn!("{e}"),
                        None => break,
                    },
                    _ = tick.tick() => {
                        // Clear the screen and home the cursor: the table refreshes in place.
                        write!(out, "\x1b[H\x1b[2J")?;
                        let states: Vec<RobotState> = latest.values().cloned().collect();
                        table(out, &states)?;
                        out.flush()?;
                        shown += 1;
                        if count > 0 && shown >= count { break; }
                    }
                }
            }
        }
        Cmd::Step { steps, .. } => {
            let states = world.step_states(steps, checked.step).await?;
            table(out, &states)?;
        }
        Cmd::Pause => status(out, world.pause().await?)?,
        Cmd::Resume => status(out, world.resume().await?)?,
        Cmd::Reset => status(out, world.reset().await?)?,
        Cmd::Mode { mode: m } => status(out, world.set_mode(mode(&m)?).await?)?,
        Cmd::Stats => {
            for s in world.stats().await? {
                writeln!(out, "{}", serde_json::to_string_pretty(&s)?)?;
            }
        }
        Cmd::Certs { dir, roles } => certs(&dir, &roles, out)?,
    }
    Ok(())
}

fn status(
    out: &mut (dyn Write + Send),
    st: Vec<fleetsim_proto::control::ClockStatus>,
) -> std::io::Result<()> {
    for s in st {
        writeln!(
            out,
            "server {}: {} {}, step {} at {:.3} s, {} Hz",
            s.server,
            s.mode.as_str(),
            if s.paused { "paused" } else { "running" },
            s.step,
            s.time,
            s.step_hz
        )?;
    }
    Ok(())
}

/// The `fleetsim` binary.
pub fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    fleetsim_zenoh_args::init_tracing("warn");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let mut stdout = std::io::stdout();
    match rt.block_on(run(args, &mut stdout)) {
        // The reader went away (`fleetsim stats | head`): done, as other tools are.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            Ok(())
        }
        r => r,
    }
}
