//! Odometry against ground truth: quantisation only at zero error, the analytic drift of
//! known radius errors and slip, and bit-for-bit repeatable random errors.

use fleetsim_proto::spec::*;
use fleetsim_proto::{Command, DriveSpec, OdomState, OdometrySpec, Pose, RobotSpec};
use fleetsim_sim::World;
use std::f64::consts::TAU;

#[path = "../benches/common/mod.rs"]
mod common;

const DT: f64 = 0.01;

fn differential() -> DifferentialParams {
    DifferentialParams {
        wheel_separation: 0.4,
        wheel_radius: 0.05,
        max_wheel_speed: 1.5,
    }
}

/// Every drive type (the benchmark fleet's), with the radius of its encoded wheels and
/// the heading error one count per wheel can cause (the quantisation's heading bound).
fn drives() -> Vec<(DriveSpec, f64, f64)> {
    let q = |r: f64| TAU * r / 4096.0;
    common::drives()
        .into_iter()
        .map(|d| {
            let (r, heading) = match d {
                DriveSpec::Differential(p) => {
                    (p.wheel_radius, 2.0 * q(p.wheel_radius) / p.wheel_separation)
                }
                DriveSpec::DiffDynamics(p) => {
                    (p.wheel_radius, 2.0 * q(p.wheel_radius) / p.wheel_separation)
                }
                DriveSpec::Synchronous(p) => (p.wheel_radius, 2.0 * TAU / 4096.0),
                DriveSpec::Tricycle(p) => (
                    p.wheel_radius,
                    2.0 * q(p.wheel_radius) / p.rear_track.unwrap_or(p.wheelbase),
                ),
                DriveSpec::Ackermann(p) => (p.wheel_radius, 2.0 * q(p.wheel_radius) / p.track),
                DriveSpec::Omni3(p) => (p.wheel_radius, 2.0 * q(p.wheel_radius) / p.base_radius),
                DriveSpec::Mecanum(p) => (
                    p.wheel_radius,
                    2.0 * q(p.wheel_radius) / (p.half_length + p.half_width),
                ),
            };
            (d, r, heading)
        })
        .collect()
}

fn spec(id: &str, drive: DriveSpec, odometry: OdometrySpec) -> RobotSpec {
    RobotSpec {
        sensors: Vec::new(),
        footprint: None,
        collisions: None,
        id: id.into(),
        drive,
        pose: Pose {
            x: 1.0,
            y: -2.0,
            theta: 0.3,
        },
        command_timeout: Some(0.0),
        server: None,
        odometry: Some(odometry),
    }
}

fn twist(vx: f64, vy: f64, omega: f64) -> Command {
    Command::Twist { vx, vy, omega }
}

/// A long path of straight runs, arcs both ways, reversing, turning in place and
/// (for omni robots) sideways motion; 5 s per segment.
fn mixed_path() -> Vec<Command> {
    vec![
        twist(0.5, 0.0, 0.0),
        twist(0.4, 0.0, 0.5),
        twist(-0.3, 0.0, -0.4),
        twist(0.3, 0.2, 0.3),
        twist(0.6, 0.0, -0.8),
        twist(0.0, 0.0, 0.6),
        twist(0.2, -0.3, 0.0),
        twist(0.5, 0.0, 0.2),
    ]
}

/// Drive `ids` along `path`, `secs` per segment; returns the ground-truth path length of
/// each robot.
fn drive(world: &mut World, ids: &[String], path: &[Command], secs: f64) -> Vec<f64> {
    let mut length = vec![0.0; ids.len()];
    for cmd in path {
        for id in ids {
            world.command(id, cmd, 0.0).expect("command");
        }
        for _ in 0..(secs / DT).round() as usize {
            let before: Vec<_> = ids.iter().map(|id| pose_of(world, id)).collect();
            world.step(DT);
            for (k, id) in ids.iter().enumerate() {
                let p = pose_of(world, id);
                length[k] += (p.x - before[k].x).hypot(p.y - before[k].y);
            }
        }
    }
    length
}

fn pose_of(world: &World, id: &str) -> Pose {
    world.state(id).expect("robot").pose
}

fn odom(world: &World, id: &str) -> OdomState {
    world.odom_state(id).expect("odometry")
}

