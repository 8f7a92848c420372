//! Several server processes serving one world over ordinary Zenoh peers.

#![allow(clippy::unwrap_used)]

use fleetsim_client::{Client, World};
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, DespawnRequest};
use fleetsim_proto::keys::Verb;
use fleetsim_proto::ErrorCode;
use fleetsim_tests::*;

fn start(config: &fleetsim_server::Config, args: &[&str]) -> ServerProcess {
    ServerProcess::start(env!("CARGO_BIN_EXE_fleetsim-test-server"), config, args)
}

fn server_config(id: &str, listen: &str) -> fleetsim_server::Config {
    let mut c = config("scale", ClockMode::Realtime);
    c.world.server = id.into();
    c.world.command_timeout = 0.0;
    c.world.publish_hz = 20.0;
    c.zenoh.listen = vec![listen.into()];
    c.robots = mixed_specs(&format!("{id}-"));
    c
}

async fn ids(world: &World) -> Vec<String> {
    world
        .robots("")
        .await
        .map(|r| r.into_iter().map(|i| i.spec.id).collect())
        .unwrap_or_default()
}

/// A differential robot `id` at (x, 0, θ) with a disc footprint of radius 0.3 m.
fn round_robot(id: &str, x: f64, theta: f64) -> fleetsim_proto::RobotSpec {
    let mut r = differential(id);
    r.pose = fleetsim_proto::Pose::new(x, 0.0, theta);
    r.footprint = Some(fleetsim_proto::geometry::Footprint::Circle {
        radius: 0.3,
        offset: [0.0, 0.0],
    });
    r
}

/// Server `id` of world `world` hosting one [`round_robot`], `<id>-bot` at (x, 0, 0).
fn one_bot(world: &str, clock: ClockMode, id: &str, x: f64) -> fleetsim_server::Config {
    let mut c = config(world, clock);
    c.world.server = id.into();
    c.robots = vec![round_robot(&format!("{id}-bot"), x, 0.0)];
    c
}

