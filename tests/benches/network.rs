//! Network, latency and spawn figures for `docs/bench.md`. Writes
//! `target/bench/network.json`.
//!
//! - **Throughput**: a server *process* with 10,000 robots (every drive type in equal
//!   shares) steps and publishes frames at 100 Hz in real time; this process subscribes to
//!   its frames over loopback, decodes them, and counts robot states per second and the
//!   share of the server's published frames it received.
//! - **Latency**: a server process with 1,000 robots at 100 Hz in real time; command put →
//!   first `robot/<id>/state` that reflects it, p50 and p99 over many commands.
//! - **Spawn**: 100,000 robots from a config file (read, parsed, laid out, spawned).
//!
//! `cargo bench -p fleetsim-tests --bench network`

#[path = "../../sim/benches/common/record.rs"]
mod record;

use anyhow::Context;
use fleetsim_client::{Client, World};
use fleetsim_proto::{codec, Frame};
use fleetsim_tests::{client_settings, endpoint, port, ServerProcess};
use record::{stats, Record};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const DRIVES: [&str; 7] = [
    r#"{ type = "differential", wheel_separation = 0.4, wheel_radius = 0.05 }"#,
    r#"{ type = "diff_dynamics", wheel_separation = 0.4, wheel_radius = 0.05, mass = 10.0, com_offset = 0.05, inertia = 0.2, wheel_inertia = 0.002, friction = 0.05, max_torque = 0.5 }"#,
    r#"{ type = "synchronous", wheel_radius = 0.05 }"#,
    r#"{ type = "tricycle", wheelbase = 0.5, wheel_radius = 0.1 }"#,
    r#"{ type = "ackermann", wheelbase = 0.6, track = 0.4, wheel_radius = 0.08 }"#,
    r#"{ type = "omni3", wheel_radius = 0.03, base_radius = 0.15 }"#,
    r#"{ type = "mecanum", wheel_radius = 0.05, half_length = 0.2, half_width = 0.15 }"#,
];

/// A config with `n` robots in seven fleets, one per drive type.
fn config(world: &str, port: u16, n: usize, extra: &str) -> String {
    config_at(world, port, n, 100, extra)
}

/// [`config`] stepping at `hz`.
fn config_at(world: &str, port: u16, n: usize, hz: u32, extra: &str) -> String {
    // One stepping thread: stepping 10k steady robots takes tens of microseconds, less
    // than waking a second thread on a core the subscriber and Zenoh share.
    let mut s = format!(
        "[world]\nname = \"{world}\"\nstep_hz = {hz}\nclock = \"realtime\"\ncommand_timeout = 0\n\
         robot_liveliness = false\nthreads = 1\n{extra}\n\
         [zenoh]\nlisten = [\"{}\"]\nmulticast_scouting = false\n",
        endpoint(port)
    );
    for (k, d) in DRIVES.iter().enumerate() {
        let count = n / 7 + usize::from(k < n % 7);
        s.push_str(&format!(
            "[[fleet]]\nprefix = \"d{k}-\"\ncount = {count}\ndrive = {d}\n\
             layout = {{ type = \"grid\", spacing = 1.0, origin = {{ x = {}, y = 0.0 }} }}\n",
            k as f64 * 200.0
        ));
    }
    s
}

/// A server process for the TOML `config`, listening on the port it names, or on another
/// one if that was taken ([`ServerProcess::start`] retries); killed on drop.
fn start_server(config: &str) -> anyhow::Result<ServerProcess> {
    let cfg = fleetsim_server::Config::parse(config)
        .map_err(|e| anyhow::anyhow!("the bench's config: {e}"))?;
    Ok(ServerProcess::start(
        env!("CARGO_BIN_EXE_fleetsim-test-server"),
        &cfg,
        &[],
    ))
}

