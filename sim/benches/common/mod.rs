//! The benchmark fleet shared by the bench targets: a mixed fleet, every drive type in
//! equal shares, every robot driven by a `twist`.

// Each bench target uses part of it.
#![allow(dead_code)]

use fleetsim_proto::spec::*;
use fleetsim_proto::{Command, DriveSpec, Pose, RobotSpec, Twist};
use fleetsim_sim::World;

pub mod record;

pub fn drives() -> [DriveSpec; 7] {
    [
        DriveSpec::Differential(DifferentialParams {
            wheel_separation: 0.4,
            wheel_radius: 0.05,
            max_wheel_speed: 1.0,
        }),
        DriveSpec::DiffDynamics(DiffDynamicsParams {
            wheel_separation: 0.4,
            wheel_radius: 0.05,
            mass: 10.0,
            com_offset: 0.05,
            inertia: 0.2,
            wheel_inertia: 0.002,
            friction: 0.05,
            max_torque: 0.5,
        }),
        DriveSpec::Synchronous(SynchronousParams {
            wheel_radius: 0.05,
            max_speed: 1.0,
            max_steer_rate: 2.0,
        }),
        DriveSpec::Tricycle(TricycleParams {
            wheelbase: 0.5,
            wheel_radius: 0.1,
            max_speed: 1.0,
            max_steer_angle: 1.5,
            rear_track: None,
        }),
        DriveSpec::Ackermann(AckermannParams {
            wheelbase: 0.6,
            track: 0.4,
            wheel_radius: 0.08,
            max_speed: 2.0,
            max_steer_angle: 0.6,
            max_steer_rate: 1.0,
        }),
        DriveSpec::Omni3(Omni3Params {
            wheel_radius: 0.03,
            base_radius: 0.15,
            max_wheel_speed: 1.0,
        }),
        DriveSpec::Mecanum(MecanumParams {
            wheel_radius: 0.05,
            half_length: 0.2,
            half_width: 0.15,
            max_wheel_speed: 1.0,
        }),
    ]
}

pub fn specs(n: usize) -> Vec<RobotSpec> {
    specs_from(0, n)
}

/// Robots `start..start + n` of the benchmark fleet.
pub fn specs_from(start: usize, n: usize) -> Vec<RobotSpec> {
    let drives = drives();
    (start..start + n)
        .map(|i| RobotSpec {
            sensors: Vec::new(),
            footprint: None,
            collisions: None,
            id: format!("r{i}"),
            drive: drives[i % drives.len()],
            pose: Pose::new(i as f64 * 0.01, 0.0, 0.0),
            command_timeout: Some(0.0),
            server: None,
            odometry: None,
        })
        .collect()
}

/// A mixed fleet of `n` robots, each driven by its own `twist`.
pub fn fleet(n: usize) -> World {
    let mut w = World::new();
    w.spawn(specs(n), 0.0, 0.0).expect("valid fleet");
    recommand(&mut w, 0);
    w
}

/// Give every robot of a [`fleet`] (ids `r0`, `r1`, …) a new `twist`, different for each
/// `round` (and without collecting the ids, so that memory figures see only the world).
pub fn recommand(w: &mut World, round: usize) {
    for i in 0..w.len() {
        let _ = w.command(&format!("r{i}"), &Command::twist(twist_of(i, round)), 0.0);
    }
}

/// The twist [`recommand`] gives robot `r{i}` in `round`.
pub fn twist_of(i: usize, round: usize) -> Twist {
    let k = i as f64 * 1e-3 + round as f64;
    Twist::new(0.3 - 0.02 * round as f64, 0.1, 0.2 + k.sin() * 0.1)
}

/// The handles of a [`fleet`]'s robots (ids `r0` … `r{n-1}`).
pub fn handles(w: &World, n: usize) -> Vec<fleetsim_sim::Handle> {
    (0..n)
        .map(|i| w.handle(&format!("r{i}")).expect("spawned"))
        .collect()
}

/// Two sets of twists for robots `r0` … `r{n-1}` of a [`fleet`], to alternate step by step
/// so that no step repeats the last one's inputs (a commanded fleet: nothing is cached).
pub fn alternating_twists(n: usize) -> [Vec<Command>; 2] {
    [0usize, 1].map(|round| {
        (0..n)
            .map(|i| {
                let k = i as f64 * 1e-3 + round as f64;
                Command::twist(Twist::new(
                    0.3 - 0.05 * round as f64,
                    0.1,
                    0.2 + k.sin() * 0.1,
                ))
            })
            .collect()
    })
}

/// Each of `sets` (a command per robot of `handles`, in order) as a batch by handle, for
/// `World::command_handles`.
pub fn batches<'a>(
    handles: &[fleetsim_sim::Handle],
    sets: &'a [Vec<Command>],
) -> Vec<Vec<(fleetsim_sim::Handle, &'a Command)>> {
    sets.iter()
        .map(|set| handles.iter().copied().zip(set.iter()).collect())
        .collect()
}

/// `count` walls of 2–6 m at random places and headings in a square of `side` (seeded).
pub fn walls(side: f64, count: usize) -> Vec<fleetsim_proto::geometry::Obstacle> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    (0..count)
        .map(|i| {
            let (x, y) = (rng.gen_range(0.0..side), rng.gen_range(0.0..side));
            let (len, a) = (
                rng.gen_range(2.0..6.0),
                rng.gen_range(0.0..std::f64::consts::TAU),
            );
            fleetsim_proto::geometry::Obstacle::Segment {
                id: Some(format!("w{i}")),
                a: [x, y],
                b: [x + len * f64::cos(a), y + len * f64::sin(a)],
            }
        })
        .collect()
}

/// A rayon pool of `threads` threads.
pub fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
}

/// The bench's `--robots N` argument, or `default`.
pub fn robots_arg(default: usize) -> usize {
    arg("--robots", default)
}

/// The value after `name` on the command line (`--seconds 10`), or `default`.
pub fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Move `s` off anything it was put on in `w`: tries on a spiral of `step` m per try
/// about where it stands, out to `reach` m; `false` (and `s` on the spiral's last
/// point) if none is free.
pub fn nudge_free(w: &World, s: &mut RobotSpec, step: f64, reach: f64) -> bool {
    let (x0, y0) = (s.pose.x, s.pose.y);
    let tries = (reach / step).floor() as usize + 1;
    (0..tries).any(|k| {
        let (r, a) = (step * k as f64, 2.4 * k as f64);
        s.pose.x = x0 + r * a.cos();
        s.pose.y = y0 + r * a.sin();
        w.check_spawn(std::slice::from_ref(s)).is_ok()
    })
}
