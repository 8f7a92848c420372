//! The fuzz harness: generated hostile inputs of every class, driven through the codec,
//! the world and a real server process. The `fuzz` bench runs 10⁶ of them and prints
//! the figures; `server/tests/fuzz.rs` runs 10⁴ and asserts the same things.
//!
//! Classes: random bytes, mutated valid messages (flips, cuts, splices), type
//! confusion, deep nesting, huge strings, extreme numbers, key-expression injection in
//! ids and keys, wrong-length binary frames.

#![allow(dead_code, clippy::unwrap_used)]

use crate::common::net::{rss_kib, session, stats, toml_inline};
use fleetsim_proto::codec::{decode, decode_specs};
use fleetsim_proto::control::{ControlRequest, DespawnRequest, Stats};
use fleetsim_proto::{binary, Command, ErrorCode, ProtoError};
use fleetsim_sim::World;
use std::collections::BTreeMap;
use std::time::Duration;

/// A small, seeded generator (xorshift64*), so that a run repeats.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    pub fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
    fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

/// Valid messages to start mutations from.
const SEEDS: &[&str] = &[
    r#"{"type":"twist","vx":0.5,"vy":0,"omega":0.3}"#,
    r#"{"type":"wheels","left":0.2,"right":0.4}"#,
    r#"{"type":"ackermann","v":0.5,"steer":0.2}"#,
    r#"{"type":"mecanum","wheels":[0.1,0.2,0.3,0.4]}"#,
    r#"{"type":"stop"}"#,
    r#"{"id":"f1","drive":{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05},"pose":{"x":1,"y":2,"theta":0.5}}"#,
    r#"[{"id":"f2","drive":{"type":"omni3","wheel_radius":0.05,"base_radius":0.2}},{"id":"f3","drive":{"type":"mecanum","wheel_radius":0.05,"half_length":0.2,"half_width":0.2}}]"#,
    r#"{"id":"f4","drive":{"type":"diff_dynamics","wheel_separation":0.4,"wheel_radius":0.05,"mass":10,"inertia":0.2,"wheel_inertia":0.002,"friction":0.05},"odometry":{"noise":0.01}}"#,
    r#"{"op":"set_rate","step_hz":100,"publish_hz":20}"#,
    r#"{"op":"step","steps":3,"commands":{"f1":{"type":"twist","vx":0.2}}}"#,
    r#"{"op":"reset_odometry","ids":["f4"]}"#,
    r#"{"op":"pause"}"#,
    r#"{"ids":["f1","f2"]}"#,
];

/// Numbers that have broken parsers and integrators before.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e400",
    "5e-324",
    "1e-300",
    "NaN",
    "Infinity",
    "-Infinity",
    "18446744073709551616",
    "-1",
    "4294967296",
    "1e6",
    "1e-22",
    "0.1e1",
    "1.7976931348623157e308",
    "2.2250738585072014e-308",
    "123456789012345678901234567890",
];

/// Ids that try to escape their key chunk.
const IDS: &[&str] = &[
    "a/b", "*", "**", "$*", "..", "a b", "", "é", "a?b=c", "#", "a\u{0}b", "f1", "x-1.y_2",
];

const WORDS: &[&str] = &[
    "type", "op", "id", "drive", "pose", "ids", "steps", "commands", "wheels", "vx", "server",
    "odometry", "twist", "step", "spawn", "x", "y", "theta", "null", "true", "[]", "{}", "\"\"",
];

/// Which class an input came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Class {
    RandomBytes,
    Mutated,
    TypeConfusion,
    DeepNesting,
    HugeString,
    ExtremeNumber,
    KeyInjection,
    BinaryFrame,
}

pub const CLASSES: [Class; 8] = [
    Class::RandomBytes,
    Class::Mutated,
    Class::TypeConfusion,
    Class::DeepNesting,
    Class::HugeString,
    Class::ExtremeNumber,
    Class::KeyInjection,
    Class::BinaryFrame,
];

