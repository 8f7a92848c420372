//! End-to-end tests of the server over real Zenoh sessions on loopback.

#![allow(clippy::unwrap_used)]

use fleetsim_client::ClientError;
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, EventKind};
use fleetsim_proto::drive::DifferentialState;
use fleetsim_proto::keys::RobotTopic;
use fleetsim_proto::{Command, DriveState, ErrorCode, RobotState};
use fleetsim_tests::*;
use std::collections::BTreeMap;
use std::time::Duration;

fn cmds(list: &[(&str, Command)]) -> BTreeMap<String, Command> {
    list.iter().map(|(id, c)| (id.to_string(), *c)).collect()
}

fn find<'a>(states: &'a [RobotState], id: &str) -> &'a RobotState {
    states.iter().find(|s| s.id == id).unwrap()
}

/// The lecture's closed form (**) for a differential drive from the origin.
fn closed_form(vl: f64, vr: f64, d: f64, t: f64) -> (f64, f64, f64) {
    let r = d / 2.0 * (vr + vl) / (vr - vl);
    let th = t * (vr - vl) / d;
    (r * th.sin(), -r * th.cos() + r, th)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spawn_command_and_state_follow_the_kinematics() {
    let server = TestServer::start(config("kin", ClockMode::Lockstep))
        .await
        .unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let spawned = world.spawn(&[differential("d1")]).await.unwrap();
    assert_eq!(spawned, vec!["d1".to_string()]);

    let mut states = world.states_of("d1").await.unwrap();
    let (vl, vr) = (0.2, 0.5);
    let frames = world
        .step(
            200,
            cmds(&[(
                "d1",
                Command::Wheels {
                    left: vl,
                    right: vr,
                },
            )]),
        )
        .await
        .unwrap();
    assert_eq!(frames.len(), 1);
    let s = find(&frames[0].robots, "d1");
    assert!(
        (s.time - 2.0).abs() < 1e-9,
        "200 steps at 100 Hz is 2 s, got {}",
        s.time
    );
    let (x, y, th) = closed_form(vl, vr, 0.4, s.time);
    assert!(
        (s.pose.x - x).abs() < 1e-9 && (s.pose.y - y).abs() < 1e-9,
        "{:?} vs ({x}, {y})",
        s.pose
    );
    assert!((s.pose.theta - th).abs() < 1e-9);
    assert!((s.twist.vx - 0.35).abs() < 1e-12 && (s.twist.omega - 0.75).abs() < 1e-12);
    match s.drive {
        DriveState::Differential(DifferentialState { wheel_speeds, .. }) => {
            assert_eq!(wheel_speeds, [vl, vr])
        }
        other => panic!("wrong drive state {other:?}"),
    }
    // The same state is published on robot/d1/state.
    let published = states
        .next_where(WAIT, |p| p.time == s.time)
        .await
        .expect("the step's state is published");
    assert_eq!(&published, s);
    // And listed by the robots queryable, with its spec.
    let info = world.robot("d1").unwrap().info().await.unwrap();
    assert_eq!(info.spec, differential("d1"));
    assert_eq!(&info.state, s);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_commands_move_robots_and_stats_count() {
    let mut cfg = config("rt", ClockMode::Realtime);
    cfg.world.publish_hz = 50.0;
    cfg.robots = mixed_specs("m-");
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let robot = world.robot("m-omni3").unwrap();
    let mut states = robot.states().await.unwrap();
    robot.twist(0.2, 0.1, 0.0).await.unwrap();
    let moving = states
        .next_where(WAIT, |s| s.twist.vx > 0.19 && s.pose.x > 5.0 + 0.01)
        .await
        .expect("the omni robot moves");
    assert!((moving.twist.vy - 0.1).abs() < 1e-9);
    let stats = world.stats().await.unwrap();
    assert_eq!(stats.len(), 1);
    assert!(stats[0].commands >= 1);
    assert!(stats[0].clock.step > 0 && stats[0].step_time_us_mean > 0.0);
    assert_eq!(stats[0].robots, 7);
    server.stop().await.unwrap();
}

/// A fleet big enough to split into several parallel chunks, with commands for all.
fn big_fleet_config(world: &str, threads: usize) -> fleetsim_server::Config {
    let mut c = config(world, ClockMode::Lockstep);
    c.world.threads = threads;
    c.world.publish_states = false;
    c.world.robot_liveliness = false;
    let mut specs = Vec::new();
    for (i, template) in mixed_specs("").into_iter().enumerate() {
        for k in 0..1500 {
            let mut s = template.clone();
            s.id = format!("r{i}-{k:04}");
            s.pose.x = k as f64 * 0.1;
            s.pose.theta = k as f64 * 0.01;
            specs.push(s);
        }
    }
    c.robots = specs;
    c
}

fn commands_for(states: &[RobotState], step: u32) -> BTreeMap<String, Command> {
    states
        .iter()
        .map(|s| {
            let k = f64::from(step) * 0.1 + s.pose.x;
            (
                s.id.clone(),
                Command::twist(fleetsim_proto::Twist::new(
                    0.3 * k.sin(),
                    0.1 * k.cos(),
                    0.5 * (k * 0.7).sin(),
                )),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_with_commands_is_identical_across_thread_counts() {
    let one = TestServer::start(big_fleet_config("det1", 1))
        .await
        .unwrap();
    let two = TestServer::start(big_fleet_config("det2", 2))
        .await
        .unwrap();
    let (_c1, w1) = one.connect().await.unwrap();
    let (_c2, w2) = two.connect().await.unwrap();
    let mut s1 = w1.step_states(1, BTreeMap::new()).await.unwrap();
    let s2 = w2.step_states(1, BTreeMap::new()).await.unwrap();
    assert_eq!(codec::encode(&s1), codec::encode(&s2));
    assert_eq!(s1.len(), 7 * 1500);
    for step in 0..5 {
        let c = commands_for(&s1, step);
        s1 = w1.step_states(10, c.clone()).await.unwrap();
        let s2 = w2.step_states(10, c).await.unwrap();
        // Bit-identical: compare the encodings, not with a tolerance.
        assert_eq!(
            codec::encode(&s1),
            codec::encode(&s2),
            "diverged at round {step}"
        );
    }
    assert!(s1.iter().any(|s| s.pose.x != 0.0 && s.twist.omega != 0.0));
    one.stop().await.unwrap();
    two.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_runs_are_reproducible_after_reset() {
    let mut cfg = config("repro", ClockMode::Lockstep);
    cfg.robots = mixed_specs("");
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let run = || async {
        let mut last = Vec::new();
        for step in 0..20u32 {
            let k = f64::from(step);
            let c = cmds(&[
                (
                    "ackermann",
                    Command::Ackermann {
                        v: 1.0,
                        steer: 0.5 * (k * 0.3).sin(),
                    },
                ),
                (
                    "diff_dynamics",
                    Command::Torques {
                        left: 0.2,
                        right: 0.3,
                    },
                ),
                ("tricycle", Command::Tricycle { v: 0.5, steer: 0.3 }),
            ]);
            last = world.step_states(5, c).await.unwrap();
        }
        last
    };
    let a = run().await;
    world.reset().await.unwrap();
    let b = run().await;
    assert_eq!(codec::encode(&a), codec::encode(&b));
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchdog_stops_a_robot_whose_commands_stop() {
    // Realtime: the command timeout runs on the wall clock.
    let mut cfg = config("dog", ClockMode::Realtime);
    cfg.world.command_timeout = 0.3;
    cfg.world.publish_hz = 50.0;
    let mut keeper = differential("keeper");
    keeper.command_timeout = Some(0.0); // per-robot: never times out
    keeper.pose.y = 1.0;
    cfg.robots = vec![differential("d"), keeper];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let mut events = world.events().await.unwrap();
    let mut frames = world.frames().await.unwrap();
    world.robot("d").unwrap().wheels(0.3, 0.3).await.unwrap();
    world
        .robot("keeper")
        .unwrap()
        .wheels(0.2, 0.2)
        .await
        .unwrap();
    let speed = |f: &fleetsim_proto::Frame, id: &str| find(&f.robots, id).twist.vx;
    frames
        .next_where(WAIT, |f| speed(f, "d") > 0.0 && speed(f, "keeper") > 0.0)
        .await
        .expect("both move");
    let ev = events
        .next_where(WAIT, |e| e.kind == EventKind::Stopped)
        .await
        .expect("a stopped event");
    assert_eq!(ev.robot.as_deref(), Some("d"));
    assert_eq!(ev.message, "command timeout");
    let after = frames
        .next_where(WAIT, |f| speed(f, "d") == 0.0)
        .await
        .expect("d stops");
    assert!(find(&after.robots, "d").pose.x > 0.0);
    assert_eq!(
        speed(&after, "keeper"),
        0.2,
        "a timeout of 0 disables the watchdog"
    );
    server.stop().await.unwrap();

    // Lockstep: nothing moves unless a client steps, so commands hold until replaced.
    let mut cfg = config("dog-ls", ClockMode::Lockstep);
    cfg.world.command_timeout = 0.3;
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    world
        .step(
            1,
            cmds(&[(
                "d",
                Command::Wheels {
                    left: 0.4,
                    right: 0.4,
                },
            )]),
        )
        .await
        .unwrap();
    let states = world.step_states(99, BTreeMap::new()).await.unwrap();
    assert!((find(&states, "d").pose.x - 0.4).abs() < 1e-12);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controller_liveliness_loss_stops_the_robot() {
    let mut cfg = config("ctl", ClockMode::Realtime);
    cfg.world.command_timeout = 0.0; // only the liveliness token can stop it
    cfg.world.publish_hz = 50.0;
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_observer, world) = server.connect().await.unwrap();
    let mut states = world.robot("d").unwrap().states().await.unwrap();
    let mut events = world.events().await.unwrap();

    let (driver, dworld) = server.connect().await.unwrap();
    let ctl = dworld.robot("d").unwrap().control().await.unwrap();
    ctl.wheels(0.5, 0.5).await.unwrap();
    states
        .next_where(WAIT, |s| s.twist.vx == 0.5)
        .await
        .expect("moves");
    // The controlling client goes away without a word.
    drop(ctl);
    driver.close().await.unwrap();
    states
        .next_where(WAIT, |s| s.twist.vx == 0.0)
        .await
        .expect("stops");
    let ev = events
        .next_where(WAIT, |e| e.kind == EventKind::Stopped)
        .await
        .expect("a stopped event");
    assert!(ev.message.contains("controller"), "{}", ev.message);
    server.stop().await.unwrap();
}

/// The safety interlock: while a session holds a robot's controller token, the
/// commands of other sessions are refused with `not_controller` and counted; the
/// controller's pass; released, the robot takes anyone's commands again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controlled_robot_refuses_other_sessions_commands() {
    let mut cfg = config("lock", ClockMode::Realtime);
    cfg.world.command_timeout = 0.0;
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_observer, world) = server.connect().await.unwrap();
    let mut states = world.robot("d").unwrap().states().await.unwrap();
    let mut events = world.events().await.unwrap();
    let (_a, a) = server.connect().await.unwrap();
    let (_b, b) = server.connect().await.unwrap();
    let other = b.robot("d").unwrap();

    let ctl = a.robot("d").unwrap().control().await.unwrap();
    // Once the server has seen the token, the other session's commands bounce.
    let deadline = tokio::time::Instant::now() + WAIT;
    let refused = loop {
        other.wheels(0.1, 0.1).await.unwrap();
        let e = events
            .next_where(Duration::from_millis(200), |e| {
                e.code == Some(ErrorCode::NotController)
            })
            .await;
        match e {
            Some(e) => break e,
            None => assert!(
                tokio::time::Instant::now() < deadline,
                "no not_controller event"
            ),
        }
    };
    assert_eq!(refused.robot.as_deref(), Some("d"));
    assert!(
        refused.message.contains("controlled by another session"),
        "{}",
        refused.message
    );

    // The server says who holds it, and the other session's own `control` is refused
    // (peers need not see each other's tokens: the server does).
    let info = other.info().await.unwrap();
    assert_eq!(info.controllers, [a.tag()], "{info:?}");
    let e = other.control().await.expect_err("the robot is held");
    assert_eq!(e.code(), Some(ErrorCode::NotController), "{e}");
    assert!(e.to_string().contains(&a.tag()), "{e}");
    // So is the CLI's drive, before it sends anything.
    let err = fleetsim_client::cli::run(
        <fleetsim_client::cli::Args as clap::Parser>::try_parse_from([
            "fleetsim",
            "--world",
            "lock",
            "-e",
            &server.endpoint,
            "drive",
            "d",
            "--twist",
            "-0.3",
            "0",
            "0",
            "--duration",
            "1",
        ])
        .unwrap(),
        &mut Vec::new(),
    )
    .await
    .expect_err("the CLI may not drive a held robot");
    assert!(
        format!("{err:#}").contains("controlled by another session"),
        "{err:#}"
    );

    ctl.wheels(0.5, 0.5).await.unwrap();
    states
        .next_where(WAIT, |s| s.twist.vx == 0.5)
        .await
        .expect("the controller drives");
    other.stop().await.unwrap();
    events
        .next_where(WAIT, |e| e.code == Some(ErrorCode::NotController))
        .await
        .expect("the other session's stop is refused");
    let s = states.next_where(WAIT, |_| true).await.expect("a state");
    assert_eq!(s.twist.vx, 0.5, "the other session stopped the robot");
    // A put without the tag, even from the controller's own session, names nobody.
    a.session()
        .put(a.keys().robot("d", RobotTopic::Cmd), r#"{"type":"stop"}"#)
        .await
        .unwrap();
    events
        .next_where(WAIT, |e| e.code == Some(ErrorCode::NotController))
        .await
        .expect("an untagged put is refused");
    // In a batch, the refused command is the robot's: its event names its own key.
    let batch = fleetsim_proto::batch::encode(&[("d".to_string(), Command::Stop {})]);
    b.session().put(b.keys().cmd_batch(), batch).await.unwrap();
    let refused = events
        .next_where(WAIT, |e| e.code == Some(ErrorCode::NotController))
        .await
        .expect("the other session's batch is refused");
    assert_eq!(
        refused.key.as_deref(),
        Some(b.keys().robot("d", RobotTopic::Cmd).as_str())
    );
    let stats = world.stats().await.unwrap();
    assert!(stats[0]
        .errors
        .get(&ErrorCode::NotController)
        .is_some_and(|n| *n >= 4));

    ctl.release().await.unwrap();
    states
        .next_where(WAIT, |s| s.twist.vx == 0.0)
        .await
        .expect("released: stopped");
    eventually("the other session to drive again", || {
        let (other, world) = (other.clone(), world.clone());
        async move {
            other.wheels(0.2, 0.2).await.ok()?;
            let s = world.robot("d").ok()?.state().await.ok()?;
            (s.twist.vx == 0.2).then_some(())
        }
    })
    .await
    .unwrap();
    server.stop().await.unwrap();
}

/// A stray `server/<id>` token (no roster behind it) with the smallest id neither
/// swallows unassigned spawns nor passes for a server; clients ignore replies from
/// a queryable whose server has no token.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stray_server_token_or_a_fake_reply_deceives_nobody() {
    let server = TestServer::start(config("stray", ClockMode::Realtime))
        .await
        .unwrap();
    let (stray, world) = server.connect().await.unwrap();
    let keys = world.keys().clone();
    let _token = stray
        .session()
        .liveliness()
        .declare_token(keys.server("0-stray"))
        .await
        .unwrap();
    eventually("the client to see the stray token", || {
        let world = world.clone();
        async move {
            world
                .servers()
                .await
                .ok()?
                .contains(&"0-stray".to_string())
                .then_some(())
        }
    })
    .await
    .unwrap();
    let ids = world.spawn(&[differential("s1")]).await.unwrap();
    assert_eq!(ids, ["s1"], "the spawn was lost to a stray token");
    let stats = world.stats().await.unwrap();
    assert_eq!(stats.len(), 1);

    // A queryable posing as server "fake" (no token) answers `robots`: ignored.
    let fake = fleetsim_proto::control::RobotsReply {
        server: "fake".into(),
        robots: Vec::new(),
    };
    let body = codec::encode(&fake);
    let _q = stray
        .session()
        .declare_queryable(keys.query(fleetsim_proto::keys::Verb::Robots, "fake"))
        .callback(move |q| {
            let key = q.key_expr().clone();
            let _ = zenoh::Wait::wait(q.reply(key, body.clone()));
        })
        .await
        .unwrap();
    let infos = world.robots("").await.unwrap();
    assert_eq!(infos.len(), 1, "{infos:?}");
    assert_eq!(infos[0].spec.id, "s1");

    // A roster change from "ghost", which has no token, claiming robot "blocked": it
    // reaches the server before the spawn (one session, one link) and is ignored.
    let delta = fleetsim_proto::control::RosterDelta {
        server: "ghost".into(),
        epoch: "0123456789abcdef".into(),
        version: 1,
        added: vec!["blocked".into()],
        removed: Vec::new(),
        cause: None,
    };
    stray
        .session()
        .put(
            keys.query(fleetsim_proto::keys::Verb::Roster, "ghost"),
            codec::encode(&delta),
        )
        .await
        .unwrap();
    let ids = world.spawn(&[differential("blocked")]).await.unwrap();
    assert_eq!(ids, ["blocked"], "a tokenless roster blocked the id");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_an_error_and_the_server_keeps_serving() {
    let mut cfg = config("bad", ClockMode::Lockstep);
    cfg.robots = mixed_specs("");
    let server = TestServer::start(cfg).await.unwrap();
    let (client, world) = server.connect().await.unwrap();
    let session = client.session();
    let mut events = world.events().await.unwrap();

    // Bad puts: each reported on the events key with its code.
    let puts: &[(&str, &str, ErrorCode)] = &[
        ("differential", "{not json", ErrorCode::Malformed),
        (
            "differential",
            r#"{"type":"wheels","left":1}"#,
            ErrorCode::Schema,
        ),
        (
            "differential",
            r#"{"type":"wheels","left":0.1,"right":0.1,"boost":1}"#,
            ErrorCode::UnknownField,
        ),
        (
            "differential",
            r#"{"type":"wheels","left":NaN,"right":0.1}"#,
            ErrorCode::NonFinite,
        ),
        (
            "differential",
            r#"{"type":"twist","vx":1e400}"#,
            ErrorCode::NonFinite,
        ),
        (
            "differential",
            r#"{"type":"wheels","left":50,"right":0.1}"#,
            ErrorCode::OutOfRange,
        ),
        (
            "differential",
            r#"{"type":"ackermann","v":1,"steer":0.1}"#,
            ErrorCode::WrongDrive,
        ),
        (
            "ackermann",
            r#"{"type":"ackermann","v":1,"steer":1.2}"#,
            ErrorCode::OutOfRange,
        ),
        ("ghost", r#"{"type":"stop"}"#, ErrorCode::UnknownRobot),
    ];
    for (id, payload, code) in puts {
        let key = world.keys().robot(id, RobotTopic::Cmd);
        session
            .put(&key, payload.as_bytes().to_vec())
            .await
            .unwrap();
        let ev = events
            .next_where(WAIT, |e| e.kind == EventKind::Error)
            .await
            .unwrap_or_else(|| panic!("no error event for {payload}"));
        assert_eq!(ev.code, Some(*code), "{payload}: {}", ev.message);
        assert_eq!(ev.robot.as_deref(), Some(*id));
        assert_eq!(ev.key.as_deref(), Some(key.as_str()));
    }

    // Bad queries: each answered with an error reply and its code.
    let spawn_err = |specs: &'static str| {
        let world = world.clone();
        async move {
            let key = world.keys().query(fleetsim_proto::keys::Verb::Spawn, "*");
            raw_query_error(&world, &key, specs).await
        }
    };
    assert_eq!(spawn_err("[{]").await, ErrorCode::Malformed);
    assert_eq!(
        spawn_err(r#"{"id":"x","drive":{"type":"differential","wheel_separation":-1,"wheel_radius":0.05}}"#).await,
        ErrorCode::OutOfRange
    );
    assert_eq!(
        spawn_err(r#"{"id":"x","drive":{"type":"hovercraft"}}"#).await,
        ErrorCode::Schema
    );
    assert_eq!(
        spawn_err(
            r#"{"id":"x y","drive":{"type":"omni3","wheel_radius":0.03,"base_radius":0.15}}"#
        )
        .await,
        ErrorCode::InvalidId
    );
    let dup = world
        .spawn(&[differential("differential")])
        .await
        .unwrap_err();
    assert_eq!(dup.code(), Some(ErrorCode::DuplicateId), "{dup}");
    let twice = world
        .spawn(&[differential("n1"), differential("n1")])
        .await
        .unwrap_err();
    assert_eq!(twice.code(), Some(ErrorCode::DuplicateId));
    assert!(
        world.robots("id=n1").await.unwrap().is_empty(),
        "an atomic batch spawns none"
    );
    let gone = world.despawn(&["ghost"]).await.unwrap_err();
    assert_eq!(gone.code(), Some(ErrorCode::UnknownRobot));
    let step = world
        .step(1, cmds(&[("ghost", Command::Stop {})]))
        .await
        .unwrap_err();
    assert_eq!(step.code(), Some(ErrorCode::UnknownRobot));
    let step = world
        .step(
            1,
            cmds(&[(
                "differential",
                Command::Torques {
                    left: 0.1,
                    right: 0.1,
                },
            )]),
        )
        .await
        .unwrap_err();
    assert_eq!(step.code(), Some(ErrorCode::WrongDrive));
    let ctl_key = world.keys().query(fleetsim_proto::keys::Verb::Control, "*");
    assert_eq!(
        raw_query_error(&world, &ctl_key, r#"{"op":"step","steps":0}"#).await,
        ErrorCode::OutOfRange
    );
    assert_eq!(
        raw_query_error(&world, &ctl_key, r#"{"op":"warp"}"#).await,
        ErrorCode::Schema
    );
    assert_eq!(
        raw_query_error(&world, &ctl_key, r#"{"op":"set_rate","step_hz":NaN}"#).await,
        ErrorCode::NonFinite
    );
    let rob_key = world.keys().query(fleetsim_proto::keys::Verb::Robots, "*");
    assert_eq!(
        raw_query_error(&world, &format!("{rob_key}?colour=red"), "").await,
        ErrorCode::UnknownField
    );
    world.set_mode(ClockMode::Realtime).await.unwrap();
    let wrong_mode = world.step(1, BTreeMap::new()).await.unwrap_err();
    assert_eq!(wrong_mode.code(), Some(ErrorCode::WrongMode));
    world.set_mode(ClockMode::Lockstep).await.unwrap();

    // Every robot is still there and the server still steps them.
    let states = world
        .step_states(
            10,
            cmds(&[(
                "omni3",
                Command::Omni3 {
                    wheels: [0.1, 0.2, 0.3],
                },
            )]),
        )
        .await
        .unwrap();
    assert_eq!(states.len(), 7);
    assert!(find(&states, "omni3").twist.omega > 0.0);
    let stats = &world.stats().await.unwrap()[0];
    assert!(stats.errors_total >= 20, "{:?}", stats.errors);
    assert!(stats.errors[&ErrorCode::NonFinite] >= 3);
    assert!(stats.errors[&ErrorCode::UnknownRobot] >= 3);
    server.stop().await.unwrap();
}

/// Send a raw query and return the error code of its (single) error reply.
async fn raw_query_error(
    world: &fleetsim_client::World,
    selector: &str,
    payload: &str,
) -> ErrorCode {
    let replies = world
        .session()
        .get(selector)
        .payload(payload.as_bytes().to_vec())
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let mut codes = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(s) => panic!(
                "{selector} {payload}: expected an error, got {:?}",
                s.payload().try_to_string()
            ),
            Err(e) => {
                let err: fleetsim_proto::ProtoError =
                    codec::decode(&e.payload().to_bytes()).unwrap();
                codes.push(err.code);
            }
        }
    }
    assert_eq!(
        codes.len(),
        1,
        "{selector} {payload}: one error reply, got {codes:?}"
    );
    codes[0]
}

/// A states subscription by id pattern: `*` inside an id (`car-*`) matches as the
/// `robots` selector's globs do (Zenoh needs `$*` there; the client turns one into the
/// other).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn states_of_an_id_pattern_match_like_the_globs() {
    let mut cfg = config("pattern", ClockMode::Realtime);
    cfg.world.command_timeout = 0.0;
    cfg.robots = ["car-1", "car-2", "d"]
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let mut s = differential(id);
            s.pose.x = i as f64;
            s
        })
        .collect();
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let mut cars = world.states_of("car-*").await.unwrap();
    let mut seen = std::collections::BTreeSet::new();
    // Both cars, then some more states: none of "d".
    for k in 0..40 {
        let s = cars
            .next_where(WAIT, |_| true)
            .await
            .expect("car states arrive");
        assert!(s.id.starts_with("car-"), "{}", s.id);
        seen.insert(s.id);
        if k >= 20 && seen.len() == 2 {
            break;
        }
    }
    assert_eq!(seen.len(), 2, "{seen:?}");
    server.stop().await.unwrap();
}

/// A shutdown asked for during a long lockstep step ends it between two of its chunks:
/// the server stops at once (it waited for the whole step), and the step is answered
/// with `internal`, saying how many steps it took.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_shutdown_cuts_a_long_lockstep_step_short() {
    let mut cfg = config("cut", ClockMode::Lockstep);
    cfg.robots = (0..1000)
        .map(|i| {
            let mut d = differential(&format!("d{i}"));
            d.pose.x = f64::from(i);
            d
        })
        .collect();
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let long = world.clone();
    // A million steps of 1,000 robots: minutes of work.
    let step = tokio::spawn(async move { long.step(1_000_000, BTreeMap::new()).await });
    // Under way once the server task answers nothing else.
    let quick = world.clone().with_timeout(Duration::from_millis(300));
    let deadline = tokio::time::Instant::now() + WAIT;
    while quick.stats().await.is_ok() {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the step never began"
        );
    }
    server.stop().await.expect("stopped within WAIT, mid-step");
    match step.await.unwrap() {
        Err(fleetsim_client::ClientError::Server(e)) => {
            assert_eq!(e.code, ErrorCode::Internal, "{e}");
            assert!(e.message.contains("shutting down"), "{e}");
        }
        other => panic!("the cut step: {:?}", other.map(|f| f.len())),
    }
}

/// In realtime at a step rate near the timer's resolution the loop is always a little
/// behind its schedule; it still publishes (it skipped every tick while catching up).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_at_a_high_step_rate_still_publishes() {
    let mut cfg = config("faststeps", ClockMode::Realtime);
    cfg.world.step_hz = 20_000.0;
    cfg.world.publish_hz = 20.0;
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    world.spawn(&[differential("d1")]).await.unwrap();
    let mut frames = world.frames().await.unwrap();
    let mut got = Vec::new();
    while got.len() < 5 {
        let f = tokio::time::timeout(WAIT, frames.next())
            .await
            .expect("frames keep coming")
            .unwrap()
            .unwrap();
        got.push(f.step);
    }
    assert!(got.windows(2).all(|w| w[0] < w[1]), "{got:?}");
    server.stop().await.unwrap();
}

/// A frame reader that fell behind (a viewer) catches up: `next_latest` returns the
/// newest waiting frame and drops the others undecoded, counting them; a reader that
/// keeps up drops nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_reader_that_fell_behind_catches_up_on_the_newest() {
    let server = TestServer::start(config("behind", ClockMode::Lockstep))
        .await
        .unwrap();
    let (_c, world) = server.connect().await.unwrap();
    world.spawn(&[differential("d1")]).await.unwrap();
    let mut frames = world.frames().await.unwrap();
    // Until the subscription reaches the server: a step's frame arrives.
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        world.step(1, BTreeMap::new()).await.unwrap();
        let next = tokio::time::timeout(Duration::from_millis(200), frames.next()).await;
        if next.is_ok() {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "no frame arrived");
    }
    while frames.queued() > 0 {
        frames.next().await.unwrap().unwrap();
    }
    // 30 steps, each publishing a frame, none read.
    let mut last = 0;
    for _ in 0..30 {
        last = world.step(1, BTreeMap::new()).await.unwrap()[0].step;
    }
    let deadline = tokio::time::Instant::now() + WAIT;
    while frames.queued() < 30 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} frames waiting",
            frames.queued()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(frames.queued(), 30, "one frame a step");
    let newest = frames.next_latest(16).await.unwrap().unwrap();
    assert_eq!(newest.step, last, "the newest waiting frame");
    assert_eq!(frames.skipped(), 29, "the others dropped and counted");
    assert_eq!(frames.queued(), 0);
    // Keeping up (fewer waiting than 16): every frame, none dropped.
    for _ in 0..3 {
        world.step(1, BTreeMap::new()).await.unwrap();
    }
    for k in 1..=3 {
        let f = tokio::time::timeout(WAIT, frames.next_latest(16))
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        assert_eq!(f.step, last + k);
    }
    assert_eq!(frames.skipped(), 29);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_publishes_a_last_frame_and_undeclares_liveliness() {
    let mut cfg = config("bye", ClockMode::Lockstep);
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    assert_eq!(world.servers().await.unwrap(), vec!["s0".to_string()]);
    let mut frames = world.frames().await.unwrap();
    // Step until the subscription is known to reach the server ...
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        world.step(1, BTreeMap::new()).await.unwrap();
        if frames
            .next_where(Duration::from_millis(200), |_| true)
            .await
            .is_some()
        {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "no frame ever arrived"
        );
    }
    let steps = world.stats().await.unwrap()[0].clock.step;
    // ... then the shutdown's last frame arrives too.
    server.stop().await.unwrap();
    let last = frames
        .next_where(WAIT, |f| f.step == steps)
        .await
        .expect("a last frame");
    assert_eq!(last.robots.len(), 1);
    eventually("the server's liveliness token to go", || async {
        world.servers().await.ok().filter(|s| s.is_empty())
    })
    .await
    .unwrap();
    let err = world.stats().await.unwrap_err();
    assert!(matches!(err, ClientError::NoReply { .. }), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_frames_carry_the_same_states_as_the_json_reply() {
    let mut cfg = config("bin", ClockMode::Lockstep);
    cfg.world.frame_encoding = fleetsim_proto::codec::FrameEncoding::Binary;
    cfg.robots = mixed_specs("b-");
    let server = TestServer::start(cfg).await.unwrap();
    let (c, world) = server.connect().await.unwrap();
    let mut frames = world.frames().await.unwrap();
    // The raw sample is marked binary.
    let raw = c
        .session()
        .declare_subscriber(world.keys().frame("*"))
        .await
        .unwrap();
    let all: BTreeMap<String, Command> = mixed_specs("b-")
        .iter()
        .map(|s| {
            (
                s.id.clone(),
                Command::twist(fleetsim_proto::Twist::new(0.2, 0.1, 0.3)),
            )
        })
        .collect();
    let reply = world.step(25, all).await.unwrap().remove(0);
    let published = frames
        .next_where(WAIT, |f| f.step == reply.step)
        .await
        .expect("the binary frame decodes");
    assert_eq!(published, reply);
    let sample = tokio::time::timeout(WAIT, raw.recv_async())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        sample.encoding().to_string(),
        fleetsim_proto::binary::FRAME_BINARY_ENCODING
    );
    assert!(fleetsim_proto::binary::decode_frame(&sample.payload().to_bytes()).is_ok());
    server.stop().await.unwrap();
}

/// A port held by someone else: [`fleetsim_server::start`] fails with an error the
/// harness recognises, and [`TestServer::start`] serves on another port instead.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_taken_port_is_a_bind_error_and_the_harness_moves_on() {
    // Find a port nobody holds and hold it (the listener stays bound to the end).
    let (taken, _holder) = (0..BIND_TRIES)
        .find_map(|_| {
            let p = port();
            std::net::TcpListener::bind(("127.0.0.1", p))
                .ok()
                .map(|l| (p, l))
        })
        .expect("a loopback port to hold");
    let mut cfg = config("taken", ClockMode::Lockstep);
    cfg.zenoh.listen = vec![endpoint(taken)];
    let err = fleetsim_server::start(cfg.clone()).await.unwrap_err();
    let text = format!("{err:#}");
    assert!(
        address_in_use(&text),
        "not recognised as a bind failure: {text}"
    );

    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg.clone()).await.unwrap();
    assert_ne!(server.endpoint, endpoint(taken));
    let (_c, world) = server.connect().await.unwrap();
    assert_eq!(world.robots("").await.unwrap().len(), 1);
    server.stop().await.unwrap();

    // A server process too: it exits on the bind failure, and is started again.
    let proc = ServerProcess::start(env!("CARGO_BIN_EXE_fleetsim-test-server"), &cfg, &[]);
    assert_ne!(proc.endpoint, endpoint(taken));
    assert_eq!(proc.listening, vec![proc.endpoint.clone()]);
    let client = fleetsim_client::Client::connect(client_settings(&proc.endpoint))
        .await
        .unwrap();
    let world = client.world("taken").unwrap();
    wait_answers(&world).await.unwrap();
    assert_eq!(proc.terminate().code(), Some(0));
}

