//! The server under load, against a real server process on loopback. Writes
//! `target/bench/load.json`.
//!
//! - **spawn**: one `spawn` request of 100,000 robots (13 MB of JSON) to a server with
//!   the default config (per-robot `state` keys published every tick); the time to its
//!   reply, and the steps the server kept taking meanwhile (as a share of its rate).
//! - **soak**: 10,000 robots at 100 Hz with binary frames, a frame every step, for 10
//!   minutes (`--seconds S`), a subscriber in this process: frames received over
//!   published, gaps (frames never received), overruns, the server's RSS every 10 s.
//!
//! `cargo bench -p fleetsim-server --bench load [-- spawn|soak] [--seconds S]`

mod common;

use common::net::{self, rss_kib, session, toml_inline};
use common::record::Record;
use fleetsim_proto::codec;
use fleetsim_proto::control::Stats;
use fleetsim_proto::keys::{Verb, WorldKeys};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A server process on the config `config(port)` makes, listening (on another port if
/// the first was taken): the child and its port.
fn start(config: impl Fn(u16) -> String, name: &str) -> (std::process::Child, u16) {
    let path =
        std::env::temp_dir().join(format!("fleetsim-load-{name}-{}.toml", std::process::id()));
    let command = |port: u16| {
        std::fs::write(&path, config(port)).expect("config written");
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-server"));
        c.arg(&path).env(
            "RUST_LOG",
            std::env::var("LOAD_LOG").unwrap_or_else(|_| "warn".into()),
        );
        c
    };
    net::start_server(command, true)
}

async fn stats(s: &zenoh::Session, keys: &WorldKeys) -> Stats {
    net::stats(s, keys)
        .await
        .expect("the server answers stats")
        .0
}

/// Seven fleets, one per drive type, `n` robots in all.
fn fleets(n: usize) -> String {
    let mut s = String::new();
    for (k, spec) in common::drives().iter().enumerate() {
        let count = n / 7 + usize::from(k < n % 7);
        let drive = serde_json::to_value(spec).expect("json");
        s.push_str(&format!(
            "[[fleet]]\nprefix = \"d{k}-\"\ncount = {count}\ndrive = {}\n\
             layout = {{ type = \"grid\", spacing = 1.0, origin = {{ x = {}, y = 0.0 }} }}\n",
            toml_inline(&drive),
            k as f64 * 400.0
        ));
    }
    s
}

async fn spawn(rec: &mut Record) {
    let mut took = Vec::new();
    let mut kept = Vec::new();
    for _ in 0..3 {
        let (t, k) = spawn_once().await;
        took.push(t);
        kept.push(k);
    }
    let took = common::record::stats(took);
    let kept = common::record::stats(kept);
    rec.figure(
        "spawn 100,000 robots over the network: reply (3 fresh servers)",
        Some("≤ 2 s"),
        took,
        "s",
        Some(took.0 <= 2.0),
    );
    rec.figure(
        "the same: sim time / wall time from the request to 1 s after the reply",
        Some("≥ 0.9"),
        kept,
        "ratio",
        Some(kept.0 >= 0.9),
    );
}

/// One spawn on a fresh server: (seconds to the reply, sim time / wall time).
async fn spawn_once() -> (f64, f64) {
    let world = "load-spawn";
    // The default config but for the endpoint.
    let config = |port: u16| {
        format!(
            "[world]\nname = \"{world}\"\n[zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false\n"
        )
    };
    let (mut child, port) = start(config, "spawn");
    let keys = WorldKeys::new(world).expect("world");
    let s = session(port).await;
    let n = 100_000;
    let specs: Vec<_> = common::specs(n)
        .into_iter()
        .map(|mut r| {
            r.command_timeout = None;
            r
        })
        .collect();
    let payload = codec::encode(&specs);
    let (s0, t0) = (stats(&s, &keys).await, Instant::now());
    let began = Instant::now();
    let replies = s
        .get(keys.query(Verb::Spawn, "*"))
        .payload(payload.clone())
        .timeout(Duration::from_secs(60))
        .await
        .expect("a spawn query");
    let mut spawned = 0;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(sample) = r.result() {
            if let Ok(rep) =
                codec::decode::<fleetsim_proto::control::SpawnReply>(&sample.payload().to_bytes())
            {
                spawned += rep.spawned.len();
                break;
            }
        }
    }
    let took = began.elapsed().as_secs_f64();
    // A window of a second past the reply: the spawn's cost shows in it, not only
    // the granularity of two stats.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let s1 = stats(&s, &keys).await;
    // Sim time kept up with wall time: the steps due were taken.
    let kept = (s1.clock.time - s0.clock.time) / t0.elapsed().as_secs_f64();
    println!(
        "\nspawn: {spawned} robots ({} MB request) answered in {took:.3} s; sim time kept {:.1} % of wall time; {} robots now",
        payload.len() / 1_000_000,
        kept * 100.0,
        s1.robots
    );
    assert_eq!(spawned, n, "the reply names every robot");
    let _ = s.close().await;
    let _ = child.kill();
    let _ = child.wait();
    (took, kept)
}