/// One generated payload, and an id for the key it may be put on.
pub fn input(rng: &mut Rng, class: Class) -> (Vec<u8>, String) {
    let seed = rng.pick(SEEDS).as_bytes().to_vec();
    let id = "f1".to_string();
    match class {
        Class::RandomBytes => {
            let n = rng.below(256);
            ((0..n).map(|_| rng.next() as u8).collect(), id)
        }
        Class::Mutated => {
            let mut b = seed;
            for _ in 0..1 + rng.below(4) {
                if b.is_empty() {
                    break;
                }
                let at = rng.below(b.len());
                match rng.below(4) {
                    0 => b[at] ^= 1 << rng.below(8),
                    1 => b.truncate(at),
                    2 => b.insert(at, *rng.pick(b"{}[]\",:0-e.\\")),
                    _ => {
                        let other = rng.pick(SEEDS).as_bytes();
                        let from = rng.below(other.len());
                        b.splice(at..at, other[from..].iter().copied());
                    }
                }
            }
            (b, id)
        }
        Class::TypeConfusion => {
            // Replace one JSON value (a number, string or bracket run) by another type.
            let text = String::from_utf8(seed).unwrap();
            let with = *rng.pick(&["\"s\"", "[1,2]", "{}", "null", "true", "{\"a\":[]}", "-1"]);
            let spots: Vec<usize> = text
                .char_indices()
                .filter(|(_, c)| *c == ':')
                .map(|(i, _)| i + 1)
                .collect();
            if spots.is_empty() {
                return (text.into_bytes(), id);
            }
            let at = *rng.pick(&spots);
            let end = text[at..]
                .find([',', '}'])
                .map(|e| at + e)
                .unwrap_or(text.len());
            (
                format!("{}{}{}", &text[..at], with, &text[end..]).into_bytes(),
                id,
            )
        }
        Class::DeepNesting => {
            let depth = 100 + rng.below(20_000);
            let (open, close) = if rng.chance(2) {
                ("[", "]")
            } else {
                ("{\"a\":", "}")
            };
            let mut s = open.repeat(depth);
            if rng.chance(2) {
                s.push_str(&close.repeat(depth));
            }
            (s.into_bytes(), id)
        }
        Class::HugeString => {
            let n = 1_000 + rng.below(1 << 16);
            let filler = "z".repeat(n);
            let text = match rng.below(3) {
                0 => format!(r#"{{"type":"{filler}"}}"#),
                1 => format!(
                    r#"{{"id":"{filler}","drive":{{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05}}}}"#
                ),
                _ => format!(r#"{{"type":"stop","{filler}":1}}"#),
            };
            (text.into_bytes(), id)
        }
        Class::ExtremeNumber => {
            let text = String::from_utf8(seed).unwrap();
            let mut out = String::new();
            let mut chars = text.chars().peekable();
            while let Some(c) = chars.next() {
                if c.is_ascii_digit() {
                    while chars
                        .peek()
                        .is_some_and(|d| d.is_ascii_digit() || *d == '.')
                    {
                        chars.next();
                    }
                    let num: &&str = rng.pick(NUMBERS);
                    out.push_str(num);
                } else {
                    out.push(c);
                }
            }
            (out.into_bytes(), id)
        }
        Class::KeyInjection => {
            let bad = rng.pick(IDS).to_string();
            let text = String::from_utf8(seed).unwrap().replace("f1", &bad);
            (text.into_bytes(), bad)
        }
        Class::BinaryFrame => {
            let n = rng.below(512);
            let mut b: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
            if n >= 4 && rng.chance(2) {
                b[..4].copy_from_slice(b"FSF1");
            }
            (b, id)
        }
    }
}

/// What a run saw.
#[derive(Debug, Default)]
pub struct Report {
    pub inputs: u64,
    /// Rejections by code (codec and world), and accepted inputs under `None`.
    pub by_code: BTreeMap<Option<ErrorCode>, u64>,
    /// Panics caught, and non-finite states seen: both must be 0.
    pub crashes: u64,
    pub non_finite: u64,
}

impl Report {
    fn note(&mut self, r: Result<(), ProtoError>) {
        *self.by_code.entry(r.err().map(|e| e.code)).or_default() += 1;
    }
}

/// Drive `n` inputs through the codec (every message type) and a world (spawns,
/// commands, despawns, steps); count crashes and non-finite states.
pub fn codec_and_world(n: u64, seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let mut world = World::with_seed(seed);
    let mut report = Report::default();
    let base: Vec<_> = crate::common::specs(14);
    world.spawn(base, 0.0, 0.0).unwrap();
    for i in 0..n {
        let class = CLASSES[(i % CLASSES.len() as u64) as usize];
        let (bytes, _) = input(&mut rng, class);
        report.inputs += 1;
        let step = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut notes = Vec::new();
            notes.push(decode::<Command>(&bytes).map(|c| {
                let id = world.ids().next().map(String::from);
                if let Some(id) = id {
                    let _ = world.command(&id, &c, 0.0);
                }
            }));
            notes.push(
                decode_specs(&bytes).and_then(|specs| world.spawn(specs, 0.5, 0.0).map(|_| ())),
            );
            notes.push(decode::<ControlRequest>(&bytes).map(|_| ()));
            notes.push(decode::<DespawnRequest>(&bytes).map(|d| {
                for id in d.ids {
                    world.despawn(&id);
                }
            }));
            notes.push(binary::decode_frame(&bytes).map(|_| ()));
            notes
        }));
        match step {
            Ok(notes) => notes.into_iter().for_each(|r| report.note(r)),
            Err(_) => report.crashes += 1,
        }
        if i % 64 == 0 {
            world.step(0.01);
            let _ = world.take_non_finite();
            let bad = world
                .states()
                .iter()
                .filter(|s| {
                    let v = [
                        s.pose.x,
                        s.pose.y,
                        s.pose.theta,
                        s.twist.vx,
                        s.twist.vy,
                        s.twist.omega,
                    ];
                    !v.iter().all(|x| x.is_finite())
                })
                .count();
            report.non_finite += bad as u64;
            // Keep the world small: drop the robots fuzzing spawned.
            if world.len() > 200 {
                let extra: Vec<String> = world.ids().skip(14).map(String::from).collect();
                for id in extra {
                    world.despawn(&id);
                }
            }
        }
    }
    report
}