/// Servers `a` and `b` (b connected to a) as processes, a client of world `world` on
/// a's endpoint, once both servers are up and `robots` lists the robots of both configs.
async fn two_servers(
    a: &fleetsim_server::Config,
    b: &fleetsim_server::Config,
    world: &str,
) -> (ServerProcess, ServerProcess, Client, World) {
    let pa = start(a, &[]);
    let pb = start(b, &["--connect", &pa.endpoint]);
    let client = Client::connect(client_settings(&pa.endpoint))
        .await
        .unwrap();
    let w = client.world(world).unwrap();
    w.wait_for_servers(2, WAIT).await.unwrap();
    let n = a.robots.len() + b.robots.len();
    eventually("both servers' robots listed", || async {
        (ids(&w).await.len() == n).then_some(())
    })
    .await
    .unwrap();
    (pa, pb, client, w)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_server_processes_serve_one_world() {
    // Each process binds a port of its own (retried on another if taken); b connects
    // to the endpoint a is known to listen on.
    let a = start(&server_config("a", &endpoint(port())), &[]);
    let b = start(
        &server_config("b", &endpoint(port())),
        &["--connect", &a.endpoint],
    );
    assert_ne!(a.endpoint, b.endpoint);

    let client = Client::connect(client_settings(&a.endpoint)).await.unwrap();
    let world = client.world("scale").unwrap();
    let servers = world.wait_for_servers(2, WAIT).await.unwrap();
    assert_eq!(servers, vec!["a".to_string(), "b".to_string()]);

    // `robots` replies come from every server.
    let all = eventually("robots of both servers", || async {
        let ids = ids(&world).await;
        (ids.len() == 14).then_some(ids)
    })
    .await
    .unwrap();
    assert!(all.iter().any(|i| i.starts_with("a-")) && all.iter().any(|i| i.starts_with("b-")));
    let stats = world.stats().await.unwrap();
    assert_eq!(stats.len(), 2);

    // Wildcard subscriptions see states from both servers.
    let mut states = world.states().await.unwrap();
    let mut seen = std::collections::BTreeSet::new();
    states
        .next_where(WAIT, |s| {
            seen.insert(s.id.chars().next().unwrap_or('?'));
            seen.len() == 2
        })
        .await
        .expect("states from a and from b");

    // A command reaches the robot on the other server.
    let b_robot = world.robot("b-omni3").unwrap();
    let mut b_states = b_robot.states().await.unwrap();
    b_robot.twist(0.0, 0.2, 0.0).await.unwrap();
    b_states
        .next_where(WAIT, |s| s.twist.vy > 0.19)
        .await
        .expect("b-omni3 moves");

    // Spawns go where they are told, or to the default server (the smallest id, "a").
    let mut on_b = differential("new-b");
    on_b.server = Some("b".into());
    assert_eq!(
        world.spawn(&[on_b]).await.unwrap(),
        vec!["new-b".to_string()]
    );
    assert_eq!(
        world.spawn(&[differential("new-a")]).await.unwrap(),
        vec!["new-a".to_string()]
    );
    let counts = |stats: Vec<fleetsim_proto::control::Stats>| {
        let mut c: Vec<(String, usize)> = stats.into_iter().map(|s| (s.server, s.robots)).collect();
        c.sort();
        c
    };
    assert_eq!(
        counts(world.stats().await.unwrap()),
        vec![("a".to_string(), 8), ("b".to_string(), 8)]
    );

    // Ids stay unique across the world.
    let dup = world.spawn(&[differential("b-omni3")]).await.unwrap_err();
    assert_eq!(dup.code(), Some(ErrorCode::DuplicateId), "{dup}");
    let mut elsewhere = differential("a-omni3");
    elsewhere.server = Some("b".into());
    let dup = world.spawn(&[elsewhere]).await.unwrap_err();
    assert_eq!(dup.code(), Some(ErrorCode::DuplicateId), "{dup}");
    let mut nowhere = differential("z");
    nowhere.server = Some("c".into());
    let err = world.spawn(&[nowhere]).await.unwrap_err();
    assert_eq!(err.code(), Some(ErrorCode::UnknownServer), "{err}");

    // Despawn finds the robot on whichever server owns it.
    assert_eq!(
        world.despawn(&["new-b"]).await.unwrap(),
        vec!["new-b".to_string()]
    );

    // SIGTERM: a clean exit, its liveliness gone, the other server keeps serving.
    assert_eq!(b.terminate().code(), Some(0));
    eventually("server b to leave", || async {
        world
            .servers()
            .await
            .ok()
            .filter(|s| s == &vec!["a".to_string()])
    })
    .await
    .unwrap();
    // b's robots left the world with b: naming one is an error at once.
    let gone = world.despawn(&["b-omni3"]).await.unwrap_err();
    assert_eq!(gone.code(), Some(ErrorCode::UnknownRobot), "{gone}");
    assert_eq!(ids(&world).await.len(), 8);
    assert_eq!(a.terminate().code(), Some(0));
}

/// Two server processes whose robots meet head on: each server takes the other's robot
/// from its frames (one publish period late) and stops its own at contact.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_of_two_servers_stop_at_each_other() {
    // Each saw the other up to one publish period (50 ms at 0.5 m/s: 25 mm) late.
    let gap = meet("meet", 20.0, 0.5).await;
    assert!(gap > -0.06 && gap < 0.06, "gap {gap}");
}

/// At a low publish rate a frame can carry each robot's image past the other (1 m a
/// period at 1 Hz and 1 m/s, against 0.6 m for the two footprints): each server takes
/// the other's robot's move from frame to frame as its motion, so they meet on the way
/// instead of passing through each other (`meet` checks that neither passed the other).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_of_two_servers_meet_when_a_frame_carries_them_past_each_other() {
    let gap = meet("meet-slow", 1.0, 1.0).await;
    // Into each other by up to what both cover in one period, or apart by up to one's.
    assert!(gap > -2.05 && gap < 1.05, "gap {gap}");
}

