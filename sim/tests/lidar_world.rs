//! Lidars in a world (issue 15): scans at their rate at the end of a step, other robots
//! seen and the robot's own footprint not, the same scans whether a batch of steps is
//! taken at once or one by one, and bit-identical on any number of threads.

mod common;

use common::{diff_p, omni_p, robot};
use fleetsim_proto::geometry::{Footprint, Obstacle};
use fleetsim_proto::sensor::{LidarNoise, LidarSpec, SensorSpec};
use fleetsim_proto::{Command, DriveSpec, Pose, RobotSpec};
use fleetsim_sim::World;

fn lidar(id: &str, beams: u32, rate_hz: f64) -> SensorSpec {
    SensorSpec::Lidar(LidarSpec {
        id: id.into(),
        pose: [0.1, 0.0, 0.0],
        fov: std::f64::consts::TAU,
        beams,
        range_min: 0.05,
        range_max: 20.0,
        rate_hz,
        noise: Some(LidarNoise {
            std: 0.01,
            dropout: 0.02,
        }),
    })
}

fn scanner(id: &str, x: f64, y: f64) -> RobotSpec {
    let mut s = robot(id, DriveSpec::Differential(diff_p()), Pose::new(x, y, 0.0));
    s.footprint = Some(Footprint::Circle {
        radius: 0.3,
        offset: [0.0, 0.0],
    });
    s.sensors = vec![lidar("front", 360, 10.0)];
    s
}

#[test]
fn a_lidar_scans_at_its_rate_at_the_end_of_a_step() {
    let mut world = World::with_seed(1);
    world
        .spawn(vec![scanner("a", 0.0, 0.0)], 0.0, 0.0)
        .expect("spawn");
    let mut times = Vec::new();
    for _ in 0..100 {
        world.step(0.01);
        times.extend(world.take_scans().into_iter().map(|(id, _, s)| {
            assert_eq!(id, "a");
            s.time
        }));
    }
    // The first at the end of the first step, then every 0.1 s of sim time.
    assert_eq!(times.len(), 11, "{times:?}");
    assert!((times[0] - 0.01).abs() < 1e-12);
    for (k, t) in times[1..].iter().enumerate() {
        assert!((t - 0.1 * (k + 1) as f64).abs() < 1e-9, "{times:?}");
    }
    assert_eq!(world.scans("a").expect("a robot").len(), 1);
    assert!(world.scans("nobody").is_none());
}

/// Scans not taken wait, at most 4 per sensor: a fast sensor loses its own oldest, not
/// a slow sensor's scans.
#[test]
fn a_fast_sensor_loses_its_own_oldest_scans_not_another_sensors() {
    let mut world = World::with_seed(1);
    let mut fast = scanner("fast", 0.0, 0.0);
    fast.sensors = vec![lidar("front", 8, 100.0)];
    let mut slow = scanner("slow", 5.0, 0.0);
    slow.sensors = vec![lidar("front", 8, 10.0)];
    world.spawn(vec![fast, slow], 0.0, 0.0).expect("spawn");
    for _ in 0..25 {
        world.step(0.01);
    }
    let taken: Vec<(String, f64)> = world
        .take_scans()
        .into_iter()
        .map(|(id, _, s)| (id, s.time))
        .collect();
    let of = |who: &str| -> Vec<f64> {
        taken
            .iter()
            .filter(|(id, _)| id == who)
            .map(|(_, t)| (t * 100.0).round() / 100.0)
            .collect()
    };
    assert_eq!(of("fast"), [0.22, 0.23, 0.24, 0.25], "{taken:?}");
    assert_eq!(of("slow"), [0.01, 0.1, 0.2], "{taken:?}");
    // Oldest first, across sensors.
    assert!(taken.windows(2).all(|w| w[0].1 <= w[1].1), "{taken:?}");
    assert_eq!(world.scans_dropped(), 21);
}

#[test]
fn other_robots_are_seen_and_the_own_footprint_is_not() {
    let mut world = World::new();
    let mut a = scanner("a", 0.0, 0.0);
    a.sensors = vec![SensorSpec::Lidar(LidarSpec {
        noise: None,
        ..match lidar("front", 4, 10.0) {
            SensorSpec::Lidar(l) => l,
        }
    })];
    // A disc of 0.5 m at 3 m east; nothing elsewhere.
    let mut b = robot("b", DriveSpec::Omni3(omni_p()), Pose::new(3.0, 0.0, 1.0));
    b.footprint = Some(Footprint::Circle {
        radius: 0.5,
        offset: [0.0, 0.0],
    });
    world.spawn(vec![a, b], 0.0, 0.0).expect("spawn");
    world.step(0.01);
    let scans = world.scans("a").expect("a robot");
    let ranges = &scans[0].1.ranges;
    // Beams at −π, −π/2, 0, π/2 from a sensor 0.1 m ahead of the robot's centre: the
    // east beam meets b's disc at 3 − 0.5 − 0.1; the others see nothing (a's own disc of
    // 0.3 around the sensor is not seen).
    assert_eq!(ranges.len(), 4);
    assert!((f64::from(ranges[2]) - 2.4).abs() < 1e-6, "{ranges:?}");
    for k in [0, 1, 3] {
        assert_eq!(ranges[k], f32::INFINITY, "beam {k}: {ranges:?}");
    }
}