#[test]
fn zero_error_tracks_the_ground_truth_within_quantisation() {
    let drives = drives();
    let mut world = World::new();
    let specs: Vec<_> = drives
        .iter()
        .enumerate()
        .map(|(i, (d, _, _))| spec(&format!("r{i}"), *d, OdometrySpec::default()))
        .collect();
    let ids: Vec<String> = specs.iter().map(|s| s.id.clone()).collect();
    world.spawn(specs, 0.0, 0.0).expect("spawn");
    let length = drive(&mut world, &ids, &mixed_path(), 5.0);
    for (k, (d, r, heading_q)) in drives.iter().enumerate() {
        let o = odom(&world, &ids[k]);
        let q = TAU * r / 4096.0;
        // Each wheel is at most one count behind, so the heading is within `heading_q`
        // at every step, and the position within that heading times the path, plus a
        // few counts of distance.
        let bound = length[k] * heading_q + 4.0 * q;
        assert!(length[k] > 5.0, "{:?} moved only {} m", d.kind(), length[k]);
        assert!(
            o.position_error <= bound,
            "{:?}: position error {} > {bound} after {} m",
            d.kind(),
            o.position_error,
            length[k]
        );
        assert!(o.heading_error.abs() <= *heading_q, "{:?}: {o:?}", d.kind());
    }
}

#[test]
fn fine_encoders_reproduce_the_ground_truth() {
    // With 2³¹ counts per revolution only the integration is left: the estimate uses the
    // models' own exact arcs, so it matches the truth to rounding, and to the small
    // lateral creep of non-arc steps where the inputs change within a step (Ackermann
    // steering, torque-driven wheels).
    let fine = OdometrySpec {
        counts_per_rev: 1 << 31,
        steer_counts_per_rev: 1 << 31,
        ..OdometrySpec::default()
    };
    let drives = drives();
    let mut world = World::new();
    let specs: Vec<_> = drives
        .iter()
        .enumerate()
        .map(|(i, (d, _, _))| spec(&format!("r{i}"), *d, fine.clone()))
        .collect();
    let ids: Vec<String> = specs.iter().map(|s| s.id.clone()).collect();
    world.spawn(specs, 0.0, 0.0).expect("spawn");
    drive(&mut world, &ids, &mixed_path(), 5.0);
    for (k, (d, _, _)) in drives.iter().enumerate() {
        let o = odom(&world, &ids[k]);
        assert!(o.position_error < 1e-5, "{:?}: {o:?}", d.kind());
        assert!(o.heading_error.abs() < 1e-6, "{:?}: {o:?}", d.kind());
    }
}

#[test]
fn a_radius_error_gives_a_distance_error_of_epsilon_times_length() {
    // A straight run of length L with every wheel's radius off by ε: the odometry
    // reports L·(1 + ε), an error of εL, for every drive that can drive straight.
    let eps = 0.02;
    let (v, secs) = (0.5, 20.0);
    for (d, r, _) in drives() {
        let mut world = World::new();
        let o = OdometrySpec {
            radius_error: vec![eps],
            ..OdometrySpec::default()
        };
        world.spawn(vec![spec("r", d, o)], 0.0, 0.0).expect("spawn");
        let ids = ["r".to_string()];
        // Let torque-driven wheels settle before measuring, from where the estimate is.
        let length = drive(&mut world, &ids, &[twist(v, 0.0, 0.0)], secs)[0];
        let start = Pose {
            x: 1.0,
            y: -2.0,
            theta: 0.3,
        };
        let o = odom(&world, "r");
        let est = (o.pose.x - start.x).hypot(o.pose.y - start.y);
        let truth = (o.truth.x - start.x).hypot(o.truth.y - start.y);
        assert!((truth - length).abs() < 1e-9);
        let q = TAU * r / 4096.0;
        assert!(
            (est - truth - eps * length).abs() <= 2.0 * q,
            "{:?}: error {} vs εL = {}",
            d.kind(),
            est - truth,
            eps * length
        );
    }
}

#[test]
fn unequal_wheel_radii_give_the_predicted_heading_drift() {
    // A differential robot driving straight for L with ε_L = −e, ε_R = +e believes it
    // turned by Δθ = (d_R − d_L)/D = 2eL/D on an arc of length L: its estimate ends at
    // L·(sin Δθ/Δθ, (1 − cos Δθ)/Δθ) in the start frame.
    let e = 0.005;
    let p = differential();
    let mut world = World::new();
    let o = OdometrySpec {
        radius_error: vec![-e, e],
        ..OdometrySpec::default()
    };
    let mut s = spec("r", DriveSpec::Differential(p), o);
    s.pose = Pose::default();
    world.spawn(vec![s], 0.0, 0.0).expect("spawn");
    let length = drive(&mut world, &["r".into()], &[twist(0.8, 0.0, 0.0)], 15.0)[0];
    let o = odom(&world, "r");
    let dtheta = 2.0 * e * length / p.wheel_separation;
    let q = TAU * p.wheel_radius / 4096.0;
    let heading_q = 2.0 * q / p.wheel_separation;
    assert!(
        (o.pose.theta - dtheta).abs() <= heading_q,
        "{} vs {dtheta}",
        o.pose.theta
    );
    let (x, y) = (
        length * dtheta.sin() / dtheta,
        length * (1.0 - dtheta.cos()) / dtheta,
    );
    let err = (o.pose.x - x).hypot(o.pose.y - y);
    assert!(
        err <= length * heading_q + 4.0 * q,
        "estimate ({}, {}) vs predicted ({x}, {y})",
        o.pose.x,
        o.pose.y
    );
    // and the truth went straight
    assert!(o.truth.y.abs() < 1e-12 && o.truth.theta.abs() < 1e-12);
}