/// Robots of servers `a` (at x = 0, heading +x) and `b` (at x = 4, heading −x) of world
/// `world`, publishing at `hz`, both driven at `v` until both stall: the gap between
/// their footprints then (negative: into each other).
async fn meet(world: &str, hz: f64, v: f64) -> f64 {
    let one = |id: &str, x: f64, theta: f64| {
        let mut c = config(world, ClockMode::Realtime);
        c.world.server = id.into();
        c.world.command_timeout = 0.0;
        c.world.publish_hz = hz;
        c.world.collisions = Some(fleetsim_proto::geometry::Collisions::Stop);
        c.robots = vec![round_robot(&format!("{id}-bot"), x, theta)];
        c
    };
    // Both servers know the other's robot (spec and pose) before they drive.
    let (a, b, _client, world) = two_servers(
        &one("a", 0.0, 0.0),
        &one("b", 4.0, std::f64::consts::PI),
        world,
    )
    .await;
    let go = fleetsim_proto::Command::Wheels { left: v, right: v };
    let mut states = world.states().await.unwrap();
    let mut last: std::collections::BTreeMap<String, fleetsim_proto::RobotState> =
        std::collections::BTreeMap::new();
    let deadline = tokio::time::Instant::now() + WAIT;
    while !(last.len() == 2 && last.values().all(|s| s.stalled)) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "they never both stalled: {last:?}"
        );
        for id in ["a-bot", "b-bot"] {
            world.robot(id).unwrap().send(&go).await.unwrap();
        }
        if let Some(s) = states
            .next_where(std::time::Duration::from_millis(100), |_| true)
            .await
        {
            last.insert(s.id.clone(), s);
        }
        // Neither passed the other.
        if let (Some(sa), Some(sb)) = (last.get("a-bot"), last.get("b-bot")) {
            assert!(sa.pose.x < sb.pose.x, "they passed: {sa:?} {sb:?}");
        }
    }
    let (sa, sb) = (&last["a-bot"], &last["b-bot"]);
    assert_eq!(sa.contacts, ["b-bot"]);
    assert_eq!(sb.contacts, ["a-bot"]);
    drop((a, b));
    sb.pose.x - sa.pose.x - 0.6
}

/// In lockstep a spawn onto another server's robot is refused as soon as that robot's
/// frame has arrived, without a step of the spawning server in between (it takes the
/// other servers' robots from their latest frames, not from its own last step).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lockstep_spawn_onto_another_servers_robot_is_refused() {
    let one = |id: &str, x: f64| {
        let mut c = one_bot("lock", ClockMode::Lockstep, id, x);
        c.world.collisions = Some(fleetsim_proto::geometry::Collisions::Stop);
        c
    };
    let (a, b, _client, world) = two_servers(&one("a", -5.0), &one("b", 1.0), "lock").await;
    // One step: b publishes the frame that shows its robot; a steps no more after it.
    world
        .step(1, std::collections::BTreeMap::new())
        .await
        .unwrap();
    let mut on_b = round_robot("x", 1.1, 0.0);
    on_b.server = Some("a".into());
    let refusal = eventually("the spawn onto b-bot refused", || {
        let (world, on_b) = (&world, on_b.clone());
        async move {
            match world.spawn(&[on_b]).await {
                Err(e) => Some(e),
                Ok(_) => {
                    // a had not heard b's frame yet: take it back and try again.
                    world.despawn(&["x"]).await.unwrap();
                    None
                }
            }
        }
    })
    .await
    .unwrap();
    assert_eq!(refusal.code(), Some(ErrorCode::Occupied), "{refusal}");
    assert!(refusal.to_string().contains("b-bot"), "{refusal}");
    drop((a, b));
}

/// A robot despawned on one server and spawned again on the other (an RL reset that
/// rebalances) is known to both at once: a step and a despawn naming it are done by
/// both servers, not refused by the one that removed it a moment ago.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_moved_to_another_server_is_known_to_both_at_once() {
    let one = |id: &str, x: f64| one_bot("move", ClockMode::Lockstep, id, x);
    let (a, b, _client, world) = two_servers(&one("a", -5.0), &one("b", 5.0), "move").await;
    for round in 0..3 {
        world.despawn(&["b-bot"]).await.unwrap();
        let mut moved = round_robot("b-bot", 0.0, 0.0);
        moved.server = Some(if round % 2 == 0 { "a" } else { "b" }.into());
        world.spawn(&[moved]).await.unwrap();
        let commands = [(
            "b-bot".to_string(),
            fleetsim_proto::Command::Twist {
                vx: 0.1,
                vy: 0.0,
                omega: 0.0,
            },
        )]
        .into_iter()
        .collect();
        let frames = world.step(2, commands).await.unwrap();
        assert_eq!(frames.len(), 2, "round {round}: both servers stepped");
        assert!(
            frames.iter().all(|f| f.step == frames[0].step),
            "round {round}: the clocks agree: {:?}",
            frames.iter().map(|f| f.step).collect::<Vec<_>>()
        );
    }
    world.despawn(&["b-bot"]).await.unwrap();
    drop((a, b));
}

