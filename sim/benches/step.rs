//! Stepping and encoding benchmarks: a mixed fleet (every drive type in equal shares),
//! stepped in-process on 1 and 2 threads, and its frame encoded as JSON and as a binary
//! frame.
//!
//! `cargo bench -p fleetsim-sim --features parallel --bench step`
//! Throughput is reported in robot-steps (elements) per second.

mod common;

use common::fleet;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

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
    let mut group = c.benchmark_group("encode_frame");
    group.sample_size(10);
    for n in [1_000usize, 10_000] {
        let world = fleet(n);
        let frame = fleetsim_proto::Frame {
            scans: Vec::new(),
            server: "s0".into(),
            step: 1,
            time: 0.01,
            robots: world.states(),
            odometry: Vec::new(),
        };
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("json", n), &frame, |b, f| {
            b.iter(|| fleetsim_proto::codec::encode(f))
        });
        group.bench_with_input(BenchmarkId::new("binary", n), &frame, |b, f| {
            b.iter(|| fleetsim_proto::binary::encode_frame(f))
        });
    }
    group.finish();
}

criterion_group!(benches, stepping, encoding);
criterion_main!(benches);
