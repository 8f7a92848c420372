//! fleetsim's side of the IR-SIM comparison (`bench/irsim_compare.py`): a mixed fleet of
//! differential, omnidirectional and Ackermann robots in equal shares, each driving a
//! circle of radius 1 m at 1 m/s, stepped 10 s at dt = 0.01 on one thread. Prints
//! `{"robots", "steps", "dt", "robot_steps_per_s": {median, min, max},
//! "position_error": {"differential", "omni3", "ackermann"}}` (the largest distance
//! after 10 s from the analytic circle, per drive type) as JSON on stdout.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench circle -- --robots 30`

mod common;

use common::arg;
use common::record::stats;
use fleetsim_proto::spec::{AckermannParams, DifferentialParams, Omni3Params};
use fleetsim_proto::{Command, DriveKind, DriveSpec, Pose, RobotSpec, Twist};
use fleetsim_sim::World;
use std::time::Instant;

const DT: f64 = 0.01;
const STEPS: usize = 1000;
const WHEELBASE: f64 = 0.6;

fn drive(i: usize) -> (DriveSpec, Command) {
    match i % 3 {
        0 => (
            DriveSpec::Differential(DifferentialParams {
                wheel_separation: 0.4,
                wheel_radius: 0.05,
                max_wheel_speed: 2.0,
            }),
            Command::twist(Twist::new(1.0, 0.0, 1.0)),
        ),
        1 => (
            DriveSpec::Omni3(Omni3Params {
                wheel_radius: 0.03,
                base_radius: 0.15,
                max_wheel_speed: 2.0,
            }),
            Command::twist(Twist::new(1.0, 0.0, 1.0)),
        ),
        // The rear axle midpoint on a 1 m circle: tan α = d/R; v is the front wheels'
        // speed, so v = 1/cos α gives 1 m/s at the rear axle. The steering reaches α
        // within half a millisecond (the largest rate a spec may have,
        // `limits::ANGULAR_RATE`, 1000 rad/s), before the run (see `SETTLE`).
        _ => {
            let alpha = WHEELBASE.atan();
            (
                DriveSpec::Ackermann(AckermannParams {
                    wheelbase: WHEELBASE,
                    track: 0.4,
                    wheel_radius: 0.08,
                    max_speed: 2.0,
                    max_steer_angle: 0.6,
                    max_steer_rate: fleetsim_proto::limits::ANGULAR_RATE.1,
                }),
                Command::Ackermann {
                    v: 1.0 / alpha.cos(),
                    steer: alpha,
                },
            )
        }
    }
}

/// How long the cars steer, standing still, before the run (s).
const SETTLE: f64 = 1e-3;

fn main() {
    let n = arg("--robots", 30);
    let repeats = arg("--repeats", 5);
    let spacing = 5.0;
    let cols = (n as f64).sqrt().ceil() as usize;
    let mut rates = Vec::new();
    let mut errors = [0.0f64; 3];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    for _ in 0..repeats {
        let mut world = World::new();
        let specs: Vec<RobotSpec> = (0..n)
            .map(|i| RobotSpec {
                sensors: Vec::new(),
                footprint: None,
                collisions: None,
                id: format!("r{i}"),
                drive: drive(i).0,
                pose: Pose::new(
                    (i % cols) as f64 * spacing,
                    (i / cols) as f64 * spacing,
                    0.0,
                ),
                command_timeout: Some(0.0),
                server: None,
                odometry: None,
            })
            .collect();
        world.spawn(specs.clone(), 0.0, 0.0).expect("a valid fleet");
        // Steer the cars into place standing still (IR-SIM's cars start already
        // steered): 1 ms at the steering rate limit covers α; nothing moves meanwhile.
        for (i, s) in specs.iter().enumerate() {
            if let Command::Ackermann { steer, .. } = drive(i).1 {
                let still = Command::Ackermann { v: 0.0, steer };
                world.command(&s.id, &still, 0.0).expect("a valid command");
            }
        }
        world.step(SETTLE);
        for (i, s) in specs.iter().enumerate() {
            world
                .command(&s.id, &drive(i).1, 0.0)
                .expect("a valid command");
        }
        let t = Instant::now();
        pool.install(|| (0..STEPS).for_each(|_| world.step(DT)));
        rates.push((n * STEPS) as f64 / t.elapsed().as_secs_f64());
        let time = world.time() - SETTLE;
        for s in &specs {
            let got = world.state(&s.id).expect("the robot").pose;
            // counter-clockwise about (x₀, y₀ + 1) from θ = 0
            let (x, y) = (s.pose.x + time.sin(), s.pose.y + 1.0 - time.cos());
            let k = match s.drive.kind() {
                DriveKind::Differential => 0,
                DriveKind::Omni3 => 1,
                _ => 2,
            };
            errors[k] = errors[k].max((got.x - x).hypot(got.y - y));
        }
    }
    let (median, min, max) = stats(rates);
    println!(
        "{}",
        serde_json::json!({
            "robots": n, "steps": STEPS, "dt": DT,
            "robot_steps_per_s": {"median": median, "min": min, "max": max},
            "position_error": {
                "differential": errors[0], "omni3": errors[1], "ackermann": errors[2],
            },
        })
    );
}