#[test]
fn acceleration_slip_overcounts_while_speeding_up() {
    // A kinematic robot reaches v in one step, at a = v/dt: the wheels turn
    // slip_accel·a·v·dt = slip_accel·v² more than the ground they cover, once.
    let k = 0.002;
    let v = 0.6;
    let mut world = World::new();
    let o = OdometrySpec {
        slip_accel: k,
        ..OdometrySpec::default()
    };
    let mut s = spec("r", DriveSpec::Differential(differential()), o);
    s.pose = Pose::default();
    world.spawn(vec![s], 0.0, 0.0).expect("spawn");
    let length = drive(
        &mut world,
        &["r".into()],
        &[twist(v, 0.0, 0.0), Command::Stop {}],
        3.0,
    )[0];
    let o = odom(&world, "r");
    let q = TAU * 0.05 / 4096.0;
    assert!(
        (o.pose.x - length - k * v * v).abs() <= 2.0 * q,
        "{} vs {}",
        o.pose.x - length,
        k * v * v
    );
}

#[test]
fn lateral_slip_moves_the_truth_outward_unseen_by_the_wheels() {
    let p = differential();
    let mk = |slip| OdometrySpec {
        slip_lateral: slip,
        ..OdometrySpec::default()
    };
    let mut world = World::new();
    let mut a = spec("slip", DriveSpec::Differential(p), mk(0.02));
    let mut b = spec("grip", DriveSpec::Differential(p), mk(0.0));
    a.pose = Pose::default();
    b.pose = Pose::default();
    world.spawn(vec![a, b], 0.0, 0.0).expect("spawn");
    // a quarter of a 1 m circle, counter-clockwise about (0, 1)
    let ids = ["slip".to_string(), "grip".to_string()];
    drive(
        &mut world,
        &ids,
        &[twist(0.5, 0.0, 0.5)],
        std::f64::consts::PI,
    );
    let (slip, grip) = (odom(&world, "slip"), odom(&world, "grip"));
    // the drive ran for 314 steps
    let th = 0.5 * 314.0 * DT;
    let circle = (th.sin(), 1.0 - th.cos());
    assert!((grip.truth.x - circle.0).abs() < 1e-9 && (grip.truth.y - circle.1).abs() < 1e-9);
    // Sliding outward along u(θ) = (sin θ, −cos θ) at v_lat = k·v·ω carries the circle's
    // centre by ∫ k·v·ω·u(ωt) dt = k·v·(1 − cos θ, −sin θ).
    let (k, v) = (0.02, 0.5);
    let want = (
        circle.0 + k * v * (1.0 - th.cos()),
        circle.1 - k * v * th.sin(),
    );
    let off = (slip.truth.x - want.0).hypot(slip.truth.y - want.1);
    assert!(
        off < 1e-4,
        "truth ({}, {}) vs {want:?}",
        slip.truth.x,
        slip.truth.y
    );
    let outward = k * v * std::f64::consts::SQRT_2;
    // the wheels saw the same motion
    assert!((slip.pose.x - grip.pose.x).abs() < 1e-9);
    assert!((slip.pose.y - grip.pose.y).abs() < 1e-9);
    assert!(slip.position_error > 0.9 * outward);
}

fn noisy() -> OdometrySpec {
    OdometrySpec {
        radius_error: vec![0.01],
        slip_accel: 0.001,
        slip_lateral: 0.01,
        noise: 0.002,
        lateral_noise: 0.001,
        encoders: true,
        ..OdometrySpec::default()
    }
}

/// A noisy mixed fleet of every drive type driven along the mixed path, stepped on a
/// pool of `threads` threads; its odometry messages.
fn noisy_run(seed: u64, threads: usize) -> Vec<OdomState> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut world = World::with_seed(seed);
        let mut specs = Vec::new();
        for copy in 0..150 {
            for (i, (d, _, _)) in drives().into_iter().enumerate() {
                specs.push(spec(&format!("r{i}_{copy}"), d, noisy()));
            }
        }
        let ids: Vec<String> = specs.iter().map(|s| s.id.clone()).collect();
        world.spawn(specs, 0.0, 0.0).expect("spawn");
        drive(&mut world, &ids, &mixed_path()[..4], 1.0);
        world.odom_states()
    })
}