/// One spawn request across two servers: an id given twice is refused by both (each
/// alone would see one spec), and a spec one server refuses is named by its place in
/// the whole request.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spawn_across_servers_checks_the_whole_request() {
    let one = |id: &str| {
        let mut c = config("split", ClockMode::Lockstep);
        c.world.server = id.into();
        c.robots = Vec::new();
        c
    };
    let (a, b, _client, world) = two_servers(&one("a"), &one("b"), "split").await;
    let on = |id: &str, server: Option<&str>, x: f64| {
        let mut s = round_robot(id, x, 0.0);
        s.server = server.map(String::from);
        s
    };
    let e = world
        .spawn(&[on("z", None, 0.0), on("z", Some("b"), 5.0)])
        .await
        .expect_err("one id twice");
    assert_eq!(e.code(), Some(ErrorCode::DuplicateId), "{e}");
    assert!(e.to_string().contains("robot 1"), "{e}");
    assert!(ids(&world).await.is_empty(), "nothing spawned");
    let mut bad = on("d", Some("b"), 5.0);
    if let fleetsim_proto::DriveSpec::Differential(p) = &mut bad.drive {
        p.wheel_separation = -1.0;
    }
    let e = world
        .spawn(&[on("c", None, 0.0), bad])
        .await
        .expect_err("b refuses its spec");
    assert_eq!(e.code(), Some(ErrorCode::OutOfRange), "{e}");
    assert!(e.to_string().contains("robot 1 (\"d\")"), "{e}");
    drop((a, b));
}

/// A request naming a robot that an earlier request removed a moment ago is refused by
/// every server: none does its part (the tombstones of that removal count for the
/// request that made it, not for later ones).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_naming_a_robot_removed_a_moment_ago_is_refused_whole() {
    let one = |id: &str, x: f64| one_bot("gone", ClockMode::Lockstep, id, x);
    let (a, b, _client, world) = two_servers(&one("a", -5.0), &one("b", 5.0), "gone").await;
    world.despawn(&["b-bot"]).await.unwrap();
    let e = world
        .despawn(&["b-bot", "a-bot"])
        .await
        .expect_err("b-bot is gone");
    assert_eq!(e.code(), Some(ErrorCode::UnknownRobot), "{e}");
    assert_eq!(ids(&world).await, ["a-bot"], "a did not do its part");
    let stop = || {
        [
            ("a-bot".to_string(), fleetsim_proto::Command::Stop {}),
            ("b-bot".to_string(), fleetsim_proto::Command::Stop {}),
        ]
        .into_iter()
        .collect()
    };
    let e = world.step(3, stop()).await.expect_err("b-bot is gone");
    assert_eq!(e.code(), Some(ErrorCode::UnknownRobot), "{e}");
    let steps: Vec<u64> = world
        .stats()
        .await
        .unwrap()
        .iter()
        .map(|s| s.clock.step)
        .collect();
    assert_eq!(steps, [0, 0], "no server stepped");
    drop((a, b));
}

