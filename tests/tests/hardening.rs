//! Hostile and careless clients: each test is one way an earlier server fell (a crash,
//! a poisoned world, a freeze, an amplified echo, a half-done request, a slow shutdown)
//! and asserts it no longer does. Every wait is bounded; counts, not timings, are
//! asserted, but for loose floors on how many steps the server kept taking.

#![allow(clippy::unwrap_used)]

use fleetsim_client::{Client, World};
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, EventKind, Stats};
use fleetsim_proto::keys::{RobotTopic, Verb};
use fleetsim_proto::{Command, ErrorCode, Frame, ProtoError, RobotSpec};
use fleetsim_tests::*;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use zenoh::query::{ConsolidationMode, QueryTarget};

/// Every reply to a raw query: Ok payloads and error payloads.
async fn raw_get(world: &World, selector: &str, payload: &[u8]) -> Vec<Result<Vec<u8>, Vec<u8>>> {
    let replies = world
        .session()
        .get(selector)
        .payload(payload.to_vec())
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        out.push(match r.result() {
            Ok(s) => Ok(s.payload().to_bytes().into_owned()),
            Err(e) => Err(e.payload().to_bytes().into_owned()),
        });
    }
    out
}

fn error_of(bytes: &[u8]) -> ProtoError {
    codec::decode::<ProtoError>(bytes).unwrap()
}

async fn stats(world: &World) -> Stats {
    world.stats().await.unwrap().remove(0)
}

/// Wait until the server has taken `n` more steps than it had.
async fn steps_go_on(world: &World, n: u64) {
    let from = stats(world).await.clock.step;
    eventually("the server to keep stepping", || async {
        (stats(world).await.clock.step >= from + n).then_some(())
    })
    .await
    .unwrap();
}

