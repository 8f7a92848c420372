//! ROS 2 over rmw_zenoh (issue 16), checked by an independent peer: a Python ROS 2 peer
//! written from rmw_zenoh's design (tests/python/ros2_peer.py: `rosbags` CDR, `xxhash`
//! GIDs, `zenoh.ext` attachments, its own liveliness parser) drives a robot through
//! `cmd_vel` and compares Odometry, TF, LaserScan and Clock with fleetsim's own state.
//! Bad `cmd_vel` input and the controller interlock are checked from Rust.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::control::ClockMode;
use fleetsim_proto::geometry::Obstacle;
use fleetsim_proto::sensor::{LidarSpec, SensorSpec};
use fleetsim_proto::{DriveKind, ErrorCode, Pose, RobotSpec};
use fleetsim_ros2::graph::{data_key, Attachment};
use fleetsim_ros2::msg::{self, MsgType};
use fleetsim_ros2::{Distro, Ros2Config};
use fleetsim_tests::*;
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

fn spec_of(kind: DriveKind, id: &str, pose: Pose) -> RobotSpec {
    let mut s = mixed_specs("")
        .into_iter()
        .find(|s| s.drive.kind() == kind)
        .unwrap();
    s.id = id.into();
    s.pose = pose;
    s
}

/// A lockstep world with ROS 2 on `domain`: `diff` (no encoders: `odom` is the ground
/// truth), `car` (Ackermann), `scout` with a 9-beam lidar facing a wall 4 m east, and
/// `robot-7`, whose id is no ROS name.
async fn ros_world(name: &str, domain: u32) -> TestServer {
    let mut cfg = config(name, ClockMode::Lockstep);
    cfg.ros2 = Some(Ros2Config {
        domain_id: domain,
        ..Ros2Config::default()
    });
    cfg.obstacles = vec![Obstacle::Segment {
        id: Some("east".into()),
        a: [24.0, 10.0],
        b: [24.0, 30.0],
    }];
    let mut scout = spec_of(DriveKind::Differential, "scout", Pose::new(20.0, 20.0, 0.0));
    scout.sensors = vec![SensorSpec::Lidar(LidarSpec {
        id: "lidar".into(),
        pose: [0.1, 0.0, 0.0],
        fov: 1.0,
        beams: 9,
        range_min: 0.05,
        range_max: 10.0,
        rate_hz: 20.0,
        noise: None,
    })];
    cfg.robots = vec![
        spec_of(DriveKind::Differential, "diff", Pose::new(0.0, 0.0, 0.3)),
        spec_of(DriveKind::Ackermann, "car", Pose::new(-10.0, 0.0, 0.0)),
        scout,
        spec_of(
            DriveKind::Differential,
            "robot-7",
            Pose::new(0.0, -10.0, 0.0),
        ),
    ];
    TestServer::start(cfg).await.unwrap()
}

/// Run the ROS 2 peer to completion (bounded); its JSON report.
fn peer(endpoint: &str, world: &str, domain: u32, args: &[&str]) -> Value {
    let mut c = Command::new(python());
    c.arg(repo().join("tests/python/ros2_peer.py"))
        .args(["--endpoint", endpoint, "--world", world])
        .args(["--domain", &domain.to_string()])
        .args(args);
    let stdout = run_python("the ROS 2 peer", c);
    serde_json::from_str(stdout.trim()).unwrap()
}

/// The graph entity of `kind` with full node name `fqn` (and `topic`, for endpoints).
fn entity<'a>(g: &'a Value, kind: &str, fqn: &str, topic: Option<&str>) -> &'a Value {
    g["entities"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == kind && e["fqn"] == fqn && topic.is_none_or(|t| e["topic"] == t))
        .unwrap_or_else(|| panic!("no {kind} {fqn} {topic:?} in the graph: {g:#}"))
}

fn assert_endpoint(g: &Value, kind: &str, fqn: &str, topic: &str, ty: MsgType) {
    let e = entity(g, kind, fqn, Some(topic));
    assert_eq!(e["type"], ty.dds_name(), "{e}");
    assert_eq!(e["hash"], ty.rihs01(), "{e}");
    assert_eq!(e["qos"]["reliability"], "", "{e}");
    assert_eq!(e["qos"]["durability"], "2", "{e}");
    assert_eq!(e["qos"]["depth"], "10", "{e}");
}