/// A server restarted under the same id while its old process still hangs (a host that
/// dropped off and came back): the other server takes the new run's roster, not the
/// old one's, and keeps it once the old process's session has expired.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_restarted_under_its_id_replaces_its_old_roster() {
    let one = |id: &str, bot: &str, x: f64| {
        let mut c = config("again", ClockMode::Realtime);
        c.world.server = id.into();
        c.robots = vec![round_robot(bot, x, 0.0)];
        c
    };
    let (a, old_b, _client, world) =
        two_servers(&one("a", "a-bot", -5.0), &one("b", "old1", 5.0), "again").await;
    old_b.signal("STOP");
    let new_b = start(&one("b", "new1", 8.0), &["--connect", &a.endpoint]);
    let on_a = |id: &str| {
        let mut s = round_robot(id, 20.0, 0.0);
        s.server = Some("a".into());
        s
    };
    // Refused as another server's robot: a knows new1 is b's.
    let elsewhere = |e: &fleetsim_client::ClientError| {
        e.code() == Some(ErrorCode::DuplicateId) && e.to_string().contains("another server")
    };
    // a knows new1 is b's (a spawn of it on a is refused); one that a took before it
    // heard is taken back from a alone.
    eventually("a to take the new run's roster", || async {
        match world.spawn(&[on_a("new1")]).await {
            Err(e) => elsewhere(&e).then_some(()),
            Ok(_) => {
                let body = codec::encode(&DespawnRequest {
                    ids: vec!["new1".into()],
                });
                let key = world.keys().query(Verb::Despawn, "a");
                let replies = world.session().get(key).payload(body).await.unwrap();
                while replies.recv_async().await.is_ok() {}
                None
            }
        }
    })
    .await
    .unwrap();
    // and forgot old1: its spawn on a goes through.
    world.spawn(&[on_a("old1")]).await.unwrap();
    // Past the old session's lease (10 s): a still knows new1 is b's.
    tokio::time::sleep(std::time::Duration::from_secs(12)).await;
    let refused = world.spawn(&[on_a("new1")]).await.expect_err("new1 is b's");
    assert!(elsewhere(&refused), "{refused}");
    drop((a, old_b, new_b));
}

/// A lockstep step that one server refuses for a command to its own robot (out of that
/// robot's range) comes back as that server's error, though another server stepped:
/// the client learns the clocks split.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_step_a_server_refuses_for_its_robot_is_answered_by_it() {
    let one = |id: &str, x: f64| one_bot("part", ClockMode::Lockstep, id, x);
    let (a, b, _client, world) = two_servers(&one("a", -5.0), &one("b", 5.0), "part").await;
    let too_fast = [(
        "b-bot".to_string(),
        fleetsim_proto::Command::Wheels {
            left: 50.0,
            right: 50.0,
        },
    )]
    .into_iter()
    .collect();
    let e = world.step(1, too_fast).await.expect_err("b refuses");
    assert_eq!(e.code(), Some(ErrorCode::OutOfRange), "{e}");
    drop((a, b));
}

/// A despawn or a lockstep step addressed to one server (`despawn/a`, `control/a`) that
/// names another server's robot is refused by it, naming the robot, rather than dropped
/// without an answer; the robot is left as it was.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_addressed_to_one_server_naming_anothers_robot_is_refused() {
    let one = |id: &str, x: f64| one_bot("addr", ClockMode::Lockstep, id, x);
    let (a, b, _client, world) = two_servers(&one("a", -5.0), &one("b", 5.0), "addr").await;
    let ask = |verb: Verb, body: Vec<u8>| {
        let key = world.keys().query(verb, "a");
        let session = world.session().clone();
        async move {
            let replies = session.get(key).payload(body).await.unwrap();
            let reply = tokio::time::timeout(WAIT, replies.recv_async())
                .await
                .expect("an answer")
                .expect("a reply");
            let err = reply.result().expect_err("refused").payload().to_bytes();
            codec::decode::<fleetsim_proto::ProtoError>(&err).unwrap()
        }
    };
    let despawn = codec::encode(&DespawnRequest {
        ids: vec!["b-bot".into()],
    });
    let e = ask(Verb::Despawn, despawn).await;
    assert_eq!(e.code, ErrorCode::UnknownRobot, "{e:?}");
    assert!(
        e.message.contains("b-bot") && e.message.contains("addressed"),
        "{e:?}"
    );
    let step = codec::encode(&fleetsim_proto::control::ControlRequest::Step {
        steps: 1,
        commands: [("b-bot".to_string(), fleetsim_proto::Command::Stop {})].into(),
        scans: Vec::new(),
    });
    let e = ask(Verb::Control, step).await;
    assert_eq!(e.code, ErrorCode::UnknownRobot, "{e:?}");
    assert_eq!(ids(&world).await.len(), 2, "b-bot is still there");
    drop((a, b));
}