/// What a run against a real server process saw.
#[derive(Debug, Default)]
pub struct ServerReport {
    pub inputs: u64,
    pub puts: u64,
    pub queries: u64,
    pub crashed: bool,
    pub rss_before_kib: u64,
    pub rss_after_kib: u64,
    /// The server's own steps per second over the run, and its configured rate.
    pub steps_per_s: f64,
    pub step_hz: f64,
    pub wall_s: f64,
    pub stats: Option<Stats>,
}

/// Start the server binary `bin` listening on a loopback port ([`start_server`]: known
/// to be listening when this returns), realtime at `step_hz`, a mixed fleet named `f*`.
/// Returns the child and its port.
pub fn start_server(bin: &str, world: &str, step_hz: f64) -> (std::process::Child, u16) {
    let dir = std::env::temp_dir().join(format!("fleetsim-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{world}.toml"));
    let command = |port: u16| {
        let mut text = format!(
            "[world]\nname = \"{world}\"\nstep_hz = {step_hz}\npublish_hz = 20.0\nthreads = 1\n\
             [zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false\n"
        );
        for (i, s) in crate::common::specs(14).into_iter().enumerate() {
            text.push_str(&format!(
                "[[robot]]\nid = \"f{i}\"\npose = {{ x = {}, y = 0.0 }}\ndrive = {}\n",
                i,
                toml_inline(&serde_json::to_value(s.drive).unwrap())
            ));
        }
        std::fs::write(&path, text).unwrap();
        let mut c = std::process::Command::new(bin);
        c.arg(&path);
        c
    };
    crate::common::net::start_server(command, false)
}

/// Put `n` generated inputs on command keys and send a tenth of them as queries to
/// every verb, against the server process `child` listening on `port`; then read its
/// stats. The stats before and after give the steps it took meanwhile.
pub async fn against_server(
    child: &mut std::process::Child,
    world: &str,
    port: u16,
    n: u64,
    seed: u64,
) -> ServerReport {
    use fleetsim_proto::keys::{RobotTopic, Verb, WorldKeys};
    let mut rng = Rng::new(seed);
    let keys = WorldKeys::new(world).unwrap();
    let session = session(port).await;
    let mut report = ServerReport::default();
    let Some((s0, t0)) = stats(&session, &keys).await else {
        report.crashed = true;
        return report;
    };
    report.rss_before_kib = rss_kib(child.id());
    report.step_hz = s0.clock.step_hz;
    let in_flight = std::sync::Arc::new(tokio::sync::Semaphore::new(64));
    for i in 0..n {
        let class = CLASSES[(i % CLASSES.len() as u64) as usize];
        let (bytes, id) = input(&mut rng, class);
        report.inputs += 1;
        if i % 10 == 9 {
            // A query to some verb, never more than 64 waiting for their replies.
            let verb = *rng.pick(Verb::ALL);
            let server = if rng.chance(2) { "*" } else { "s0" };
            let mut key = keys.query(verb, server);
            if rng.chance(8) {
                key.push_str(&format!("?{}={}", rng.pick(WORDS), rng.pick(IDS)));
            }
            // A control request that would stop or reset the world is left out: the
            // run measures steps per second.
            let text = String::from_utf8_lossy(&bytes);
            if verb == Verb::Control && (text.contains("pause") || text.contains("set_")) {
                continue;
            }
            let permit = in_flight.clone().acquire_owned().await.unwrap();
            let session = session.clone();
            tokio::spawn(async move {
                let _p = permit;
                if let Ok(replies) = session
                    .get(key)
                    .payload(bytes)
                    .timeout(Duration::from_secs(2))
                    .await
                {
                    while replies.recv_async().await.is_ok() {}
                }
            });
            report.queries += 1;
        } else {
            let key = if class == Class::KeyInjection && !rng.chance(4) {
                format!("{}/robot/{id}/cmd", keys.prefix())
            } else {
                keys.robot(&format!("f{}", rng.below(16)), RobotTopic::Cmd)
            };
            // Zenoh itself refuses keys that are not key expressions.
            let _ = session
                .put(key, bytes)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await;
            report.puts += 1;
        }
        if i % 10_000 == 0 && child.try_wait().ok().flatten().is_some() {
            report.crashed = true;
            return report;
        }
    }
    let _ = in_flight.acquire_many(64).await;
    let Some((s1, t1)) = stats(&session, &keys).await else {
        report.crashed = true;
        return report;
    };
    report.crashed |= child.try_wait().ok().flatten().is_some();
    report.rss_after_kib = rss_kib(child.id());
    report.wall_s = (t1 - t0).as_secs_f64();
    report.steps_per_s = (s1.clock.step - s0.clock.step) as f64 / report.wall_s;
    report.stats = Some(s1);
    let _ = session.close().await;
    report
}