fn all_finite(f: &Frame) -> bool {
    let v = serde_json::to_value(f).unwrap();
    fn walk(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Null => false,
            serde_json::Value::Array(a) => a.iter().all(walk),
            serde_json::Value::Object(o) => o.values().all(walk),
            serde_json::Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
            _ => true,
        }
    }
    walk(&v)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rates_outside_their_ranges_are_refused_and_the_server_keeps_stepping() {
    let server = TestServer::start(config("rates", ClockMode::Realtime))
        .await
        .unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let control = world.keys().query(Verb::Control, "*");
    for bad in [
        r#"{"op":"set_rate","step_hz":1e-300}"#,
        r#"{"op":"set_rate","publish_hz":1e-22}"#,
        r#"{"op":"set_rate","realtime_factor":1e-19}"#,
        r#"{"op":"set_rate","step_hz":1e300}"#,
        r#"{"op":"set_rate","realtime_factor":1e300}"#,
    ] {
        let replies = raw_get(&world, &control, bad.as_bytes()).await;
        assert_eq!(replies.len(), 1, "{bad}");
        let e = error_of(replies[0].as_ref().unwrap_err());
        assert_eq!(e.code, ErrorCode::OutOfRange, "{bad}: {e}");
    }
    // A wildcard get that reaches every queryable, `control` among them.
    let everything = format!("{}/*/*", world.keys().prefix());
    let replies = raw_get(
        &world,
        &everything,
        br#"{"op":"set_rate","step_hz":1e-300}"#,
    )
    .await;
    assert!(!replies.is_empty());
    let status = world.control(&fleetsim_proto::control::ControlRequest::SetRate {
        step_hz: None,
        publish_hz: None,
        realtime_factor: None,
    });
    let status = status.await.unwrap();
    assert_eq!(status[0].step_hz, 100.0, "the rates are unchanged");
    steps_go_on(&world, 20).await;
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_binary_refuses_rates_outside_their_ranges() {
    for args in [
        ["--publish-hz", "1e-300"],
        ["--step-hz", "1e-300"],
        ["--realtime-factor", "1e-19"],
        // A negative number after a space is the flag's value, not another flag.
        ["--step-hz", "-1"],
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-test-server"))
            .args(args)
            .args(["--empty", "-l", "tcp/127.0.0.1:0"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}: {:?}", out.status);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("must be within"), "{args:?}: {err}");
    }
}

/// A lidar faster than the step rate is refused at start-up whether the rate comes from
/// the config or from `--step-hz`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lidar_faster_than_a_command_lines_step_rate_is_refused() {
    let dir = std::env::temp_dir().join(format!("fleetsim-lidar-rate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("lidar.toml");
    std::fs::write(
        &path,
        "[world]\nname = \"lidar-rate\"\nstep_hz = 100\n\n[[robot]]\nid = \"r\"\n\
         drive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n\
         sensors = [{ type = \"lidar\", id = \"front\", beams = 8, range_max = 5.0, rate_hz = 50.0 }]\n",
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-test-server"))
        .arg(&path)
        .args(["--step-hz", "10", "-l", "tcp/127.0.0.1:0"])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{:?}", out.status);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rate_hz") && err.contains("10 Hz"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn specs_that_would_poison_the_world_are_refused() {
    let mut cfg = config("poison", ClockMode::Lockstep);
    cfg.robots = vec![differential("ok")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let spawn = world.keys().query(Verb::Spawn, "*");
    for bad in [
        r#"{"id":"p1","drive":{"type":"differential","wheel_separation":5e-324,"wheel_radius":0.05}}"#,
        r#"{"id":"p2","drive":{"type":"mecanum","wheel_radius":0.05,"half_length":1e-300,"half_width":1e-300}}"#,
        r#"{"id":"p3","drive":{"type":"tricycle","wheelbase":1e-300,"wheel_radius":0.1}}"#,
        r#"{"id":"p4","drive":{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05,"max_wheel_speed":1e308},"pose":{"x":1e300,"y":0}}"#,
        r#"{"id":"p5","drive":{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05,"max_wheel_speed":1e308}}"#,
        r#"{"id":"p6","drive":{"type":"diff_dynamics","wheel_separation":0.4,"wheel_radius":0.05,"mass":1e-300,"inertia":0,"wheel_inertia":1e-300,"friction":1e-300}}"#,
        r#"{"id":"p7","drive":{"type":"omni3","wheel_radius":0.05,"base_radius":0.2},"odometry":{"slip_lateral":1e300}}"#,
        r#"{"id":"p8","drive":{"type":"omni3","wheel_radius":0.05,"base_radius":0.2},"command_timeout":1e300}"#,
    ] {
        let replies = raw_get(&world, &spawn, bad.as_bytes()).await;
        assert_eq!(replies.len(), 1, "{bad}");
        let e = error_of(replies[0].as_ref().unwrap_err());
        assert_eq!(e.code, ErrorCode::OutOfRange, "{bad}: {e}");
    }
    // The largest twist a command may carry is clamped, never overflows.
    let mut commands = BTreeMap::new();
    commands.insert(
        "ok".to_string(),
        Command::Twist {
            vx: 1e6,
            vy: -1e6,
            omega: 1e6,
        },
    );
    let frames = world.step(1000, commands).await.unwrap();
    assert!(all_finite(&frames[0]), "{frames:?}");
    let huge = r#"{"op":"step","commands":{"ok":{"type":"twist","vx":1e300}}}"#;
    let control = world.keys().query(Verb::Control, "*");
    let e = error_of(
        raw_get(&world, &control, huge.as_bytes()).await[0]
            .as_ref()
            .unwrap_err(),
    );
    assert_eq!(e.code, ErrorCode::OutOfRange);
    // Listing the world still works for the whole world.
    let listed = world.robots("").await.unwrap();
    assert_eq!(listed.len(), 1);
    server.stop().await.unwrap();
}

/// A server process (a flood must not share the test's Zenoh runtime with the server),
/// and a client of it.
async fn server_process(world: &str, robots: Vec<RobotSpec>) -> (ServerProcess, Client, World) {
    let mut cfg = config(world, ClockMode::Realtime);
    cfg.robots = robots;
    let proc = ServerProcess::start(env!("CARGO_BIN_EXE_fleetsim-test-server"), &cfg, &[]);
    let client = Client::connect(client_settings(&proc.endpoint))
        .await
        .unwrap();
    let w = client.world(world).unwrap();
    wait_answers(&w).await.unwrap();
    (proc, client, w)
}

/// The share of wall time between two stats that the server's clock lost (0 when sim
/// time kept up, 1 when it stood still). A loop that waits on the network loses nearly
/// all of it (the old server managed 0.5 steps/s at 100 Hz: 99.5 %). A starved server
/// loses time too: the two tests that measure it ran beside each other on 2 cores, and
/// one CI run saw the jammed peer's server lose 77 % (the flood sender, or the jammed
/// peer's replies, starving the other's server). They now take [`JAM`] in turn, and
/// allow three quarters: a stall still fails.
fn lag(a: &Stats, at_a: Instant, b: &Stats, at_b: Instant) -> f64 {
    let wall = (at_b - at_a).as_secs_f64();
    (wall - (b.clock.time - a.clock.time)) / wall
}

/// The share of wall time a server may lose while it is flooded or jammed.
const LAG_ALLOWED: f64 = 0.75;

/// Held by each test that measures [`lag`] under load while it loads the machine, so
/// that one test's flood or jammed peer does not starve the other's server.
static JAM: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_bad_puts_neither_stops_stepping_nor_floods_events() {
    let _jam = JAM.lock().await;
    let (server, _c, watcher) = server_process("flood", vec![differential("d")]).await;
    // Read events all along: an unread subscription would hold up this session.
    let mut events = watcher.events().await.unwrap();
    let errors = tokio::spawn(async move {
        let mut got = 0u64;
        while let Ok(Some(Ok(ev))) =
            tokio::time::timeout(Duration::from_secs(2), events.next()).await
        {
            if ev.kind == EventKind::Error {
                got += 1;
            }
        }
        got
    });
    let (s0, t0) = (stats(&watcher).await, Instant::now());
    let keys = [
        watcher.keys().robot("d", RobotTopic::Cmd),
        watcher.keys().robot("nobody", RobotTopic::Cmd),
        format!("{}/robot/not/a/cmd", watcher.keys().prefix()),
    ];
    let began = Instant::now();
    let endpoint = server.endpoint.clone();
    let out = tokio::task::spawn_blocking(move || {
        std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-test-flood"))
            .args([endpoint.as_str(), "3", "{not json"])
            .args(&keys)
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    let sent: u64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    // The window ends when the stats query is sent: the server answers it after that.
    let t1 = Instant::now();
    let s1 = stats(&watcher).await;
    // The clock kept its rate: sim time kept up with the wall clock through the flood
    // (a stalled loop drops the steps it missed; the old server managed 0.5 steps/s).
    let behind = lag(&s0, t0, &s1, t1);
    assert!(
        behind < LAG_ALLOWED,
        "sim time lost {:.0} % of wall time during a {sent}-put flood",
        100.0 * behind
    );
    // Refused puts are counted (in `errors` and `inbound`), logged once a second.
    let s = eventually("the flood counted", || async {
        let s = stats(&watcher).await;
        (s.inbound.commands_refused > 0).then_some(s)
    })
    .await
    .unwrap();
    assert_eq!(s.errors_total, s.inbound.commands_refused);
    let log = std::fs::metadata(&server.stderr).unwrap().len();
    assert!(log < 64 * 1024, "{log} bytes of log for {sent} bad puts");
    // Error events stay within their rate: at most 100 a second (+ one window).
    let got = errors.await.unwrap();
    let window = began.elapsed().as_secs_f64().ceil() + 1.0;
    assert!(got > 0, "some error events arrive");
    assert!(
        (got as f64) <= 100.0 * window,
        "{got} error events in {window} s"
    );
    if s.inbound.commands_refused > 100 * window as u64 {
        assert!(s.inbound.events_dropped > 0, "{s:?}");
    }
    server.terminate();
}

/// A Python peer of `endpoint` (its session `s`, `arg` as `sys.argv[2]`) running `body`,
/// returned once it has printed a line (then it stops itself); killed when dropped,
/// however the test ends: a stopped peer left behind would outlive it.
async fn stopping_peer(endpoint: &str, arg: &str, body: &str) -> KillOnDrop {
    let script = format!("{PEER_SESSION}{body}");
    let mut peer = KillOnDrop(
        std::process::Command::new(python())
            .args(["-c", &script, endpoint, arg])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let out = peer.0.stdout.take().unwrap();
    tokio::task::spawn_blocking(move || {
        use std::io::BufRead;
        let mut line = String::new();
        std::io::BufReader::new(out).read_line(&mut line).unwrap();
    })
    .await
    .unwrap();
    peer
}

/// The start of a [`stopping_peer`]'s script: a peer session `s` of `sys.argv[1]`,
/// listening nowhere, multicast scouting off.
const PEER_SESSION: &str = r#"import os, signal, sys, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", '["%s"]' % sys.argv[1])
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_that_stops_reading_neither_stalls_stepping_nor_shutdown() {
    let _jam = JAM.lock().await;
    // Big replies: 500 robots (120 kB) listed per `robots` query.
    let robots = (0..500).map(|i| differential(&format!("r{i}"))).collect();
    let (mut server, _c, watcher) = server_process("stall", robots).await;
    // A Python peer asks for the list 200 times with congestion control BLOCK, then
    // stops itself (SIGSTOP) without reading the replies.
    let body = r#"
for _ in range(200):
    s.get(sys.argv[2], handler=lambda r: None,
          congestion_control=zenoh.CongestionControl.BLOCK, timeout=60.0)
print("asked", flush=True)
os.kill(os.getpid(), signal.SIGSTOP)
"#;
    let peer = stopping_peer(
        &server.endpoint,
        &watcher.keys().query(Verb::Robots, "*"),
        body,
    )
    .await;
    // The measurement window: 4 s of wall time with the replies piling up against the
    // stopped peer, opened once the peer has asked (Python's start-up is not in it). The
    // clock is read from the frames the server publishes meanwhile: a stats *reply* can
    // wait in Zenoh behind the stopped peer's replies (seen: 4.8 s, and once over 20 s),
    // which says nothing about stepping. Frames go out with congestion control drop.
    frames_keep_flowing(&watcher).await;
    exits_promptly(&mut server);
    drop(peer);
}

/// Over 4 s of wall time, frames reach `watcher` over more than 2 s of it, and the sim
/// time they carry keeps up with the wall clock (within [`LAG_ALLOWED`]).
async fn frames_keep_flowing(watcher: &World) {
    let mut frames = watcher.frames().await.unwrap();
    let opened = Instant::now();
    let (mut first, mut last) = (None::<(Instant, f64)>, None::<(Instant, f64)>);
    while opened.elapsed() < Duration::from_secs(4) {
        if let Ok(Some(Ok(f))) = tokio::time::timeout(Duration::from_secs(1), frames.next()).await {
            let at = (Instant::now(), f.time);
            first.get_or_insert(at);
            last = Some(at);
        }
    }
    drop(frames);
    let ((w0, t0), (w1, t1)) = (first.expect("a frame"), last.expect("a frame"));
    let wall = (w1 - w0).as_secs_f64();
    assert!(wall > 2.0, "frames only over {wall:.2} s of the window");
    let behind = (wall - (t1 - t0)) / wall;
    eprintln!(
        "stopped peer: sim time lost {:.1} % of {wall:.2} s",
        100.0 * behind
    );
    assert!(
        behind < LAG_ALLOWED,
        "sim time lost {:.0} % of wall time with a stopped peer",
        100.0 * behind
    );
}

/// SIGINT with a stopped peer still connected: a prompt, clean exit.
fn exits_promptly(server: &mut ServerProcess) {
    let asked = Instant::now();
    server.signal("INT");
    let status = server
        .wait(Duration::from_secs(8))
        .expect("exits on SIGINT");
    assert!(status.success(), "{status:?}");
    let took = asked.elapsed();
    assert!(took < Duration::from_secs(6), "SIGINT took {took:?}");
}

/// A peer that subscribes to every key of the world and stops reading: a spawn's roster
/// change (congestion control block, never dropped) waits for it, and frames do not
/// wait behind that change.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_subscriber_holds_no_frames_behind_a_roster_change() {
    let _jam = JAM.lock().await;
    let robots = (0..500).map(|i| differential(&format!("r{i}"))).collect();
    let (mut server, _c, watcher) = server_process("stopsub", robots).await;
    let body = r#"
import time
got = []
sub = s.declare_subscriber(sys.argv[2], lambda sample: got.append(1))
while not got:
    time.sleep(0.05)
print("subscribed", flush=True)
os.kill(os.getpid(), signal.SIGSTOP)
"#;
    let everything = format!("{}/**", watcher.keys().prefix());
    let peer = stopping_peer(&server.endpoint, &everything, body).await;
    // Until the stopped peer's link is full: the states and frames of 500 robots at
    // 20 Hz fill its socket buffers within a second or two.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let spawner = watcher.clone().with_timeout(WAIT);
    let spawn = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(500)).await;
        spawner.spawn(&[differential("late")]).await
    });
    frames_keep_flowing(&watcher).await;
    // The change went out once Zenoh gave up on the stopped peer's link.
    let spawned = tokio::time::timeout(WAIT, spawn).await.unwrap().unwrap();
    assert_eq!(spawned.unwrap(), ["late"]);
    exits_promptly(&mut server);
    drop(peer);
}

/// A lockstep server with one differential robot `d`, kept busy by a long lockstep
/// request from a second client while the test's puts arrive: each put replaces the one
/// before it in the pending table until the server is free to apply them.
struct Busy {
    server: TestServer,
    _clients: (Client, Client),
    world: World,
    long: tokio::task::JoinHandle<(World, Result<Vec<Frame>, fleetsim_client::ClientError>)>,
}

impl Busy {
    async fn start(name: &str) -> Busy {
        let mut cfg = config(name, ClockMode::Lockstep);
        cfg.robots = vec![differential("d")];
        let server = TestServer::start(cfg).await.unwrap();
        let (c, world) = server.connect().await.unwrap();
        let (c2, stepper) = server.connect().await.unwrap();
        let long = tokio::spawn(async move {
            let r = stepper.step(1_000_000, BTreeMap::new()).await;
            (stepper, r)
        });
        Busy {
            server,
            _clients: (c, c2),
            world,
            long,
        }
    }

    /// Wait for the long request to end (the puts are then applied or refused).
    async fn free(&mut self) {
        let (_stepper, r) = (&mut self.long).await.unwrap();
        r.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn puts_while_the_server_is_busy_are_latest_per_robot_and_counted() {
    let mut busy = Busy::start("busy").await;
    let world = busy.world.clone();
    let robot = world.robot("d").unwrap();
    let n = 5_000u64;
    for i in 0..n {
        let v = (i % 100) as f64 / 1000.0;
        robot.wheels(v, v).await.unwrap();
    }
    let last = ((n - 1) % 100) as f64 / 1000.0;
    busy.free().await;
    let s = eventually("every put accounted for", || async {
        let s = stats(&world).await;
        (s.commands + s.inbound.commands_superseded + s.inbound.commands_dropped == n).then_some(s)
    })
    .await
    .unwrap();
    assert_eq!(s.inbound.commands_received, n);
    assert_eq!(s.inbound.commands_dropped, 0);
    // Latest wins: the robot holds the last command sent.
    let frames = world.step(1, BTreeMap::new()).await.unwrap();
    let d = &frames[0].robots[0];
    assert!((d.twist.vx - last).abs() < 1e-12, "{d:?}");
    busy.server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_put_replaced_before_it_was_applied_is_still_refused_and_counted() {
    // The puts race the long request to the server: the first of them may arrive before
    // it and be applied one by one. A try in which none was replaced tested nothing, and
    // another one starts (on a fresh server).
    for attempt in 1..=5 {
        let mut busy = Busy::start(&format!("replaced{attempt}")).await;
        let world = busy.world.clone();
        let robot = world.robot("d").unwrap();
        // Wheel speeds past the robot's limit (out_of_range), then one good command.
        let bad = 300u64;
        for _ in 0..bad {
            robot.wheels(50.0, 0.0).await.unwrap();
        }
        robot.wheels(0.2, 0.2).await.unwrap();
        busy.free().await;
        let n = bad + 1;
        // Each put is applied (the good one), or refused (every bad one, replaced or not).
        let s = eventually("every bad put refused", || async {
            let s = stats(&world).await;
            let refused = s.errors.get(&ErrorCode::OutOfRange).copied().unwrap_or(0);
            (s.commands == 1 && refused == bad).then_some(s)
        })
        .await
        .unwrap();
        assert_eq!(s.inbound.commands_received, n);
        assert_eq!(s.inbound.commands_refused, bad);
        assert_eq!(s.errors_total, bad);
        // Replaced or not, a bad put never took effect: the robot holds the good one.
        let frames = world.step(1, BTreeMap::new()).await.unwrap();
        let d = &frames[0].robots[0];
        assert!((d.twist.vx - 0.2).abs() < 1e-12, "{d:?}");
        busy.server.stop().await.unwrap();
        if s.inbound.commands_superseded > 0 {
            return;
        }
    }
    panic!("in 5 tries no put was replaced: the test did not test replacement");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn echoed_input_is_cut_short() {
    let mut cfg = config("echo", ClockMode::Lockstep);
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let mut events = world.events().await.unwrap();
    // A 1 MB id.
    let long_id = "x".repeat(1 << 20);
    let spec = format!(
        r#"{{"id":"{long_id}","drive":{{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05}}}}"#
    );
    let spawn = world.keys().query(Verb::Spawn, "*");
    let replies = raw_get(&world, &spawn, spec.as_bytes()).await;
    let bytes = replies[0].as_ref().unwrap_err();
    assert!(bytes.len() < 1024, "a {} byte error reply", bytes.len());
    assert_eq!(error_of(bytes).code, ErrorCode::InvalidId);
    // A 1 MB unknown field name in a command.
    let field = "f".repeat(1 << 20);
    let cmd = format!(r#"{{"type":"stop","{field}":1}}"#);
    let control = world.keys().query(Verb::Control, "*");
    let step = format!(r#"{{"op":"step","commands":{{"d":{cmd}}}}}"#);
    let replies = raw_get(&world, &control, step.as_bytes()).await;
    let bytes = replies[0].as_ref().unwrap_err();
    assert!(bytes.len() < 1024, "a {} byte error reply", bytes.len());
    // 10,000 unknown ids in one step.
    let many: BTreeMap<String, Command> = (0..10_000)
        .map(|i| (format!("nobody{i}"), Command::Stop {}))
        .collect();
    let err = world.step(1, many).await.unwrap_err();
    let msg = err.to_string();
    assert!(msg.len() < 400 && msg.contains("9995 more"), "{msg}");
    // A put too large for a command, with a long id in its key.
    let key = world.keys().robot(&"k".repeat(10_000), RobotTopic::Cmd);
    world
        .session()
        .put(&key, vec![b' '; 1 << 20])
        .await
        .unwrap();
    let ev = events
        .next_where(WAIT, |e| e.kind == EventKind::Error)
        .await
        .expect("an error event");
    let size = codec::encode(&ev).len();
    assert!(size < 1024, "a {size} byte event: {ev:?}");
    // Its key is cut once, and says how many of its bytes it left out.
    let shown = ev.key.as_deref().expect("the event names the key");
    let (head, note) = shown.split_once('…').expect("the key is cut");
    assert!(key.starts_with(head), "{shown}");
    assert_eq!(
        note,
        format!(" ({} more bytes)", key.len() - head.len()),
        "{shown}"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_large_spawn_is_answered_while_the_world_keeps_stepping() {
    // The default config: per-robot states published at every tick.
    let server = TestServer::start(config("big", ClockMode::Realtime))
        .await
        .unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let world = world.with_timeout(WAIT * 3);
    let n = 5_000;
    let specs: Vec<RobotSpec> = (0..n)
        .map(|i| {
            let mut s = differential(&format!("r{i}"));
            s.pose.x = (i % 100) as f64;
            s.pose.y = (i / 100) as f64;
            s
        })
        .collect();
    let s0 = stats(&world).await.clock.step;
    let spawned = world.spawn(&specs).await.unwrap();
    assert_eq!(spawned.len(), n);
    let after = stats(&world).await;
    assert_eq!(after.robots, n);
    assert!(after.clock.step > s0, "the world stepped during the spawn");
    steps_go_on(&world, 50).await;
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cross_server_despawns_are_all_or_nothing() {
    let mut ca = config("pair", ClockMode::Realtime);
    ca.world.server = "a".into();
    let a = TestServer::start(ca).await.unwrap();
    let mut cb = config("pair", ClockMode::Realtime);
    cb.world.server = "b".into();
    cb.zenoh.connect = vec![a.endpoint.clone()];
    let b = TestServer::start(cb).await.unwrap();
    let (_c, world) = a.connect().await.unwrap();
    world.wait_for_servers(2, WAIT).await.unwrap();
    let on = |id: &str, server: &str| {
        let mut s = differential(id);
        s.server = Some(server.into());
        s
    };
    // Both servers must know each other before the first request.
    eventually("both servers answer", || async {
        (world.stats().await.ok()?.len() == 2).then_some(())
    })
    .await
    .unwrap();
    for i in 0..200 {
        let (x, y) = (format!("x{i}"), format!("y{i}"));
        let mut got = world.spawn(&[on(&x, "a"), on(&y, "b")]).await.unwrap();
        got.sort();
        assert_eq!(got, vec![x.clone(), y.clone()], "round {i}");
        if i % 10 == 0 {
            // One unknown id: nothing is removed, anywhere.
            let e = world.despawn(&[&x, &y, "nobody"]).await.unwrap_err();
            assert_eq!(e.code(), Some(ErrorCode::UnknownRobot), "round {i}: {e}");
            let left = world.robots("").await.unwrap();
            assert_eq!(left.len(), 2, "round {i}: {left:?}");
        }
        let mut gone = world.despawn(&[&x, &y]).await.unwrap();
        gone.sort();
        assert_eq!(gone, vec![x.clone(), y.clone()], "round {i}");
    }
    let left = world.robots("").await.unwrap();
    assert!(left.is_empty(), "{left:?}");
    b.stop().await.unwrap();
    a.stop().await.unwrap();
}

/// A `robots` selector may list any number of plain ids (looked up) but only a few
/// patterns with `*` (each matched against every robot): one of 20,000 patterns held an
/// earlier server's task for 15 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robots_selector_of_many_patterns_is_bounded() {
    let server = TestServer::start(config("sel", ClockMode::Lockstep))
        .await
        .unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let specs: Vec<RobotSpec> = (0..20)
        .map(|i| {
            let mut s = differential(&format!("r{i}"));
            s.pose.x = i as f64;
            s
        })
        .collect();
    world.spawn(&specs).await.unwrap();
    let key = world.keys().query(Verb::Robots, "*");
    let wild: Vec<String> = (0..=fleetsim_proto::limits::ID_WILDCARDS)
        .map(|i| format!("*q{i}*"))
        .collect();
    let replies = raw_get(&world, &format!("{key}?id={}", wild.join(",")), b"").await;
    assert_eq!(replies.len(), 1, "{replies:?}");
    let e = error_of(replies[0].as_ref().unwrap_err());
    assert_eq!(e.code, ErrorCode::TooLarge, "{e:?}");
    assert!(e.message.contains("at most"), "{e:?}");
    // Many plain ids and two patterns: the robots they name.
    let mut ids: Vec<String> = (0..5_000).map(|i| format!("x{i}")).collect();
    ids.extend(["r1".to_string(), "r1*".to_string(), "*9".to_string()]);
    let replies = raw_get(&world, &format!("{key}?id={}", ids.join(",")), b"").await;
    assert_eq!(replies.len(), 1);
    let reply: fleetsim_proto::control::RobotsReply =
        codec::decode(replies[0].as_ref().unwrap()).unwrap();
    let mut got: Vec<&str> = reply.robots.iter().map(|r| r.spec.id.as_str()).collect();
    got.sort_unstable();
    assert_eq!(
        got,
        ["r1", "r10", "r11", "r12", "r13", "r14", "r15", "r16", "r17", "r18", "r19", "r9"]
    );
    // An invalid pattern is an error, not an empty list.
    let replies = raw_get(&world, &format!("{key}?id=a$b"), b"").await;
    assert_eq!(
        error_of(replies[0].as_ref().unwrap_err()).code,
        ErrorCode::InvalidId
    );
    server.stop().await.unwrap();
}