async fn soak(rec: &mut Record, seconds: u64) {
    let world = "load-soak";
    let fleet = fleets(10_000);
    let config = |port: u16| {
        format!(
            "[world]\nname = \"{world}\"\nstep_hz = 100\npublish_hz = 100\ncommand_timeout = 0\n\
             frame_encoding = \"binary\"\npublish_states = false\npublish_odometry = false\nthreads = 1\n\
             [zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false\n{fleet}"
        )
    };
    let (mut child, port) = start(config, "soak");
    let keys = WorldKeys::new(world).expect("world");
    let s = session(port).await;
    let _ = stats(&s, &keys).await;
    let received = Arc::new(AtomicU64::new(0));
    let missing = Arc::new(AtomicU64::new(0));
    let gaps = Arc::new(AtomicU64::new(0));
    let last = Arc::new(AtomicU64::new(0));
    let (r, m, g, l) = (
        received.clone(),
        missing.clone(),
        gaps.clone(),
        last.clone(),
    );
    let _sub = s
        .declare_subscriber(keys.frame("*"))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let Ok(f) = fleetsim_proto::binary::decode_frame(&bytes) else {
                return;
            };
            r.fetch_add(1, Ordering::Relaxed);
            let prev = l.swap(f.step, Ordering::Relaxed);
            if prev > 0 && f.step > prev + 1 {
                m.fetch_add(f.step - prev - 1, Ordering::Relaxed);
                g.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .expect("a subscriber");
    let s0 = stats(&s, &keys).await;
    let (r0, t0) = (received.load(Ordering::Relaxed), Instant::now());
    println!("\nsoak: 10,000 robots, 100 Hz, binary frames, {seconds} s");
    println!("| t (s) | RSS (MiB) | frames received | overruns |");
    println!("|---|---|---|---|");
    let mut rss = Vec::new();
    let mut t = 0;
    while t < seconds {
        tokio::time::sleep(Duration::from_secs(10.min(seconds - t))).await;
        t += 10.min(seconds - t);
        let kib = rss_kib(child.id());
        let st = stats(&s, &keys).await;
        rss.push(kib as f64 / 1024.0);
        println!(
            "| {t} | {:.1} | {} | {} |",
            kib as f64 / 1024.0,
            received.load(Ordering::Relaxed) - r0,
            st.overruns - s0.overruns
        );
    }
    let s1 = stats(&s, &keys).await;
    let wall = t0.elapsed().as_secs_f64();
    let got = received.load(Ordering::Relaxed) - r0;
    let published = s1.frames_published - s0.frames_published;
    let share = got as f64 / published.max(1) as f64;
    println!(
        "frames received {got} of {published} published ({:.4} %), {} gaps ({} frames), {} overruns, {:.1} steps/s",
        share * 100.0,
        gaps.load(Ordering::Relaxed),
        missing.load(Ordering::Relaxed),
        s1.overruns - s0.overruns,
        (s1.clock.step - s0.clock.step) as f64 / wall
    );
    rec.single(
        "soak 10k robots, 100 Hz, binary: frames received / published",
        Some("≥ 0.999"),
        share,
        "ratio",
        Some(share >= 0.999),
    );
    rec.single(
        "the same: gaps (runs of frames never received)",
        None,
        gaps.load(Ordering::Relaxed) as f64,
        "count",
        None,
    );
    rec.single(
        "the same: overruns",
        None,
        (s1.overruns - s0.overruns) as f64,
        "count",
        None,
    );
    let (first, lastv) = (
        rss.first().copied().unwrap_or(0.0),
        rss.last().copied().unwrap_or(0.0),
    );
    let max = rss.iter().copied().fold(0.0, f64::max);
    let min = rss.iter().copied().fold(f64::INFINITY, f64::min);
    rec.figure(
        "the same: server RSS every 10 s",
        None,
        (lastv, min, max),
        "MiB",
        None,
    );
    rec.single(
        "the same: RSS growth, last − first sample",
        None,
        lastv - first,
        "MiB",
        None,
    );
    rec.single("the same: duration", None, wall, "s", None);
    let _ = s.close().await;
    let _ = child.kill();
    let _ = child.wait();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: u64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let only: Vec<&str> = args
        .iter()
        .skip(1)
        .map(String::as_str)
        .filter(|a| *a == "spawn" || *a == "soak")
        .collect();
    let want = |s: &str| only.is_empty() || only.contains(&s);
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    let mut rec = Record::new();
    if want("spawn") {
        rt.block_on(spawn(&mut rec));
    }
    if want("soak") {
        rt.block_on(soak(&mut rec, seconds));
    }
    rec.write("load");
}
