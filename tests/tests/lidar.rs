//! Lidars over the wire (issue 15): a lockstep `step` returns the scans it is asked for,
//! `robot/<id>/scan/<sensor>` carries every scan (JSON, or binary in a binary world),
//! and bad sensor specs are refused by field.

use fleetsim_client::ClientError;
use fleetsim_proto::codec::FrameEncoding;
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::geometry::Obstacle;
use fleetsim_proto::sensor::{LaserScan, LidarSpec, SensorSpec};
use fleetsim_proto::ErrorCode;
use fleetsim_tests::{config, differential, TestServer, WAIT};
use std::collections::BTreeMap;

fn lidar(beams: u32, rate_hz: f64) -> LidarSpec {
    LidarSpec {
        id: "front".into(),
        pose: [0.1, 0.0, 0.0],
        fov: std::f64::consts::TAU,
        beams,
        range_min: 0.05,
        range_max: 20.0,
        rate_hz,
        noise: None,
    }
}

/// A lockstep world with a wall 5 m east of robot `a`, which carries a 4-beam lidar
/// (beams at −π, −π/2, 0, π/2) 0.1 m ahead of its centre; `b` carries nothing.
async fn walled(name: &str, encoding: FrameEncoding) -> anyhow::Result<TestServer> {
    let mut cfg = config(name, ClockMode::Lockstep);
    cfg.world.frame_encoding = encoding;
    cfg.obstacles = vec![Obstacle::Segment {
        id: Some("east".into()),
        a: [5.0, -50.0],
        b: [5.0, 50.0],
    }];
    let mut a = differential("a");
    a.sensors = vec![SensorSpec::Lidar(lidar(4, 10.0))];
    let mut b = differential("b");
    b.pose.y = 30.0;
    cfg.robots = vec![a, b];
    TestServer::start(cfg).await
}

fn assert_wall_scan(s: &LaserScan) {
    assert_eq!((s.robot.as_str(), s.sensor.as_str()), ("a", "front"));
    assert_eq!(s.ranges.len(), 4);
    assert!(
        (f64::from(s.ranges[2]) - 4.9).abs() < 1e-5,
        "{:?}",
        s.ranges
    );
    for k in [0, 1, 3] {
        assert_eq!(s.ranges[k], f32::INFINITY, "beam {k}: {:?}", s.ranges);
    }
    assert!((s.angle_min + std::f64::consts::PI).abs() < 1e-12);
    assert!((s.angle_increment - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((s.angle_max - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((s.scan_time - 0.1).abs() < 1e-12);
    assert!((s.pose.x - 0.1).abs() < 1e-12, "{:?}", s.pose);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lockstep_step_returns_the_scans_it_asks_for_and_the_key_carries_them(
) -> anyhow::Result<()> {
    let server = walled("scans", FrameEncoding::Json).await?;
    let (_c, world) = server.connect().await?;
    let mut scans = world.scans_of("*", "*").await?;
    // Without `scans`, a step's frame carries none.
    let frames = world.step(1, BTreeMap::new()).await?;
    assert!(frames[0].scans.is_empty());
    let frames = world.step_scans(10, BTreeMap::new(), &["a", "b"]).await?;
    assert_eq!(frames[0].scans.len(), 1, "only a has a sensor");
    let s = &frames[0].scans[0];
    assert_wall_scan(s);
    // Scans at 0.01 s (the first step) and 0.1 s: the reply has the latest.
    assert!((s.time - 0.1).abs() < 1e-9, "{}", s.time);
    // The key carried both, in order.
    let first = scans.next_where(WAIT, |_| true).await.expect("a scan");
    assert!((first.time - 0.01).abs() < 1e-9, "{}", first.time);
    assert_wall_scan(&first);
    let second = scans.next_where(WAIT, |_| true).await.expect("a scan");
    assert_eq!(&second, s);
    // Patterns, and a robot no server has.
    let frames = world.step_scans(10, BTreeMap::new(), &["*"]).await?;
    assert_eq!(frames[0].scans.len(), 1);
    match world.step_scans(1, BTreeMap::new(), &["ghost"]).await {
        Err(ClientError::Server(e)) => assert_eq!(e.code, ErrorCode::UnknownRobot),
        other => panic!("scans of a robot nobody has: {other:?}"),
    }
    let stats = world.stats().await?;
    assert!(stats[0].scans_published >= 3, "{:?}", stats[0]);
    assert_eq!(stats[0].scans_dropped, 0);
    server.stop().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_binary_world_puts_binary_scans() -> anyhow::Result<()> {
    let server = walled("binscans", FrameEncoding::Binary).await?;
    let (_c, world) = server.connect().await?;
    let mut scans = world.scans_of("a", "front").await?;
    let frames = world.step_scans(1, BTreeMap::new(), &["a"]).await?;
    let got = scans.next_where(WAIT, |_| true).await.expect("a scan");
    assert_wall_scan(&got);
    assert_eq!(got, frames[0].scans[0]);
    server.stop().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_sensor_specs_are_refused_by_field() -> anyhow::Result<()> {
    let server = walled("badscans", FrameEncoding::Json).await?;
    let (_c, world) = server.connect().await?;
    let with = |l: LidarSpec| {
        let mut r = differential("c");
        r.pose.y = -20.0;
        r.sensors = vec![SensorSpec::Lidar(l)];
        r
    };
    let cases = [
        (with(lidar(4, 500.0)), ErrorCode::OutOfRange, "rate_hz"),
        (with(lidar(0, 10.0)), ErrorCode::OutOfRange, "beams"),
        (with(lidar(100_000, 10.0)), ErrorCode::OutOfRange, "beams"),
        (
            with(LidarSpec {
                range_min: 30.0,
                ..lidar(4, 10.0)
            }),
            ErrorCode::OutOfRange,
            "range_m",
        ),
        (
            with(LidarSpec {
                range_max: 1e9,
                ..lidar(4, 10.0)
            }),
            ErrorCode::OutOfRange,
            "range_max",
        ),
        (
            {
                let mut r = with(lidar(4, 10.0));
                r.sensors.push(r.sensors[0].clone());
                r
            },
            ErrorCode::DuplicateId,
            "front",
        ),
    ];
    for (spec, code, field) in cases {
        match world.spawn(std::slice::from_ref(&spec)).await {
            Err(ClientError::Server(e)) => {
                assert_eq!(e.code, code, "{}", e.message);
                assert!(e.message.contains(field), "{}", e.message);
            }
            other => panic!("spawned {spec:?}: {other:?}"),
        }
    }
    // The server lost nothing.
    assert_eq!(world.robots("").await?.len(), 2);
    // Nor may a new step rate fall below a's 10 Hz lidar (it scans at most once a step).
    let slower = fleetsim_proto::control::ControlRequest::SetRate {
        step_hz: Some(5.0),
        publish_hz: None,
        realtime_factor: None,
    };
    match world.control(&slower).await {
        Err(ClientError::Server(e)) => {
            assert_eq!(e.code, ErrorCode::OutOfRange, "{}", e.message);
            assert!(e.message.contains("robot \"a\""), "{}", e.message);
        }
        other => panic!("a step rate below a lidar's: {other:?}"),
    }
    assert_eq!(world.stats().await?[0].clock.step_hz, 100.0);
    server.stop().await
}
