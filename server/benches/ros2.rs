//! ROS 2 over rmw_zenoh under load (issue 16): 1,000 robots whose `odom` and `/tf` go
//! out as ROS messages at 50 Hz, from a real server process, to a subscriber in this
//! process that checks each sample's attachment. Alternating runs with `[ros2]` on and
//! off give the marginal CPU cost per ROS message (the process's user + system time);
//! an in-process loop gives the encode cost alone. Writes `target/bench/ros2.json`.
//!
//! `cargo bench -p fleetsim-server --bench ros2 [-- --seconds S --runs N]`

mod common;

use common::arg;
use common::net::{self, session};
use common::record::{stats, Record};
use fleetsim_proto::control::Stats;
use fleetsim_proto::keys::WorldKeys;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const ROBOTS: usize = 1000;
const HZ: f64 = 50.0;

/// Clock ticks of user + system time of process `pid`, in seconds.
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command's closing parenthesis; utime and stime are 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

struct Run {
    odom_per_s: f64,
    cpu_per_s: f64,
    ros_published: u64,
    ros_dropped: u64,
    overruns: u64,
    frames_skipped: u64,
    bad_attachments: u64,
}

async fn run(ros: bool, seconds: u64) -> Run {
    let world = if ros { "ros2-on" } else { "ros2-off" };
    let fleet = format!(
        "[[fleet]]\nprefix = \"r\"\ncount = {ROBOTS}\n\
         drive = {{ type = \"differential\", wheel_separation = 0.4, wheel_radius = 0.05 }}\n\
         layout = {{ type = \"grid\", spacing = 1.0 }}\n"
    );
    let ros_table = if ros {
        "[ros2]\ntopics = [\"cmd_vel\", \"odom\", \"tf\", \"clock\"]\n"
    } else {
        ""
    };
    let path =
        std::env::temp_dir().join(format!("fleetsim-ros2-{world}-{}.toml", std::process::id()));
    let (mut child, port) = net::start_server(
        |port| {
            let text = format!(
                "[world]\nname = \"{world}\"\nstep_hz = 100\npublish_hz = {HZ}\ncommand_timeout = 0\n\
                 publish_states = false\npublish_odometry = false\nframe_encoding = \"binary\"\n\
                 [zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false\n\
                 {ros_table}{fleet}"
            );
            std::fs::write(&path, text).expect("config written");
            let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-server"));
            c.arg(&path).env("RUST_LOG", "warn");
            c
        },
        true,
    );
    let keys = WorldKeys::new(world).expect("world");
    let s = session(port).await;
    let st = |s: &zenoh::Session| {
        let (s, keys) = (s.clone(), keys.clone());
        async move {
            net::stats(&s, &keys)
                .await
                .expect("the server answers stats")
                .0
        }
    };
    let received = Arc::new(AtomicU64::new(0));
    let bad = Arc::new(AtomicU64::new(0));
    let (r, b) = (received.clone(), bad.clone());
    let _odom = s
        .declare_subscriber("0/*/odom/**")
        .callback(move |sample| {
            r.fetch_add(1, Ordering::Relaxed);
            let ok = sample
                .attachment()
                .and_then(|a| fleetsim_ros2::graph::Attachment::decode(&a.to_bytes()))
                .is_some();
            if !ok {
                b.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .expect("a subscriber");
    // Let the robots' nodes be declared and the first ticks flow.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let s0: Stats = st(&s).await;
    let (r0, c0, t0) = (
        received.load(Ordering::Relaxed),
        cpu_seconds(child.id()),
        Instant::now(),
    );
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let s1: Stats = st(&s).await;
    let wall = t0.elapsed().as_secs_f64();
    let (r1, c1) = (received.load(Ordering::Relaxed), cpu_seconds(child.id()));
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_file(&path);
    let published = s1.ros2_published - s0.ros2_published;
    Run {
        odom_per_s: (r1 - r0) as f64 / wall,
        cpu_per_s: (c1 - c0) / wall,
        ros_published: published,
        ros_dropped: s1.ros2_dropped - s0.ros2_dropped,
        overruns: s1.overruns - s0.overruns,
        frames_skipped: s1.inbound.frames_skipped - s0.inbound.frames_skipped,
        bad_attachments: bad.load(Ordering::Relaxed),
    }
}

/// Nanoseconds per message of [`fleetsim_ros2::Bridge::tick`] for 1,000 robots (CDR,
/// attachments, keys): the encode cost without Zenoh.
fn encode_ns() -> Vec<f64> {
    let cfg = fleetsim_ros2::Ros2Config::default();
    let mut b = fleetsim_ros2::Bridge::new(cfg, "0123456789abcdef".into(), "s0");
    let mut w = fleetsim_sim::World::new();
    let specs: Vec<fleetsim_proto::RobotSpec> = (0..ROBOTS)
        .map(|i| {
            serde_json::from_value(serde_json::json!({
                "id": format!("r{i}"), "pose": {"x": i as f64, "y": 0.0, "theta": 0.0},
                "drive": {"type": "differential", "wheel_separation": 0.4, "wheel_radius": 0.05}
            }))
            .expect("a spec")
        })
        .collect();
    for s in &specs {
        b.add(s);
    }
    w.spawn(specs, 0.0, 0.0).expect("spawned");
    let frame = fleetsim_proto::Frame {
        server: "s0".into(),
        step: 0,
        time: 0.0,
        robots: w.states(),
        odometry: Vec::new(),
        scans: Vec::new(),
    };
    (0..21)
        .map(|_| {
            let t = Instant::now();
            let n = b.tick(&frame, &[], &[], 0).len();
            t.elapsed().as_secs_f64() * 1e9 / n as f64
        })
        .collect()
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let seconds: u64 = arg("--seconds", 10);
    let runs: u64 = arg("--runs", 3);
    let mut rec = Record::new();
    let enc = stats(encode_ns());
    let (mut on, mut off) = (Vec::new(), Vec::new());
    for _ in 0..runs {
        off.push(run(false, seconds).await);
        on.push(run(true, seconds).await);
    }
    let med = |v: &[Run], f: &dyn Fn(&Run) -> f64| stats(v.iter().map(f).collect());
    let odom = med(&on, &|r| r.odom_per_s);
    let share = med(&on, &|r| r.odom_per_s / (ROBOTS as f64 * HZ));
    let overruns: u64 = on.iter().map(|r| r.overruns).sum();
    let skipped: u64 = on.iter().map(|r| r.frames_skipped).sum();
    let dropped: u64 = on.iter().map(|r| r.ros_dropped).sum();
    let bad: u64 = on.iter().map(|r| r.bad_attachments).sum();
    // Marginal CPU per message: each on-run against the off-run before it.
    let per_msg: Vec<f64> = on
        .iter()
        .zip(&off)
        .map(|(a, b)| {
            let msgs = a.ros_published as f64 / seconds as f64;
            (a.cpu_per_s - b.cpu_per_s) * 1e9 / msgs.max(1.0)
        })
        .collect();
    println!(
        "\n{ROBOTS} robots, odom + /tf + /clock as ROS 2 messages at {HZ} Hz, {runs} runs of {seconds} s each way"
    );
    rec.figure(
        "ROS 2: odom messages received per second (1,000 robots at 50 Hz)",
        Some("5e4"),
        odom,
        "msg/s",
        Some(odom.0 >= 0.95 * ROBOTS as f64 * HZ),
    );
    rec.figure(
        "the same: odom received / 1,000 × 50 Hz",
        Some("≥ 0.999"),
        share,
        "ratio",
        Some(share.0 >= 0.999),
    );
    rec.single(
        "the same: server overruns (all runs)",
        Some("0"),
        overruns as f64,
        "count",
        Some(overruns == 0),
    );
    rec.single(
        "the same: publish ticks superseded, ROS puts failed, bad attachments (all runs)",
        None,
        (skipped + dropped + bad) as f64,
        "count",
        None,
    );
    rec.figure(
        "the same: server CPU per ROS message, on − off (encode + put)",
        None,
        stats(per_msg),
        "ns",
        None,
    );
    rec.figure(
        "ROS 2 encode alone (Bridge::tick, 1,000 robots: CDR, keys, attachments)",
        None,
        enc,
        "ns/msg",
        None,
    );
    rec.figure(
        "server CPU with [ros2] on",
        None,
        med(&on, &|r| r.cpu_per_s),
        "cores",
        None,
    );
    rec.figure(
        "server CPU with [ros2] off",
        None,
        med(&off, &|r| r.cpu_per_s),
        "cores",
        None,
    );
    rec.write("ros2");
}
