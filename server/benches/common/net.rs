//! What the benches (and `server/tests/fuzz.rs`) that talk to a real server process
//! share: a loopback port, a client session, stats, RSS, fleet configs as TOML.

#![allow(dead_code, clippy::unwrap_used)]

use fleetsim_proto::codec;
use fleetsim_proto::control::Stats;
use fleetsim_proto::keys::{Verb, WorldKeys};
use std::time::{Duration, Instant};

/// A loopback port free now (the server binds it itself a moment later).
pub fn port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a loopback port")
}

/// A client peer session linked to the server on `port` only (no listening, no
/// multicast scouting).
pub async fn session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("listen/endpoints", "[]").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).await.unwrap()
}

/// The stats of some server of the world, and when they arrived; `None` if none
/// answered within 20 s.
pub async fn stats(s: &zenoh::Session, keys: &WorldKeys) -> Option<(Stats, Instant)> {
    for _ in 0..200 {
        if let Ok(replies) = s
            .get(keys.query(Verb::Stats, "*"))
            .timeout(Duration::from_secs(2))
            .await
        {
            while let Ok(r) = replies.recv_async().await {
                if let Ok(sample) = r.result() {
                    if let Ok(st) = codec::decode::<Stats>(&sample.payload().to_bytes()) {
                        return Some((st, Instant::now()));
                    }
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    None
}

/// Resident memory of process `pid` (KiB).
pub fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1).map(|v| v.parse().unwrap_or(0)))
        })
        .unwrap_or(0)
}

/// A JSON value as a TOML inline value (a drive spec in a fleet config).
pub fn toml_inline(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(o) => {
            let parts: Vec<String> = o
                .iter()
                .map(|(k, v)| format!("{k} = {}", toml_inline(v)))
                .collect();
            format!("{{ {} }}", parts.join(", "))
        }
        other => other.to_string(),
    }
}
