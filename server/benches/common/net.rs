//! What the benches (and `server/tests/fuzz.rs`) that talk to a real server process
//! share: a loopback port and a server process listening on it, a client session, stats, RSS, fleet configs as TOML.

#![allow(dead_code, clippy::unwrap_used)]

use fleetsim_proto::codec;
use fleetsim_proto::control::Stats;
use fleetsim_proto::keys::{Verb, WorldKeys};
use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

/// How many ports a server process is tried on before a bind failure is fatal.
pub const BIND_TRIES: usize = 20;

/// A loopback port for a server process to bind: a per-process counter mixed with the
/// pid, in 20000..60000. Nothing binds it here (a port bound and released is free for
/// anyone until the server binds it); [`start_server`] retries on another if it is taken.
pub fn port() -> u16 {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    const FIRST: u32 = 20_000;
    const SPAN: u32 = 40_000;
    // Start where the pid says, step by a prime coprime to the span (2⁶·5⁴).
    let start = std::process::id().wrapping_mul(2_654_435_761) % SPAN;
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let offset = (u64::from(start) + u64::from(n) * 7_919) % u64::from(SPAN);
    u16::try_from(u64::from(FIRST) + offset).expect("ports are below 65536")
}

/// Start a server process, `command(port)` for a [`port`] (its config listening there),
/// and wait (bounded) until it has printed its banner, which it does once its listeners
/// are bound. A process that exits saying its address is in use is started again on
/// another port, at most [`BIND_TRIES`] times. Its standard output is drained by a
/// thread; its standard error is kept (the first 64 KiB) for the failure message and
/// copied to this process's with `echo_stderr`. Returns the child and its port.
pub fn start_server(
    mut command: impl FnMut(u16) -> std::process::Command,
    echo_stderr: bool,
) -> (std::process::Child, u16) {
    for attempt in 1..=BIND_TRIES {
        let port = port();
        let mut child = command(port)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the server binary starts");
        let (tx, lines) = mpsc::channel::<String>();
        let out = child.stdout.take().expect("a piped stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let kept = Arc::new(Mutex::new(String::new()));
        let err = child.stderr.take().expect("a piped stderr");
        let k = kept.clone();
        let stderr_done = std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if echo_stderr {
                    eprintln!("{line}");
                }
                if let Ok(mut k) = k.lock() {
                    if k.len() < 64 * 1024 {
                        k.push_str(&line);
                        k.push('\n');
                    }
                }
            }
        });
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match lines.recv_timeout(left) {
                Ok(line) if line.starts_with("fleetsim server") => return (child, port),
                Ok(_) => {}
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let _ = child.kill();
                    panic!("no server banner within 60 s on port {port}");
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        // Its standard output ended before the banner: it is exiting.
        let status = child.wait().expect("the server process is waited for");
        let _ = stderr_done.join();
        let text = kept.lock().map(|k| k.clone()).unwrap_or_default();
        let in_use = text.to_ascii_lowercase().contains("address already in use");
        assert!(
            in_use && attempt < BIND_TRIES,
            "the server exited before listening on port {port} ({status}, try {attempt}):\n{text}"
        );
    }
    unreachable!("the last try returns or panics")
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