/// A walled pen with robots driving about, each with a noisy lidar.
fn pen(seed: u64) -> World {
    let mut world = World::with_seed(seed);
    world
        .set_obstacles(&[
            Obstacle::Polyline {
                id: Some("pen".into()),
                points: vec![
                    [-1.0, -1.0],
                    [31.0, -1.0],
                    [31.0, 31.0],
                    [-1.0, 31.0],
                    [-1.0, -1.0],
                ],
            },
            Obstacle::Circle {
                id: Some("pillar".into()),
                center: [15.0, 15.0],
                radius: 2.0,
            },
        ])
        .expect("walls");
    let specs: Vec<RobotSpec> = (0..210)
        .map(|i| {
            let (x, y) = (1.0 + 2.0 * (i % 15) as f64, 1.0 + 2.0 * (i / 15) as f64);
            let mut s = scanner(&format!("r{i}"), x, y);
            // Rates that fall between steps, so that batches must stop for them.
            s.sensors = vec![lidar("l", 90 + i as u32 % 7, 7.0 + (i % 5) as f64)];
            s
        })
        .filter(|s| (s.pose.x - 15.0).hypot(s.pose.y - 15.0) > 2.6)
        .collect();
    world.spawn(specs, 0.0, 0.0).expect("spawn");
    drive(&mut world);
    world
}

/// Every robot on a circle of its own.
fn drive(world: &mut World) {
    let ids: Vec<String> = world.ids().map(String::from).collect();
    for (k, id) in ids.iter().enumerate() {
        let t = Command::Twist {
            vx: 0.3 + 0.01 * (k % 9) as f64,
            vy: 0.0,
            omega: 0.2 - 0.05 * (k % 8) as f64,
        };
        world.command(id, &t, 0.0).expect("command");
    }
}

/// Every robot's latest scans, in id order.
fn latest(world: &World) -> Vec<(String, f64, Vec<u32>)> {
    let mut ids: Vec<String> = world.ids().map(String::from).collect();
    ids.sort();
    ids.into_iter()
        .flat_map(|id| {
            let scans = world.scans(&id).expect("a robot");
            scans
                .into_iter()
                .map(|(_, s)| {
                    (
                        id.clone(),
                        s.time,
                        s.ranges.iter().map(|r| r.to_bits()).collect(),
                    )
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn a_batch_of_steps_scans_as_the_same_steps_one_by_one() {
    let (mut batch, mut single) = (pen(5), pen(5));
    batch.step_many(0.01, 250);
    for _ in 0..250 {
        single.step(0.01);
    }
    let (a, b) = (latest(&batch), latest(&single));
    assert!(!a.is_empty());
    assert_eq!(a, b);
    // The walls and pillar are seen: some beams return.
    assert!(a
        .iter()
        .any(|(_, _, r)| r.iter().any(|&x| f32::from_bits(x).is_finite())));
}

#[test]
fn scans_are_bit_identical_on_any_number_of_threads() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let mut world = pen(9);
            let mut all = Vec::new();
            for _ in 0..60 {
                world.step(0.01);
                for (id, _, s) in world.take_scans() {
                    all.push((
                        id,
                        s.time,
                        s.ranges.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
                    ));
                }
            }
            all
        })
    };
    let (one, two) = (run(1), run(2));
    assert!(one.len() > 1000, "{} scans", one.len());
    assert_eq!(one, two);
    // Another seed gives other noise.
    let other = {
        let mut world = pen(10);
        world.step(0.01);
        world.take_scans()
    };
    assert_ne!(
        other[0].2.ranges,
        one.iter()
            .find(|(id, _, _)| *id == other[0].0)
            .expect("same robot")
            .2
            .iter()
            .map(|&b| f32::from_bits(b))
            .collect::<Vec<_>>()
    );
}

#[test]
fn a_reset_repeats_the_scans_and_despawn_forgets_the_sensors() {
    let mut world = pen(3);
    world.step_many(0.01, 30);
    let first = latest(&world);
    world.reset(0.0);
    drive(&mut world);
    let ids: Vec<String> = world.ids().map(String::from).collect();
    assert!(world.scans(&ids[0]).expect("robot").is_empty());
    world.step_many(0.01, 30);
    assert_eq!(latest(&world), first);
    let spec = world.despawn(&ids[0]).expect("despawned");
    assert_eq!(spec.sensors.len(), 1, "the spec keeps its sensors");
    assert!(world.scans(&ids[0]).is_none());
    world.step_many(0.01, 30);
    assert!(world.take_scans().iter().all(|(id, _, _)| *id != ids[0]));
}