async fn connect(endpoint: &str, world: &str) -> anyhow::Result<(Client, World)> {
    let client = Client::connect(client_settings(endpoint)).await?;
    let w = client.world(world)?;
    let deadline = Instant::now() + Duration::from_secs(60);
    while w.stats().await.is_err() {
        anyhow::ensure!(Instant::now() < deadline, "the server never answered");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Ok((client, w))
}

fn frames_published(stats: &[fleetsim_proto::control::Stats]) -> u64 {
    stats.iter().map(|s| s.frames_published).sum()
}

/// Robot states received per second and the share of the server's frames received, with
/// frames encoded as `encoding` (`json` or `binary`).
/// 10k robots publishing frames at `hz` (stepping at `hz`) to a subscriber in this
/// process. At 100 Hz, the target's setting, the states received per second can at most
/// equal the 1e6 published; 200 Hz shows the headroom beyond it.
async fn throughput(rec: &mut Record, encoding: &str, hz: u32) -> anyhow::Result<()> {
    let n = 10_000;
    let extra =
        format!("publish_hz = {hz}\npublish_states = false\nframe_encoding = \"{encoding}\"");
    let server = start_server(&config_at("netbench", port(), n, hz, &extra))?;
    let (client, world) = connect(&server.endpoint, "netbench").await?;
    let frames = Arc::new(AtomicU64::new(0));
    let bad = Arc::new(AtomicU64::new(0));
    // When each frame arrived, and how many states it carried.
    let arrivals = Arc::new(std::sync::Mutex::new(Vec::<(Instant, u64)>::new()));
    let (f, a, b) = (frames.clone(), arrivals.clone(), bad.clone());
    // Decode every frame in the subscriber's callback, as a client would.
    let _sub = client
        .session()
        .declare_subscriber(world.keys().frame("*"))
        .callback(move |sample| {
            let encoding = sample.encoding().to_string();
            match codec::decode_as::<Frame>(&sample.payload().to_bytes(), &encoding) {
                Ok(frame) => {
                    f.fetch_add(1, Ordering::Relaxed);
                    if let Ok(mut a) = a.lock() {
                        a.push((Instant::now(), frame.robots.len() as u64));
                    }
                }
                Err(_) => {
                    b.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // Let the first frames arrive before counting.
    let deadline = Instant::now() + Duration::from_secs(60);
    while frames.load(Ordering::Relaxed) < 10 {
        anyhow::ensure!(Instant::now() < deadline, "no frames arrive");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut rates = Vec::new();
    let mut shares = Vec::new();
    for _ in 0..5 {
        let p0 = frames_published(&world.stats().await?);
        let f0 = frames.load(Ordering::Relaxed);
        if let Ok(mut a) = arrivals.lock() {
            a.clear();
        }
        tokio::time::sleep(Duration::from_secs(4)).await;
        let p1 = frames_published(&world.stats().await?);
        let f1 = frames.load(Ordering::Relaxed);
        // States per second between the window's first and last frames, timed by their
        // arrival (not by the stats queries around the window).
        let window = arrivals.lock().map(|a| a.clone()).unwrap_or_default();
        let (Some(first), Some(last)) = (window.first(), window.last()) else {
            anyhow::bail!("no frames in a window");
        };
        let secs = last.0.duration_since(first.0).as_secs_f64().max(1e-9);
        let carried: u64 = window[1..].iter().map(|(_, n)| n).sum();
        rates.push(carried as f64 / secs);
        // Frames in flight at either end of the window even out over 4 s.
        shares.push(100.0 * (f1 - f0) as f64 / (p1 - p0).max(1) as f64);
        let per_s = (p1 - p0) as f64 / secs;
        eprintln!("server published {per_s:.1} frames/s");
    }
    let r = stats(rates);
    // The target's own setting: binary frames at 100 Hz.
    let target = encoding == "binary" && hz == 100;
    let nominal = n as f64 * f64::from(hz);
    let at = format!("10k robots, frames at {hz} Hz, another process, {encoding} frames");
    // At 100 Hz the nominal rate is the target itself, so a median a hair either side of
    // it is the measurement's resolution: met when within 0.1 % of it.
    rec.figure(
        &format!("network: robot states received per second ({at})"),
        target.then_some("≥ 1e6 (= all published; met within 0.1 %)"),
        r,
        "states/s",
        target.then_some(r.0 >= 0.999 * nominal && nominal >= 1e6),
    );
    rec.single(
        &format!("network: states received / published per second ({at})"),
        None,
        100.0 * r.0 / nominal,
        "%",
        None,
    );
    let sh = stats(shares);
    rec.figure(
        &format!("network: share of published frames received ({encoding} frames, {hz} Hz)"),
        target.then_some("≥ 99.9"),
        sh,
        "%",
        target.then_some(sh.0 >= 99.9),
    );
    let st = world.stats().await?;
    let published = st.iter().map(|s| s.frames_published).sum::<u64>() as f64;
    let secs = st.iter().map(|s| s.clock.time).fold(0.0, f64::max);
    rec.single(
        &format!("network: frames the server published per second of sim time ({encoding} frames, {hz} Hz)"),
        None,
        published / secs.max(1e-9),
        "frames/s",
        None,
    );
    anyhow::ensure!(bad.load(Ordering::Relaxed) == 0, "undecodable frames");
    rec.single(
        &format!(
            "network: server overruns (steps more than a period late; {encoding} frames, {hz} Hz)"
        ),
        None,
        st.iter().map(|s| s.overruns).sum::<u64>() as f64,
        "steps",
        None,
    );
    Ok(())
}

/// Command put → first published state that reflects it, in a frame (binary frames,
/// no per-robot state puts: the way to watch a fleet).
async fn latency(rec: &mut Record) -> anyhow::Result<()> {
    let n = 1_000;
    let extra = "publish_hz = 100\npublish_states = false\nframe_encoding = \"binary\"";
    let server = start_server(&config("latbench", port(), n, extra))?;
    let (_client, world) = connect(&server.endpoint, "latbench").await?;
    let robot = world.robot("d0-000")?;
    let mut frames = world.frames().await?;
    let mut lat = Vec::new();
    for k in 0..300 {
        let vx = 0.1 + 0.001 * f64::from(k % 100 + 1);
        let t = Instant::now();
        robot.twist(vx, 0.0, 0.0).await?;
        frames
            .next_where(Duration::from_secs(5), |f| {
                f.robots
                    .iter()
                    .any(|s| s.id == "d0-000" && (s.twist.vx - vx).abs() < 1e-12)
            })
            .await
            .context("no state reflects the command")?;
        lat.push(t.elapsed().as_secs_f64() * 1e3);
        // Spread the puts over the step period.
        tokio::time::sleep(Duration::from_micros(3_700)).await;
    }
    lat.sort_by(f64::total_cmp);
    let p = |q: f64| lat[((lat.len() - 1) as f64 * q).round() as usize];
    rec.single(
        "latency: command → state, 1000 robots at 100 Hz, p50",
        None,
        p(0.5),
        "ms",
        None,
    );
    let p99 = p(0.99);
    rec.single(
        "latency: command → state, 1000 robots at 100 Hz, p99",
        Some("≤ 12 (one 10 ms step + 2 ms)"),
        p99,
        "ms",
        Some(p99 <= 12.0),
    );
    Ok(())
}

/// 100k robots from a config file into a world.
fn spawn(rec: &mut Record) -> anyhow::Result<()> {
    let text = config("spawnbench", 7447, 100_000, "");
    let path =
        std::env::temp_dir().join(format!("fleetsim-bench-spawn-{}.toml", std::process::id()));
    std::fs::write(&path, text)?;
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let cfg = fleetsim_server::Config::load(&path)?;
        let mut world = fleetsim_sim::World::with_seed(cfg.world.seed);
        world
            .spawn(cfg.specs(), cfg.world.command_timeout, 0.0)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        times.push(t.elapsed().as_secs_f64());
        anyhow::ensure!(world.len() == 100_000);
    }
    let r = stats(times);
    rec.figure(
        "spawn: 100k robots from a config file (read, parse, lay out, spawn)",
        Some("≤ 1"),
        r,
        "s",
        Some(r.0 <= 1.0),
    );
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let mut rec = Record::new();
    spawn(&mut rec)?;
    latency(&mut rec).await?;
    throughput(&mut rec, "binary", 100).await?;
    throughput(&mut rec, "binary", 200).await?;
    throughput(&mut rec, "json", 100).await?;
    rec.write("network");
    Ok(())
}
