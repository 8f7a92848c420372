//! Go-to-pose on every drive type, in lockstep against a real server.

#![allow(clippy::unwrap_used)]

use fleetsim_client::goto::{self, goto_lockstep, Tolerance};
use fleetsim_client::ClientError;
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{Pose, RobotSpec};
use fleetsim_tests::*;
use std::f64::consts::PI;

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Goals relative to the robot's start: ahead, to the side facing back, and behind.
const GOALS: [(f64, f64, f64); 3] = [(2.0, 1.0, 0.5), (0.0, 1.5, PI), (-1.5, -0.5, -PI / 2.0)];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_drive_type_reaches_its_goals() {
    let mut cfg = config("goto", ClockMode::Lockstep);
    let mut limited = mixed_specs("g-limited-")
        .into_iter()
        .find(|s| s.drive.kind() == fleetsim_proto::DriveKind::Tricycle)
        .unwrap();
    if let fleetsim_proto::DriveSpec::Tricycle(p) = &mut limited.drive {
        p.max_steer_angle = 0.8; // a minimum turning radius: pure pursuit with reversing
    }
    limited.pose.x = 7.0;
    let specs: Vec<RobotSpec> = mixed_specs("g-")
        .into_iter()
        .chain([limited])
        .map(|mut s| {
            // Spread out; headings zero so the goals mean the same for all.
            s.pose = Pose::new(s.pose.x * 10.0, 0.0, 0.0);
            s
        })
        .collect();
    cfg.robots = specs.clone();
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let tol = Tolerance {
        position: 0.05,
        heading: 0.05,
    };
    for spec in &specs {
        let mut start = spec.pose;
        for (gx, gy, gt) in GOALS {
            let goal = Pose::new(start.x + gx, start.y + gy, gt);
            let reached = goto_lockstep(&world, &spec.id, goal, tol, 5, 60_000)
                .await
                .unwrap_or_else(|e| panic!("{} to {goal:?}: {e}", spec.id));
            let p = reached.pose;
            assert!(
                (p.x - goal.x).hypot(p.y - goal.y) <= tol.position,
                "{}: {p:?} vs {goal:?}",
                spec.id
            );
            assert!(
                wrap(p.theta - goal.theta).abs() <= tol.heading,
                "{}: {p:?}",
                spec.id
            );
            start = Pose::new(spec.pose.x, 0.0, 0.0);
            // back to the start for the next goal
            goto_lockstep(&world, &spec.id, start, tol, 5, 60_000)
                .await
                .unwrap_or_else(|e| panic!("{} back to start: {e}", spec.id));
        }
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unreachable_goal_is_reported() {
    let mut cfg = config("goto-no", ClockMode::Lockstep);
    cfg.robots = mixed_specs("");
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    // A car cannot reach a goal beside it, facing the other way, in 10 steps.
    let car = world.robot("ackermann").unwrap().info().await.unwrap();
    let p = car.spec.pose;
    let goal = Pose::new(p.x, p.y + 0.5, p.theta + PI);
    let err = goto_lockstep(&world, "ackermann", goal, Tolerance::default(), 1, 10)
        .await
        .unwrap_err();
    assert!(matches!(err, ClientError::Unreachable(_)), "{err}");
    // The kinematics helpers come from the server's own model.
    assert!((goto::min_turning_radius(&car.spec).unwrap() - 0.6 / 0.6f64.tan()).abs() < 1e-12);
    let diff = world.robot("differential").unwrap().info().await.unwrap();
    assert_eq!(goto::min_turning_radius(&diff.spec).unwrap(), 0.0);
    let (l, r) = goto::wheel_speeds(&diff.spec, 0.5, 1.0).unwrap();
    assert!((l - 0.3).abs() < 1e-12 && (r - 0.7).abs() < 1e-12);
    server.stop().await.unwrap();
}

/// A goal behind a wall: the robot drives into the wall and stalls there, and the
/// controller (which plans around nothing) gives up at once, naming the wall, instead of
/// pushing on until its step limit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_stalled_at_a_wall_is_given_up() {
    let mut cfg = config("goto-wall", ClockMode::Lockstep);
    cfg.obstacles = vec![fleetsim_proto::geometry::Obstacle::Segment {
        id: Some("wall".into()),
        a: [1.0, -5.0],
        b: [1.0, 5.0],
    }];
    cfg.robots = vec![differential("d")];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let goal = Pose::new(3.0, 0.0, 0.0);
    let err = goto_lockstep(&world, "d", goal, Tolerance::default(), 5, 60_000)
        .await
        .unwrap_err();
    let ClientError::Unreachable(why) = &err else {
        panic!("{err}");
    };
    assert!(why.contains("stalled at [\"wall\"]"), "{why}");
    let s = world.robot("d").unwrap().info().await.unwrap().state;
    assert!(s.stalled && s.pose.x < 1.0, "{s:?}");
    // Given up within moments of sim time, not at the step limit (600 s).
    assert!(s.time < 30.0, "gave up at t = {}", s.time);
    server.stop().await.unwrap();
}