/// [`port`] never hands out the same port twice in a row, and stays in its range.
#[test]
fn ports_are_distinct_and_in_range() {
    let ports: std::collections::BTreeSet<u16> = (0..1000).map(|_| port()).collect();
    assert_eq!(ports.len(), 1000);
    assert!(
        ports.iter().all(|p| (20_000..60_000).contains(p)),
        "{ports:?}"
    );
}

/// A server whose standard error's reader has gone (`server 2>&1 | head -1`) still stops
/// on SIGTERM and on SIGINT: a log line it cannot write is dropped, not a panic in the
/// task that logged it (the shutdown watcher logs the signal).
#[test]
fn a_server_with_its_stderr_closed_still_stops_on_a_signal() {
    for signal in ["TERM", "INT"] {
        let cfg = config(
            &format!("closed-{}", signal.to_lowercase()),
            ClockMode::Realtime,
        );
        let dir = std::env::temp_dir().join(format!("fleetsim-closed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{signal}.toml"));
        std::fs::write(&path, toml::to_string(&cfg).unwrap()).unwrap();
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-test-server"))
            .arg(&path)
            .env("RUST_LOG", "info")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let out = Lines::spawn(child.stdout.take().unwrap());
        drop(child.stderr.take());
        let mut child = KillOnDrop(child);
        assert!(
            out.wait_for(Duration::from_secs(30), |l| l
                .starts_with("fleetsim server"))
                .is_some(),
            "no banner"
        );
        send_signal(&child.0, signal);
        let status = wait_exit(&mut child.0, Duration::from_secs(20));
        let status =
            status.unwrap_or_else(|| panic!("SIG{signal} with stderr closed: still running"));
        assert!(status.success(), "SIG{signal}: {status}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