fn bits(states: &[OdomState]) -> Vec<[u64; 6]> {
    states
        .iter()
        .map(|o| {
            [
                o.pose.x.to_bits(),
                o.pose.y.to_bits(),
                o.pose.theta.to_bits(),
                o.truth.x.to_bits(),
                o.truth.y.to_bits(),
                o.truth.theta.to_bits(),
            ]
        })
        .collect()
}

#[test]
fn one_seed_repeats_bit_for_bit_on_any_thread_count() {
    let a = noisy_run(7, 1);
    let b = noisy_run(7, 2);
    assert_eq!(a.len(), 7 * 150);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a, b);
    let c = noisy_run(8, 2);
    let differ = bits(&a)
        .iter()
        .zip(bits(&c))
        .filter(|(x, y)| **x != *y)
        .count();
    assert!(differ > a.len() * 9 / 10, "only {differ} robots differ");
    // The noise drifts the estimate (and the lateral slip the truth).
    assert!(a.iter().all(|o| o.position_error > 0.0));
}

#[test]
fn encoder_counts_follow_the_wheels() {
    // One metre straight on a differential drive: each wheel turns 1/(2πr) revolutions.
    let p = differential();
    let mut world = World::new();
    let o = OdometrySpec {
        encoders: true,
        ..OdometrySpec::default()
    };
    world
        .spawn(vec![spec("r", DriveSpec::Differential(p), o)], 0.0, 0.0)
        .expect("spawn");
    drive(&mut world, &["r".into()], &[twist(0.5, 0.0, 0.0)], 2.0);
    let enc = odom(&world, "r").encoders.expect("encoders");
    let want = (1.0 / (TAU * p.wheel_radius) * 4096.0).floor() as i64;
    assert!(enc.wheels.iter().all(|c| (c - want).abs() <= 1), "{enc:?}");
    assert_eq!(enc.steer, None);
    assert_eq!(enc.counts_per_rev, 4096);
}

#[test]
fn reset_odometry_puts_the_estimate_on_the_truth_or_a_given_pose() {
    let mut world = World::with_seed(3);
    let o = noisy();
    world
        .spawn(
            vec![
                spec("a", DriveSpec::Differential(differential()), o.clone()),
                spec("b", DriveSpec::Differential(differential()), o),
                RobotSpec {
                    odometry: None,
                    ..spec("plain", DriveSpec::Differential(differential()), noisy())
                },
            ],
            0.0,
            0.0,
        )
        .expect("spawn");
    drive(
        &mut world,
        &["a".into(), "b".into()],
        &mixed_path()[..3],
        2.0,
    );
    assert!(odom(&world, "a").position_error > 1e-4);
    // all or nothing
    let e = world
        .reset_odometry(&["a".into(), "plain".into()], None)
        .expect_err("plain has none");
    assert_eq!(e.code, fleetsim_proto::ErrorCode::NoOdometry);
    let e = world
        .reset_odometry(&["nope".into()], None)
        .expect_err("unknown");
    assert_eq!(e.code, fleetsim_proto::ErrorCode::UnknownRobot);
    assert!(odom(&world, "a").position_error > 1e-4);
    let reset = world.reset_odometry(&[], None).expect("reset");
    assert_eq!(reset, vec!["a".to_string(), "b".to_string()]);
    assert_eq!(odom(&world, "a").position_error, 0.0);
    let to = Pose {
        x: 5.0,
        y: 6.0,
        theta: 1.0,
    };
    world
        .reset_odometry(&["b".into()], Some(to))
        .expect("reset");
    let b = odom(&world, "b");
    assert!((b.pose.x - 5.0).abs() < 1e-12 && (b.pose.theta - 1.0).abs() < 1e-12);
    assert!(world.odom_state("plain").is_none());
}

#[test]
fn bad_odometry_specs_are_refused() {
    let bad = [
        OdometrySpec {
            counts_per_rev: 0,
            ..OdometrySpec::default()
        },
        OdometrySpec {
            radius_error: vec![0.1, 0.1, 0.1],
            ..OdometrySpec::default()
        },
        OdometrySpec {
            radius_error: vec![0.7],
            ..OdometrySpec::default()
        },
        OdometrySpec {
            noise: -1.0,
            ..OdometrySpec::default()
        },
        OdometrySpec {
            slip_accel: f64::NAN,
            ..OdometrySpec::default()
        },
    ];
    for o in bad {
        let mut world = World::new();
        let e = world
            .spawn(
                vec![spec(
                    "r",
                    DriveSpec::Differential(differential()),
                    o.clone(),
                )],
                0.0,
                0.0,
            )
            .expect_err("refused");
        assert!(world.is_empty(), "{o:?}");
        assert!(e.message.contains("odometry"), "{e}");
    }
}
