//! Walls and contact over the wire: a server with obstacles stops a robot at first
//! contact and says so in its state, a `contact` event and its stats; a spawn into
//! occupied space is refused with `occupied`.

use fleetsim_client::ClientError;
use fleetsim_proto::control::{ClockMode, EventKind};
use fleetsim_proto::geometry::{Footprint, Obstacle};
use fleetsim_proto::{Command, ErrorCode};
use fleetsim_tests::{config, differential, TestServer, WAIT};
use std::collections::BTreeMap;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_stops_at_a_wall_and_the_server_says_so() -> anyhow::Result<()> {
    let mut cfg = config("walls", ClockMode::Lockstep);
    cfg.obstacles = vec![Obstacle::Segment {
        id: Some("east".into()),
        a: [2.0, -3.0],
        b: [2.0, 3.0],
    }];
    let mut robot = differential("d");
    robot.footprint = Some(Footprint::Circle {
        radius: 0.3,
        offset: [0.0, 0.0],
    });
    cfg.robots = vec![robot];
    let server = TestServer::start(cfg).await?;
    let (_c, world) = server.connect().await?;
    let mut events = world.events().await?;

    // 1.7 m to contact at 0.5 m/s: 3.4 s, 340 steps; 400 steps reach it.
    let go = BTreeMap::from([(
        "d".to_string(),
        Command::Wheels {
            left: 0.5,
            right: 0.5,
        },
    )]);
    let states = world.step_states(400, go).await?;
    let s = &states[0];
    assert!(s.stalled, "{s:?}");
    assert_eq!(s.contacts, ["east"]);
    assert!(
        s.pose.x <= 1.7 && s.pose.x > 1.7 - 1e-3,
        "stopped at {}",
        s.pose.x
    );
    let ev = events
        .next_where(WAIT, |e| e.kind == EventKind::Contact)
        .await
        .expect("a contact event");
    assert_eq!(ev.robot.as_deref(), Some("d"));
    assert_eq!(ev.touching, ["east"]);
    assert_eq!(world.stats().await?[0].contacts, 1);
    let map = world.map().await?;
    assert_eq!(
        map[0].collisions,
        fleetsim_proto::geometry::Collisions::Stop
    );
    assert_eq!(map[0].obstacles.len(), 1);
    assert_eq!(map[0].obstacles[0].id(), Some("east"));

    // A spawn into the wall is refused, naming it.
    let mut on_wall = differential("w");
    on_wall.pose.x = 2.0;
    match world.spawn(&[on_wall]).await {
        Err(ClientError::Server(e)) => {
            assert_eq!(e.code, ErrorCode::Occupied);
            assert!(e.message.contains("east"), "{}", e.message);
        }
        other => panic!("spawned onto a wall: {other:?}"),
    }
    // Backing off frees it.
    let back = BTreeMap::from([(
        "d".to_string(),
        Command::Wheels {
            left: -0.5,
            right: -0.5,
        },
    )]);
    let s = &world.step_states(10, back).await?[0];
    assert!(
        !s.stalled && s.contacts.is_empty() && s.pose.x < 1.65,
        "{s:?}"
    );
    server.stop().await
}

/// The shipped ROS map (`examples/mapped.toml`): its wall cells stop a robot, its grey
/// (below `occupied_thresh`) cells do not, and `map/*` hands out the grid.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros_map_stops_robots_at_its_walls() -> anyhow::Result<()> {
    let mut cfg =
        fleetsim_server::Config::load(&fleetsim_tests::repo().join("examples/mapped.toml"))?;
    let base = config("mapped", ClockMode::Lockstep);
    cfg.world.name = base.world.name.clone();
    cfg.world.clock = ClockMode::Lockstep;
    cfg.zenoh = base.zenoh.clone();
    let server = TestServer::start(cfg).await?;
    let (_c, world) = server.connect().await?;
    let map = world.map().await?;
    let grid = map[0].grid.as_ref().expect("the grid");
    assert_eq!((grid.width, grid.height), (200, 120));
    // "diff" starts at (-4, -2) on grey (free) cells and drives east to the frame's inner
    // edge at x = 5 − 0.15; its box footprint reaches 0.16 m ahead of the axle.
    let go = BTreeMap::from([(
        "diff".to_string(),
        Command::Wheels {
            left: 1.0,
            right: 1.0,
        },
    )]);
    let states = world.step_states(1000, go).await?;
    let s = states.iter().find(|s| s.id == "diff").expect("diff");
    let wall = 5.0 - 0.15 - 0.16;
    assert!(s.stalled && s.contacts == ["map"], "{s:?}");
    assert!(
        s.pose.x <= wall && s.pose.x > wall - 1e-3,
        "stopped at {}",
        s.pose.x
    );
    server.stop().await
}
