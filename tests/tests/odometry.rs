//! Odometry over Zenoh: `robot/<id>/odom`, odometry in frames, encoder counts, the
//! `reset_odometry` control request, and seeded runs that repeat bit for bit.

#![allow(clippy::unwrap_used)]

use fleetsim_client::ClientError;
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{Command, ErrorCode, Frame, OdometrySpec, Pose, RobotSpec};
use fleetsim_tests::*;
use std::collections::BTreeMap;

fn with_odometry(id: &str, odometry: OdometrySpec) -> RobotSpec {
    RobotSpec {
        odometry: Some(odometry),
        ..differential(id)
    }
}

fn straight(ids: &[&str], v: f64) -> BTreeMap<String, Command> {
    ids.iter()
        .map(|id| {
            (
                id.to_string(),
                Command::Twist {
                    vx: v,
                    vy: 0.0,
                    omega: 0.0,
                },
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odometry_is_published_beside_the_truth_and_can_be_reset() {
    let mut cfg = config("odom", ClockMode::Lockstep);
    cfg.world.frame_odometry = true;
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let eps = 0.02;
    let odometry = OdometrySpec {
        radius_error: vec![eps],
        encoders: true,
        ..OdometrySpec::default()
    };
    world
        .spawn(&[with_odometry("o1", odometry), differential("plain")])
        .await
        .unwrap();
    let mut odom = world.robot("o1").unwrap().odometry().await.unwrap();

    // 2.5 m straight: the estimate is εL ahead.
    let frames: Vec<Frame> = world
        .step(500, straight(&["o1", "plain"], 0.5))
        .await
        .unwrap();
    let f = &frames[0];
    assert_eq!(
        f.odometry.len(),
        1,
        "only o1 has odometry: {:?}",
        f.odometry
    );
    let o = &f.odometry[0];
    assert_eq!(o.id, "o1");
    let truth = f.robots.iter().find(|s| s.id == "o1").unwrap();
    assert_eq!(o.truth, truth.pose);
    assert!((truth.pose.x - 2.5).abs() < 1e-9);
    let q = std::f64::consts::TAU * 0.05 / 4096.0;
    assert!(
        (o.pose.x - truth.pose.x - eps * 2.5).abs() <= 2.0 * q,
        "{o:?}"
    );
    assert!((o.position_error - eps * 2.5).abs() <= 2.0 * q);
    let enc = o.encoders.as_ref().expect("encoders asked for");
    assert_eq!(enc.wheels.len(), 2);
    assert!(enc.wheels[0] > 30_000, "{enc:?}");

    // The same message on robot/o1/odom.
    let published = odom
        .next_where(WAIT, |p| p.time == o.time)
        .await
        .expect("odometry is published");
    assert_eq!(&published, o);

    // Bad resets change nothing and say why.
    let err = world
        .reset_odometry(&["o1", "plain"], None)
        .await
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Server(e) if e.code == ErrorCode::NoOdometry),
        "{err}"
    );
    let err = world.reset_odometry(&["ghost"], None).await.unwrap_err();
    assert!(
        matches!(&err, ClientError::Server(e) if e.code == ErrorCode::UnknownRobot),
        "{err}"
    );
    // Reset to the truth, then to a given pose.
    assert_eq!(
        world.reset_odometry(&[], None).await.unwrap(),
        vec!["o1".to_string()]
    );
    let reset = odom
        .next_where(WAIT, |p| p.position_error == 0.0)
        .await
        .expect("the reset estimate is published");
    assert_eq!(reset.pose, reset.truth);
    let to = Pose::new(-1.0, 2.0, 0.5);
    world.reset_odometry(&["o1"], Some(to)).await.unwrap();
    let stop = BTreeMap::from([("o1".to_string(), Command::Stop {})]);
    let f = world.step(1, stop).await.unwrap();
    let o = &f[0].odometry[0];
    assert!(
        (o.pose.x + 1.0).abs() < 1e-9 && (o.pose.theta - 0.5).abs() < 1e-9,
        "{o:?}"
    );
    server.stop().await.unwrap();
}

/// A noisy fleet from a config file's `[[fleet]]`, stepped in lockstep; its frames'
/// odometry.
async fn noisy_fleet_run(world_name: &str, seed: u64) -> Vec<fleetsim_proto::OdomState> {
    let toml = format!(
        r#"
        [world]
        name = "{world_name}"
        clock = "lockstep"
        seed = {seed}
        frame_odometry = true
        [[fleet]]
        prefix = "n"
        count = 20
        drive = {{ type = "differential", wheel_separation = 0.4, wheel_radius = 0.05 }}
        layout = {{ type = "grid", spacing = 2.0 }}
        odometry = {{ noise = 0.003, slip_accel = 0.001, slip_lateral = 0.01, lateral_noise = 0.001 }}
        "#
    );
    let mut cfg: fleetsim_server::Config = fleetsim_server::Config::parse(&toml).unwrap();
    cfg.zenoh = config(world_name, ClockMode::Lockstep).zenoh;
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let ids: Vec<String> = (0..20).map(|i| format!("n{i:02}")).collect();
    let mut last = Vec::new();
    for (k, omega) in [0.0, 0.4, -0.6].into_iter().enumerate() {
        let cmds = ids
            .iter()
            .map(|id| {
                (
                    id.clone(),
                    Command::Twist {
                        vx: 0.3 + 0.1 * k as f64,
                        vy: 0.0,
                        omega,
                    },
                )
            })
            .collect();
        last = world.step(150, cmds).await.unwrap().remove(0).odometry;
    }
    server.stop().await.unwrap();
    last
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_seed_repeats_a_run_bit_for_bit_and_another_seed_does_not() {
    let a = noisy_fleet_run("seed-a", 42).await;
    let b = noisy_fleet_run("seed-b", 42).await;
    let c = noisy_fleet_run("seed-c", 43).await;
    assert_eq!(a.len(), 20);
    // The JSON round trip is exact, so equal messages mean equal bits.
    assert_eq!(a, b);
    for (x, z) in a.iter().zip(&c) {
        assert_ne!(
            x.pose, z.pose,
            "{} drifted the same under another seed",
            x.id
        );
    }
    assert!(a.iter().all(|o| o.position_error > 1e-4), "{a:?}");
}