/// Samples of a topic: rmw_zenoh's 33-byte attachment with a known GID and contiguous
/// sequence numbers, and CDR that `rosbags` writes back byte for byte.
fn assert_samples(t: &Value, what: &str) {
    assert!(t["count"].as_u64().unwrap() > 0, "{what}: {t}");
    for k in ["all_33", "gid_known", "contiguous", "reserialized_equal"] {
        assert_eq!(t[k], true, "{what}: {k}: {t}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros_2_peer_drives_a_robot_and_sees_its_graph_odometry_tf_scan_and_clock() {
    let server = ros_world("ros-peer", 3).await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let steps = 20u64;
    let g = tokio::task::spawn_blocking(move || {
        peer(
            &ep,
            &w,
            3,
            &["--robot", "diff", "--lidar-robot", "scout", "--steps", "20"],
        )
    })
    .await
    .unwrap();

    // The graph: a node per robot, one per server, each endpoint with type and hash.
    assert_eq!(g["bad_tokens"].as_array().unwrap().len(), 0, "{g:#}");
    for robot in ["diff", "car", "scout", "robot_7"] {
        let node = format!("/{robot}/fleetsim");
        entity(&g, "node", &node, None);
        let ns = format!("/{robot}");
        assert_endpoint(
            &g,
            "subscription",
            &node,
            &format!("{ns}/cmd_vel"),
            MsgType::Twist,
        );
        assert_endpoint(
            &g,
            "publisher",
            &node,
            &format!("{ns}/odom"),
            MsgType::Odometry,
        );
        assert_endpoint(
            &g,
            "publisher",
            &node,
            &format!("{ns}/ground_truth"),
            MsgType::Odometry,
        );
    }
    assert_endpoint(
        &g,
        "publisher",
        "/scout/fleetsim",
        "/scout/scan",
        MsgType::LaserScan,
    );
    entity(&g, "node", "/fleetsim_s0", None);
    assert_endpoint(&g, "publisher", "/fleetsim_s0", "/tf", MsgType::TfMessage);
    assert_endpoint(&g, "publisher", "/fleetsim_s0", "/clock", MsgType::Clock);
    let zids: std::collections::BTreeSet<&str> = g["entities"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["fqn"] != "/teleop")
        .map(|e| e["zid"].as_str().unwrap())
        .collect();
    assert_eq!(zids.len(), 1, "one session serves the graph: {zids:?}");

    // What the peer received, against the server's state at the same sim time.
    let t = &g["topics"];
    for name in ["odom", "ground_truth", "tf", "clock", "scan"] {
        assert_samples(&t[name], name);
    }
    for name in ["odom", "ground_truth", "tf"] {
        let matched = t[name]["matched"].as_u64().unwrap();
        assert!(
            matched >= steps / 2,
            "{name}: {matched} of {steps} steps matched: {t:#}"
        );
        let err = t[name]["max_error"].as_f64().unwrap();
        assert!(err <= 1e-9, "{name}: pose or twist off by {err}");
    }
    assert_eq!(
        t["odom"]["frames"][0],
        serde_json::json!(["diff/odom", "diff/base_link"])
    );
    assert_eq!(
        t["ground_truth"]["frames"][0],
        serde_json::json!(["world", "diff/base_link"])
    );
    let tf_frames = t["tf"]["frames"].as_array().unwrap();
    for pair in [
        ["robot_7/odom", "robot_7/base_link"],
        ["scout/base_link", "scout/lidar"],
    ] {
        assert!(
            tf_frames.contains(&serde_json::json!(pair)),
            "{pair:?} in {tf_frames:?}"
        );
    }
    // /clock advances with the lockstep steps, to the last one's time.
    let c = &t["clock"];
    assert_eq!(c["monotonic"], true, "{c}");
    let last_step = c["step_ns"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .as_u64()
        .unwrap();
    assert_eq!(c["last_ns"].as_u64().unwrap(), last_step, "{c}");
    assert!(c["first_ns"].as_u64().unwrap() < last_step, "{c}");
    // The lidar, as LaserScan: the beams fleetsim's own scan reply holds.
    let s = &t["scan"];
    assert!(s["matched"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["all_equal"], true, "{s}");
    assert_eq!(s["frame"], "scout/lidar");
    assert_eq!(s["beams"], 9);

    // The Twist moved the robot: fleetsim's own client sees the peer's last pose.
    let (_c, world) = server.connect().await.unwrap();
    let info = world.robots("id=diff").await.unwrap();
    let state = &info[0].state;
    let last = &g["final"];
    assert_eq!(state.pose.x, last["pose"]["x"].as_f64().unwrap());
    assert_eq!(state.pose.y, last["pose"]["y"].as_f64().unwrap());
    assert!((state.twist.vx - 0.4).abs() < 1e-12, "{:?}", state.twist);
    assert!((state.twist.omega - 0.3).abs() < 1e-12, "{:?}", state.twist);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cmd_vel_steers_a_car_by_the_bicycle_convention() {
    let server = ros_world("ros-car", 4).await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let g = tokio::task::spawn_blocking(move || {
        peer(
            &ep,
            &w,
            4,
            &[
                "--robot", "car", "--vx", "0.5", "--wz", "0.2", "--steps", "150",
            ],
        )
    })
    .await
    .unwrap();
    assert!(g["topics"]["odom"]["max_error"].as_f64().unwrap() <= 1e-9);
    // (v_x, ω) became a steering angle: once it has settled, the car turns at ω.
    let twist = &g["final"]["twist"];
    assert!(
        (twist["vx"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "{twist}"
    );
    assert!(
        (twist["omega"].as_f64().unwrap() - 0.2).abs() < 1e-9,
        "{twist}"
    );
    server.stop().await.unwrap();
}

/// Put one `cmd_vel` sample as rmw_zenoh would (sequence number 1, GID zero).
async fn put_cmd_vel(session: &zenoh::Session, domain: u32, robot: &str, payload: Vec<u8>) {
    let key = data_key(
        domain,
        &format!("/{robot}/cmd_vel"),
        MsgType::Twist,
        Distro::Jazzy,
    );
    let att = Attachment {
        sequence_number: 1,
        source_timestamp: 0,
        gid: [0; 16],
    }
    .encode();
    session
        .put(key, payload)
        .attachment(&att[..])
        .await
        .unwrap();
}

fn twist(vx: f64, wz: f64) -> Vec<u8> {
    msg::Twist {
        linear: msg::Vector3 {
            x: vx,
            y: 0.0,
            z: 0.0,
        },
        angular: msg::Vector3 {
            x: 0.0,
            y: 0.0,
            z: wz,
        },
    }
    .encode()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_cmd_vel_is_refused_and_counted_and_a_controller_locks_ros_out() {
    let server = ros_world("ros-bad", 5).await;
    let (client, world) = server.connect().await.unwrap();
    let session = client.session().clone();
    let errors = |code: ErrorCode| {
        let world = world.clone();
        async move {
            world.stats().await.unwrap()[0]
                .errors
                .get(&code)
                .copied()
                .unwrap_or(0)
        }
    };
    // Not CDR, a NaN, and a speed of 10⁹ m/s: each refused with its code, none applied.
    put_cmd_vel(&session, 5, "diff", vec![0, 1, 0, 0, 7]).await;
    put_cmd_vel(&session, 5, "diff", twist(f64::NAN, 0.0)).await;
    put_cmd_vel(&session, 5, "car", twist(1e9, 0.0)).await;
    for code in [
        ErrorCode::Malformed,
        ErrorCode::NonFinite,
        ErrorCode::OutOfRange,
    ] {
        eventually(&format!("a {code:?} cmd_vel counted"), || async move {
            (errors(code).await >= 1).then_some(())
        })
        .await
        .unwrap();
    }
    // An unknown namespace is nobody's robot here: ignored, not refused.
    put_cmd_vel(&session, 5, "nobody", twist(0.1, 0.0)).await;
    // Under a controller token, a cmd_vel (its attachment is no controller tag) is
    // refused as not_controller; the robot stays at rest.
    let controller = world.robot("robot-7").unwrap().control().await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await; // the token's way to the server
    eventually("not_controller counted", || {
        let session = session.clone();
        async move {
            put_cmd_vel(&session, 5, "robot_7", twist(0.3, 0.0)).await;
            (errors(ErrorCode::NotController).await >= 1).then_some(())
        }
    })
    .await
    .unwrap();
    world.step(1, Default::default()).await.unwrap();
    let info = world.robots("id=robot-7").await.unwrap();
    assert_eq!(
        info[0].state.twist.vx, 0.0,
        "a refused cmd_vel moved robot-7"
    );
    drop(controller);
    // Without the token, the same put drives it.
    eventually("cmd_vel applied once the controller is gone", || {
        let (session, world) = (session.clone(), world.clone());
        async move {
            put_cmd_vel(&session, 5, "robot_7", twist(0.3, 0.0)).await;
            let info = world.robots("id=robot-7").await.unwrap();
            (info[0].state.twist.vx == 0.3).then_some(())
        }
    })
    .await
    .unwrap();
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spawn_and_despawn_add_and_remove_ros_nodes() {
    let server = ros_world("ros-graph", 6).await;
    let (client, world) = server.connect().await.unwrap();
    let session = client.session().clone();
    let nodes = |session: zenoh::Session| async move {
        let replies = session
            .liveliness()
            .get("@ros2_lv/6/**")
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        let mut out = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                let key = s.key_expr().as_str().to_string();
                if key.split('/').nth(5) == Some("NN") {
                    out.push(key);
                }
            }
        }
        out
    };
    let has =
        |keys: &[String], ns: &str| keys.iter().any(|k| k.ends_with(&format!("/{ns}/fleetsim")));
    world
        .spawn(&[spec_of(
            DriveKind::Mecanum,
            "late",
            Pose::new(5.0, 5.0, 0.0),
        )])
        .await
        .unwrap();
    eventually("the node of a spawned robot", || {
        let s = session.clone();
        async move { has(&nodes(s).await, "%late").then_some(()) }
    })
    .await
    .unwrap();
    world.despawn(&["late", "robot-7"]).await.unwrap();
    eventually("the nodes of despawned robots gone", || {
        let s = session.clone();
        async move {
            let n = nodes(s).await;
            (!has(&n, "%late") && !has(&n, "%robot_7") && has(&n, "%diff")).then_some(())
        }
    })
    .await
    .unwrap();
    server.stop().await.unwrap();
}
