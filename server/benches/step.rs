//! Stepping and encoding benchmarks: a mixed fleet (every drive type in equal shares),
//! stepped in-process on 1 and 2 threads, and its frame encoded as JSON.
//!
//! `cargo bench -p fleetsim-server --features parallel --bench step`
//! Throughput is reported in robot-steps (elements) per second.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use fleetsim_proto::spec::*;
use fleetsim_proto::{Command, DriveSpec, Pose, RobotSpec, Twist};
use fleetsim_server::sim::World;

fn drives() -> [DriveSpec; 7] {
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

/// A mixed fleet of `n` robots, every one moving (steering ones with steering settled
/// half of the time, as a fleet in use would be).
pub fn fleet(n: usize) -> World {
    let drives = drives();
    let specs: Vec<RobotSpec> = (0..n)
        .map(|i| RobotSpec {
            id: format!("r{i}"),
            drive: drives[i % drives.len()],
            pose: Pose::new(i as f64 * 0.01, 0.0, 0.0),
            command_timeout: Some(0.0),
            server: None,
        })
        .collect();
    let mut w = World::new();
    w.spawn(specs, 0.0, 0.0).expect("valid fleet");
    for i in 0..n {
        let k = i as f64 * 1e-3;
        let _ = w.command(
            &format!("r{i}"),
            &Command::twist(Twist::new(0.3, 0.1, 0.2 + k.sin() * 0.1)),
            0.0,
        );
    }
    w
}

fn stepping(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    group.sample_size(10);
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        let mut world = fleet(n);
        group.throughput(Throughput::Elements(n as u64));
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            group.bench_with_input(
                BenchmarkId::new(format!("{threads}-thread"), n),
                &n,
                |b, _| b.iter(|| pool.install(|| world.step(0.01))),
            );
        }
    }
    group.finish();
}

fn encoding(c: &mut Criterion) {
    let mut group = c.benchmark_group("encode_frame_json");
    group.sample_size(10);
    for n in [1_000usize, 10_000] {
        let world = fleet(n);
        let frame = fleetsim_proto::Frame {
            server: "s0".into(),
            step: 1,
            time: 0.01,
            robots: world.states(),
        };
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &frame, |b, f| {
            b.iter(|| fleetsim_proto::codec::encode(f))
        });
    }
    group.finish();
}

criterion_group!(benches, stepping, encoding);
criterion_main!(benches);
